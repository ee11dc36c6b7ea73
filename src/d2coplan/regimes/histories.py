"""Closed-loop histories for the DMP (``regime.data.source=closed_loop``).

The static regime data (:func:`~d2coplan.data.moving.generate_moving`) keep each robot on one cell
while it observes its ``H`` steps; in an episode a robot moves, and the env observes its history in
the frame of its current cell (``("agents", "window_history")``: older windows only partly overlap
today's). Here the regimes' states come from :class:`~d2coplan.envs.CoverageEnv` episodes of
``steps`` steps rolled out by a planner (``policy``: ``expert``, the Expert on the next-step truth,
i.e. the Expert labels themselves; or ``dg`` on the robots' windows), one state per step and
episode, episode-major. Each state keeps what the static data keep (global maps of ``t - H + 1 ..
t + 1``, robots at ``t``, Expert labels on the targets at ``t + 1``) and the robots' cells during
the history, from which :class:`~d2coplan.data.moving.ClosedLoopDataset` rebuilds exactly the env's
``window_history`` (the same function, :func:`~d2coplan.world.windows.history_windows`). With
``covered_once`` the episodes count each target once: a state then keeps only the targets the team
had not covered before ``t`` (in every map of the history and at ``t + 1``), so the histories are
the env's ``window_history - covered_history``, what the chain's DMP reads in such an episode
(:func:`~d2coplan.rl.belief.chain_map`), and the labels are the Expert's on those targets. Cached
as the other datasets: a key over config, sizes, seed, chunking, steps, policy and covered_once;
atomic writes.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import torch

from ..data.cache import check_sizes, digest_key, generate_chunks, load_or_build
from ..data.moving import ClosedLoopDataset, moving_config
from ..envs import NEXT_TARGETS_KEY, CoverageEnv, DecentralizedPolicy
from ..envs.observations import covered_maps
from ..planners import make_planner
from ..world import Scenes, WorldConfig, count_dtype

ROLLOUT_POLICIES = ("expert", "dg")
"""``regime.data.policy``: who drives the robots while the histories are recorded."""


def check_policy(policy: str, steps: int) -> None:
    """Raise naming the bad value and the allowed ones unless ``policy`` and ``steps`` are valid."""
    if policy not in ROLLOUT_POLICIES:
        raise ValueError(f"regime.data.policy={policy!r} is unknown; allowed: {ROLLOUT_POLICIES}")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"regime.data.steps={steps!r} is out of range; allowed: an int >= 1")


def rollout_states(
    config: WorldConfig,
    n_episodes: int,
    n_robots: int,
    steps: int,
    seed: int,
    policy: str = "expert",
    covered_once: bool = False,
) -> dict[str, torch.Tensor]:
    """Roll ``n_episodes`` env episodes of ``steps`` steps; per state (episode-major, ``S = E T``):
    ``counts [S, H+1, G, G]``, ``robots`` long ``[S, N, 2]``, ``past`` long ``[S, N, H, 2]``,
    ``labels`` long ``[S, N]`` (Expert on the targets at ``t + 1``) and ``window_history``
    ``[S, N, H, W, W]`` (what the env observed; ``covered_once``: of the targets still to cover,
    ``window_history - covered_history``, as are ``counts`` and the labels' targets)."""
    config = moving_config(config)
    check_policy(policy, steps)
    env = CoverageEnv(
        n_episodes, n_robots, config, max_steps=steps, seed=seed, graph="none",
        covered_once=covered_once,
    )  # fmt: skip
    expert = make_planner("expert", config)
    dg = None
    if policy == "dg":
        dg = DecentralizedPolicy(make_planner("dg", config), config, covered_once=covered_once)
    td = env.reset()
    out: dict[str, list[torch.Tensor]] = {k: [] for k in ("counts", "robots", "past", "labels")}
    out["window_history"] = []
    for _ in range(steps):
        maps, past = env.history_state()
        hist = td["agents", "window_history"]
        nxt = td[NEXT_TARGETS_KEY]
        if covered_once:  # only the targets never covered before t
            maps = maps - covered_maps(env)
            hist = hist - td["agents", "covered_history"]
            nxt = td["privileged", "uncovered_targets"]
        robots = td["agents", "position"].round().long()
        labels = expert(Scenes(targets=nxt, robots=robots, batch_size=[n_episodes]))
        out["counts"].append(torch.cat([maps, nxt[:, None]], 1))
        out["robots"].append(robots)
        out["past"].append(past)
        out["labels"].append(labels)
        out["window_history"].append(hist)
        if dg is None:
            td.set(("agents", "action"), labels)
        else:
            dg(td)
        td = env.step(td)["next"]
    return {k: torch.stack(v, 1).flatten(0, 1) for k, v in out.items()}  # [E, T, ...] -> [S, ...]


def closed_loop_cache_key(
    config: WorldConfig,
    n_scenes: int,
    n_robots: int,
    seed: int,
    chunk: int,
    steps: int,
    policy: str,
    covered_once: bool = False,
) -> str:
    """Hex digest identifying a closed-loop dataset (config, sizes, seed, chunking, steps, policy,
    covered_once; without covered_once the key of the files written before it existed)."""
    fields = {
        "kind": "closed_loop",
        "world": moving_config(config).to_dict(),
        "n_scenes": n_scenes,
        "n_robots": n_robots,
        "seed": seed,
        "chunk": chunk,
        "steps": steps,
        "policy": policy,
    }
    if covered_once:
        fields["covered_once"] = True
    return digest_key(fields)


def generate_closed_loop(
    config: WorldConfig,
    n_scenes: int,
    n_robots: int,
    seed: int = 0,
    chunk: int = 500,
    steps: int = 20,
    policy: str = "expert",
    progress: bool = True,
    parts_dir: str | os.PathLike | None = None,
    covered_once: bool = False,
) -> ClosedLoopDataset:
    """``n_scenes`` closed-loop states, ``chunk`` at a time (chunk c rolls ``ceil(chunk / steps)``
    episodes from a seed of the stream ``(seed, c)`` and keeps the first ``chunk`` states)."""
    config = moving_config(config)
    check_policy(policy, steps)
    dtype = count_dtype(config)

    def make(m: int, g: torch.Generator) -> tuple[torch.Tensor, ...]:
        env_seed = int(torch.randint(0, 2**62, (1,), generator=g))
        e = math.ceil(m / steps)
        r = rollout_states(config, e, n_robots, steps, env_seed, policy, covered_once)
        return (
            r["counts"][:m].to(dtype),
            r["robots"][:m].to(torch.int16),
            r["labels"][:m].to(torch.int8),
            r["past"][:m].to(torch.int16),
        )

    key = closed_loop_cache_key(
        config, n_scenes, n_robots, seed, chunk, steps, policy, covered_once
    )
    t, r, y, p = generate_chunks(
        n_scenes,
        chunk,
        seed,
        make,
        "rolling closed-loop histories",
        progress,
        purpose="closed_loop_data",
        parts_dir=None if parts_dir is None else Path(parts_dir),
        parts_key=key if parts_dir else "",
    )
    return ClosedLoopDataset(config, t, r, y, seed, past=p)


def load_or_generate_closed_loop(
    config: WorldConfig,
    n_scenes: int,
    n_robots: int,
    seed: int = 0,
    cache_dir: str | os.PathLike | None = None,
    chunk: int = 500,
    steps: int = 20,
    policy: str = "expert",
    progress: bool = True,
    covered_once: bool = False,
) -> tuple[ClosedLoopDataset, Path | None, bool]:
    """Closed-loop dataset, from ``cache_dir`` when a valid file exists: ``(dataset, path, hit)``;
    regenerated and written atomically otherwise (``cache_dir=None``: in memory only)."""
    check_sizes(n_scenes, n_robots, seed, chunk)
    check_policy(policy, steps)
    key = closed_loop_cache_key(
        config, n_scenes, n_robots, seed, chunk, steps, policy, covered_once
    )
    world = moving_config(config)
    meta = {"world": world.to_dict(), "n_scenes": n_scenes, "n_robots": n_robots, "seed": seed}
    meta.update(steps=steps, policy=policy)
    if covered_once:
        meta["covered_once"] = True

    def build(parts_dir: Path | None) -> dict[str, torch.Tensor]:
        ds = generate_closed_loop(
            config, n_scenes, n_robots, seed, chunk, steps, policy, progress, parts_dir,
            covered_once,
        )  # fmt: skip
        return {"counts": ds.counts, "robots": ds.robots, "labels": ds.labels, "past": ds.past}

    once = "-once" if covered_once else ""
    name = f"closed-loop-{policy}{once}-n{n_robots}-s{n_scenes}-T{steps}-seed{seed}-{key}.pt"
    t, path, hit = load_or_build(cache_dir, name, key, meta, build)
    ds = ClosedLoopDataset(world, t["counts"], t["robots"], t["labels"], seed, past=t["past"])
    return ds, path, hit
