# @package _global_
# Closed-loop episodes in the TorchRL CoverageEnv: every planner on the same seeded episodes.
# Run: python -m d2coplan.evaluate experiment=rollout [planner.checkpoint=PATH] [evaluate.steps=20]
# Options are checked against d2coplan.experiments.rollout.RolloutConfig (unknown keys raise).
defaults:
  - override /evaluate: rollout  # conf/evaluate/rollout.yaml (d2coplan.experiments.rollout)
