# planner=gnn: the former name of planner=d2coplan (the same planner, kept as an alias).
defaults:
  - d2coplan  # conf/planner/d2coplan.yaml
  - _self_
