"""Closed-loop scoring: policies drive seeded episodes of :class:`~d2coplan.envs.CoverageEnv`, and
their per-step team coverage is compared with paired bootstrap intervals over the episodes."""

from __future__ import annotations

import math
from typing import Any

import torch

from ..envs import (
    TARGETS_KEY,
    UNCOVERED_KEY,
    CoverageEnv,
    DecentralizedPolicy,
    PlannerPolicy,
    RandomPolicy,
)
from ..planners import make_planner
from ..world import WorldConfig
from .scoring import paired_bootstrap


@torch.no_grad()
def episode_rewards(
    world: WorldConfig,
    policy: Any,
    n_robots: int,
    steps: int,
    covered_once: bool,
    episodes: int,
    seed: int,
    obs: str = "window",
) -> torch.Tensor:
    """Team coverage per step of ``policy`` on ``episodes`` seeded episodes: float64 ``[E, T]``."""

    env = CoverageEnv(
        num_envs=episodes,
        n_robots=n_robots,
        world=world,
        max_steps=steps,
        covered_once=covered_once,
        seed=seed,
        obs=obs,
    )
    env.set_seed(seed)
    r = env.rollout(steps, policy)
    return r["next", "agents", "reward"][..., 0, 0].double()  # team reward, [E, T]


@torch.no_grad()
def episode_targets(world: WorldConfig, n_robots: int, episodes: int, seed: int) -> torch.Tensor:
    """Targets of each of the seeded episodes of :func:`episode_rewards`: float64 ``[E]``.

    With ``covered_once`` a target counts once per episode, so this bounds every planner's
    episode coverage (moving targets: the episode's target identities, counted).
    """
    env = CoverageEnv(num_envs=episodes, n_robots=n_robots, world=world, seed=seed)
    env.set_seed(seed)
    env.reset()
    return env.scenes().targets.flatten(1).sum(1, dtype=torch.float64)


def baseline_policies(
    world: WorldConfig, covered_once: bool, names: list[str], seed: int = 0, obs: str = "window"
) -> dict[str, Any]:
    """TorchRL policies for ``random``, ``dg`` (agents' keys only) and ``expert`` (privileged).

    ``obs`` is the env's observation layout (``CoverageEnv(obs=...)``) that DG reads.
    """

    out: dict[str, Any] = {}
    for name in names:
        if name == "random":
            out[name] = RandomPolicy(seed)
        elif name == "dg":
            out[name] = DecentralizedPolicy(
                make_planner("dg", world), world, obs=obs, covered_once=covered_once
            )
        elif name == "expert":
            key = UNCOVERED_KEY if covered_once else TARGETS_KEY
            out[name] = PlannerPolicy(make_planner("expert", world), world, key)
    return out


def compare(
    per_step: dict[str, torch.Tensor],
    against: str,
    others: list[str],
    reference: str = "expert",
    n_boot: int = 2000,
    ceiling: torch.Tensor | None = None,
) -> dict[str, Any]:
    """Means and paired intervals of ``against - other`` per episode, in Expert points.

    ``per_step``: name -> float ``[E, T]``. Returns ``{"mean": {name: coverage}, "ratio":
    {name: % of reference}, "diff": {other: {"mean", "low", "high", "n"} in points}}``; with
    ``ceiling`` (``[E]``, e.g. :func:`episode_targets` under ``covered_once``) also
    ``"ceiling": {"targets": mean, "ratio": {name: % of the ceiling}}``.
    """
    cum = {k: v.sum(1) for k, v in per_step.items()}
    ref = cum.get(reference)
    out: dict[str, Any] = {"mean": {k: float(v.mean()) for k, v in cum.items()}}
    if ceiling is not None:
        top = float(ceiling.double().mean())
        pct = {k: 100.0 * float(v.mean()) / max(top, 1e-9) for k, v in cum.items()}
        out["ceiling"] = {"targets": top, "ratio": pct}
    if ref is None:
        return out
    scale = 100.0 / float(ref.mean().clamp_min(1e-9))
    out["ratio"] = {k: float(v.mean()) * scale for k, v in cum.items()}
    if against in cum:
        out["diff"] = {
            o: paired_bootstrap(cum[against] * scale, cum[o] * scale, n_boot=n_boot)
            for o in others
            if o in cum and o != against
        }
    return out


def per_step_ratio(per_step: dict[str, torch.Tensor], reference: str = "expert") -> dict[str, list]:
    """Mean coverage at each step as % of ``reference``'s mean at that step: name -> ``[T]``
    (NaN where the reference covers nothing at a step); ``{}`` without the reference."""
    ref = per_step.get(reference)
    if ref is None:
        return {}
    base = ref.double().mean(0)
    scale = torch.where(base > 0, 100.0 / base.clamp_min(1e-9), torch.full_like(base, math.nan))
    return {k: (v.double().mean(0) * scale).tolist() for k, v in per_step.items()}
