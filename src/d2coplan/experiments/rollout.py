"""Closed-loop episodes in :class:`~d2coplan.envs.CoverageEnv` (``experiment=rollout``).

Every planner of ``evaluate.planners`` drives the same seeded episodes (the env is reseeded with
``evaluate.seed`` before each planner) for ``evaluate.steps`` steps through
:class:`~d2coplan.envs.PlannerPolicy`. Cumulative coverage is the sum over steps of the team reward
(``evaluate.covered_once``: each target counts once per episode). Writes ``rollout.md`` (table),
``rollout.csv`` (mean cumulative coverage per step), ``rollout_coverage.png`` (over time) and
``rollout_episode.png`` (robots, footprints and targets of one episode at a few steps).

``d2coplan`` runs only when ``planner.checkpoint`` is set (skipped with a printed note otherwise);
``oracle`` (Expert on the next step's targets) needs ``world.moving``. With ``covered_once`` the
planners plan on the env's privileged ``uncovered_targets`` (what is still worth covering).
"""

from __future__ import annotations

import csv
import io
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from ..envs import NEXT_TARGETS_KEY, TARGETS_KEY, UNCOVERED_KEY, CoverageEnv, PlannerPolicy
from ..files import atomic_write_text
from ..paths import resolve_checkpoint
from ..pipeline import world_of
from ..planners import make_planner, planner_file
from ..plotting import COLORS, LABELS
from ..world import Scenes, chosen_footprints

if TYPE_CHECKING:
    from ..config.types import Config

log = logging.getLogger(__name__)

PLANNERS = ("expert", "dg", "random", "d2coplan", "oracle")


@dataclass
class RolloutConfig:
    """``conf/evaluate/rollout.yaml``: closed-loop episodes (checked when built)."""

    kind: str = "rollout"
    planners: list[str] = field(default_factory=lambda: ["expert", "dg", "random", "d2coplan"])
    num_envs: int = 8
    n_robots: int = 20
    steps: int = 10
    reward: str = "team"
    covered_once: bool = False
    seed: int = 1234
    snapshots: list[int] = field(default_factory=lambda: [0, 3, 6, 9])
    episode: int = 0

    def __post_init__(self) -> None:
        bad = [p for p in self.planners if p not in PLANNERS]
        if bad:
            raise ValueError(
                f"unknown planner(s) {bad} in evaluate.planners; allowed: {list(PLANNERS)}"
            )
        if self.steps < 1:
            raise ValueError(f"evaluate.steps={self.steps} is out of range; allowed: >= 1")
        if not 0 <= self.episode < self.num_envs:
            raise ValueError(
                f"evaluate.episode={self.episode} is out of range; allowed: [0, {self.num_envs - 1}]"
            )


RolloutOptions = RolloutConfig
"""Former name of :class:`RolloutConfig`."""


def make_policies(config: Config, world, opts: RolloutConfig) -> tuple[dict[str, Any], list[str]]:
    """One :class:`PlannerPolicy` per planner name, and notes on the planners that were skipped."""

    key = UNCOVERED_KEY if opts.covered_once else TARGETS_KEY
    policies, notes = {}, []
    for name in opts.planners:
        if name == "expert":
            policies[name] = PlannerPolicy(make_planner("expert", world), world, key)
        elif name == "dg":
            policies[name] = PlannerPolicy(make_planner("dg", world), world, key)
        elif name == "random":
            policies[name] = PlannerPolicy(
                make_planner("random", world, seed=int(config.seed)), world, key
            )
        elif name == "oracle":
            if not world.moving:
                notes.append("oracle skipped: it needs moving targets (world.moving=true)")
                continue
            okey = UNCOVERED_KEY if opts.covered_once else NEXT_TARGETS_KEY
            policies[name] = PlannerPolicy(make_planner("expert", world), world, okey)
        elif name == "d2coplan":
            path = getattr(config.planner, "checkpoint", None)
            if path is None:
                notes.append("d2coplan skipped: no planner.checkpoint given")
                continue

            path = resolve_checkpoint(path)
            if not planner_file(path).is_file():
                raise FileNotFoundError(f"planner.checkpoint={path} does not exist")
            trusted = config.planner.trusted_modules
            learned = make_planner("d2coplan", world, checkpoint=path, trusted_modules=trusted)
            policies[name] = PlannerPolicy(learned, world, key)
    return policies, notes


