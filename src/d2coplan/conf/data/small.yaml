# The default CPU run's data: 2 000 new Expert-labelled scenes every epoch for training (labels are
# nearly free here), and the cached 8 000 scenes' val/test splits (1 600 scenes each) for scoring.
defaults:
  - data_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

n_scenes: 8000  # scenes generated (60/20/20 train/val/test split)
n_robots: 20  # robots per training scene (paper: 20)
seed: 0  # dataset seed (independent of the model seed)
cache_dir: ${oc.env:D2COPLAN_CACHE,.cache/d2coplan}  # cache folder; relative = to the launch dir
chunk: 2000  # scenes labelled per chunk (part of the cache key)
fresh_per_epoch: 2000  # new training scenes per epoch (seed stream fresh_data); null = the cached train split
rollout_fraction: 0.5  # share of each epoch's fresh scenes that are states of closed-loop rollouts (DAgger), Expert-labelled
rollout_steps: 20  # episode length T of those rollouts (every visited state is kept)
rollout_policy: planner  # who drives the rollouts: planner (the model being trained: DAgger) | expert | dg
rollout_covered_once: false  # rollout states keep only the targets not covered yet in their episode
cost_to_go_horizon: 0  # > 0: one robot per rollout state is labelled by its cost-to-go over H Expert steps (AggreVaTe)
