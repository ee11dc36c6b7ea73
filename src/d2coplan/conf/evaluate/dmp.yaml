# The dmp experiment (python -m d2coplan.evaluate experiment=dmp).
defaults:
  - dmp_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

kind: dmp  # experiment module d2coplan.experiments.dmp
regimes: [separate, joint, frozen]  # regimes run, each from conf/regime/<name>.yaml, in this order
dg_dmp_from: separate  # Fig. 6: DMP + DG uses this regime's DMP (paper: trained on the map loss)
d2coplan_from: frozen  # Fig. 6: DMP + D2CoPlan of this regime (paper: frozen)
data: null  # dataset of every regime (null: the first regime file's data block, reused by all)
pretrain: null  # planner pre-training shared by separate and frozen (null: the regime file's)
overrides: {}  # per regime, merged onto conf/regime/<name>.yaml, e.g. {joint: {action_train: {epochs: 4}}}
