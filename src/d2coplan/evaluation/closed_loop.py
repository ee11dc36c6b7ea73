"""Closed-loop scoring: policies drive seeded episodes of :class:`~d2coplan.envs.CoverageEnv`, and
their per-step team coverage is compared with paired bootstrap intervals over the episodes."""

from __future__ import annotations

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
) -> torch.Tensor:
    """Team coverage per step of ``policy`` on ``episodes`` seeded episodes: float64 ``[E, T]``."""

    env = CoverageEnv(
        num_envs=episodes,
        n_robots=n_robots,
        world=world,
        max_steps=steps,
        covered_once=covered_once,
        seed=seed,
    )
    env.set_seed(seed)
    r = env.rollout(steps, policy)
    return r["next", "agents", "reward"][..., 0, 0].double()  # team reward, [E, T]


def baseline_policies(
    world: WorldConfig, covered_once: bool, names: list[str], seed: int = 0
) -> dict[str, Any]:
    """TorchRL policies for ``random``, ``dg`` (agents' keys only) and ``expert`` (privileged)."""

    out: dict[str, Any] = {}
    for name in names:
        if name == "random":
            out[name] = RandomPolicy(seed)
        elif name == "dg":
            out[name] = DecentralizedPolicy(
                make_planner("dg", world), world, covered_once=covered_once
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
) -> dict[str, Any]:
    """Means and paired intervals of ``against - other`` per episode, in Expert points.

    ``per_step``: name -> float ``[E, T]``. Returns ``{"mean": {name: coverage}, "ratio":
    {name: % of reference}, "diff": {other: {"mean", "low", "high", "n"} in points}}``.
    """
    cum = {k: v.sum(1) for k, v in per_step.items()}
    ref = cum.get(reference)
    out: dict[str, Any] = {"mean": {k: float(v.mean()) for k, v in cum.items()}}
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
