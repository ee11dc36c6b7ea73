# Random: a uniform action per robot.
name: random  # planner name (gnn | expert | dg | random)
