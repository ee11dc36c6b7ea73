# @package _global_
# Prediction and planning (the paper's Fig. 6 / Fig. 7): Oracle + Expert, DMP + DG and DMP + D2CoPlan,
# and the separate / joint / frozen regimes, all on the same moving-target test episodes.
# Run: python -m d2coplan.evaluate experiment=dmp [planner.checkpoint=PATH] [evaluate.regimes=[frozen]]
# Options are checked against d2coplan.experiments.dmp.DMPExperimentOptions (unknown keys raise).
defaults:
  - override /evaluate: null  # replace the default evaluate option (scaling) by the node below
  - override /mapper: dmp  # the learned map predictor (conf/mapper/dmp.yaml)

evaluate:
  kind: dmp  # experiment module d2coplan.experiments.dmp
  regimes: [separate, joint, frozen]  # regimes run, each from conf/regime/<name>.yaml, in this order
  dg_dmp_from: separate  # Fig. 6: DMP + DG uses this regime's DMP (paper: trained on the map loss)
  d2coplan_from: frozen  # Fig. 6: DMP + D2CoPlan of this regime (paper: frozen)
  data: null  # dataset of every regime (null: the first regime file's data block, reused by all)
  pretrain: null  # planner pre-training shared by separate and frozen (null: the regime file's)
  overrides: {}  # per regime, merged onto conf/regime/<name>.yaml, e.g. {joint: {action_train: {epochs: 4}}}
