# @package _global_
# The paper's Table I: D2CoPlan trained on 10, 20 and 30 robots, each tested on 10, 20 and 30 robots.
# Run: python -m d2coplan.evaluate experiment=generalization_robots [data=paper train=paper ...]
# A Hydra multirun (one job per training team size); each job trains or reuses its checkpoint
# (d2coplan.reuse) and scores its row; the callback assembles table.md / table.csv / table.png in the
# sweep dir and prints the table. Options: d2coplan.experiments.generalization.GeneralizationOptions.
defaults:
  - override /evaluate: null  # replace the default evaluate option (scaling) by the node below

evaluate:
  kind: generalization  # experiment module d2coplan.experiments.generalization
  axis: n_robots  # what train and test vary: n_robots (Table I) | density (Table II)
  test: [10, 20, 30]  # test team sizes (columns); the grid and ranges stay those of world
  trials: 100  # test scenes per cell (paper: 1000)
  batch_size: 50  # scenes per planner call
  seed: 4321  # seed of the test scenes (the same scenes for every row of a column)
  baselines: [dg]  # also scored against Expert on the same scenes (dg | random)
  cache_dir: null  # checkpoint cache root (null: data.cache_dir); entries in <root>/planners

hydra:
  mode: MULTIRUN  # one job per training team size (python ... hydra.mode=RUN data.n_robots=20 for one row)
  sweeper:
    params:
      data.n_robots: 10,20,30  # training team sizes (rows)
  callbacks:
    generalization_table:  # on_multirun_end: rows -> table.md / table.csv / table.png
      _target_: d2coplan.experiments.generalization.GeneralizationTable
      title: "Table I: generalization across team sizes"
