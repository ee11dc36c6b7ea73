"""One seed stream per purpose: training data, moving-target data and each evaluation never share
a generator seed, even when the user gives them the same seed.

Item ``i`` of stream ``purpose`` seeded by ``seed`` uses the generator seed
``seed * 1 000 003 + i + PURPOSES[purpose] * 2**28``. torch's CPU generator (MT19937) keeps only
the low 32 bits of a seed, so the streams are told apart there: for one user seed, items
``i < 2**28`` of different purposes never share those 32 bits. The static training data keeps
``PURPOSES["static_data"] = 0`` and its historical formula ``seed * 1 000 003 + i`` unchanged, so
existing datasets keep their bytes.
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
    "fresh_data": 6,
    "dagger": 7,
    "closed_loop_data": 8,  # regime.data.source=closed_loop (regimes.histories)
}
"""Stream ids (at most 16: each owns ``2**28`` consecutive low-32-bit seeds)."""

BLOCK = 1 << 28
"""Items per stream before two streams of one seed could meet (torch keeps 32 seed bits)."""


def stream_seed(purpose: str, seed: int, index: int = 0) -> int:
    """The generator seed of item ``index`` of stream ``purpose`` (an int in torch's seed range)."""
    if purpose not in PURPOSES:
        raise ValueError(f"purpose={purpose!r} is unknown; allowed: {sorted(PURPOSES)}")
    if not 0 <= int(index) < BLOCK:
        raise ValueError(f"index={index} is out of range; allowed: [0, {BLOCK - 1}]")
    return int(seed) * SEED_STRIDE + int(index) + PURPOSES[purpose] * BLOCK


def stream_generator(purpose: str, seed: int, index: int = 0) -> torch.Generator:
    """A CPU ``torch.Generator`` seeded with :func:`stream_seed`."""
    return torch.Generator().manual_seed(stream_seed(purpose, seed, index))
