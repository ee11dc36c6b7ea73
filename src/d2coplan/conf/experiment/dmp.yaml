# @package _global_
# Prediction and planning (the paper's Fig. 6 / Fig. 7): Oracle + Expert, DMP + DG and DMP + D2CoPlan,
# and the separate / joint / frozen regimes, all on the same moving-target test episodes.
# Run: python -m d2coplan.evaluate experiment=dmp [planner.checkpoint=PATH] [evaluate.regimes=[frozen]]
# Options are checked against d2coplan.experiments.dmp.DMPExperimentConfig (unknown keys raise).
defaults:
  - override /evaluate: dmp  # conf/evaluate/dmp.yaml (d2coplan.experiments.dmp)
  - override /mapper: dmp  # the learned map predictor (conf/mapper/dmp.yaml)
