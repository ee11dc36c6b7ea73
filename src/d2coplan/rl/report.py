"""What a finished RL run reports: the final paired comparison and the learning-curve PNG."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..nn.model import D2CoPlan
from ..world import WorldConfig
from .actor import D2CoPlanNet, GreedyPolicy, imitation_net
from .config import RLConfig


def final_evaluation(
    cfg: RLConfig, world: WorldConfig, net: D2CoPlanNet, imit: D2CoPlan | None
) -> dict[str, Any]:
    """Greedy RL vs imitation, DG and Expert (per step) on the same seeded episodes, paired."""
    from ..experiments.closed_loop import baseline_policies, compare
    from .ppo import greedy_coverage

    pols = baseline_policies(world, cfg.covered_once, ["expert", "dg"], seed=cfg.seed)
    if imit is not None:
        pols["imitation"] = GreedyPolicy(
            imitation_net(imit, world, cfg.covered_once), cfg.covered_once
        )
    pols["rl"] = GreedyPolicy(net, cfg.covered_once)
    per = {
        k: greedy_coverage(cfg, world, v, cfg.eval_episodes, cfg.eval_seed) for k, v in pols.items()
    }
    return compare(per, "rl", [k for k in per if k != "rl"])


def learning_curve(path: Path, history: list[dict], evaluation: dict | None) -> Path:
    """Sampled-policy episode coverage per iteration and greedy evaluation points; PNG."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 4.0), layout="constrained")
    ax = fig.subplots()
    tr = [(h["iteration"], h["episode_coverage"]) for h in history if "episode_coverage" in h]
    ev = [(h["iteration"], h["eval_coverage"]) for h in history if "eval_coverage" in h]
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
