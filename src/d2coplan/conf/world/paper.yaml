# The paper's world (docs/conventions.md); fields of d2coplan.world.WorldConfig.
defaults:
  - world_schema  # typed schema: misspelt or ill-typed keys fail at composition
  - _self_

grid: 100  # G: the ground is G x G cells
sensing_range: 6  # r_s: Chebyshev radius a robot sees
step: 20  # d_s: length of one motion primitive (cells)
comm_range: 20.0  # r_c: robots within this Euclidean distance are neighbours
density: 0.15  # fraction of G^2 cells drawn (with replacement) from the mixture as targets
min_components: 10  # fewest Gaussian bumps in the target mixture
max_components: 30  # most Gaussian bumps in the target mixture
sigmas: [20.0, 30.0, 40.0, 50.0]  # bump widths, drawn uniformly per bump
flip_prob: 0.5  # probability that a bump is negated
graph_shift: spectral  # spectral (A / lambda_max) | symmetric (D^-1/2 A D^-1/2) | degree (D^-1 A: a robot computes it)
moving: false  # targets move linearly (docs/conventions.md); false = static scenes
max_speed: 2  # moving targets: integer velocity per axis in [-v, v]
shared_velocity: false  # moving targets: one velocity for all targets of a scene
history: 3  # moving targets: observed steps stacked as channels for the map predictor
