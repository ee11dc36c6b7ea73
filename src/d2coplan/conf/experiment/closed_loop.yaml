# @package _global_
# Closed-loop benchmark: Random, DG, Expert (greedy each step), imitation and RL D2CoPlan.
# Run: python -m d2coplan.evaluate experiment=closed_loop planner.checkpoint=PATH evaluate.rl_checkpoint=PATH
defaults:
  - override /evaluate: closed_loop  # conf/evaluate/closed_loop.yaml (d2coplan.experiments.closed_loop)
