# The closed-loop benchmark (python -m d2coplan.evaluate experiment=closed_loop).
defaults:
  - closed_loop_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

kind: closed_loop  # experiment module d2coplan.experiments.closed_loop
planners: [random, dg, expert, imitation, rl]  # imitation needs planner.checkpoint, rl evaluate.rl_checkpoint
episodes: 64  # seeded episodes per setting (the same for every planner)
n_robots: 20  # robots per episode
steps: [10, 20]  # episode lengths T
moving: [false, true]  # static and moving targets
covered_once: [false, true]  # true: a target counts once per episode
seed: 777  # seed of the episodes
rl_checkpoint: null  # rl_planner.pt of python -m d2coplan.rl
dmp_checkpoint: null  # moving settings: the imitation planner reads this DMP (a regime run's dmp.pt)
reference: expert  # differences are reported in points of this planner's coverage
n_boot: 2000  # bootstrap resamples
