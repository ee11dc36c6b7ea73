"""DG as each robot runs it: its neighbourhood greedy from the windows its neighbours send it.

Every robot broadcasts one message per decision: its id, its cell and its egocentric window (the
targets inside its plus-shaped local map). Robot ``i`` paints its own and its 1-hop neighbours'
windows onto a ``G x G`` canvas and runs the greedy over those robots, keeping its own action. Every
footprint of a robot lies inside its own window, so the canvas holds exactly the targets that the
greedy can count, and the actions equal :class:`~d2coplan.planners.DecentralizedGreedy`'s (tested).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np
import torch

from ..planners.greedy import greedy_assign
from ..world import Scenes, WorldConfig, adjacency, footprints
from ..world.windows import local_windows, window_size, windows_to_maps


def robot_dg(
    config: WorldConfig,
    ego: int,
    ids: torch.Tensor,
    cells: torch.Tensor,
    windows: torch.Tensor,
) -> int:
    """Robot ``ego``'s DG action from its neighbourhood's messages.

    ``ids`` long ``[M]`` (ascending, ``ego`` among them), ``cells`` long ``[M, 2]``, ``windows``
    bool ``[M, W, W]``: the id, cell and window each member of the neighbourhood sent.
    """
    canvas = windows_to_maps(config, windows[:, None].to(torch.uint8), cells)  # [M, 1, G, G]
    targets = canvas.amax(0).bool()  # [1, G, G]: union of the members' windows
    boxes = footprints(config, cells[None])  # [1, M, A, 4]
    e = (ids == ego).nonzero()[0]
    return int(greedy_assign(targets, boxes, ego=e)[0, e])


def dg_message_bytes(config: WorldConfig) -> int:
    """Bytes one DG robot broadcasts per decision: window bits packed, int16 cell and id."""
    return math.ceil(window_size(config) ** 2 / 8) + 2 * 2 + 2


def team_dg(
    config: WorldConfig,
    scene: Scenes,
    clock: Callable[[], float] = time.perf_counter,
    order: Sequence[int] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Every robot's own DG on one scene: actions ``[N]`` and each robot's compute seconds ``[N]``.

    Building the messages (each robot's window) is not timed; each robot's time covers painting
    the windows it received, its footprints and its greedy, read with ``clock``; robots run in
    ``order`` (default ``0 .. N-1``; the actions do not depend on it).
    """
    if scene.batch_size[0] != 1:
        raise ValueError(f"team_dg takes one scene, got a batch of {scene.batch_size[0]}")
    robots = scene.robots[0]
    n = robots.shape[0]
    windows = local_windows(config, scene.robots, scene.targets)[0]  # the messages: [N, W, W]
    hood = adjacency(config, scene.robots)[0] | torch.eye(n, dtype=torch.bool)
    actions = np.zeros(n, dtype=np.int64)
    seconds = np.zeros(n)
    for i in range(n) if order is None else order:
        ids = hood[i].nonzero().squeeze(1)  # what robot i received (and its own message)
        cells, wins = robots[ids], windows[ids]
        t = clock()
        actions[i] = robot_dg(config, i, ids, cells, wins)
        seconds[i] = clock() - t
    return actions, seconds
