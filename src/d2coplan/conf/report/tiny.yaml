# @package report
# Tiny scale for the tests: a 40 x 40 grid, a few scenes, one epoch; a minute or so on one core.
# Numbers at this scale only show that every part runs end to end.
defaults:
  - report_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

scale: tiny  # name shown in the report
note: smoke test of every part (40 x 40 grid, 1 epoch); the numbers mean nothing  # one line in the report
device: null  # null: keep the top-level device
world: {grid: 40, step: 8, sensing_range: 3, comm_range: 12.0}  # merged onto world for every part
planner: {gnn: {features: [16, 8]}}  # merged onto planner (the crop encoder; small and fast)
data: {n_scenes: 30, fresh_per_epoch: null, rollout_fraction: 0.0}  # training scenes per planner (60/20/20 split)
train: {epochs: 1, batch_size: 8, progress: false, logger: none, eval_trials: 4}  # merged onto train
train_n_robots: 20  # the planner of scaling, Table II and the DMP regimes
scaling: {planners: [expert, dg, random, d2coplan], n_robots: [4, 8], trials: 4, timing_trials: 2, batch_size: 4}  # merged onto evaluate/scaling.yaml
generalization: {trials: 6, batch_size: 6}  # Tables I/II: test scenes per cell, scenes per call
table1: {train: [10, 20, 30], test: [10, 20, 30]}  # Table I: train x test team sizes
table2: {train: 0.15, test: [0.05, 0.15, 0.25, 0.5]}  # Table II: train density, test densities
dmp:  # Fig. 6/7 (d2coplan.experiments.dmp); evaluate is merged onto experiment/dmp.yaml's evaluate
  enabled: true  # false: the section says it was not run
  evaluate:
    data: {n_scenes: 10, n_robots: 6}  # moving-target episodes shared by every regime
    pretrain: {epochs: 1, batch_size: 6}  # unused when the report's planner is given (it is)
    overrides:  # per regime, merged onto conf/regime/<name>.yaml
      separate: {map_train: {epochs: 1, batch_size: 6, train_scenes: null, val_scenes: null}, eval_batch_size: 6}
      joint: {action_train: {epochs: 1, batch_size: 6}, eval_batch_size: 6}
      frozen: {action_train: {epochs: 1, batch_size: 6, train_scenes: null, val_scenes: null}, eval_batch_size: 6}
  closed_loop: {episodes: 2, steps: [2], settings: [{n_robots: 3, steps: 2, moving: true, covered_once: true}], n_boot: 20}  # the chain over whole episodes
closed_loop:  # RL fine-tuning of the planner (conf/rl.yaml) and experiment=closed_loop (conf/evaluate/closed_loop.yaml)
  rl: {n_robots: 4, max_steps: 3, collector: {num_envs: 2, iterations: 2}, ppo: {epochs: 1, minibatch: 3, critic_warmup: 1}, eval_episodes: 0, eval_every: 0, threads: 1}
  evaluate: {episodes: 3, n_robots: [4], steps: [2, 3], settings: [{n_robots: 3, steps: 2, moving: false, covered_once: true}], n_boot: 20}
parts: [scaling, table1, table2, dmp, closed_loop]  # which parts run
label: D2CoPlan  # the planner above
compare:  # a second planner on the same scenes (only the parts listed)
  label: wider
  planner: {gnn: {features: [24, 8]}}
  parts: [scaling, table2]
