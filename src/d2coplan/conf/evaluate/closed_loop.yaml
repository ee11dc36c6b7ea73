# The closed-loop benchmark (python -m d2coplan.evaluate experiment=closed_loop).
defaults:
  - closed_loop_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

kind: closed_loop  # experiment module d2coplan.experiments.closed_loop
planners: [random, dg, expert, imitation, rl]  # imitation needs planner.checkpoint, rl evaluate.rl_checkpoint; dmp_dg (DG on the DMP belief) runs with evaluate.dmp_checkpoint
episodes: 64  # seeded episodes per setting (the same for every planner)
# Settings, in this order: the cross product n_robots x moving x covered_once x steps, then each
# entry of settings. A setting's episodes depend on its n_robots and on episodes and seed only.
n_robots: [20]  # team sizes of the cross product, each >= 1 (e.g. [4, 10, 20, 50]; [] = only settings)
steps: [10, 20]  # episode lengths T of the cross product, each >= 1
moving: [false, true]  # static and moving targets
covered_once: [false, true]  # true: a target counts once per episode (the table adds % of all targets, the ceiling)
settings:  # explicit extra settings {n_robots >= 1, steps >= 1, moving: bool, covered_once: bool}; [] = none
  # covered_once with headroom: the per-step Expert covers 68.5 % / 77.3 % of the targets (paper world, 64 episodes)
  - {n_robots: 5, steps: 5, moving: false, covered_once: true}
  - {n_robots: 10, steps: 3, moving: false, covered_once: true}
seed: 777  # seed of the episodes
rl_checkpoint: null  # rl_planner.pt of python -m d2coplan.rl
dmp_checkpoint: null  # moving settings: the imitation planner reads this DMP (a regime run's dmp.pt)
reference: expert  # differences are reported in points of this planner's coverage
n_boot: 2000  # bootstrap resamples
