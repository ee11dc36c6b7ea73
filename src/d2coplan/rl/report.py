"""What a finished RL run reports: the final paired comparison and the learning-curve PNG."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..envs import TARGETS_KEY
from ..evaluation import baseline_policies, compare
from ..nn.model import D2CoPlan
from ..world import WorldConfig
from .actor import D2CoPlanNet, GreedyPolicy, imitation_net
from .config import RLConfig
from .env import greedy_coverage, make_env


def final_evaluation(
    cfg: RLConfig,
    world: WorldConfig,
    net: D2CoPlanNet,
    imit: D2CoPlan | None,
    dmp: nn.Module | None = None,
) -> dict[str, Any]:
    """Greedy RL vs imitation (behind ``dmp`` when given), DG and Expert (per step) on the same
    seeded episodes, paired."""

    pols = baseline_policies(world, cfg.covered_once, ["expert", "dg"], seed=cfg.seed)
    if imit is not None:
        pols["imitation"] = GreedyPolicy(
            imitation_net(imit, world, cfg.covered_once, dmp=dmp), cfg.covered_once
        )
    pols["rl"] = GreedyPolicy(net, cfg.covered_once)
    per = {
        k: greedy_coverage(cfg, world, v, cfg.eval_episodes, cfg.eval_seed) for k, v in pols.items()
    }
    out = compare(per, "rl", [k for k in per if k != "rl"])
    if cfg.covered_once and not world.moving:
        total = episode_targets(cfg, world, cfg.eval_episodes, cfg.eval_seed).mean()
        ratio = 100.0 * float(total) / max(out["mean"]["expert"], 1e-9)
        out["ceiling"] = {"targets": float(total), "ratio": ratio}
    return out


def episode_targets(cfg: RLConfig, world: WorldConfig, episodes: int, seed: int) -> torch.Tensor:
    """Targets per evaluation episode (static scenes: with ``covered_once`` no planner covers
    more): float64 ``[E]``, on the episodes of :func:`~d2coplan.rl.ppo.greedy_coverage`."""

    env = make_env(cfg, world, episodes, seed, 1.0)
    env.set_seed(seed)
    return env.reset()[TARGETS_KEY].flatten(1).sum(1).double()


def eval_points(history: list[dict]) -> list[tuple[int, float]]:
    """``(iteration, greedy evaluation coverage)`` of each record of an RL run's ``history``."""
    return [
        (int(h["iteration"]), float(h["eval_coverage"])) for h in history if "eval_coverage" in h
    ]


def learning_curve(path: Path, history: list[dict], evaluation: dict | None) -> Path:
    """Sampled-policy episode coverage per iteration and greedy evaluation points; PNG."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 4.0), layout="constrained")
    ax = fig.subplots()
    tr = [(h["iteration"], h["episode_coverage"]) for h in history if "episode_coverage" in h]
    ev = eval_points(history)
    if tr:
        ax.plot(*zip(*tr, strict=True), color="#1f6fa8", lw=1, label="training (sampled)")
    if ev:
        ax.plot(*zip(*ev, strict=True), "-o", ms=3, color="#b03a2e", label="greedy (eval episodes)")
    for name, color in (("expert", "#2e7d32"), ("dg", "#7b5ea7")):
        if evaluation and name in evaluation.get("mean", {}):
            ax.axhline(evaluation["mean"][name], ls="--", color=color, label=f"{name} (final eval)")
    ax.set_xlabel("PPO iteration")
    ax.set_ylabel("episode coverage")
    ax.grid(alpha=0.4)
    ax.legend(loc="lower right", fontsize=8)
    fig.savefig(path, dpi=120)
    return path
