# Oracle mapper: planners see the ground-truth (next-step) coverage maps.
defaults:
  - oracle_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

name: oracle  # oracle | dmp (learned map predictor, conf/mapper/dmp.yaml)