def run(config: Config, output_dir: str | Path) -> dict[str, Any]:
    """Roll out every planner on the same seeded episodes; table, CSV, PNGs into ``output_dir``."""

    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    opts: RolloutConfig = config.evaluate
    world = world_of(config.world)
    policies, notes = make_policies(config, world, opts)
    for note in notes:
        print(f"note: {note}", flush=True)
    env = CoverageEnv(
        num_envs=opts.num_envs,
        n_robots=opts.n_robots,
        world=world,
        max_steps=opts.steps,
        reward=opts.reward,
        covered_once=opts.covered_once,
        seed=opts.seed,
    )
    per_step: dict[str, torch.Tensor] = {}  # planner -> team reward [E, T]
    episode: dict[str, dict[str, torch.Tensor]] = {}
    for name, policy in policies.items():
        env.set_seed(opts.seed)  # same episodes for every planner
        r = env.rollout(opts.steps, policy)
        reward = r["next", "agents", "reward"][..., 0].double()  # [E, T, N]
        # team: every robot holds the team value; marginal: the gains sum to it
        per_step[name] = reward[..., 0] if opts.reward == "team" else reward.sum(-1)
        e = opts.episode
        episode[name] = {
            "targets": r["next", "privileged", "targets"][e],  # scored targets X_{t+1}  [T, G, G]
            "robots": r["agents", "position"][e].long(),  # [T, N, 2] cells
            "actions": r["agents", "action"][e],  # [T, N]
        }
        log.info("%s: %.1f", name, float(per_step[name].sum(1).mean()))

    rows = summary_rows(per_step)
    table = markdown_table(rows, opts)
    print(table, flush=True)
    files = {
        "markdown": output_dir / "rollout.md",
        "csv": output_dir / "rollout.csv",
        "coverage_png": output_dir / "rollout_coverage.png",
        "episode_png": output_dir / "rollout_episode.png",
    }
    atomic_write_text(table + "\n" + "".join(f"\n{n}" for n in notes) + "\n", files["markdown"])
    atomic_write_text(_csv_text(per_step), files["csv"])
    if per_step:
        coverage_figure(files["coverage_png"], per_step, opts)
        episode_figure(files["episode_png"], world, episode, opts)
    else:
        files.pop("coverage_png"), files.pop("episode_png")
    return {
        "cumulative_coverage": {r["planner"]: r["cumulative_mean"] for r in rows},
        "rows": rows,
        "notes": notes,
        "files": {k: str(v) for k, v in files.items()},
    }


def summary_rows(per_step: dict[str, torch.Tensor]) -> list[dict[str, Any]]:
    """Cumulative coverage per episode (mean, std), per step, and relative to Expert."""
    expert = per_step["expert"].sum(1) if "expert" in per_step else None
    rows = []
    for name, r in per_step.items():
        cum = r.sum(1)  # [E]
        rows.append(
            {
                "planner": name,
                "episodes": int(cum.numel()),
                "cumulative_mean": float(cum.mean()),
                "cumulative_std": float(cum.std()) if cum.numel() > 1 else 0.0,
                "per_step_mean": float(r.mean()),
                "ratio_vs_expert": None
                if expert is None
                else float((cum / expert.clamp_min(1)).mean()),
            }
        )
    return rows


