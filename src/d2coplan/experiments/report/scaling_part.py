"""The report's scaling part (paper Fig. 4/5): every planner of the report on the same scenes.

The scale's planner runs the full scaling experiment; ``report.compare``'s planner runs it again
with only the Expert and itself (the scenes of a team size depend only on the evaluation seed and
the size, so both see the same scenes), and each planner's coverage minus DG's carries a paired
bootstrap interval over those scenes.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import torch

from ...evaluation import format_interval, paired_bootstrap
from .. import scaling
from .options import scaling_options
from .util import Section, machine_info, with_checkpoint


def per_scene_vs_dg(cov: dict[str, dict[int, list[float]]], dg: dict[int, list[float]], n: int):
    """Paired interval of (planner − DG) / Expert over the scenes of team size ``n``, in points."""
    expert = torch.tensor(cov["expert"][n], dtype=torch.float64).clamp_min(1)
    a = 100 * torch.tensor(cov["d2coplan"][n], dtype=torch.float64) / expert
    b = 100 * torch.tensor(dg[n], dtype=torch.float64) / expert
    return paired_bootstrap(a, b)


def run_scaling(rep: Any, sec: Section) -> None:
    """Fig. 4/5 for the scale's planner (and ``report.compare``'s): coverage, intervals, runtime."""

    ev = scaling_options(rep.scale)
    runs: list[tuple[str, dict[str, Any], Any]] = []
    for i, (label, base) in enumerate(rep.models("scaling")):
        r = rep.planner(rep.scale.train_n_robots, base=base)
        sec.reuse.append(r.to_dict())
        e = ev if i == 0 else dataclasses.replace(ev, planners=["expert", "d2coplan"])
        out = rep.out / ("scaling" if i == 0 else f"scaling_{i}")
        runs.append((label, scaling.run(with_checkpoint(base, r.checkpoint, evaluate=e), out), r))
    main = runs[0][1]
    ns = sorted({x["n_robots"] for x in main["rows"]})
    dg = main["coverage"].get("dg", {})
    labels = [label for label, _, _ in runs]
    cmp_by = [{(x["n_robots"], x["planner"]): x for x in res["rows"]} for _, res, _ in runs]
    by = cmp_by[0]  # the scale's planner: every baseline's row
    intervals = {
        label: {n: per_scene_vs_dg(res["coverage"], dg, n) for n in ns if n in dg}
        for label, res, _ in runs
    }
    sec.numbers = {
        "rows": main["rows"],
        "checkpoint": str(runs[0][2].checkpoint),
        "models": {
            label: {"rows": res["rows"], "checkpoint": str(r.checkpoint)} for label, res, r in runs
        },
        "minus_dg_points": {
            lab: {str(n): v for n, v in iv.items()} for lab, iv in intervals.items()
        },
    }

    def pct(b: dict, n: int, p: str) -> str:
        return f"{100 * b[(n, p)]['ratio_vs_expert']:.2f}" if (n, p) in b else "-"

    def secs(b: dict, n: int, p: str) -> str:
        return f"{b[(n, p)]['paper_s']:.2e}" if (n, p) in b else "-"

    def speed(n: int, a: str, b: str) -> str:
        if (n, a) in by and (n, b) in by and by[(n, b)]["paper_s"] > 0:
            return f"{by[(n, a)]['paper_s'] / by[(n, b)]['paper_s']:.2g}x"
        return "-"

    load = machine_info()["load_avg_1m"]
    lines = [
        f"Planners trained on {rep.scale.train_n_robots} robots; {ev.trials} test scenes per team "
        f"size (paper: 1000), the same scenes for every planner. "
        + " ".join(f"**{lab}**: {_describe(r)}." for lab, _, r in runs),
        "",
        "Coverage, % of the Expert's (mean over scenes); `- DG` is the planner's coverage minus "
        "DG's on the same scenes, in points of the Expert's, with its paired bootstrap 95 % "
        "interval (above 0: the planner beats DG).",
        "",
        "| N | Expert covered | "
        + " | ".join(f"{lab} % | {lab} - DG" for lab in labels)
        + " | DG % | Random % |",
        "|---|---|" + "---|---|" * len(labels) + "---|---|",
    ]
    for n in ns:
        cov = f"{by[(n, 'expert')]['covered_mean']:.1f}" if (n, "expert") in by else "-"
        cells = []
        for lab, b in zip(labels, cmp_by, strict=True):
            iv = intervals[lab].get(n)
            cells.append(f"{pct(b, n, 'd2coplan')} | {format_interval(iv, 2) if iv else '-'}")
        lines.append(
            f"| {n} | {cov} | {' | '.join(cells)} | {pct(by, n, 'dg')} | {pct(by, n, 'random')} |"
        )
    lines += [
        "",
        "Runtime per decision (median over "
        f"{ev.timing_trials} single decisions), paper convention: Expert: one call over the team; "
        "DG: the slowest robot's greedy over its neighbourhood; D2CoPlan: one batched forward pass "
        f"over the team. Measured on this machine (1-minute load average {load} on "
        f"{os.cpu_count()} cores when the part ended): on a shared CPU they are noisy. "
        "`Expert (loop)` is the straightforward loop Expert (the same actions as the batched one), "
        "the kind of Expert the paper's speed-ups are measured against.",
        "",
        "| N | Expert s | Expert (loop) s | DG s | "
        + " | ".join(f"{lab} s" for lab in labels)
        + f" | Expert / {labels[0]} | Expert (loop) / {labels[0]} | DG / {labels[0]} |",
        "|---|---|---|---|" + "---|" * len(labels) + "---|---|---|",
    ]
    for n in ns:
        own = " | ".join(secs(b, n, "d2coplan") for b in cmp_by)
        lines.append(
            f"| {n} | {secs(by, n, 'expert')} | {secs(by, n, 'expert_loop')} | {secs(by, n, 'dg')} "
            f"| {own} | {speed(n, 'expert', 'd2coplan')} | {speed(n, 'expert_loop', 'd2coplan')} "
            f"| {speed(n, 'dg', 'd2coplan')} |"
        )
    nmax = max(ns)
    summary = ["", "| claim | paper | ours |", "|---|---|---|"]
    for lab, b in zip(labels, cmp_by, strict=True):
        ours = [100 * b[(n, "d2coplan")]["ratio_vs_expert"] for n in ns if (n, "d2coplan") in b]
        rng = f"{min(ours):.1f}-{max(ours):.1f} %" if ours else "-"
        summary.append(f"| {lab} coverage, % of Expert, N = {ns[0]}...{nmax} | 92-96 % | {rng} |")
        summary.append(f"| {lab} >= DG at every N | about equal | {_verdict(intervals[lab])} |")
    summary += [
        f"| {labels[0]} speed-up over Expert at N = {nmax} | > 100x (N = 50) | "
        f"{speed(nmax, 'expert', 'd2coplan')} over our batched Expert, "
        f"{speed(nmax, 'expert_loop', 'd2coplan')} over the loop Expert |",
        f"| {labels[0]} speed-up over DG at N = {nmax} | ~2x (N = 50) | "
        f"{speed(nmax, 'dg', 'd2coplan')} |",
    ]
    sec.body = "\n".join(lines + summary)
    files = main["files"]
    for key, name in (
        ("fig4", "fig4_expert_scaling.png"),
        ("fig5", "fig5_dg_scaling.png"),
        ("runtime", "runtime_conventions.png"),
    ):
        if key in files:
            sec.figures.append(rep.figure(files[key], name))


def _describe(reuse: Any) -> str:
    """Encoder, GNN and training of a trained planner, from its reuse record's scale metrics."""
    scale = (reuse.metrics or {}).get("scale") or {}
    names = {"encoder": "encoder", "n_parameters": "parameters", "n_scenes": "cached scenes",
             "fresh_scenes_per_epoch": "fresh scenes per epoch", "epochs": "epochs",
             "batch_size": "batch"}  # fmt: skip
    out = [f"{v} {scale[k]}" for k, v in names.items() if scale.get(k) is not None]
    return ", ".join(out) or "see the models table"


def _verdict(intervals: dict[int, dict[str, float]]) -> str:
    """Which team sizes are above DG, tied (interval includes 0) or below, by the intervals."""
    above = [n for n, iv in intervals.items() if iv["low"] > 0]
    below = [n for n, iv in intervals.items() if iv["high"] < 0]
    tied = [n for n in intervals if n not in above and n not in below]
    if not intervals:
        return "-"
    parts = [f"{name}: N = {', '.join(map(str, v))}" for name, v in
             (("above", above), ("tied", tied), ("below", below)) if v]  # fmt: skip
    ok = "yes" if not below and not tied else "no"
    return f"{ok} ({'; '.join(parts)})"
