# Expert: centralized greedy on the global ground-truth map (the teacher).
defaults:
  - expert_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

name: expert  # planner name (gnn | expert | dg | random)