def markdown_table(rows: list[dict[str, Any]], opts: RolloutConfig) -> str:
    """Cumulative coverage per planner as a markdown table."""
    what = "targets covered once per episode" if opts.covered_once else "targets covered per step"
    lines = [
        f"Closed-loop rollouts: {opts.num_envs} episodes x {opts.steps} steps, "
        f"{opts.n_robots} robots, seed {opts.seed} (sum of {what})",
        "",
        "| planner | cumulative coverage (mean ± std) | per step | % of Expert |",
        "|---|---|---|---|",
    ]
    for r in rows:
        pct = "–" if r["ratio_vs_expert"] is None else f"{100 * r['ratio_vs_expert']:.1f}"
        lines.append(
            f"| {r['planner']} | {r['cumulative_mean']:.1f} ± {r['cumulative_std']:.1f} | "
            f"{r['per_step_mean']:.1f} | {pct} |"
        )
    return "\n".join(lines)


def _csv_text(per_step: dict[str, torch.Tensor]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["planner", "step", "coverage_mean", "cumulative_mean"])
    for name, r in per_step.items():
        for t, (c, cum) in enumerate(
            zip(r.mean(0).tolist(), r.cumsum(1).mean(0).tolist(), strict=True)
        ):
            w.writerow([name, t, f"{c:.3f}", f"{cum:.3f}"])
    return buf.getvalue()


def coverage_figure(path: Path, per_step: dict[str, torch.Tensor], opts: RolloutConfig) -> Path:
    """Mean cumulative coverage over time per planner (band: ± one std over episodes); PNG."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 4.2), layout="constrained")
    ax = fig.subplots()
    for name, r in per_step.items():
        cum = r.cumsum(1)
        mean, std = cum.mean(0).numpy(), cum.std(0).numpy() if cum.shape[0] > 1 else 0 * cum[0]
        steps = range(1, cum.shape[1] + 1)
        color = COLORS.get(name, "#b03a2e")
        ax.plot(steps, mean, "-o", ms=3, color=color, label=LABELS.get(name, name.upper()))
        ax.fill_between(steps, mean - std, mean + std, color=color, alpha=0.15)
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_xlabel("step")
    ax.set_ylabel("cumulative targets covered")
    ax.set_title(f"{opts.num_envs} episodes, {opts.n_robots} robots")
    ax.grid(alpha=0.4)
    ax.legend(loc="upper left")
    fig.savefig(path, dpi=120)
    return path


def episode_figure(
    path: Path, world, episode: dict[str, dict[str, torch.Tensor]], opts: RolloutConfig
) -> Path:
    """One row per planner, one column per snapshot step: targets, footprints and robots; PNG."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    steps = [t for t in opts.snapshots if 0 <= t < opts.steps] or [0]
    names = list(episode)
    fig = Figure(figsize=(3.2 * len(steps), 3.3 * len(names)), layout="constrained")
    axes = fig.subplots(len(names), len(steps), squeeze=False)
    g = world.grid
    for i, name in enumerate(names):
        ep = episode[name]
        for j, t in enumerate(steps):
            ax = axes[i][j]
            targets, robots, acts = ep["targets"][t], ep["robots"][t], ep["actions"][t]
            scene = Scenes(targets=targets[None], robots=robots[None], batch_size=[1])
            boxes = chosen_footprints(world, scene, acts[None])[0]
            ax.imshow(targets.numpy(), cmap="Greys", vmin=0, vmax=2.5, interpolation="nearest")
            for r0, r1, c0, c1 in boxes.tolist():
                ax.add_patch(
                    Rectangle(
                        (c0 - 0.5, r0 - 0.5), c1 - c0 + 1, r1 - r0 + 1, color="#1f6fa8", alpha=0.18
                    )
                )
            ax.scatter(robots[:, 1], robots[:, 0], s=14, c="#d62728", zorder=3)
            ax.set_xlim(-0.5, g - 0.5)
            ax.set_ylim(g - 0.5, -0.5)  # row 0 at the top, as the grid is indexed [row, col]
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_aspect("equal")
            ax.set_title(f"{name}, step {t}", fontsize=9)
    fig.suptitle(f"episode {opts.episode}: targets (grey), footprints (blue), robots (red)")
    fig.savefig(path, dpi=110)
    return path
