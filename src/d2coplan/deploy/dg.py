"""DG as each robot runs it: its neighbourhood greedy from the windows its neighbours send it.

Every robot broadcasts one message per decision: its id, its cell and its egocentric window (the
targets inside its plus-shaped local map). Robot ``i`` turns its own and its 1-hop neighbours'
windows into one list of target cells (their union: a target two windows share counts once), builds
each member's five footprint boxes from its cell, and runs the greedy over those robots on that
list -- vectorised numpy on the neighbourhood only (a few hundred targets, ``5 M`` boxes), never a
``G x G`` canvas -- stopping once its own action is assigned. Every footprint of a robot lies inside
its own window, so the list holds exactly the targets that the greedy can count, and the actions
equal :class:`~d2coplan.planners.DecentralizedGreedy`'s (tested).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from ..world import adjacency
from ..world.windows import local_windows

#: unit (row, col) direction of each action (0 stay, 1 up, 2 down, 3 left, 4 right), as in world
_DIRS = np.array([(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)], dtype=np.int64)


def footprint_boxes(cells: np.ndarray, grid: int, step: int, sensing_range: int) -> np.ndarray:
    """Inclusive boxes ``(r0, r1, c0, c1)`` of every action of robots at ``cells [M, 2]``: ``[M, A, 4]``
    (the world's :func:`~d2coplan.world.footprints`, in numpy)."""
    cur = cells[:, None, :].astype(np.int64)
    nxt = np.clip(cur + _DIRS[None] * step, 0, grid - 1)
    lo = np.clip(np.minimum(cur, nxt) - sensing_range, 0, grid - 1)
    hi = np.clip(np.maximum(cur, nxt) + sensing_range, 0, grid - 1)
    return np.stack([lo[..., 0], hi[..., 0], lo[..., 1], hi[..., 1]], axis=-1)


def neighbourhood_targets(cells: np.ndarray, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The union of the members' windows as target cells ``[T, 2]`` and their counts ``[T]``."""
    half = windows.shape[-1] // 2
    m, r, c = np.nonzero(windows)
    rows = cells[m, 0].astype(np.int64) + r - half
    cols = cells[m, 1].astype(np.int64) + c - half
    key = rows * 1_000_003 + cols
    key, first = np.unique(key, return_index=True)  # a target in two windows counts once
    where = np.stack([rows[first], cols[first]], axis=1)
    return where, windows[m[first], r[first], c[first]].astype(np.float32)


def robot_dg(config, ego: int, ids, cells, windows) -> int:
    """Robot ``ego``'s DG action from its neighbourhood's messages.

    ``ids`` ``[M]`` (ascending, ``ego`` among them), ``cells`` ``[M, 2]``, ``windows`` ``[M, W, W]``
    (bool or counts): the id, cell and window each member of the neighbourhood sent (numpy, or
    tensors, converted). Ties go to the lowest robot id, then the lowest action, as in the Expert.
    """
    ids, cells, windows = (np.asarray(x) for x in (ids, cells, windows))
    boxes = footprint_boxes(cells, config.grid, config.step, config.sensing_range)  # [M, A, 4]
    m, a = boxes.shape[:2]
    where, count = neighbourhood_targets(cells, windows)
    flat = boxes.reshape(m * a, 4)
    inside = (
        (where[None, :, 0] >= flat[:, None, 0])
        & (where[None, :, 0] <= flat[:, None, 1])
        & (where[None, :, 1] >= flat[:, None, 2])
        & (where[None, :, 1] <= flat[:, None, 3])
    ).astype(np.float32)  # [M A, T]
    e = int(np.flatnonzero(ids == ego)[0])
    uncovered = count.copy()
    free = np.ones(m, dtype=bool)
    gains = np.empty((m, a), dtype=np.float32)
    for _ in range(m):
        gains[:] = (inside @ uncovered).reshape(m, a)
        gains[~free] = -1.0
        pick = int(np.argmax(gains))  # first maximum: lowest robot, then lowest action
        robot, action = divmod(pick, a)
        if robot == e:
            return action
        free[robot] = False
        uncovered *= 1.0 - inside[pick]
    raise AssertionError("the ego robot was never assigned")  # pragma: no cover


def dg_message_bytes(config) -> int:
    """Bytes one DG robot broadcasts per decision: window bits packed, int16 cell and id."""
    w = 2 * (config.step + config.sensing_range) + 1
    return math.ceil(w * w / 8) + 2 * 2 + 2


def team_dg(
    config,
    scene,
    clock: Callable[[], float] = time.perf_counter,
    order: Sequence[int] | None = None,
    heard: np.ndarray | None = None,
    late: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Every robot's own DG on one scene: actions ``[N]`` and each robot's compute seconds ``[N]``.

    Building the messages (each robot's window) is not timed; each robot's time covers its union
    of the windows it received, its footprints and its greedy, read with ``clock``; robots run in
    ``order`` (default ``0 .. N-1``; the actions do not depend on it). ``heard`` bool ``[N, N]``
    (lost messages, :mod:`d2coplan.world.comm`, round 0): robot ``i`` gets ``j``'s message only
    when ``heard[i, j]``. ``late`` (late messages, ``comm.delay = d``): the cells ``[N, 2]`` and
    windows ``[N, W, W]`` the robots sent, of step ``t - d``; robot ``i`` then plans with its own
    cell and window of now and its neighbours' (of now) of then.
    """

    if scene.batch_size[0] != 1:
        raise ValueError(f"team_dg takes one scene, got a batch of {scene.batch_size[0]}")
    robots = scene.robots[0]
    n = robots.shape[0]
    windows = local_windows(config, scene.robots, scene.targets)[0].numpy()  # messages [N, W, W]
    adj = adjacency(config, scene.robots)[0].numpy()
    if heard is not None:
        heard = np.asarray(heard, dtype=bool)
        if heard.shape != (n, n):
            raise ValueError(f"heard has shape {list(heard.shape)}; expected [N, N] = {[n, n]}")
        adj = adj & heard
    hood = adj | np.eye(n, dtype=bool)
    cells_all = robots.numpy()
    if late is not None:
        cells_then, windows_then = (np.asarray(x) for x in late)
        if cells_then.shape != cells_all.shape or windows_then.shape != windows.shape:
            raise ValueError(
                f"late has cells {list(cells_then.shape)} and windows {list(windows_then.shape)}; "
                f"expected {list(cells_all.shape)} and {list(windows.shape)}"
            )
    actions = np.zeros(n, dtype=np.int64)
    seconds = np.zeros(n)
    for i in range(n) if order is None else order:
        ids = np.flatnonzero(hood[i])  # what robot i received (and its own message)
        cells, wins = cells_all[ids], windows[ids]
        if late is not None:  # the neighbours' messages are d steps old, robot i's own of now
            old = ids != i
            cells = np.where(old[:, None], cells_then[ids], cells)
            wins = np.where(old[:, None, None], windows_then[ids], wins)
        t = clock()
        actions[i] = robot_dg(config, i, ids, cells, wins)
        seconds[i] = clock() - t
    return actions, seconds
