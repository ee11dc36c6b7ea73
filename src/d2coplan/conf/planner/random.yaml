# Random: a uniform action per robot.
defaults:
  - random_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

name: random  # planner name (gnn | expert | dg | random)
