# @package _global_
# The paper's full run: 40 000 scenes, 1 500 epochs, 1 000 trials per team size (use a GPU).
defaults:
  - override /data: paper  # 40 000 scenes
  - override /train: paper  # 1 500 epochs, batch 64
  - override /planner/encoder: full  # the CNN over the whole G x G local map (paper)
  - override /planner/gnn/layer: graph_filter  # the K-tap graph filter of Li et al. (paper)
  - override /planner/gnn/edges: null  # the graph filter takes no edge features

device: auto  # cuda when available
planner:  # the paper's network
  gnn:  # aggregator
    features: [512, 128]  # two graph-filter layers of 512 and 128 features (paper)
data:  # the paper's data: its 24 000 cached training scenes, passed over 1 500 times
  fresh_per_epoch: null  # no new scenes per epoch
  rollout_fraction: 0.0  # and no rollout states (they are drawn with the fresh scenes)
evaluate:  # the scaling experiment at the paper's size
  trials: 1000  # paper: 1000 Monte Carlo trials per team size
  timing_trials: 100  # decisions timed per team size
