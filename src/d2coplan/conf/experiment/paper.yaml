# @package _global_
# The paper's full run: 40 000 scenes, 1 500 epochs, 1 000 trials per team size (use a GPU).
defaults:
  - override /data: paper  # 40 000 scenes
  - override /train: paper  # 1 500 epochs, batch 64
  - override /planner/encoder: full  # the CNN over the whole G x G local map (paper)

device: auto  # cuda when available
evaluate:  # the scaling experiment at the paper's size
  trials: 1000  # paper: 1000 Monte Carlo trials per team size
  timing_trials: 100  # decisions timed per team size
