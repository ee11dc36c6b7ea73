# DG: decentralized greedy over each robot's 1-hop neighbourhood.
name: dg  # planner name (gnn | expert | dg | random)
