# @package report
# The default report scale: the paper's world on this CPU, the default recipe first and the paper's
# network beside it on the same scenes (planner training dominates; the three Table I planners cost
# 0.5x, 1x and 1.5x one 20-robot planner, and the 20-robot one is shared by scaling, Table II and
# the DMP regimes).
defaults:
  - report_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

scale: cpu  # name shown in the report
note: the default recipe (2 000 fresh scenes per epoch x 54 epochs) and the paper's network (2 000 scenes x 8 epochs; paper 40 000 x 1 500) on the same scenes  # one line in the report
device: null  # null: keep the top-level device (cpu)
world: {}  # the paper's world (conf/world/paper.yaml)
planner: {}  # the default recipe (conf/planner/d2coplan.yaml)
data: {}  # the default data (8 000 cached scenes for val/test, 2 000 fresh scenes per epoch)
train: {progress: false, logger: csv, eval_trials: 100}  # the default schedule (54 epochs of batch 16)
train_n_robots: 20  # the planner of scaling, Table II and the DMP regimes (paper: 20)
scaling: {planners: [expert, dg, random, d2coplan, expert_loop], n_robots: [4, 6, 8, 10, 20, 30, 40, 50], trials: 100, timing_trials: 10, batch_size: 50}  # paper: 1000 trials
generalization: {trials: 200, batch_size: 50}  # Tables I/II: test scenes per cell (paper: 1000)
table1: {train: [10, 20, 30], test: [10, 20, 30]}  # Table I: train x test team sizes
table2: {train: 0.15, test: [0.05, 0.15, 0.25, 0.5]}  # Table II: train density, test densities
dmp:  # Fig. 6/7 (d2coplan.experiments.dmp); evaluate is merged onto experiment/dmp.yaml's evaluate
  enabled: true  # false: the section says it was not run
  evaluate:
    data: {n_scenes: 400, n_robots: 20}  # moving-target episodes shared by every regime (240 train)
    overrides: {}  # per regime, merged onto conf/regime/<name>.yaml (their CPU-sized defaults)
  closed_loop: {episodes: 64}  # the chain over whole episodes (report/closed_loop_part.CHAIN; null: not run)
closed_loop:  # RL fine-tuning of the planner (conf/rl.yaml: the default run) and experiment=closed_loop
  rl: {}  # the default python -m d2coplan.rl (60 iterations, covered_once, T = 20, 20 robots)
  # static and moving, covered_once or not, T = 10 and 20 (20 robots), the two covered_once settings
  # with headroom and the default recipe's team sizes 4, 10, 50 (static, T = 20); 64 episodes each
  evaluate: {episodes: 64, settings: [{n_robots: 5, steps: 5, moving: false, covered_once: true}, {n_robots: 10, steps: 3, moving: false, covered_once: true}, {n_robots: 4, steps: 20, moving: false, covered_once: false}, {n_robots: 10, steps: 20, moving: false, covered_once: false}, {n_robots: 50, steps: 20, moving: false, covered_once: false}]}
parts: [scaling, table1, table2, dmp, closed_loop]  # which parts run
label: D2CoPlan  # the planner above: the default recipe
compare:  # the paper's network beside it, on the same scenes (applied on top of the dicts above)
  label: paper network
  planner: {encoder: {_target_: d2coplan.nn.FullMapEncoder, sparse_first_conv: true}, gnn: {features: [512, 128], layer: {_target_: d2coplan.nn.GraphFilter}, edges: null}}  # the paper's D2CoPlan (full encoder [4, 8, 16], GNN [512, 128])
  data: {n_scenes: 2000, fresh_per_epoch: null, rollout_fraction: 0.0}  # 2 000 cached scenes (60/20/20 split); paper: 40 000
  train: {epochs: 8, batch_size: 64, loss: cross_entropy}  # paper: 1 500 epochs, cross-entropy
  parts: [scaling, table1, table2, dmp]
