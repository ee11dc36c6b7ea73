# The paper's Fig. 4 / Fig. 5: coverage and runtime vs team size for Expert, DG, Random, D2CoPlan.
defaults:
  - scaling_schema  # typed schema (d2coplan.experiments.scaling.ScalingConfig)
  - _self_

kind: scaling  # experiment module d2coplan.experiments.<kind>
n_robots: [4, 6, 8, 10, 20, 30, 40, 50]  # team sizes N evaluated
trials: 20  # scenes per team size (paper: 1000)
timing_trials: 5  # scenes per team size timed one decision at a time
planners: [expert, dg, random, d2coplan, expert_loop]  # planners compared (d2coplan uses planner.checkpoint; expert_loop = the loop Expert, timed only)
batch_size: 100  # scenes per planner call while scoring coverage
seed: 1234  # seed of the evaluation scenes (independent of the training data)
train_if_missing: true  # no planner.checkpoint: train one with the data/train config first
