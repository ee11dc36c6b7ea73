"""Sizes checked against the machine before anything is allocated.

A world grid, a team size or a network width too big for this machine used to fail deep inside
the allocator (after a 5 GB dataset command had grown, or a forged checkpoint spec had allocated
10 GB), naming no key. These estimates are lower bounds of what the work must hold at once; a
value whose estimate exceeds :data:`USABLE` of the memory available now is refused naming the key,
its value, the estimate and the largest value that fits.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

USABLE = 0.8
"""Share of the memory available now that one piece of work may plan to use."""
N_ACTIONS = 5


class TooBigError(ValueError):
    """A size whose memory estimate does not fit this machine."""


def available_bytes() -> int:
    """Memory available now (``MemAvailable`` of ``/proc/meminfo``; else free physical pages)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        return 1 << 62  # unknown: refuse nothing


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def scene_bytes(grid: int, n_robots: int, sensing_range: int) -> float:
    """Lower bound of the bytes one scene takes while it is sampled and labelled: the target
    mixture and maps (about 16 bytes per cell) and every robot's footprint per action."""
    window = (2 * int(sensing_range) + 1) ** 2
    return 16.0 * int(grid) ** 2 + 8.0 * int(n_robots) * N_ACTIONS * window


def check_generation(
    config: Any, n_scenes: int, n_robots: int, chunk: int, workers: int | None = None
) -> None:
    """Refuse ``world.grid`` / ``n_robots`` whose chunks (``workers`` at once) cannot fit."""
    workers = workers or min(2, os.cpu_count() or 1)
    per_scene = scene_bytes(config.grid, n_robots, config.sensing_range)
    n_chunks = -(-int(n_scenes) // int(chunk))
    at_once = min(int(chunk), int(n_scenes)) * max(1, min(int(workers), n_chunks))
    need, have = per_scene * at_once, available_bytes() * USABLE
    if need <= have:
        return
    grid_part = 16.0 * int(config.grid) ** 2
    window = (2 * int(config.sensing_range) + 1) ** 2
    if grid_part >= per_scene - grid_part:  # the grid dominates
        fit = math.isqrt(max(0, int(have / at_once / 16.0)))
        key, value, allowed = "world.grid", config.grid, f"world.grid <= {fit}"
    else:
        fit = int((have / at_once - grid_part) / (8.0 * N_ACTIONS * window))
        key, value, allowed = "n_robots", n_robots, f"n_robots <= {max(fit, 0)}"
    raise TooBigError(
        f"{key}={value} is too big for this machine: {at_once} scene(s) at once (data.chunk="
        f"{chunk} on {workers} worker(s)) need at least {_gb(need)} and "
        f"{_gb(available_bytes())} is available; allowed here: {allowed}, or a smaller data.chunk"
    )


def check_widths(
    features: Sequence[int], key: str = "planner.gnn.features", have: int | None = None
) -> None:
    """Refuse graph-layer widths whose weights (at least ``F_in x F_out`` floats between two layers)
    cannot fit, or, with ``have`` (the parameters a checkpoint holds), that a checkpoint cannot hold."""
    widths = [int(f) for f in features]
    need = sum(a * b for a, b in zip(widths, widths[1:], strict=False))
    if have is not None and need > have:
        raise TooBigError(
            f"{key}={widths} needs at least {need} weights ({_gb(4.0 * need)}) but the checkpoint "
            f"holds {have} values: its spec does not describe its weights (forged or damaged); "
            "nothing was allocated"
        )
    if 4.0 * need > available_bytes() * USABLE:
        raise TooBigError(
            f"{key}={widths} is too big for this machine: its weights need at least "
            f"{_gb(4.0 * need)} and {_gb(available_bytes())} is available; allowed here: "
            "narrower layers"
        )
