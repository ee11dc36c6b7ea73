# @package report
# The paper's scale: 40 000 scenes, 1 500 epochs, 1 000 trials per team size / table cell. For a GPU
# (device: auto); expect many GPU-hours for the four planners, most of it planner training.
defaults:
  - report_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

scale: paper  # name shown in the report
note: the paper's scale (40 000 scenes, 1 500 epochs, 1 000 trials); meant for a GPU  # one line in the report
device: auto  # cuda when available
world: {}  # the paper's world (conf/world/paper.yaml)
planner: {encoder: {_target_: d2coplan.nn.FullMapEncoder, sparse_first_conv: true}, gnn: {features: [512, 128], layer: {_target_: d2coplan.nn.GraphFilter}, edges: null}}  # pinned to the paper's D2CoPlan (full encoder, GNN [512, 128])
data: {n_scenes: 40000, chunk: 2000, fresh_per_epoch: null, rollout_fraction: 0.0}  # training scenes per planner (60/20/20 split)
train: {epochs: 1500, batch_size: 64, progress: false, logger: csv, eval_trials: 1000, loss: cross_entropy}  # paper schedule and loss
train_n_robots: 20  # the planner of scaling, Table II and the DMP regimes (paper: 20)
scaling: {planners: [expert, dg, random, d2coplan, expert_loop], n_robots: [4, 6, 8, 10, 20, 30, 40, 50], trials: 1000, timing_trials: 100, batch_size: 100}  # paper: 1000 trials
generalization: {trials: 1000, batch_size: 100}  # Tables I/II: 1000 Monte Carlo trials per cell
table1: {train: [10, 20, 30], test: [10, 20, 30]}  # Table I: train x test team sizes
table2: {train: 0.15, test: [0.05, 0.15, 0.25, 0.5]}  # Table II: train density, test densities
dmp:  # Fig. 6/7; the paper trains the DMP 2000 epochs on 5 scenes of 20 robots
  enabled: true  # false: the section says it was not run
  evaluate:
    data: {n_scenes: 1000, n_robots: 20}  # moving-target episodes shared by every regime
    overrides:  # per regime, merged onto conf/regime/<name>.yaml
      separate: {map_train: {epochs: 2000, train_scenes: 5}}  # paper: 2000 epochs, 5 scenes
      frozen: {action_train: {epochs: 2000, train_scenes: 5}}  # paper: 2000 epochs, 5 scenes
      joint: {action_train: {epochs: 200}}  # not stated in the paper: planner + DMP from scratch
closed_loop:  # RL fine-tuning of the planner (conf/rl.yaml: the default run) and experiment=closed_loop
  rl: {}  # the default python -m d2coplan.rl (60 iterations, covered_once, T = 20, 20 robots)
  evaluate: {episodes: 64}  # static and moving, covered_once or not, T = 10 and 20
parts: [scaling, table1, table2, dmp, closed_loop]  # which parts run
label: paper network  # the planner above (add a compare: block for a second one beside it)
