"""Fresh Expert-labelled training scenes every epoch (``data.fresh_per_epoch``), optionally with
states of closed-loop rollouts (DAgger, ``data.rollout_fraction``), cost-to-go labels
(``data.cost_to_go_horizon``) and several team sizes (``data.team_sizes``)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

import torch

from ..data import generate, labelled_states, rollout_policy, rollout_states
from ..seeds import BLOCK, stream_generator
from ..world import WorldConfig
from .ahead import MIN_SCENES, Ahead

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

    ``data.prefetch`` (one rank, at least :data:`~d2coplan.pipeline.ahead.MIN_SCENES` of them): once
    an epoch's shuffle is drawn, the next epoch's fresh scenes (those that need no model) are
    labelled in a worker process while this epoch trains (:class:`~d2coplan.pipeline.ahead.Ahead`);
    the epochs are the same bit for bit either way. The returned function's ``close()`` stops the
    worker (the trainer calls it when it is done).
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

    ahead = Ahead()

    def job(k: int, m: int, first: int) -> dict[str, Any]:  # the model-free part: new scenes
        return dict(config=world, n_scenes=m - round(m * frac), n_robots=k, seed=int(data.seed),
                    chunk=chunk, progress=False, purpose="fresh_data", first_chunk=first,
                    gains=gains)  # fmt: skip

    def part(k: int, m: int, first: int) -> Any:
        n_roll = round(m * frac)
        ds = ahead.take((k, m, first), lambda: generate(**job(k, m, first)))
        if n_roll:
            gen = stream_generator("dagger", int(data.seed), first % BLOCK)
            states = rollout_states(world, rollout_policy(who, world, model, device), n_roll, k,
                                    int(data.rollout_steps), gen,
                                    bool(data.rollout_covered_once))  # fmt: skip
            ds = ds.concat(labelled_states(world, states, gains, int(data.seed), horizon, gen,
                                           bool(data.rollout_covered_once)))  # fmt: skip
        return ds

    def keys(g: torch.Generator) -> list[tuple[int, int, int]]:  # draws the epoch's block
        first = int(torch.randint(0, FRESH_EPOCHS, (1,), generator=g)) * per_epoch
        first += int(rank) * per_rank
        if len(scenes) == 1:  # one team size: the epoch as before team_sizes existed
            return [(sizes[0], n, first)]
        # several: size j's chunks sit at its own offset of a block L times as wide
        return [(k, m, first * len(sizes) * stride // per_rank + j * stride)
                for j, (k, m) in enumerate(zip(sizes, scenes, strict=True))]  # fmt: skip

    worth = any(m - round(m * frac) >= MIN_SCENES for m in scenes)
    prefetch = bool(getattr(data, "prefetch", False)) and int(world_size) == 1 and worth

    def next_epoch(g: torch.Generator) -> None:  # once this epoch's shuffle is drawn
        peek = torch.Generator()
        peek.set_state(g.get_state())  # g itself is not touched
        todo = [key for key in keys(peek) if job(*key)["n_scenes"] >= MIN_SCENES]
        ahead.start({key: job(*key) for key in todo})

    def batches(g: torch.Generator):
        parts = [part(*key) for key in keys(g)]
        if len(parts) == 1:
            out = parts[0].batches(torch.arange(n), batch_size, shuffle=True, generator=g)
        else:
            out = _mixed(parts, [max(1, round(batch_size * base / k)) for k in sizes], g)
        return _after_first(out, lambda: next_epoch(g)) if prefetch else out

    batches.ahead = ahead  # type: ignore[attr-defined]
    batches.close = ahead.close  # type: ignore[attr-defined]
    return batches


def _after_first(batches: Iterable, then: Callable[[], None]) -> Iterator:
    """``batches`` as they are, calling ``then()`` once the first is drawn (the epoch's shuffle
    is drawn by then) or, when there is none, at the end."""
    it = iter(batches)
    first = next(it, None)
    then()
    if first is not None:
        yield first
        yield from it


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
