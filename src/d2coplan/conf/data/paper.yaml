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
