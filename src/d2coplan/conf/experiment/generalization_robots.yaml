# @package _global_
# The paper's Table I: D2CoPlan trained on 10, 20 and 30 robots, each tested on 10, 20 and 30 robots.
# Run: python -m d2coplan.evaluate experiment=generalization_robots [data=paper train=paper ...]
# A Hydra multirun (one job per training team size); each job trains or reuses its checkpoint
# (d2coplan.reuse) and scores its row; the callback assembles table.md / table.csv / table.png in the
# sweep dir and prints the table. Options: d2coplan.experiments.generalization.GeneralizationConfig.
defaults:
  - override /evaluate: generalization  # conf/evaluate/generalization.yaml (axis n_robots)


hydra:
  mode: MULTIRUN  # one job per training team size (python ... hydra.mode=RUN data.n_robots=20 for one row)
  sweeper:
    params:
      data.n_robots: 10,20,30  # training team sizes (rows)
  callbacks:
    generalization_table:  # on_multirun_end: rows -> table.md / table.csv / table.png
      _target_: d2coplan.experiments.generalization.GeneralizationTable
      title: "Table I: generalization across team sizes"
