"""Greedy evaluation curves of several ``python -m d2coplan.rl`` runs on one plot, and a table.

    python benchmarks/rl_curves.py RUN [RUN ...] [--labels A B ...] [--out curves.png]

Each run folder's ``metrics.json`` holds the greedy evaluation of every ``eval_every`` iterations
(``eval_curve_episodes`` seeded episodes, the same for every iteration). The plot gives each
point in % of the run's own iteration 0, which is the imitation planner it started from, so
runs from different planners share one axis. The table prints the raw coverage. These few
episodes are noisy: compare runs on the closed-loop benchmark
(``python -m d2coplan.evaluate experiment=closed_loop evaluate.rl_checkpoint=...``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from d2coplan.paths import METRICS_FILE
from d2coplan.rl.report import eval_points


def eval_curve(run: Path) -> list[tuple[int, float]]:
    """``(iteration, greedy episode coverage)`` pairs of a run's ``metrics.json``."""
    return eval_points(json.loads((run / METRICS_FILE).read_text())["history"])


def main() -> None:
    """Plot and print the curves of the runs named on the command line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--labels", nargs="+", default=None)
    ap.add_argument("--out", type=Path, default=Path("rl_curves.png"))
    args = ap.parse_args()
    labels = args.labels or [r.name for r in args.runs]
    if len(labels) != len(args.runs):
        raise SystemExit(f"--labels: {len(labels)} given for {len(args.runs)} runs")
    curves = {lab: eval_curve(run) for lab, run in zip(labels, args.runs, strict=True)}
    for lab, pts in curves.items():
        if not pts or pts[0][0] != 0:
            raise SystemExit(
                f"{lab}: no greedy evaluation at iteration 0 (run with eval_every > 0)"
            )

    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 4.0), layout="constrained")
    ax = fig.subplots()
    for lab, pts in curves.items():
        base = pts[0][1]
        ax.plot([i for i, _ in pts], [100 * (c / base - 1) for _, c in pts], marker="o", ms=3,
                label=lab)  # fmt: skip
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("PPO iteration")
    ax.set_ylabel("greedy coverage vs the imitation start, %")
    ax.legend(fontsize=8)
    fig.savefig(args.out, dpi=110)
    for lab, pts in curves.items():
        print(f"{lab}: " + ", ".join(f"{i}: {c:.0f}" for i, c in pts))
    print(f"plot: {args.out}")


if __name__ == "__main__":
    main()
