"""Straightforward loop versions of the planners and of coverage: the references tests compare to.

Slow on purpose: plain Python over scenes, robots and actions, counting targets with numpy. Target
maps are bool occupancy (one target per cell) or integer counts (a cell holding k targets adds k).
"""

from __future__ import annotations

import itertools

import numpy as np
import torch

from ..world import N_ACTIONS, Scenes, WorldConfig

_DIRS = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))


def footprint_box(
    config: WorldConfig, row: int, col: int, action: int
) -> tuple[int, int, int, int]:
    """Inclusive box (r0, r1, c0, c1) swept by one action, computed cell by cell."""
    g, d, rs = config.grid, config.step, config.sensing_range
    nr = min(max(row + _DIRS[action][0] * d, 0), g - 1)
    nc = min(max(col + _DIRS[action][1] * d, 0), g - 1)
    return (
        max(min(row, nr) - rs, 0),
        min(max(row, nr) + rs, g - 1),
        max(min(col, nc) - rs, 0),
        min(max(col, nc) + rs, g - 1),
    )


def box_cells(box: tuple[int, int, int, int], grid: int) -> np.ndarray:
    """Bool ``[G, G]`` mask of an inclusive box."""
    m = np.zeros((grid, grid), dtype=bool)
    m[box[0] : box[1] + 1, box[2] : box[3] + 1] = True
    return m


def coverage_ref(config: WorldConfig, targets: np.ndarray, robots: np.ndarray, actions) -> int:
    """Targets in the union of the chosen boxes of one scene (brute force; counts add up)."""
    seen = np.zeros(targets.shape, dtype=bool)
    for (r, c), a in zip(robots.tolist(), list(actions), strict=True):
        seen |= box_cells(footprint_box(config, r, c, int(a)), config.grid)
    return int(targets.astype(np.int64)[seen].sum())


def greedy_ref(
    config: WorldConfig,
    targets: np.ndarray,
    robots: np.ndarray,
    members: list[int],
    gains: dict[int, list[int]] | None = None,
) -> dict[int, int]:
    """Greedy over ``members`` of one scene, re-counting every candidate each round (``gains``,
    when given, gets each robot's uncovered count of every action at its turn)."""
    uncovered = targets.astype(np.int64)  # targets per cell not yet covered
    todo, out = list(members), {}
    while todo:
        best, rows = None, {}
        for i in sorted(todo):
            for a in range(N_ACTIONS):
                m = box_cells(footprint_box(config, *robots[i].tolist(), a), config.grid)
                v = int(uncovered[m].sum())
                rows.setdefault(i, []).append(v)
                if best is None or v > best[0]:
                    best = (v, i, a)
        _, i, a = best
        out[i] = a
        if gains is not None:
            gains[i] = rows[i]
        uncovered[box_cells(footprint_box(config, *robots[i].tolist(), a), config.grid)] = 0
        todo.remove(i)
    return out


def expert_ref(config: WorldConfig, scenes: Scenes) -> torch.Tensor:
    """Loop Expert: long ``[B, N]``."""
    out = []
    for t, r in zip(scenes.targets.numpy(), scenes.robots.numpy(), strict=True):
        picks = greedy_ref(config, t, r, list(range(len(r))))
        out.append([picks[i] for i in range(len(r))])
    return torch.tensor(out, dtype=torch.long).view(scenes.batch_size[0], scenes.n_robots)


def expert_gains_ref(config: WorldConfig, scenes: Scenes) -> torch.Tensor:
    """Loop Expert's gain of every action of each robot at its turn: float ``[B, N, A]``."""
    out = []
    for t, r in zip(scenes.targets.numpy(), scenes.robots.numpy(), strict=True):
        gains: dict[int, list[int]] = {}
        greedy_ref(config, t, r, list(range(len(r))), gains)
        out.append([gains[i] for i in range(len(r))])
    return torch.tensor(out, dtype=torch.float32).view(scenes.batch_size[0], scenes.n_robots, -1)


def neighbours_ref(config: WorldConfig, robots: np.ndarray) -> list[list[int]]:
    """1-hop neighbour lists by a distance loop (Euclidean <= comm_range, no self)."""
    n = len(robots)
    return [
        [
            j
            for j in range(n)
            if j != i and float(np.hypot(*(robots[i] - robots[j]))) <= config.comm_range
        ]
        for i in range(n)
    ]


def dg_ref(config: WorldConfig, scenes: Scenes) -> torch.Tensor:
    """Loop DG: each robot's own action from greedy over itself and its neighbours: long ``[B, N]``."""
    out = []
    for t, r in zip(scenes.targets.numpy(), scenes.robots.numpy(), strict=True):
        nb = neighbours_ref(config, r)
        out.append([greedy_ref(config, t, r, [i, *nb[i]])[i] for i in range(len(r))])
    return torch.tensor(out, dtype=torch.long).view(scenes.batch_size[0], scenes.n_robots)


def random_ref(scenes: Scenes, seed: int = 0) -> torch.Tensor:
    """Loop Random: one scene at a time from the same seeded stream: long ``[B, N]``."""
    g = torch.Generator().manual_seed(seed)
    rows = [
        torch.randint(0, N_ACTIONS, (1, scenes.n_robots), generator=g)
        for _ in range(scenes.batch_size[0])
    ]
    return torch.cat(rows) if rows else torch.zeros(0, scenes.n_robots, dtype=torch.long)


def optimum_ref(config: WorldConfig, targets: np.ndarray, robots: np.ndarray) -> int:
    """Best coverage over all 5^N joint actions of one scene (brute force; N <= 5)."""
    return max(
        coverage_ref(config, targets, robots, acts)
        for acts in itertools.product(range(N_ACTIONS), repeat=len(robots))
    )
