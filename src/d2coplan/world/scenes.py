"""Batched scenes and their sampling from the paper's Gaussian-mixture target density."""

from __future__ import annotations

import torch
from tensordict import tensorclass

from .config import WorldConfig


@tensorclass
class Scenes:
    """A batch of B coverage scenes on one G x G grid with N robots each.

    Fields:
        targets: ``[B, G, G]``, bool occupancy (one target per occupied cell: static scenes) or
            integer counts >= 0 (uint8/int16/int32/long: targets per cell, moving targets).
        robots: long ``[B, N, 2]``, each robot's ``(row, col)`` cell.
    """

    targets: torch.Tensor
    robots: torch.Tensor

    def __post_init__(self) -> None:
        t, r = self.targets, self.robots
        if t.dim() != len(self.batch_size) + 2 or t.shape[-1] != t.shape[-2]:
            raise ValueError(f"targets must be [B, G, G], got shape {tuple(t.shape)}")
        check_targets(t)
        if r.dim() != len(self.batch_size) + 2 or r.shape[-1] != 2:
            raise ValueError(f"robots must be [B, N, 2] (row, col), got shape {tuple(r.shape)}")
        if r.dtype != torch.long:
            raise TypeError(f"robots must be torch.long, got {r.dtype}")
        g = t.shape[-1]
        if r.numel() and (r.min() < 0 or r.max() >= g):
            bad = r[(r < 0) | (r >= g)][0].item()
            raise ValueError(f"robot coordinate {bad} is off the grid; allowed: [0, {g - 1}]")

    @property
    def grid(self) -> int:
        """Grid side G."""
        return self.targets.shape[-1]

    @property
    def n_robots(self) -> int:
        """Robots per scene N."""
        return self.robots.shape[-2]


#: Integer dtypes a target-count map may have (bool is occupancy: one target per cell).
COUNT_DTYPES = (torch.uint8, torch.int16, torch.int32, torch.int64)


def check_targets(targets: torch.Tensor) -> None:
    """Raise unless ``targets`` is bool occupancy or non-negative integer counts (any shape);
    costs one min over count maps, nothing for bool."""
    if not isinstance(targets, torch.Tensor):
        raise TypeError(f"targets must be a torch.Tensor, got {type(targets).__name__}")
    if targets.dtype == torch.bool:
        return
    if targets.dtype not in COUNT_DTYPES:
        raise TypeError(
            f"targets must be torch.bool occupancy or integer counts "
            f"(uint8/int16/int32/int64), got {targets.dtype}"
        )
    if targets.dtype != torch.uint8 and targets.numel() and int(targets.min()) < 0:
        raise ValueError(
            f"target counts must be >= 0, got {int(targets.min())} (a cell holds k >= 0 targets)"
        )


def check_robots(grid: int, robots: torch.Tensor, dtype: torch.dtype | None = torch.long) -> None:
    """Raise unless ``robots`` is ``[..., N, 2]`` of ``dtype`` (any integer dtype for ``None``) with
    every cell on the ``grid``; costs one min/max."""
    if not isinstance(robots, torch.Tensor):
        raise TypeError(f"robots must be a torch.Tensor, got {type(robots).__name__}")
    if dtype is not None and robots.dtype != dtype:
        want = "torch.long" if dtype == torch.long else str(dtype)
        raise TypeError(f"robots must be {want}, got {robots.dtype}")
    if robots.dtype.is_floating_point or robots.dtype.is_complex or robots.dtype == torch.bool:
        raise TypeError(f"robots must hold integer cells, got {robots.dtype}")
    if robots.dim() < 2 or robots.shape[-1] != 2:
        raise ValueError(f"robots must be [B, N, 2] (row, col), got shape {tuple(robots.shape)}")
    if not robots.numel():
        return
    lo, hi = torch.stack(torch.aminmax(robots)).tolist()  # one device sync
    if lo < 0 or hi >= grid:
        bad = robots[(robots < 0) | (robots >= grid)][0].item()
        raise ValueError(f"robot coordinate {bad} is off the grid; allowed: [0, {grid - 1}]")


