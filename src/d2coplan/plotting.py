"""Figures like the paper's: coverage box plots vs team size and log-scale runtime bars.

Uses matplotlib's object API on an Agg canvas (``matplotlib.figure.Figure``), so it never touches the
global backend and works headless.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from matplotlib.figure import Figure

COLORS = {
    "expert": "#1f6fa8",
    "d2coplan": "#d9a21b",
    "dg": "#3a923a",
    "random": "#9a9a9a",
    "expert_loop": "#7b4ea3",
}
LABELS = {
    "expert": "EXPERT",
    "d2coplan": "D2CoPLAN",
    "dg": "DG",
    "random": "RANDOM",
    "expert_loop": "EXPERT (loop)",
}


def _label(name: str) -> str:
    return LABELS.get(name, name.upper())


def coverage_boxplot(
    ax,
    coverage: Mapping[str, Mapping[int, Sequence[float]]],
    n_robots: Sequence[int],
    planners: Sequence[str],
) -> None:
    """Grouped box plots of targets covered per team size (``coverage[planner][N] -> values``)."""
    k = len(planners)
    width = 0.8 / max(1, k)
    for j, name in enumerate(planners):
        pos = [i + (j - (k - 1) / 2) * width for i in range(len(n_robots))]
        data = [list(coverage[name][n]) for n in n_robots]
        bp = ax.boxplot(
            data, positions=pos, widths=width * 0.9, patch_artist=True, manage_ticks=False
        )
        for box in bp["boxes"]:
            box.set_facecolor(COLORS.get(name, "#777777"))
        for med in bp["medians"]:
            med.set_color("black")
        ax.plot([], [], "s", color=COLORS.get(name, "#777777"), label=_label(name))
    ax.set_xticks(range(len(n_robots)))
    ax.set_xticklabels([str(n) for n in n_robots])
    ax.set_xlabel("Number of robots")
    ax.set_ylabel("Number of targets covered")
    ax.grid(axis="y", alpha=0.4)
    ax.legend(loc="best")


def runtime_bars(
    ax,
    runtime: Mapping[str, Mapping[int, float]],
    n_robots: Sequence[int],
    planners: Sequence[str],
    ylabel: str = "Runtime per decision (s, log scale)",
) -> None:
    """Grouped bars of seconds per decision, log scale (``runtime[planner][N] -> seconds``)."""
    k = len(planners)
    width = 0.8 / max(1, k)
    for j, name in enumerate(planners):
        xs = [i + (j - (k - 1) / 2) * width for i in range(len(n_robots))]
        ys = [max(float(runtime[name][n]), 1e-7) for n in n_robots]
        ax.bar(xs, ys, width=width * 0.95, color=COLORS.get(name, "#777777"), label=_label(name))
    ax.set_yscale("log")
    ax.set_xticks(range(len(n_robots)))
    ax.set_xticklabels([str(n) for n in n_robots])
    ax.set_xlabel("Number of robots")
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.4)
    ax.legend(loc="best")


def scaling_figure(
    path: str | Path,
    coverage: Mapping[str, Mapping[int, Sequence[float]]],
    runtime: Mapping[str, Mapping[int, float]],
    n_robots: Sequence[int],
    planners: Sequence[str],
    title: str = "",
    runtime_label: str = "Runtime per decision (s, log scale)",
) -> Path:
    """Two panels as in the paper's Fig. 4/5: (a) coverage box plots, (b) runtime bars; PNG."""
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    coverage_boxplot(ax1, coverage, n_robots, planners)
    ax1.set_title("(a) Scaling in terms of coverage")
    runtime_bars(ax2, runtime, n_robots, planners, runtime_label)
    ax2.set_title("(b) Scaling in terms of time")
    if title:
        fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def runtime_conventions_figure(
    path: str | Path,
    runtimes: Mapping[str, Mapping[str, Mapping[int, float]]],
    n_robots: Sequence[int],
    planners: Sequence[str],
) -> Path:
    """One log-scale runtime panel per timing convention (``runtimes[convention][planner][N]``)."""
    fig = Figure(figsize=(5.5 * len(runtimes), 4.2), layout="constrained")
    axes = fig.subplots(1, len(runtimes), squeeze=False)[0]
    for ax, (conv, rt) in zip(axes, runtimes.items(), strict=True):
        runtime_bars(ax, rt, n_robots, planners, "seconds per decision (log)")
        ax.set_title(conv)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path
