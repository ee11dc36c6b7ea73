"""Closed-loop benchmark (``python -m d2coplan.evaluate experiment=closed_loop``).

Cumulative team coverage over episodes of every length in ``evaluate.steps`` (default 10 and 20),
static and moving targets, with and without ``covered_once``, for every team size in
``evaluate.n_robots`` (default 20), then each explicit ``evaluate.settings`` entry (default: the
covered_once settings with headroom, 5 robots with T = 5 and 10 robots with T = 3, where the
per-step Expert covers 68.5 % and 77.3 % of the targets, paper world, 64 episodes), for Random, DG,
the Expert replanning greedily every step (centralized, privileged), the imitation D2CoPlan
(``planner.checkpoint``) and the RL-fine-tuned D2CoPlan (``evaluate.rl_checkpoint``, an
``rl_planner.pt`` of ``python -m d2coplan.rl``). Every planner of a setting drives the same
seeded episodes (the env is reseeded before each); differences are reported with paired bootstrap
intervals (:func:`~d2coplan.evaluation.paired_bootstrap`) over episodes, in points of the Expert's
coverage. With ``covered_once`` the episode's target count bounds every planner's coverage: the
table also gives each planner's coverage in % of it. Writes ``closed_loop.md``,
``closed_loop.json`` and ``closed_loop_coverage.png`` (per-step coverage in % of the reference).

:func:`train_line` is the closed-loop line of ``python -m d2coplan.train``: the trained planner
(the policy this benchmark uses for ``imitation``) against DG on fixed seeded static episodes.

With ``covered_once`` the Expert plans on ``("privileged", "uncovered_targets")``; DG, Random and
both D2CoPlans read only ``("agents", ...)`` keys (their windows drop what the team covered; the
RL actor also sees the covered window). On moving targets the imitation planner reads the current
window, or, with ``evaluate.dmp_checkpoint`` (a regime run's ``dmp.pt``, its ``planner.pt`` as
``planner.checkpoint``), the DMP's prediction on each robot's window (the chain,
:func:`~d2coplan.rl.belief.chain_map`), and then ``dmp_dg`` runs too: DG on the same DMP's belief
(:class:`~d2coplan.rl.belief.BeliefPolicy`, at the ``dg_threshold`` of the ``metrics.json`` beside
the DMP, else ``mapper.threshold``, else 0.5), next to DG
on the true windows; an RL planner fine-tuned behind a DMP runs on moving settings only.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from ..evaluation import (
    baseline_policies,
    compare,
    episode_rewards,
    episode_targets,
    format_interval,
    per_step_ratio,
)
from ..files import atomic_write_text
from ..nn import read_checkpoint
from ..paths import resolve_checkpoint, resolve_path
from ..pipeline import world_of
from ..planners import check_world, make_planner
from ..regimes.run import load_dmp
from ..rl.actor import GreedyPolicy, imitation_net
from ..rl.belief import BeliefPolicy
from ..rl.checkpoints import load_imitation, load_rl_planner
from ..world import WorldConfig
from .closed_loop_config import PLANNERS, ClosedLoopConfig, closed_loop_options
from .closed_loop_config import ClosedLoopOptions as ClosedLoopOptions  # former name

TRAIN_SEED = 777
"""Seed of :func:`train_line`'s episodes (the benchmark's default ``evaluate.seed``)."""


def imitation_policy(model: Any, world: WorldConfig, covered_once: bool, dmp: Any = None) -> Any:
    """The env policy of an imitation D2CoPlan (greedy, reads only ``("agents", ...)`` keys)."""
    return GreedyPolicy(imitation_net(model, world, covered_once, dmp=dmp), covered_once)


def run_dg_threshold(dmp_path: Path, default: float) -> float:
    """The threshold at which the DMP's regime run scored DMP + DG (``dg_threshold`` of the
    ``metrics.json`` beside ``dmp_path``, chosen on its validation episodes), else ``default``."""
    metrics = Path(dmp_path).parent / "metrics.json"
    try:
        value = json.loads(metrics.read_text()).get("dg_threshold")
    except (OSError, ValueError, AttributeError):
        return default
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < 1:
        return default
    return float(value)


def _learned(cfg: Any, world: WorldConfig, opts: ClosedLoopConfig, cov: bool) -> dict[str, Any]:

    out: dict[str, Any] = {}
    path = getattr(getattr(cfg, "planner", None), "checkpoint", None)  # typed Config or mapping
    use_dmp = world.moving and opts.dmp_checkpoint
    dmp = load_dmp(resolve_path(opts.dmp_checkpoint)) if use_dmp else None
    if "imitation" in opts.planners and path:
        trusted = getattr(cfg.planner, "trusted_modules", ())
        model = load_imitation(resolve_checkpoint(path), world, trusted)
        out["imitation"] = imitation_policy(model, world, cov, dmp)
    if dmp is not None and ("dmp_dg" in opts.planners or "imitation" in out):
        threshold = float(getattr(getattr(cfg, "mapper", None), "threshold", 0.5))
        threshold = run_dg_threshold(resolve_path(opts.dmp_checkpoint), threshold)
        out["dmp_dg"] = BeliefPolicy(make_planner("dg", world), dmp, world, cov, threshold)
    if "rl" in opts.planners and opts.rl_checkpoint:
        net, _ = load_rl_planner(resolve_path(opts.rl_checkpoint))
        if net.dmp is None or world.moving:
            out["rl"] = GreedyPolicy(net, cov)
        else:
            print(
                f"rl: {opts.rl_checkpoint} was fine-tuned behind a DMP; skipped on static targets"
            )
    return out


def check_learned(cfg: Any, world: WorldConfig, opts: ClosedLoopConfig) -> None:
    """Refuse, before any setting runs, a requested learned planner without its checkpoint, a file
    that is missing or damaged, and a checkpoint trained for another world (RL and DMP included)."""
    path = getattr(getattr(cfg, "planner", None), "checkpoint", None)  # typed Config or mapping
    files = {"planner.checkpoint": None, "evaluate.rl_checkpoint": opts.rl_checkpoint}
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
        load_imitation(resolve_checkpoint(path), world, getattr(cfg.planner, "trusted_modules", ()))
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
    if "dmp_dg" in opts.planners and not opts.dmp_checkpoint:
        raise ValueError(
            "evaluate.planners holds dmp_dg but evaluate.dmp_checkpoint is not set; set "
            "evaluate.dmp_checkpoint=PATH (a regime run's dmp.pt) or drop dmp_dg from "
            f"evaluate.planners={opts.planners}"
        )
    if opts.dmp_checkpoint:
        load_dmp(resolve_path(opts.dmp_checkpoint))  # a damaged file fails here, not mid-run


def run(cfg: Any, output_dir: str | Path) -> dict[str, Any]:
    """Every setting x planner on the same seeded episodes; table, JSON and plot."""

    output_dir = Path(output_dir)
    opts = closed_loop_options(cfg.evaluate)
    base = world_of(cfg.world)
    check_learned(cfg, base, opts)  # before any setting runs
    output_dir.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    curves: dict[str, dict[str, list[float]]] = {}
    pct: dict[str, dict[str, list[float]]] = {}

    def score(world: WorldConfig, pols: dict[str, Any], n: int, t: int, cov: bool) -> None:
        per = {
            k: episode_rewards(world, p, n, t, cov, opts.episodes, opts.seed)
            for k, p in pols.items()
        }
        best = "rl" if "rl" in per else ("imitation" if "imitation" in per else "dg")
        top = episode_targets(world, n, opts.episodes, opts.seed) if cov else None
        res = compare(per, best, list(per), opts.reference, opts.n_boot, ceiling=top)
        if best == "rl" and "imitation" in per:  # the imitation planner's own intervals too
            rest = [k for k in per if k not in ("rl", "imitation")]
            res["diff_imitation"] = compare(per, "imitation", rest, opts.reference, opts.n_boot)[
                "diff"
            ]
        kind = "moving" if world.moving else "static"
        setting = f"N={n}, {kind}, T={t}, covered_once={cov}"
        where = {"n_robots": n, "steps": t, "moving": world.moving, "covered_once": cov}
        results.append({"setting": setting, **where, "against": best, **res})
        curves[setting] = {k: v.cumsum(1).mean(0).tolist() for k, v in per.items()}
        pct[setting] = per_step_ratio(per, opts.reference)
        print(f"{setting}: " + ", ".join(f"{k} {v:.0f}" for k, v in res["mean"].items()))

    for n in opts.n_robots:  # the cross product; its policies are shared over T, as always
        for moving in opts.moving:
            world = dataclasses.replace(base, moving=bool(moving))
            for cov in opts.covered_once:
                pols = baseline_policies(world, cov, opts.planners, seed=opts.seed)
                pols.update(_learned(cfg, world, opts, cov))
                for t in opts.steps:
                    score(world, pols, n, t, cov)
    for s in opts.settings:  # explicit settings: fresh policies each
        world = dataclasses.replace(base, moving=bool(s.moving))
        pols = baseline_policies(world, s.covered_once, opts.planners, seed=opts.seed)
        pols.update(_learned(cfg, world, opts, s.covered_once))
        score(world, pols, s.n_robots, s.steps, s.covered_once)
    table = markdown_table(results, opts)
    files = {
        "markdown": output_dir / "closed_loop.md",
        "json": output_dir / "closed_loop.json",
        "coverage_png": output_dir / "closed_loop_coverage.png",
    }
    atomic_write_text(table + "\n", files["markdown"])
    dump = {"results": results, "curves": curves, "per_step_pct": pct}
    atomic_write_text(json.dumps(dump, indent=2), files["json"])
    if any(pct.values()):
        coverage_figure(files["coverage_png"], pct, opts.reference)
    else:  # no reference planner: cumulative coverage
        coverage_figure(files["coverage_png"], curves)
    print(table, flush=True)
    return {"results": results, "files": {k: str(v) for k, v in files.items()}}


def _spec_modules(spec: Any) -> list[str]:
    """Modules of every ``_target_`` in a checkpoint's spec: :func:`train_line` reads the
    checkpoint its own run has just written from the user's config, whose modules it trusted."""
    out: set[str] = set()
    stack = [spec]
    while stack:
        x = stack.pop()
        if isinstance(x, Mapping):
            target = x.get("_target_")
            if isinstance(target, str) and "." in target:
                out.add(target.rpartition(".")[0])
            stack.extend(x.values())
        elif isinstance(x, list | tuple):
            stack.extend(x)
    return sorted(out)


