# The paper's dataset size (40 000 scenes of 20 robots); generation takes a while, then is cached.
defaults:
  - data_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

n_scenes: 40000  # scenes generated (60/20/20 train/val/test split)
n_robots: 20  # robots per training scene (paper: 20)
seed: 0  # dataset seed (independent of the model seed)
cache_dir: ${oc.env:D2COPLAN_CACHE,.cache/d2coplan}  # cache folder; relative = to the launch dir
chunk: 2000  # scenes labelled per chunk (part of the cache key)
fresh_per_epoch: null  # train on the cached train split (the paper's protocol)
rollout_fraction: 0.0  # share of each epoch's fresh scenes that are states of closed-loop rollouts (DAgger), Expert-labelled
rollout_steps: 20  # episode length T of those rollouts (every visited state is kept)
rollout_policy: planner  # who drives the rollouts: planner (the model being trained: DAgger) | expert | dg
rollout_covered_once: false  # rollout states keep only the targets not covered yet in their episode
cost_to_go_horizon: 0  # > 0: one robot per rollout state is labelled by its cost-to-go over H Expert steps (AggreVaTe)
