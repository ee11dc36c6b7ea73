# Generalization tables (the paper's Tables I and II): one row per training value of the axis.
defaults:
  - generalization_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

kind: generalization  # experiment module d2coplan.experiments.generalization
axis: n_robots  # what train and test vary: n_robots (Table I) | density (Table II)
test: [10, 20, 30]  # test team sizes (columns); the grid and ranges stay those of world
trials: 100  # test scenes per cell (paper: 1000)
batch_size: 50  # scenes per planner call
seed: 4321  # seed of the test scenes (the same scenes for every row of a column)
baselines: [dg]  # also scored against Expert on the same scenes (dg | random)
cache_dir: null  # checkpoint cache root (null: data.cache_dir); entries in <root>/planners
