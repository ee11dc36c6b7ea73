# @package _global_
# The paper's Table II: D2CoPlan trained at 15 % target density, tested at 5, 15, 25 and 50 %.
# Run: python -m d2coplan.evaluate experiment=generalization_density [data=paper train=paper ...]
# A Hydra multirun over the training density (one job here; add values to train at several); each job
# trains or reuses its checkpoint and scores its row; the callback writes table.md / .csv / .png.
defaults:
  - override /evaluate: generalization  # conf/evaluate/generalization.yaml

evaluate:  # conf/evaluate/generalization.yaml, with the density axis
  axis: density  # what train and test vary: n_robots (Table I) | density (Table II)
  test: [0.05, 0.15, 0.25, 0.5]  # test target densities (columns); robots = data.n_robots

hydra:
  mode: MULTIRUN  # one job per training density
  sweeper:
    params:
      world.density: 0.15  # training target density (rows); paper: 0.15
  callbacks:
    generalization_table:  # on_multirun_end: rows -> table.md / table.csv / table.png
      _target_: d2coplan.experiments.generalization.GeneralizationTable
      title: "Table II: generalization across target density"
