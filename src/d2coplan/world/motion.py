"""Moving targets (docs/conventions.md): linear motion with reflection, and episode samples.

Conventions (written down here because the paper leaves them open):

* The targets of a scene are its occupied cells at ``t = 0`` (one target per cell), listed in
  row-major order and padded to the batch's largest count ``T`` with a ``valid`` mask.
* Each target draws one integer velocity ``(v_row, v_col)`` uniformly from ``[-v, v]^2``
  (``v = config.max_speed``; zero is allowed, so some targets stand still). With
  ``config.shared_velocity`` all targets of a scene share one draw.
* Reflection at the border is the mirror rule applied per axis: a coordinate that steps past
  ``G - 1`` by ``d`` cells lands on ``G - 1 - d`` and its velocity on that axis flips sign (likewise
  past ``0``). Over ``t`` steps this is the closed form ``q = (p + v t) mod 2(G-1)``, then
  ``q -> 2(G-1) - q`` when ``q > G-1`` (exact for ``|v| <= G-1``; :func:`move_targets` uses it).
* Several targets may share a cell after moving. **Targets are counted** (docs/conventions.md):
  :func:`target_counts` gives targets per cell, and every planner input map, Expert gain and label,
  coverage score and observed map holds those counts, i.e. a cell holding k targets adds k. Only
  the DMP predicts occupancy (``counts > 0``, :func:`target_occupancy`), as in the paper.
* Count maps are stored compactly as :func:`count_dtype` (uint8 at the paper's ``v = 2``): every
  cell holds at most :func:`max_targets_per_cell` targets, since the targets start in distinct
  cells and, per velocity and axis, the folded motion maps at most two start coordinates onto one.
* An episode sample observes steps ``t = 0 .. H-1`` (``H = config.history``) with static robots, and
  its ground truth is the target counts at ``t = H`` ("the next step").
"""

from __future__ import annotations

import torch
from tensordict import tensorclass

from .config import WorldConfig
from .geometry import local_map_masks
from .scenes import Scenes, check_scenes, check_targets, sample_scenes


def max_targets_per_cell(config: WorldConfig) -> int:
    """Upper bound on the targets one cell can hold in ``config``'s world (1 for static targets).

    Targets start in distinct cells; for one velocity, ``p -> reflect(p + v t)`` sends at most two
    coordinates of ``[0, G-1]`` to one cell per axis, so at most 4 targets per distinct velocity
    (``(2v+1)^2`` of them, 1 when shared) meet in a cell; never more than the draws.
    """
    if not config.moving:
        return 1
    v = int(config.max_speed)
    velocities = 1 if config.shared_velocity else (2 * v + 1) ** 2
    return max(1, min(int(config.n_target_draws), 4 * velocities))


def count_dtype(config: WorldConfig) -> torch.dtype:
    """Smallest integer dtype holding every count of ``config``'s world: uint8 (paper), int16, int32."""
    m = max_targets_per_cell(config)
    if m <= torch.iinfo(torch.uint8).max:
        return torch.uint8
    return torch.int16 if m <= torch.iinfo(torch.int16).max else torch.int32


