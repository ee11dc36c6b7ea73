"""Prediction and planning (the paper's Fig. 6 and Fig. 7): ``python -m d2coplan.evaluate experiment=dmp``.

On one moving-target dataset (so every method is scored on the same test episodes) it runs the
regimes of ``evaluate.regimes`` (default ``separate``, ``joint``, ``frozen``), each into
``<run dir>/<regime>/`` with its own ``metrics.json``, and then draws

* ``fig6_prediction_planning.png`` -- targets covered by Oracle + Expert, DMP + DG (the DMP of the
  ``evaluate.dg_dmp_from`` regime, by default ``separate``: trained on the map loss, as in the
  paper) and DMP + D2CoPlan (the ``frozen`` regime);
* ``fig7_regimes.png`` -- DMP + D2CoPlan under each regime;

plus ``results.md`` (a markdown table, also printed). ``separate`` and ``frozen`` share one
planner pre-trained on ground-truth maps (``planner.checkpoint`` when set), so they differ only in
how the DMP learns; ``joint`` trains its own planner from scratch.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from matplotlib.figure import Figure

from ..config.loader import compose_config, override, patched
from ..evaluation import episode_rewards, paired_bootstrap
from ..files import atomic_write_text
from ..mappers import DMPMapperConfig
from ..pipeline import config_context, starting_planner, world_of
from ..regimes import REGIMES, RegimeConfig, pretrain_planner, run_context
from ..world import WorldConfig
from .closed_loop import imitation_policy

if TYPE_CHECKING:
    from ..config.types import Config

log = logging.getLogger(__name__)

COLORS = {
    "oracle_expert": "#1f6fa8",
    "dmp_dg": "#3a923a",
    "dmp_d2coplan": "#d9a21b",
    "separate": "#8c6bb1",
    "joint": "#e34a33",
    "frozen": "#d9a21b",
}
LABELS = {
    "oracle_expert": "ORACLE + EXPERT",
    "dmp_dg": "DMP + DG",
    "dmp_d2coplan": "DMP + D2CoPLAN",
    "separate": "separate",
    "joint": "joint",
    "frozen": "frozen",
}


@dataclass
class DMPExperimentConfig:
    """``conf/evaluate/dmp.yaml``: the regimes run on one dataset (checked when built)."""

    kind: str = "dmp"
    regimes: list[str] = field(default_factory=lambda: list(REGIMES))  # run in this order
    dg_dmp_from: str = "separate"  # whose DMP feeds DG in Fig. 6
    d2coplan_from: str = "frozen"  # whose DMP + D2CoPlan is shown in Fig. 6
    data: dict | None = None  # the dataset of every regime (None: the frozen regime's)
    pretrain: dict | None = None  # shared planner pre-training stage (None: the frozen regime's)
    overrides: dict = field(default_factory=dict)  # per regime, merged onto conf/regime/<name>.yaml

    def __post_init__(self) -> None:
        bad = [r for r in self.regimes if r not in REGIMES]
        if bad or not self.regimes:
            raise ValueError(
                f"evaluate.regimes={self.regimes}: allowed regimes are {list(REGIMES)}"
            )


DMPExperimentOptions = DMPExperimentConfig
"""Former name of :class:`DMPExperimentConfig`."""


def regime_config(config: Config, name: str, opts: DMPExperimentConfig) -> RegimeConfig:
    """The typed config of regime ``name`` (``conf/regime/<name>.yaml``, composed through Hydra
    with the run's ``data.cache_dir``) with the experiment's shared data and pre-training stage and
    ``evaluate.overrides[name]``."""
    cache = getattr(config.data, "cache_dir", None)
    regime = compose_config([f"regime={name}", override("data.cache_dir", cache)]).regime
    shared: dict[str, Any] = {}
    if opts.data is not None:
        shared["data"] = opts.data
    if opts.pretrain is not None and hasattr(regime, "pretrain"):
        shared["pretrain"] = opts.pretrain
    regime = patched(regime, shared, "evaluate")
    return patched(regime, opts.overrides.get(name), f"evaluate.overrides.{name}")


def regime_context(
    config: Config, name: str, opts: DMPExperimentConfig, output_dir: Path, data
) -> Any:
    """The :class:`~d2coplan.regimes.RegimeContext` of regime ``name`` on the run's world/planner."""

    world = world_of(config.world)
    regime = regime_config(config, name, opts)
    pretrained, _ = starting_planner(config, world, regime)
    mapper = config.mapper
    if not isinstance(mapper, DMPMapperConfig):  # e.g. evaluate=dmp with mapper=oracle
        mapper = DMPMapperConfig()
    return config_context(
        config, world, regime, mapper, output_dir, data, pretrained, chain_coverage
    )


def chain_coverage(
    world: WorldConfig,
    planner: torch.nn.Module,
    dmp: torch.nn.Module,
    n_robots: int,
    steps: int,
    episodes: int,
    seed: int,
) -> float:
    """Mean targets per episode that the chain (``dmp`` -> ``planner``, greedy, as
    ``experiment=closed_loop`` runs it) covers over ``episodes`` seeded episodes of ``steps`` steps
    on ``world`` (no ``covered_once``): ``regime.restart_pick=episodes``'s score. The global RNG is
    left as it was."""
    with torch.random.fork_rng(devices=[]):
        policy = imitation_policy(planner, world, False, dmp)
        per = episode_rewards(world, policy, n_robots, steps, False, episodes, seed)
    return float(per.sum(1).mean())


def _boxplot(ax, data: dict[str, list[float]], title: str) -> None:
    names = list(data)
    bp = ax.boxplot([data[k] for k in names], patch_artist=True)
    for box, k in zip(bp["boxes"], names, strict=True):
        box.set_facecolor(COLORS.get(k, "#777777"))
    for med in bp["medians"]:
        med.set_color("black")
    ax.set_xticks(range(1, len(names) + 1))
    ax.set_xticklabels([LABELS.get(k, k) for k in names])
    ax.set_ylabel("Number of targets covered")
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.4)


