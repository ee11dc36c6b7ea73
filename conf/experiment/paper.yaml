# @package _global_
# The paper's full run: 40 000 scenes, 1 500 epochs, 1 000 trials per team size (use a GPU).
defaults:
  - override /data: paper
  - override /train: paper

device: auto  # cuda when available
planner:  # the paper's network
  encoder:  # map encoder
    kind: full  # the CNN over the whole G x G local map (paper)
evaluate:  # the scaling experiment at the paper's size
  trials: 1000  # paper: 1000 Monte Carlo trials per team size
  timing_trials: 100  # decisions timed per team size
