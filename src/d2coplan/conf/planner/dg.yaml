# DG: decentralized greedy over each robot's 1-hop neighbourhood.
defaults:
  - dg_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

name: dg  # planner name (gnn | expert | dg | random)