def train_line(
    checkpoint: str | Path,
    world: WorldConfig,
    n_robots: int,
    episodes: int = 32,
    steps: int = 20,
    seed: int = TRAIN_SEED,
    n_boot: int = 2000,
) -> dict[str, Any]:
    """The closed-loop line of ``python -m d2coplan.train``: D2CoPlan vs DG in closed loop.

    ``episodes`` seeded static episodes of ``steps`` steps with ``n_robots`` robots (without
    ``covered_once``); the trained planner ``checkpoint`` drives them through the policy this
    benchmark uses for ``imitation`` (:func:`imitation_policy`), DG and the per-step Expert the
    same episodes, and Random. Returns ``{episodes, steps, n_robots, seed, d2coplan, dg, expert,
    random}`` (% of the per-step Expert's coverage), ``coverage`` (targets per episode),
    ``d2coplan_minus_dg`` and ``d2coplan_minus_random`` (``{mean, low, high, n}``, paired
    bootstrap over episodes, in points of the Expert) and
    ``time_s``. The global RNG is left as it was (own generators, forked RNG).

    It runs on one intra-op thread (restored afterwards): its ops are small, and on a shared
    2-core CPU (load 7) two threads took 50-70 s where one took 6 s at the default scale.
    """
    t0 = time.perf_counter()
    world = dataclasses.replace(world, moving=False)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        with torch.random.fork_rng(devices=[]):
            spec = read_checkpoint(checkpoint, "planner")["spec"]
            model = load_imitation(checkpoint, world, _spec_modules(spec))
            pols = baseline_policies(world, False, ["random", "dg", "expert"], seed=seed)
            pols["d2coplan"] = imitation_policy(model, world, False)
            per = {
                k: episode_rewards(world, p, n_robots, steps, False, episodes, seed)
                for k, p in pols.items()
            }
            res = compare(per, "d2coplan", ["dg", "random"], "expert", n_boot)
    finally:
        torch.set_num_threads(threads)
    diff, rand = res["diff"]["dg"], res["diff"]["random"]
    return {
        "episodes": int(episodes),
        "steps": int(steps),
        "n_robots": int(n_robots),
        "seed": int(seed),
        **{k: res["ratio"][k] for k in ("d2coplan", "dg", "expert", "random")},
        "coverage": res["mean"],
        "d2coplan_minus_dg": {k: diff[k] for k in ("mean", "low", "high", "n")},
        "d2coplan_minus_random": {k: rand[k] for k in ("mean", "low", "high", "n")},
        "time_s": time.perf_counter() - t0,
    }


