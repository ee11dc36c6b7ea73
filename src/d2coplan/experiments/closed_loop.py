"""Closed-loop benchmark (``python -m d2coplan.evaluate experiment=closed_loop``).

Cumulative team coverage over episodes of every length in ``evaluate.steps`` (default 10 and 20),
static and moving targets, with and without ``covered_once``, for Random, DG, the Expert
replanning greedily every step (centralized, privileged), the imitation D2CoPlan
(``planner.checkpoint``) and the RL-fine-tuned D2CoPlan (``evaluate.rl_checkpoint``, an
``rl_planner.pt`` of ``python -m d2coplan.rl``). Every planner of a setting drives the same
seeded episodes (the env is reseeded before each); differences are reported with paired bootstrap
intervals (:func:`~d2coplan.evaluation.paired_bootstrap`) over episodes, in points of the Expert's
coverage. Writes ``closed_loop.md``, ``closed_loop.json`` and ``closed_loop_coverage.png``.

With ``covered_once`` the Expert plans on ``("privileged", "uncovered_targets")``; DG, Random and
both D2CoPlans read only ``("agents", ...)`` keys (their windows drop what the team covered; the
RL actor also sees the covered window). On moving targets the imitation planner reads the current
window, or, with ``evaluate.dmp_checkpoint`` (a regime run's ``dmp.pt``, its ``planner.pt`` as
``planner.checkpoint``), the DMP's prediction on each robot's window; an RL planner fine-tuned
behind a DMP runs on moving settings only.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from ..evaluation import paired_bootstrap
from ..io import atomic_write_text
from ..paths import resolve_path
from ..world import WorldConfig

PLANNERS = ("random", "dg", "expert", "imitation", "rl")


@dataclass
class ClosedLoopOptions:
    """The ``evaluate`` node of ``experiment=closed_loop`` (unknown keys raise)."""

    kind: str = "closed_loop"
    planners: list[str] = field(default_factory=lambda: list(PLANNERS))
    episodes: int = 64  # seeded episodes per setting (the same for every planner)
    n_robots: int = 20
    steps: list[int] = field(default_factory=lambda: [10, 20])  # episode lengths T
    moving: list[bool] = field(default_factory=lambda: [False, True])
    covered_once: list[bool] = field(default_factory=lambda: [False, True])
    seed: int = 777
    rl_checkpoint: str | None = None  # rl_planner.pt of python -m d2coplan.rl
    dmp_checkpoint: str | None = None  # moving settings: the imitation planner reads this DMP
    reference: str = "expert"  # differences are in points of this planner's coverage
    n_boot: int = 2000

    def __post_init__(self) -> None:
        bad = [p for p in self.planners if p not in PLANNERS]
        if bad:
            raise ValueError(f"unknown planner(s) {bad}; allowed: {list(PLANNERS)}")
        if self.episodes < 2 or not self.steps or min(self.steps) < 1:
            raise ValueError("evaluate.episodes must be >= 2 and evaluate.steps >= 1")
        for key in ("planners", "moving", "covered_once"):
            if not getattr(self, key):
                raise ValueError(
                    f"evaluate.{key}=[] leaves nothing to run; allowed: a non-empty list "
                    f"(default {getattr(ClosedLoopOptions(), key)})"
                )
        if self.reference not in PLANNERS:
            raise ValueError(
                f"evaluate.reference={self.reference!r} is unknown; allowed: {list(PLANNERS)}"
            )
        if self.reference not in self.planners:
            raise ValueError(
                f"evaluate.reference={self.reference!r} is not among evaluate.planners="
                f"{self.planners}; allowed: one of {self.planners}"
            )
        if self.n_robots < 1 or self.n_boot < 1:
            raise ValueError(
                f"evaluate.n_robots={self.n_robots}, evaluate.n_boot={self.n_boot}; allowed: >= 1"
            )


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
    from ..envs import CoverageEnv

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
    from ..envs import (
        TARGETS_KEY,
        UNCOVERED_KEY,
        DecentralizedPolicy,
        PlannerPolicy,
        RandomPolicy,
    )
    from ..planners import DecentralizedGreedy, Expert

    out: dict[str, Any] = {}
    for name in names:
        if name == "random":
            out[name] = RandomPolicy(seed)
        elif name == "dg":
            out[name] = DecentralizedPolicy(
                DecentralizedGreedy(world), world, covered_once=covered_once
            )
        elif name == "expert":
            key = UNCOVERED_KEY if covered_once else TARGETS_KEY
            out[name] = PlannerPolicy(Expert(world), world, key)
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


def closed_loop_options(node: Any) -> ClosedLoopOptions:
    """The typed options (``config.evaluate`` already is; a plain mapping is checked here)."""
    if isinstance(node, ClosedLoopOptions):
        return node
    return ClosedLoopOptions(**dict(node or {}))


def _learned(cfg: Any, world: WorldConfig, opts: ClosedLoopOptions, cov: bool) -> dict[str, Any]:
    from ..regimes.run import load_dmp
    from ..rl.actor import GreedyPolicy, imitation_net
    from ..rl.ppo import load_imitation, load_rl_planner

    out: dict[str, Any] = {}
    path = getattr(getattr(cfg, "planner", None), "checkpoint", None)  # typed Config or mapping
    if "imitation" in opts.planners and path:
        model = load_imitation(resolve_path(path), world)
        use_dmp = world.moving and opts.dmp_checkpoint
        dmp = load_dmp(resolve_path(opts.dmp_checkpoint)) if use_dmp else None
        out["imitation"] = GreedyPolicy(imitation_net(model, world, cov, dmp=dmp), cov)
    if "rl" in opts.planners and opts.rl_checkpoint:
        net, _ = load_rl_planner(resolve_path(opts.rl_checkpoint))
        if net.dmp is None or world.moving:
            out["rl"] = GreedyPolicy(net, cov)
        else:
            print(
                f"rl: {opts.rl_checkpoint} was fine-tuned behind a DMP; skipped on static targets"
            )
    return out


def check_learned(cfg: Any, world: WorldConfig, opts: ClosedLoopOptions) -> None:
    """Refuse, before any setting runs, a requested learned planner without its checkpoint, a file
    that is missing or damaged, and a checkpoint trained for another world (RL and DMP included)."""
    from ..planners import check_world
    from ..regimes.run import load_dmp
    from ..rl.ppo import load_imitation, load_rl_planner

    path = getattr(getattr(cfg, "planner", None), "checkpoint", None)  # typed Config or mapping
    files = {"planner.checkpoint": path, "evaluate.rl_checkpoint": opts.rl_checkpoint}
    files["evaluate.dmp_checkpoint"] = opts.dmp_checkpoint
    for key, f in files.items():
        if f and (resolve_path(f) is None or not resolve_path(f).is_file()):
            raise FileNotFoundError(f"{key}={f} does not exist (resolved: {resolve_path(f)})")
    if "imitation" in opts.planners:
        if not path:
            raise ValueError(
                "evaluate.planners holds imitation but planner.checkpoint is not set; set "
                "planner.checkpoint=PATH (a planner.pt of python -m d2coplan.train) or drop "
                f"imitation from evaluate.planners={opts.planners}"
            )
        load_imitation(resolve_path(path), world)  # refuses another world
    if "rl" in opts.planners:
        if not opts.rl_checkpoint:
            raise ValueError(
                "evaluate.planners holds rl but evaluate.rl_checkpoint is not set; set "
                "evaluate.rl_checkpoint=PATH (an rl_planner.pt of python -m d2coplan.rl) or drop "
                f"rl from evaluate.planners={opts.planners}"
            )
        net, extra = load_rl_planner(resolve_path(opts.rl_checkpoint))
        grid_free = bool(getattr(net.model, "grid_free", False))
        source = f"evaluate.rl_checkpoint {opts.rl_checkpoint}"
        check_world(extra.get("world", {}), world, source, grid_free)
        if net.dmp is not None and True not in [bool(m) for m in opts.moving]:
            raise ValueError(
                f"{source} was fine-tuned behind a DMP, so it runs on moving targets only, and "
                f"evaluate.moving={opts.moving}; allowed: a list holding true"
            )
    if opts.dmp_checkpoint:
        load_dmp(resolve_path(opts.dmp_checkpoint))  # a damaged file fails here, not mid-run


def run(cfg: Any, output_dir: str | Path) -> dict[str, Any]:
    """Every setting x planner on the same seeded episodes; table, JSON and plot."""
    from ..hydra_config import world_config

    output_dir = Path(output_dir)
    opts = closed_loop_options(cfg.evaluate)
    base = world_config(cfg.world)
    check_learned(cfg, base, opts)  # before any setting runs
    output_dir.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    curves: dict[str, dict[str, list[float]]] = {}
    for moving in opts.moving:
        world = dataclasses.replace(base, moving=bool(moving))
        for cov in opts.covered_once:
            pols = baseline_policies(world, cov, opts.planners, seed=opts.seed)
            pols.update(_learned(cfg, world, opts, cov))
            for t in opts.steps:
                per = {
                    k: episode_rewards(world, p, opts.n_robots, t, cov, opts.episodes, opts.seed)
                    for k, p in pols.items()
                }
                best = "rl" if "rl" in per else ("imitation" if "imitation" in per else "dg")
                res = compare(per, best, list(per), opts.reference, opts.n_boot)
                setting = f"{'moving' if moving else 'static'}, T={t}, covered_once={cov}"
                results.append({"setting": setting, "against": best, **res})
                curves[setting] = {k: v.cumsum(1).mean(0).tolist() for k, v in per.items()}
                print(f"{setting}: " + ", ".join(f"{k} {v:.0f}" for k, v in res["mean"].items()))
    table = markdown_table(results, opts)
    files = {
        "markdown": output_dir / "closed_loop.md",
        "json": output_dir / "closed_loop.json",
        "coverage_png": output_dir / "closed_loop_coverage.png",
    }
    atomic_write_text(table + "\n", files["markdown"])
    atomic_write_text(json.dumps({"results": results, "curves": curves}, indent=2), files["json"])
    coverage_figure(files["coverage_png"], curves)
    print(table, flush=True)
    return {"results": results, "files": {k: str(v) for k, v in files.items()}}


def markdown_table(results: list[dict[str, Any]], opts: ClosedLoopOptions) -> str:
    """One row per setting: mean episode coverage per planner (% of Expert) and paired diffs."""
    names = [p for p in PLANNERS if any(p in r["mean"] for r in results)]
    lines = [
        f"Closed loop: {opts.episodes} seeded episodes per setting, {opts.n_robots} robots, "
        f"seed {opts.seed}. Coverage (% of {opts.reference}); diff = paired bootstrap 95 % "
        f"interval of the best learned planner minus each, in points of {opts.reference}.",
        "",
        "| setting | " + " | ".join(names) + " | diffs |",
        "|---|" + "---|" * len(names) + "---|",
    ]
    for r in results:
        cells = []
        for n in names:
            m = r["mean"].get(n)
            pct = r.get("ratio", {}).get(n)
            cells.append("–" if m is None else f"{m:.0f} ({pct:.1f} %)" if pct else f"{m:.0f}")
        diffs = "; ".join(
            f"{r['against']}−{o}: {d['mean']:+.2f} [{d['low']:+.2f}, {d['high']:+.2f}]"
            for o, d in r.get("diff", {}).items()
        )
        lines.append(f"| {r['setting']} | " + " | ".join(cells) + f" | {diffs} |")
    return "\n".join(lines)


def coverage_figure(path: Path, curves: dict[str, dict[str, list[float]]]) -> Path:
    """Mean cumulative coverage over time, one panel per setting; PNG."""
    from matplotlib.figure import Figure

    n = len(curves)
    cols = min(4, max(1, n))
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(3.6 * cols, 3.0 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    colors = {"random": "#999999", "dg": "#7b5ea7", "expert": "#2e7d32"}
    colors |= {"imitation": "#1f6fa8", "rl": "#b03a2e"}
    for ax, (setting, per) in zip(axes.flat, curves.items(), strict=False):
        for name, c in per.items():
            ax.plot(range(1, len(c) + 1), c, color=colors.get(name), label=name, lw=1.3)
        ax.set_title(setting, fontsize=8)
        ax.set_xlabel("step")
        ax.grid(alpha=0.4)
    axes.flat[0].set_ylabel("cumulative coverage")
    axes.flat[0].legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.savefig(path, dpi=110)
    return path
