"""Fresh Expert-labelled training scenes every epoch (``data.fresh_per_epoch``), optionally with
states of closed-loop rollouts (DAgger, ``data.rollout_fraction``), cost-to-go labels
(``data.cost_to_go_horizon``) and several team sizes (``data.team_sizes``)."""

from __future__ import annotations

from typing import Any

import torch

from ..data import generate, labelled_states, rollout_policy, rollout_states
from ..seeds import BLOCK, stream_generator
from ..world import WorldConfig

FRESH_EPOCHS = 1 << 16
"""Distinct epochs of fresh scenes before their seed stream repeats (2**16 x chunks per epoch)."""


def fresh_total(data: Any, world_size: int) -> int | None:
    """Fresh scenes trained on per epoch over all ranks (``None`` without fresh data)."""
    n = getattr(data, "fresh_per_epoch", None)
    return None if not n else int(n) // int(world_size) * int(world_size)


def fresh_batches(
    world: WorldConfig,
    data: Any,
    batch_size: int,
    gains: bool = False,
    rank: int = 0,
    world_size: int = 1,
    model: torch.nn.Module | None = None,
    device: torch.device | str = "cpu",
):
    """``train_batches(generator)`` that labels ``data.fresh_per_epoch`` new scenes every epoch.

    The scenes come from the ``fresh_data`` seed stream (never the cached val/test scenes), at a
    block drawn from the shuffle generator, so a resumed run redraws exactly the same epochs.
    ``gains``: the batches also carry the Expert's per-action gains (``train.loss=regret``).
    With ``world_size`` ranks (DDP) rank ``r`` labels its own ``fresh_per_epoch // world_size``
    scenes, the ``r``-th part of its block: an epoch is ``fresh_per_epoch`` scenes in all, as
    with one rank, and every rank takes the same number of steps.

    ``data.rollout_fraction`` > 0 (DAgger): that share of the scenes are the states of episodes
    that ``data.rollout_policy`` drives (``planner``: ``model`` as it is at the epoch's start, in
    eval mode), labelled by the Expert like the others (:func:`~d2coplan.data.rollout_states`, seed
    stream ``dagger`` at the same block); the rest are fresh scenes as above. With
    ``data.cost_to_go_horizon`` H > 0 one robot of each rollout state is labelled by its
    cost-to-go over H Expert steps (:mod:`d2coplan.data.cost_to_go`).
    """

    n, chunk = int(data.fresh_per_epoch) // int(world_size), int(data.chunk)
    if n < 1:
        raise ValueError(
            f"data.fresh_per_epoch={data.fresh_per_epoch} cannot be split over world_size="
            f"{world_size} ranks; allowed: >= {world_size}"
        )
    per_rank = -(-n // chunk)  # chunks of one rank's part
    per_epoch = per_rank * int(world_size)
    frac = float(getattr(data, "rollout_fraction", 0.0) or 0.0)
    who = str(getattr(data, "rollout_policy", "planner"))
    horizon = int(getattr(data, "cost_to_go_horizon", 0) or 0)
    if frac > 0 and who == "planner" and model is None:
        raise ValueError("data.rollout_policy=planner needs the model being trained (model=...)")

    base = int(data.n_robots)
    sizes = [int(k) for k in (getattr(data, "team_sizes", None) or [base])]
    # each team size gets an equal share of the epoch's robot-samples (n scenes of data.n_robots)
    scenes = [n] if sizes == [base] else [max(1, round(n * base / (k * len(sizes)))) for k in sizes]
    stride = max(-(-m // chunk) for m in scenes)  # chunks of one size's part

    def part(k: int, m: int, first: int) -> Any:
        n_roll = round(m * frac)
        ds = generate(world, m - n_roll, k, seed=int(data.seed), chunk=chunk, progress=False,
                      purpose="fresh_data", first_chunk=first, gains=gains)  # fmt: skip
        if n_roll:
            gen = stream_generator("dagger", int(data.seed), first % BLOCK)
            states = rollout_states(world, rollout_policy(who, world, model, device), n_roll, k,
                                    int(data.rollout_steps), gen,
                                    bool(data.rollout_covered_once))  # fmt: skip
            ds = ds.concat(labelled_states(world, states, gains, int(data.seed), horizon, gen,
                                           bool(data.rollout_covered_once)))  # fmt: skip
        return ds

    def batches(g: torch.Generator):
        block = int(torch.randint(0, FRESH_EPOCHS, (1,), generator=g))
        first = block * per_epoch + int(rank) * per_rank
        if len(scenes) == 1:  # one team size: the epoch as before team_sizes existed
            ds = part(sizes[0], n, first)
            return ds.batches(torch.arange(n), batch_size, shuffle=True, generator=g)
        # several: size j's chunks sit at its own offset of a block L times as wide
        parts = [part(k, m, first * len(sizes) * stride // per_rank + j * stride)
                 for j, (k, m) in enumerate(zip(sizes, scenes, strict=True))]  # fmt: skip
        return _mixed(parts, [max(1, round(batch_size * base / k)) for k in sizes], g)

    return batches


def _mixed(parts: list[Any], sizes: list[int], g: torch.Generator):
    """Batches of several datasets (``sizes[j]`` scenes each from ``parts[j]``), each shuffled,
    in a seeded random order: PyG batches."""
    plan = []
    for j, (ds, bs) in enumerate(zip(parts, sizes, strict=True)):
        idx = torch.randperm(len(ds), generator=g)
        plan += [(j, idx[i : i + bs]) for i in range(0, len(ds), bs)]
    for o in torch.randperm(len(plan), generator=g).tolist():
        j, idx = plan[o]
        yield parts[j].batch(idx)
