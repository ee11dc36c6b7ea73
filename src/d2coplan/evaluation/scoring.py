"""Scoring planners: the one place that computes coverage ratios, and paired bootstrap intervals.

A coverage ratio is the mean over scenes of (planner coverage / Expert coverage) on the same scenes.
"A beats B" is reported with a paired bootstrap 95 % interval of the mean per-scene difference
(:func:`paired_bootstrap`), resampling scenes, so both planners are always judged on the same ones.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from ..batch import scenes_to_batch
from ..planners import make_planner
from ..world import coverage


def paired_bootstrap(
    a: torch.Tensor | list[float],
    b: torch.Tensor | list[float],
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, float]:
    """Mean of ``a - b`` over paired scenes and its percentile bootstrap interval.

    ``a``, ``b``: per-scene values ``[S]`` of two planners on the same scenes. Returns
    ``{"mean", "low", "high", "n"}``; an interval above 0 means ``a`` beats ``b`` at that level.
    """
    a = torch.as_tensor(a, dtype=torch.float64)
    b = torch.as_tensor(b, dtype=torch.float64)
    if a.shape != b.shape or a.dim() != 1:
        raise ValueError(
            f"paired values must be two [S] tensors, got {list(a.shape)}, {list(b.shape)}"
        )
    if not 0 < level < 1:
        raise ValueError(f"level={level} is out of range; allowed: (0, 1)")
    d = a - b
    n = d.numel()
    if n == 0:
        nan = float("nan")
        return {"mean": nan, "low": nan, "high": nan, "n": 0}
    g = torch.Generator().manual_seed(int(seed))
    idx = torch.randint(0, n, (int(n_boot), n), generator=g)
    means = d[idx].mean(1)
    q = torch.tensor([(1 - level) / 2, 1 - (1 - level) / 2], dtype=torch.float64)
    lo, hi = torch.quantile(means, q).tolist()
    return {"mean": float(d.mean()), "low": float(lo), "high": float(hi), "n": int(n)}


def format_interval(ci: dict[str, float], digits: int = 4) -> str:
    """``"+0.0123 [+0.0100, +0.0150]"`` for a :func:`paired_bootstrap` result."""
    f = f"{{:+.{digits}f}}"
    return f"{f.format(ci['mean'])} [{f.format(ci['low'])}, {f.format(ci['high'])}]"


@torch.no_grad()
def score_test(
    model, world, dataset, index: torch.Tensor, batch_size: int, device, seed: int = 0
) -> dict[str, Any]:
    """Accuracy vs Expert labels and coverage ratios vs Expert on scenes ``index`` of ``dataset``.

    A ratio is the mean over scenes of (planner coverage / Expert coverage); D2CoPlan acts by the
    argmax of its logits, exactly as :class:`~d2coplan.planners.LearnedPlanner` does. The
    D2CoPlan - DG difference of the per-scene ratios carries a paired bootstrap 95 % interval.
    """

    model.eval()
    dg, rnd = make_planner("dg", world), make_planner("random", world, seed=seed)
    sums = {"d2coplan": 0.0, "dg": 0.0, "random": 0.0}
    cov_sum = {"expert": 0.0, "d2coplan": 0.0, "dg": 0.0, "random": 0.0}
    per: dict[str, list[float]] = {"d2coplan": [], "dg": [], "random": []}
    correct = total = 0
    loss_sum = 0.0
    for i in range(0, len(index), batch_size):
        idx = index[i : i + batch_size]
        scenes, labels = dataset.scenes(idx), dataset.actions(idx)
        batch = scenes_to_batch(world, scenes, labels).to(device)
        logits = model(batch)
        loss_sum += float(torch.nn.functional.cross_entropy(logits, batch.y, reduction="sum"))
        pred = logits.argmax(-1).cpu().view_as(labels)
        correct += int((pred == labels).sum())
        total += labels.numel()
        expert = coverage(world, scenes, labels).double().clamp_min(1)
        cov_sum["expert"] += float(expert.sum())
        for name, acts in (("d2coplan", pred), ("dg", dg(scenes)), ("random", rnd(scenes))):
            c = coverage(world, scenes, acts).double()
            sums[name] += float((c / expert).sum())
            cov_sum[name] += float(c.sum())
            per[name] += (c / expert).tolist()
    n = max(1, len(index))
    ci = paired_bootstrap(per["d2coplan"], per["dg"], seed=seed)
    return {
        "test_cross_entropy": loss_sum / max(1, total),
        "test_accuracy": correct / max(1, total),
        "coverage_ratio_vs_expert": sums["d2coplan"] / n,
        "dg_coverage_ratio_vs_expert": sums["dg"] / n,
        "random_coverage_ratio_vs_expert": sums["random"] / n,
        "expert_coverage_mean": cov_sum["expert"] / n,
        "coverage_mean": cov_sum["d2coplan"] / n,
        "dg_coverage_mean": cov_sum["dg"] / n,
        "random_coverage_mean": cov_sum["random"] / n,
        "d2coplan_minus_dg_ratio": ci,
    }


ROWS = (
    ("best_val_loss", "best validation loss"),
    ("test_accuracy", "test accuracy vs Expert actions"),
    ("coverage_ratio_vs_expert", "D2CoPlan coverage / Expert"),
    ("dg_coverage_ratio_vs_expert", "DG coverage / Expert"),
    ("random_coverage_ratio_vs_expert", "Random coverage / Expert"),
    ("expert_coverage_mean", "Expert targets covered (mean)"),
    ("coverage_oracle_expert", "Oracle + Expert targets covered (mean)"),
    ("coverage_dmp_d2coplan", "DMP + D2CoPlan targets covered (mean)"),
    ("coverage_dmp_dg", "DMP + DG targets covered (mean)"),
    ("ratio_dmp_d2coplan", "DMP + D2CoPlan / Oracle + Expert"),
    ("ratio_dmp_dg", "DMP + DG / Oracle + Expert"),
    ("map_weighted_ce", "map weighted cross-entropy (test)"),
    ("map_iou", "map IoU (test)"),
    ("wall_time_s", "wall time (s)"),
)
"""Headline metrics of a run and their labels."""

INTERVALS = (
    ("d2coplan_minus_dg_ratio", "D2CoPlan - DG (coverage / Expert), 95 % CI"),
    ("dmp_d2coplan_minus_dmp_dg", "DMP + D2CoPlan - DMP + DG (targets), 95 % CI"),
)


def closed_loop_rows(line: dict[str, Any]) -> list[str]:
    """The table rows of a run's closed-loop line (``metrics["closed_loop"]``)."""
    where = f"{line['episodes']} episodes, static, T = {line['steps']}, {line['n_robots']} robots"
    return [
        f"| closed loop ({where}): D2CoPlan / DG / Random, % of per-step Expert | "
        f"{line['d2coplan']:.2f} / {line['dg']:.2f} / {line.get('random', math.nan):.2f} |",
        f"| closed loop: D2CoPlan - DG (points of per-step Expert), 95 % CI | "
        f"{format_interval(line['d2coplan_minus_dg'], 2)} |",
    ]


def format_table(metrics: dict[str, Any]) -> str:
    """Markdown table of the headline numbers of a run (with paired intervals where present)."""
    lines = ["| metric | value |", "|---|---|"]
    for key, label in ROWS:
        if key in metrics and isinstance(metrics[key], int | float):
            lines.append(f"| {label} | {metrics[key]:.4f} |")
    for key, label in INTERVALS:
        if isinstance(metrics.get(key), dict):
            lines.append(f"| {label} | {format_interval(metrics[key])} |")
    if isinstance(metrics.get("closed_loop"), dict):
        lines += closed_loop_rows(metrics["closed_loop"])
    scale = metrics.get("scale")
    if isinstance(scale, dict):
        desc = ", ".join(f"{k}={v}" for k, v in scale.items())
        lines.append(f"| scale | {desc} |")
    return "\n".join(lines)