def markdown_table(results: list[dict[str, Any]], opts: ClosedLoopConfig) -> str:
    """One row per setting: mean episode coverage per planner (% of Expert) and paired diffs."""
    names = [p for p in PLANNERS if any(p in r["mean"] for r in results)]
    lines = [
        f"Closed loop: {opts.episodes} seeded episodes per setting (N robots each), seed "
        f"{opts.seed}. Coverage per episode (% of {opts.reference}; covered_once: also % of the "
        f"episode's targets, the ceiling); diff = paired bootstrap 95 % interval of the best "
        f"learned planner minus each (with rl: also imitation minus each), in points of "
        f"{opts.reference}.",
        "",
        "| setting | " + " | ".join(names) + " | diffs |",
        "|---|" + "---|" * len(names) + "---|",
    ]
    for r in results:
        cells = []
        for n in names:
            m = r["mean"].get(n)
            pct = r.get("ratio", {}).get(n)
            top = r.get("ceiling", {}).get("ratio", {}).get(n)
            if m is None:
                cells.append("–")
                continue
            parts = [f"{pct:.1f} %"] if pct else []
            parts += [] if top is None else [f"{top:.1f} % of targets"]
            cells.append(f"{m:.0f} ({'; '.join(parts)})" if parts else f"{m:.0f}")
        pairs = [(r["against"], o, d) for o, d in r.get("diff", {}).items()]
        pairs += [("imitation", o, d) for o, d in r.get("diff_imitation", {}).items()]
        diffs = "; ".join(f"{a}−{o}: {format_interval(d, 2)}" for a, o, d in pairs)
        lines.append(f"| {r['setting']} | " + " | ".join(cells) + f" | {diffs} |")
    return "\n".join(lines)


def coverage_figure(
    path: Path, curves: dict[str, dict[str, list[float]]], reference: str | None = None
) -> Path:
    """Mean coverage over time, one panel per setting; PNG. With ``reference`` the curves are
    per-step coverage in % of it (:func:`~d2coplan.evaluation.per_step_ratio`), else cumulative
    coverage."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    n = len(curves)
    cols = min(4, max(1, n))
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(3.6 * cols, 3.0 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    colors = {"random": "#999999", "dg": "#7b5ea7", "expert": "#2e7d32"}
    colors |= {"imitation": "#1f6fa8", "rl": "#b03a2e", "dmp_dg": "#c08a00"}
    for ax, (setting, per) in zip(axes.flat, curves.items(), strict=False):
        for name, c in per.items():
            ax.plot(range(1, len(c) + 1), c, color=colors.get(name), label=name, lw=1.3)
        ax.set_title(setting, fontsize=8)
        ax.set_xlabel("step")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.4)
    label = "cumulative coverage" if reference is None else f"coverage per step, % of {reference}"
    axes.flat[0].set_ylabel(label)
    axes.flat[0].legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.savefig(path, dpi=110)
    return path