def _save(fig: Figure, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=120, bbox_inches="tight")


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """Markdown table: one row per method (Oracle + Expert, then each regime's two compositions)."""
    lines = [
        "| method | regime | targets covered (mean) | / Oracle+Expert | map wCE | map IoU | train s |",
        "|---|---|---|---|---|---|---|",
    ]
    first = next(iter(results.values()))
    lines.append(
        f"| Oracle + Expert | - | {first['coverage_oracle_expert']:.1f} | 1.000 | - | - | - |"
    )
    for name, m in results.items():
        t = m.get("timings", {}).get("regime_s", float("nan"))
        for key, label in (("dmp_d2coplan", "DMP + D2CoPlan"), ("dmp_dg", "DMP + DG")):
            lines.append(
                f"| {label} | {name} | {m[f'coverage_{key}']:.1f} | {m[f'ratio_{key}']:.3f} | "
                f"{m['map_weighted_ce']:.4f} | {m['map_iou']:.3f} | {t:.0f} |"
            )
        lines.append(
            f"| Oracle + D2CoPlan | {name} | {m['coverage_oracle_d2coplan']:.1f} | "
            f"{m['ratio_oracle_d2coplan']:.3f} | - | - | - |"
        )
    return "\n".join(lines)


def run(config: Config, output_dir: str | Path) -> dict[str, Any]:
    """Run the regimes on one dataset, draw Fig. 6/7, write and print ``results.md``."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    opts: DMPExperimentConfig = config.evaluate
    results: dict[str, dict[str, Any]] = {}
    per_scene: dict[str, dict[str, list[float]]] = {}
    shared_planner: torch.nn.Module | None = None
    shared_pretrain: dict[str, Any] = {}
    data = None
    for name in opts.regimes:
        # the same episodes for every regime (generated or loaded once)
        ctx = regime_context(config, name, opts, output_dir / name, data)
        data = ctx.data
        if REGIMES[name].uses_pretrained_planner:
            if shared_planner is None:
                shared_planner = ctx.pretrained_planner  # planner.checkpoint
            if shared_planner is None:
                pre = dataclasses.replace(ctx, output_dir=output_dir, stages={}, timings={})
                shared_planner = pretrain_planner(pre)
                shared_pretrain = {**pre.stages["pretrain"], "seconds": pre.timings["pretrain_s"]}
                log.info("shared planner pre-trained: %s", shared_pretrain)
            ctx.pretrained_planner = copy.deepcopy(shared_planner)
        metrics, _, per = run_context(ctx)
        results[name], per_scene[name] = metrics, per
        log.info("regime %s done", name)

    fig6: dict[str, list[float]] = {
        "oracle_expert": next(iter(per_scene.values()))["oracle_expert"]
    }
    if opts.dg_dmp_from in per_scene:
        fig6["dmp_dg"] = per_scene[opts.dg_dmp_from]["dmp_dg"]
    if opts.d2coplan_from in per_scene:
        fig6["dmp_d2coplan"] = per_scene[opts.d2coplan_from]["dmp_d2coplan"]
    fig = Figure(figsize=(6, 4))
    _boxplot(fig.add_subplot(), fig6, "Prediction and planning (test episodes)")
    _save(fig, output_dir / "fig6_prediction_planning.png")
    fig = Figure(figsize=(6, 4))
    _boxplot(
        fig.add_subplot(),
        {k: v["dmp_d2coplan"] for k, v in per_scene.items()},
        "DMP + D2CoPlan by training regime",
    )
    _save(fig, output_dir / "fig7_regimes.png")

    table = format_table(results)
    atomic_write_text(table + "\n", output_dir / "results.md")
    print(table, flush=True)
    summary = {
        "regimes": results,
        "shared_pretrain": shared_pretrain,
        "fig6": {k: float(torch.tensor(v, dtype=torch.float64).mean()) for k, v in fig6.items()},
        # an ordering is claimed only where every paired 95 % interval excludes zero
        "frozen_beats_separate_beats_joint": _ordered(per_scene, ("frozen", "separate", "joint")),
        "regime_intervals": _pairwise(per_scene, ("frozen", "separate", "joint")),
        "dmp_d2coplan_beats_dmp_dg": (
            paired_bootstrap(fig6["dmp_d2coplan"], fig6["dmp_dg"])["low"] > 0
            if "dmp_d2coplan" in fig6 and "dmp_dg" in fig6
            else None
        ),
        "dmp_d2coplan_minus_dmp_dg": (
            paired_bootstrap(fig6["dmp_d2coplan"], fig6["dmp_dg"])
            if "dmp_d2coplan" in fig6 and "dmp_dg" in fig6
            else None
        ),
        "figures": [
            str(output_dir / "fig6_prediction_planning.png"),
            str(output_dir / "fig7_regimes.png"),
        ],
        "table": str(output_dir / "results.md"),
    }
    return summary


def _pairwise(per: dict[str, dict[str, list[float]]], order: tuple[str, ...]) -> dict[str, Any]:
    """Paired intervals of DMP + D2CoPlan between consecutive regimes of ``order`` (same episodes)."""
    out: dict[str, Any] = {}
    for a, b in zip(order, order[1:], strict=False):
        if a in per and b in per:
            out[f"{a}_minus_{b}"] = paired_bootstrap(per[a]["dmp_d2coplan"], per[b]["dmp_d2coplan"])
    return out


def _ordered(per: dict[str, dict[str, list[float]]], order: tuple[str, ...]) -> bool | None:
    """``order`` holds (each regime beats the next) only where every paired interval is above 0."""
    if not all(k in per for k in order):
        return None
    return all(ci["low"] > 0 for ci in _pairwise(per, order).values())
