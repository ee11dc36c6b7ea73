"""Fresh Expert-labelled training scenes every epoch (``data.fresh_per_epoch``), optionally with
states of closed-loop rollouts (DAgger, ``data.rollout_fraction``), cost-to-go labels
(``data.cost_to_go_horizon``) and several team sizes (``data.team_sizes``)."""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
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
    prefetch: bool = True,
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

    ``prefetch``: once an epoch's shuffle is drawn, the next epoch's fresh scenes (those that need
    no model) are labelled on a background thread while this epoch trains; the epochs are the
    same bit for bit either way (``False``: labelled when the epoch starts).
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

    ahead = _Ahead()

    def scenes_of(k: int, m: int, first: int) -> Any:  # the model-free part: new labelled scenes
        return generate(world, m - round(m * frac), k, seed=int(data.seed), chunk=chunk,
                        progress=False, purpose="fresh_data", first_chunk=first, gains=gains)  # fmt: skip

    def part(k: int, m: int, first: int) -> Any:
        n_roll = round(m * frac)
        ds = ahead.take((k, m, first), lambda: scenes_of(k, m, first))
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
        if len(scenes) == 1:
            return [(sizes[0], n, first)]
        # several team sizes: size j's chunks sit at its own offset of a block L times as wide
        return [(k, m, first * len(sizes) * stride // per_rank + j * stride)
                for j, (k, m) in enumerate(zip(sizes, scenes, strict=True))]  # fmt: skip

    def next_epoch(g: torch.Generator) -> None:  # once this epoch's shuffle is drawn
        if not prefetch:
            return
        peek = torch.Generator()
        peek.set_state(g.get_state())  # g itself is not touched
        ahead.start({key: functools.partial(scenes_of, *key) for key in keys(peek)})

    def batches(g: torch.Generator):
        parts = [part(*key) for key in keys(g)]
        if len(parts) == 1:  # one team size: the epoch as before team_sizes existed
            out = parts[0].batches(torch.arange(n), batch_size, shuffle=True, generator=g)
        else:
            out = _mixed(parts, [max(1, round(batch_size * base / k)) for k in sizes], g)
        return _after_first(out, lambda: next_epoch(g))

    batches.ahead = ahead  # type: ignore[attr-defined]
    return batches


class _Ahead:
    """The next epoch's fresh scenes (they need no model), labelled on one background thread
    while this epoch trains. A job is used only for the exact scenes it was started for (keyed by
    team size, scene count and first chunk), so an epoch is the same with or without it."""

    def __init__(self) -> None:
        self.pool: ThreadPoolExecutor | None = None
        self.jobs: dict[tuple[int, int, int], Future] = {}
        self.used = 0  # epochs' parts that came from a job (tests)

    def start(self, makers: dict[tuple[int, int, int], Callable[[], Any]]) -> None:
        """Start labelling ``makers``' scenes; jobs not yet taken are dropped."""
        if self.pool is None:
            self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="d2coplan-fresh")
        self.jobs = {key: self.pool.submit(make) for key, make in makers.items()}

    def take(self, key: tuple[int, int, int], make: Callable[[], Any]) -> Any:
        """The scenes of ``key``: its job's result when one was started, else ``make()``."""
        job = self.jobs.pop(key, None)
        if job is None:
            return make()
        self.used += 1
        return job.result()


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
