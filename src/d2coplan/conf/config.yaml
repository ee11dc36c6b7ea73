# D2CoPlan experiment: the defaults list is the table of contents (one group per component).
# Run: python -m d2coplan.train [group=option] [key=value]   |   python -m d2coplan.evaluate
defaults:
  - config_schema  # typed schema (d2coplan.configs.Config): misspelt / ill-typed keys fail
  - world: paper  # geometry and randomness of a scene (d2coplan.world.WorldConfig)
  - planner: d2coplan  # d2coplan (learned; alias gnn) | expert | dg | random
  - mapper: oracle  # map given to the planner: oracle (ground truth) | dmp (learned predictor)
  - regime: separate  # how mapper and planner are trained together (used when mapper != oracle)
  - data: small  # labelled scenes (cached): small | paper
  - train: small  # optimiser and schedule: small | paper
  - evaluate: scaling  # what python -m d2coplan.evaluate runs (evaluate.kind)
  - report: null  # scale of experiment=report: cpu | paper | tiny
  - optional experiment: null  # a preset that overrides any of the above (experiment=paper)
  - override hydra/job_logging: when_used  # <job>.log appears only when something is logged
  - _self_

seed: 0  # seeds model init, shuffling and dropout (datasets have their own data.seed)
device: cpu  # torch device: cpu | cuda | cuda:0 | auto (cuda when available)

hydra:  # Hydra's own settings
  job:  # how each run (job) is executed
    chdir: false  # never rely on Hydra's chdir: everything is written under runtime.output_dir
