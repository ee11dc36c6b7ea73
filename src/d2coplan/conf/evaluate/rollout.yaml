# The rollout experiment (python -m d2coplan.evaluate experiment=rollout).
defaults:
  - rollout_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

kind: rollout  # experiment module d2coplan.experiments.rollout
planners: [expert, dg, random, d2coplan]  # also: oracle (world.moving only); d2coplan needs planner.checkpoint
num_envs: 8  # episodes rolled out in parallel (the env's batch)
n_robots: 20  # robots per episode
steps: 10  # T: steps per episode (the env truncates after T)
reward: team  # team (shared coverage) | marginal (each robot's gain in index order)
covered_once: false  # true: a target counts only the first time it is covered in an episode
seed: 1234  # seed of the episodes (the same for every planner)
snapshots: [0, 3, 6, 9]  # steps drawn in rollout_episode.png
episode: 0  # which episode rollout_episode.png draws
