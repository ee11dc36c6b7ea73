"""Action footprints, coverage and local coverage maps, batched over scenes."""

from __future__ import annotations

import torch

from .config import WorldConfig
from .scenes import Scenes, check_robots, check_scenes

#: Number of motion primitives: 0 stay, 1 up, 2 down, 3 left, 4 right.
N_ACTIONS = 5
ACTION_NAMES = ("stay", "up", "down", "left", "right")
#: Unit (row, col) direction of each action: long ``[A, 2]``.
ACTION_DIRECTIONS = torch.tensor([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=torch.long)


def _robots_of(scenes_or_robots: Scenes | torch.Tensor) -> torch.Tensor:
    return scenes_or_robots.robots if isinstance(scenes_or_robots, Scenes) else scenes_or_robots


def next_cells(config: WorldConfig, robots: Scenes | torch.Tensor) -> torch.Tensor:
    """Cell reached by every action, clipped to the grid: long ``[B, N, A, 2]`` from robots ``[B, N, 2]``."""
    r = _robots_of(robots)
    moved = r[..., None, :] + config.step * ACTION_DIRECTIONS.to(r.device)
    return moved.clamp(0, config.grid - 1)


def footprints(config: WorldConfig, scenes: Scenes | torch.Tensor) -> torch.Tensor:
    """Inclusive boxes ``(r0, r1, c0, c1)`` swept by every action: long ``[B, N, A, 4]``.

    The box spans the current and the new cell, padded by ``sensing_range`` and clipped to the grid.
    """
    if isinstance(scenes, Scenes):
        check_scenes(config, scenes)  # a Scenes may have been changed since it was built
    else:
        check_robots(config.grid, scenes, dtype=None)
    r = _robots_of(scenes)
    nxt = next_cells(config, r)
    cur = r[..., None, :].expand_as(nxt)
    lo = torch.minimum(cur, nxt) - config.sensing_range
    hi = torch.maximum(cur, nxt) + config.sensing_range
    lo, hi = lo.clamp(0, config.grid - 1), hi.clamp(0, config.grid - 1)
    return torch.stack([lo[..., 0], hi[..., 0], lo[..., 1], hi[..., 1]], dim=-1)


def box_mask(boxes: torch.Tensor, grid: int) -> torch.Tensor:
    """Rasterise inclusive boxes ``[..., 4]`` into bool masks ``[..., G, G]``."""
    ar = torch.arange(grid, device=boxes.device)
    rows = (ar >= boxes[..., 0:1]) & (ar <= boxes[..., 1:2])
    cols = (ar >= boxes[..., 2:3]) & (ar <= boxes[..., 3:4])
    return rows[..., :, None] & cols[..., None, :]


def union_mask(boxes: torch.Tensor, grid: int) -> torch.Tensor:
    """Union of M inclusive boxes per scene ``[B, M, 4]`` as bool ``[B, G, G]`` (2-D difference array)."""
    b, m = boxes.shape[:2]
    diff = torch.zeros(b, (grid + 1) * (grid + 1), dtype=torch.int32, device=boxes.device)
    r0, r1, c0, c1 = boxes.unbind(-1)
    w = grid + 1
    one = torch.ones(b, m, dtype=torch.int32, device=boxes.device)
    diff.scatter_add_(1, r0 * w + c0, one)
    diff.scatter_add_(1, r0 * w + c1 + 1, -one)
    diff.scatter_add_(1, (r1 + 1) * w + c0, -one)
    diff.scatter_add_(1, (r1 + 1) * w + c1 + 1, one)
    count = diff.view(b, w, w).cumsum(1).cumsum(2)[:, :grid, :grid]
    return count > 0


def chosen_footprints(config: WorldConfig, scenes: Scenes, actions: torch.Tensor) -> torch.Tensor:
    """Boxes of the chosen actions: long ``[B, N, 4]`` from actions long ``[B, N]``."""
    check_actions(scenes, actions)
    fp = footprints(config, scenes)
    return fp.gather(2, actions[..., None, None].expand(-1, -1, 1, 4)).squeeze(2)


def check_actions(scenes: Scenes, actions: torch.Tensor) -> None:
    """Raise a clear error unless ``actions`` is long ``[B, N]`` with values in ``[0, A-1]``."""
    want = (*scenes.batch_size, scenes.n_robots)
    if tuple(actions.shape) != tuple(want):
        raise ValueError(f"actions must have shape {list(want)} (B, N), got {list(actions.shape)}")
    if actions.dtype != torch.long:
        raise TypeError(f"actions must be torch.long, got {actions.dtype}")
    if actions.numel() and (actions.min() < 0 or actions.max() >= N_ACTIONS):
        bad = actions[(actions < 0) | (actions >= N_ACTIONS)][0].item()
        raise ValueError(f"action {bad} is out of range; allowed: [0, {N_ACTIONS - 1}]")


def coverage_mask(config: WorldConfig, scenes: Scenes, actions: torch.Tensor) -> torch.Tensor:
    """Cells seen by the team's joint action: bool ``[B, G, G]``."""
    return union_mask(chosen_footprints(config, scenes, actions), config.grid)


def moved_robots(config: WorldConfig, robots: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Each robot's cell after its action (clipped): long ``[B, N, 2]`` from ``[B, N, 2]`` and
    actions long ``[B, N]``."""
    cells = next_cells(config, robots)  # [B, N, A, 2]
    return cells.gather(2, actions[..., None, None].expand(-1, -1, 1, 2)).squeeze(2)


def static_step(
    config: WorldConfig, scenes: Scenes, actions: torch.Tensor, covered_once: bool = False
) -> tuple[torch.Tensor, Scenes]:
    """One closed-loop step on static targets: the team's coverage long ``[B]`` of ``actions``
    ``[B, N]`` and the next state (robots moved; with ``covered_once`` the swept targets gone)."""
    seen = coverage_mask(config, scenes, actions)
    covered = (seen & scenes.targets).flatten(1).sum(1)
    targets = scenes.targets & ~seen if covered_once else scenes.targets
    robots = moved_robots(config, scenes.robots, actions)
    return covered, Scenes(targets=targets, robots=robots, batch_size=[robots.shape[0]])


def coverage(config: WorldConfig, scenes: Scenes, actions: torch.Tensor) -> torch.Tensor:
    """Targets inside the union of the chosen footprints (overlap counts once): long ``[B]``.

    With count targets a cell holding k targets adds k; bool occupancy is one target per cell.
    """
    mask = coverage_mask(config, scenes, actions)
    return (mask * scenes.targets).flatten(1).sum(1, dtype=torch.long)


def local_map_masks(config: WorldConfig, robots: Scenes | torch.Tensor) -> torch.Tensor:
    """Each robot's window, the union of its five footprints (a plus): bool ``[B, N, G, G]``."""
    fp = footprints(config, robots)  # [B, N, A, 4]
    up, down, left, right = fp[..., 1, :], fp[..., 2, :], fp[..., 3, :], fp[..., 4, :]
    # vertical arm rows [up.r0, down.r1] x cols of stay; horizontal arm rows of stay x [left.c0, right.c1]
    vert = torch.stack([up[..., 0], down[..., 1], up[..., 2], up[..., 3]], dim=-1)
    horiz = torch.stack([left[..., 0], left[..., 1], left[..., 2], right[..., 3]], dim=-1)
    return box_mask(vert, config.grid) | box_mask(horiz, config.grid)


def local_maps(config: WorldConfig, scenes: Scenes) -> torch.Tensor:
    """Robot i's local coverage map, the targets inside its plus-shaped window: float ``[B, N, G, G]``
    (0/1 for bool occupancy, the number of targets per cell for count targets)."""
    check_scenes(config, scenes)
    return (local_map_masks(config, scenes.robots) * scenes.targets[:, None]).float()
