# Expert: centralized greedy on the global ground-truth map (the teacher).
name: expert  # planner name (gnn | expert | dg | random)
