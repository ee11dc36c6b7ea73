# @package _global_
# One reproduction report: scaling (Fig. 4/5), Table I, Table II and the map predictor (Fig. 6/7),
# each next to the paper's values, in REPORT.md + figures/ in the run dir.
# Run: python -m d2coplan.evaluate experiment=report [report=cpu|paper|tiny] [evaluate.docs_dir=docs]
# Options: d2coplan.experiments.report.ReportConfig / ReportScaleConfig (unknown keys raise).
defaults:
  - override /report: cpu  # the scale (conf/report/<name>.yaml): cpu | paper | tiny
  - override /evaluate: report  # conf/evaluate/report.yaml (d2coplan.experiments.report)