def target_positions(targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Targets of each scene as cells: long ``[B, T, 2]`` and a bool ``valid [B, T]`` mask.

    ``targets`` is bool occupancy ``[B, G, G]`` (one target per occupied cell, as sampled at
    ``t = 0``); ``T`` is the largest target count in the batch and padded slots hold cell ``(0, 0)``
    with ``valid = False``. Targets are in row-major cell order.
    """
    if targets.dtype != torch.bool:
        raise TypeError(
            f"target_positions needs bool occupancy (one target per cell), got {targets.dtype}"
        )
    b, g = targets.shape[0], targets.shape[-1]
    flat = targets.reshape(b, g * g)
    counts = flat.sum(1)
    t = int(counts.max()) if b else 0
    # a stable descending sort puts the occupied cells first, in increasing cell index
    order = torch.sort(flat.to(torch.int8), dim=1, descending=True, stable=True).indices[:, :t]
    valid = torch.arange(t, device=targets.device)[None, :] < counts[:, None]
    cells = torch.where(valid, order, torch.zeros_like(order))
    return torch.stack([cells // g, cells % g], dim=-1), valid


def sample_velocities(
    config: WorldConfig, n_scenes: int, n_targets: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Integer velocities uniform in ``[-v, v]^2``: long ``[B, T, 2]``, one per target, or one per
    scene broadcast to all its targets when ``config.shared_velocity``."""
    v = config.max_speed
    shape = (n_scenes, 1 if config.shared_velocity else n_targets, 2)
    vel = torch.randint(-v, v + 1, shape, generator=generator)
    return vel.expand(n_scenes, n_targets, 2) if config.shared_velocity else vel


def reflect(coord: torch.Tensor, grid: int) -> torch.Tensor:
    """Fold unbounded integer coordinates onto ``[0, G-1]`` by mirror reflection at both borders."""
    period = 2 * (grid - 1)
    if period == 0:
        return torch.zeros_like(coord)
    q = torch.remainder(coord, period)
    return torch.where(q > grid - 1, period - q, q)


def move_targets(
    config: WorldConfig, positions: torch.Tensor, velocities: torch.Tensor, steps: torch.Tensor
) -> torch.Tensor:
    """Cells of every target after each of ``steps`` (long ``[S]``): long ``[B, S, T, 2]``.

    ``positions``/``velocities`` are long ``[B, T, 2]``; reflection as in the module docstring.
    """
    steps = torch.as_tensor(steps, dtype=torch.long, device=positions.device)
    unfolded = positions[:, None] + velocities[:, None] * steps[None, :, None, None]
    return reflect(unfolded, config.grid)


def target_counts(grid: int, positions: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Targets per cell: long ``[..., G, G]`` from cells ``[..., T, 2]`` and ``valid [..., T]``."""
    lead = positions.shape[:-2]
    flat_pos = (positions[..., 0] * grid + positions[..., 1]).reshape(-1, positions.shape[-2])
    w = valid.expand(*lead, valid.shape[-1]).reshape(flat_pos.shape).long()
    counts = torch.zeros(flat_pos.shape[0], grid * grid, dtype=torch.long, device=positions.device)
    counts.scatter_add_(1, flat_pos, w)
    return counts.view(*lead, grid, grid)


def target_occupancy(grid: int, positions: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Occupancy (at least one target in the cell): bool ``[..., G, G]``."""
    return target_counts(grid, positions, valid) > 0


@tensorclass
class Episodes:
    """A batch of B moving-target episode samples (robots static within a sample).

    Fields:
        counts: integer ``[B, H+1, G, G]`` (uint8 for :func:`sample_episodes` at paper values; any
            of uint8/int16/int32/long >= 0), targets per cell at ``t = 0 .. H``; the first H steps
            are observed, step H is the next-step ground truth.
        robots: long ``[B, N, 2]``.
    """

    counts: torch.Tensor
    robots: torch.Tensor

    def __post_init__(self) -> None:
        o, r = self.counts, self.robots
        if o.dim() != len(self.batch_size) + 3 or o.shape[-1] != o.shape[-2] or o.shape[-3] < 2:
            raise ValueError(f"counts must be [B, H+1, G, G] with H >= 1, got {tuple(o.shape)}")
        if o.dtype == torch.bool:
            raise TypeError("counts must be integer targets per cell, got torch.bool occupancy")
        check_targets(o)
        if r.dim() != len(self.batch_size) + 2 or r.shape[-1] != 2 or r.dtype != torch.long:
            raise ValueError(f"robots must be long [B, N, 2], got {r.dtype} {tuple(r.shape)}")

    @property
    def occupancy(self) -> torch.Tensor:
        """Target occupancy ``counts > 0``: bool ``[B, H+1, G, G]`` (what the DMP predicts)."""
        return self.counts > 0

    @property
    def grid(self) -> int:
        """Grid side G."""
        return self.counts.shape[-1]

    @property
    def history_length(self) -> int:
        """Observed steps H."""
        return self.counts.shape[-3] - 1

    @property
    def n_robots(self) -> int:
        """Robots per scene N."""
        return self.robots.shape[-2]

    @property
    def next_scenes(self) -> Scenes:
        """Ground truth at the next step ``t = H`` (count targets): every Expert label and coverage
        score uses it."""
        return Scenes(targets=self.counts[:, -1], robots=self.robots, batch_size=self.batch_size)

    def history(self, config: WorldConfig) -> torch.Tensor:
        """Each robot's observations: float ``[B, N, H, G, G]``, channel h = the targets inside its
        own plus window at step ``t = h`` (see :func:`observation_history`)."""
        return observation_history(config, self)


def observation_history(config: WorldConfig, episodes: Episodes) -> torch.Tensor:
    """Robot i's observed target counts at ``t = 0, ..., H-1`` inside its own window: float
    ``[B, N, H, G, G]``."""
    check_scenes(config, episodes.next_scenes)
    mask = local_map_masks(config, episodes.robots)  # [B, N, G, G]
    return (mask[:, :, None] * episodes.counts[:, None, :-1]).float()


def sample_episodes(
    config: WorldConfig,
    n_scenes: int,
    n_robots: int,
    generator: torch.Generator | None = None,
) -> Episodes:
    """Sample B episodes: scenes as in :func:`sample_scenes` (targets at ``t = 0``), one velocity draw
    per target (or per scene), ``config.history`` observed steps and the next step; ``counts`` are
    :func:`count_dtype` (uint8 at paper values).

    Reproducible for a seeded ``generator`` and a given ``n_scenes`` (``T`` is per batch).
    """
    scenes = sample_scenes(config, n_scenes, n_robots, generator)
    pos, valid = target_positions(scenes.targets)
    vel = sample_velocities(config, n_scenes, pos.shape[1], generator)
    traj = move_targets(config, pos, vel, torch.arange(config.history + 1))  # [B, H+1, T, 2]
    counts = target_counts(config.grid, traj, valid[:, None]).to(count_dtype(config))
    return Episodes(counts=counts, robots=scenes.robots, batch_size=[n_scenes])
