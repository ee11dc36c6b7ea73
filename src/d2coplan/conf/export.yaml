# Per-robot programs of a trained planner: python -m d2coplan.export planner.checkpoint=PATH [key=value]
# Its own primary config (d2coplan.deploy.config.ExportConfig): misspelt or ill-typed keys fail.
defaults:
  - export_schema  # typed schema: keys checked at composition, ranges before any work
  - override hydra/job_logging: stdout  # log to the terminal, write no export.log
  - _self_

planner:  # the trained planner
  checkpoint: ???  # planner.pt of python -m d2coplan.train (or its run dir); required
  trusted_modules: []  # your own modules the checkpoint's spec may import
out: null  # folder the programs are written to; null = robot_programs/ beside the checkpoint (pretrained: ./robot_programs)
max_neighbours: 32  # D: neighbour rows each program takes (1..4096; a robot with more is refused)
formats: [torch, onnx]  # torch (torch.export .pt2) and/or onnx (onnxruntime; what a robot runs)
message_dtype: float32  # how messages travel: float32 | float16 | int8 (one float32 scale per message)

hydra:  # Hydra's own settings
  job:  # how the run is executed
    chdir: false  # paths are taken from the launch directory
  output_subdir: null  # the export writes nothing but its programs folder
  run:  # where Hydra's run dir would be (unused: nothing is written there)
    dir: .