def check_scenes(config: WorldConfig, scenes: Scenes) -> None:
    """Raise ``ValueError``/``TypeError`` unless ``scenes`` fit ``config``: same grid, targets
    ``[B, G, G]`` (bool occupancy or counts >= 0), long robots ``[B, N, 2]`` on the grid.

    Run where scenes are used, since a ``Scenes`` can be changed after construction (a field
    replaced, robots moved in place); it costs one min/max over the robots.
    """
    t = scenes.targets
    check_targets(t)
    if t.dim() < 2 or t.shape[-1] != t.shape[-2]:
        raise ValueError(f"targets must be [B, G, G], got shape {tuple(t.shape)}")
    if scenes.grid != config.grid:
        raise ValueError(
            f"scenes have grid {scenes.grid} but the WorldConfig has grid={config.grid}"
        )
    check_robots(config.grid, scenes.robots)


def mixture_weights(
    config: WorldConfig, n_scenes: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """The scene's Gaussian mixture over cells, shifted by its minimum: float ``[B, G*G]`` >= 0 (unnormalised)."""
    g, k_max = config.grid, config.max_components
    k = torch.randint(
        config.min_components, config.max_components + 1, (n_scenes,), generator=generator
    )
    active = torch.arange(k_max)[None, :] < k[:, None]  # [B, K]
    mu = torch.rand(n_scenes, k_max, 2, generator=generator) * g
    sig_idx = torch.randint(0, len(config.sigmas), (n_scenes, k_max), generator=generator)
    sigma = torch.tensor(config.sigmas, dtype=torch.float32)[sig_idx]  # [B, K]
    flip = torch.rand(n_scenes, k_max, generator=generator) < config.flip_prob
    sign = torch.where(flip, -1.0, 1.0) * active
    cells = torch.arange(g, dtype=torch.float32)
    # exp(-|x-mu|^2 / 2s^2) factorises over rows and cols, so the sum over bumps is one batched matmul
    inv = -0.5 / sigma[..., None] ** 2
    er = torch.exp((cells - mu[..., 0:1]) ** 2 * inv)
    ec = torch.exp((cells - mu[..., 1:2]) ** 2 * inv)
    dens = torch.bmm((er * sign[..., None]).transpose(1, 2), ec).view(n_scenes, g * g)
    dens -= dens.min(dim=1, keepdim=True).values
    flat = dens.sum(dim=1) <= 0  # a constant mixture: fall back to uniform
    if bool(flat.any()):
        dens[flat] = 1.0
    return dens


def mixture_density(
    config: WorldConfig, n_scenes: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Sample the Gaussian-mixture categorical density over cells: float ``[B, G*G]``, rows sum to 1."""
    w = mixture_weights(config, n_scenes, generator)
    return w / w.sum(dim=1, keepdim=True)


def sample_targets(
    config: WorldConfig, n_scenes: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Draw ``density * G^2`` cells with replacement from the mixture: bool ``[B, G, G]`` occupancy."""
    g = config.grid
    weights = mixture_weights(config, n_scenes, generator)  # multinomial normalises itself
    idx = torch.multinomial(weights, config.n_target_draws, replacement=True, generator=generator)
    occ = torch.zeros(n_scenes, g * g, dtype=torch.bool)
    occ.scatter_(1, idx, True)
    return occ.view(n_scenes, g, g)


def sample_robots(
    config: WorldConfig, n_scenes: int, n_robots: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Robot cells uniform on the grid (sharing allowed): long ``[B, N, 2]``."""
    return torch.randint(0, config.grid, (n_scenes, n_robots, 2), generator=generator)


def _check_counts(n_scenes: int, n_robots: int) -> None:
    for name, v, low in (("n_scenes", n_scenes, 0), ("n_robots", n_robots, 1)):
        if isinstance(v, bool) or not isinstance(v, int):
            raise TypeError(f"{name} must be an int, got {v!r}")
        if v < low:
            raise ValueError(f"{name}={v} is out of range; allowed: >= {low}")


def sample_scenes(
    config: WorldConfig,
    n_scenes: int,
    n_robots: int,
    generator: torch.Generator | None = None,
) -> Scenes:
    """Sample B scenes (targets ``[B, G, G]``, robots ``[B, N, 2]``); reproducible for a seeded generator."""
    _check_counts(n_scenes, n_robots)
    targets = sample_targets(config, n_scenes, generator)
    robots = sample_robots(config, n_scenes, n_robots, generator)
    return Scenes(targets=targets, robots=robots, batch_size=[n_scenes])
