"""One seed stream per purpose: training data, moving-target data and each evaluation never share
a generator seed, even when the user gives them the same seed.

Item ``i`` of stream ``purpose`` seeded by ``seed`` uses the generator seed
``(PURPOSES[purpose] << 60) + (seed * 1 000 003 + i) mod 2**60``. The static training data keeps
``PURPOSES["static_data"] = 0`` and its historical formula ``seed * 1 000 003 + i`` unchanged, so
existing datasets keep their bytes; every other purpose lives in its own ``2**60`` block.
"""

from __future__ import annotations

import torch

SEED_STRIDE = 1_000_003
"""Items of one stream are ``seed * SEED_STRIDE + index`` apart (the historical chunk formula)."""

PURPOSES: dict[str, int] = {
    "static_data": 0,
    "moving_data": 1,
    "scaling": 2,
    "generalization": 3,
    "rollout": 4,
    "closed_loop": 5,
}
"""Stream ids; ids stay <= 14 so that no block wraps onto a negative static seed."""


def stream_seed(purpose: str, seed: int, index: int = 0) -> int:
    """The generator seed of item ``index`` of stream ``purpose`` (an int in torch's seed range)."""
    if purpose not in PURPOSES:
        raise ValueError(f"purpose={purpose!r} is unknown; allowed: {sorted(PURPOSES)}")
    base = int(seed) * SEED_STRIDE + int(index)
    block = PURPOSES[purpose]
    if block == 0:
        return base
    return (block << 60) + base % (1 << 60)


def stream_generator(purpose: str, seed: int, index: int = 0) -> torch.Generator:
    """A CPU ``torch.Generator`` seeded with :func:`stream_seed`."""
    return torch.Generator().manual_seed(stream_seed(purpose, seed, index))
