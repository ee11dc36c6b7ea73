"""One row of Table I / Table II: the planner of one training setting, scored on every test value.

``python -m d2coplan.evaluate experiment=generalization_robots`` (Table I) and
``experiment=generalization_density`` (Table II) are Hydra multiruns: each job of the sweep
(``hydra.sweeper.params`` over ``data.n_robots`` or ``world.density``) trains its D2CoPlan, or
reuses it from the checkpoint cache (:func:`d2coplan.reuse.train_or_reuse`), and evaluates one
*row*: for every test value in ``evaluate.test`` it samples ``evaluate.trials`` scenes and records
the mean over scenes of D2CoPlan coverage / Expert coverage (and DG's, for context). A job writes
``row.json`` into its own folder; the :class:`GeneralizationTable` callback (``hydra.callbacks``)
assembles every row of the sweep on ``on_multirun_end`` into ``table.md``, ``table.csv`` and
``table.png`` (a heatmap, ours next to the paper's value) in the sweep dir and prints the table.

The test scenes of a column depend only on ``evaluate.seed`` and the test value, so every row of a
column is scored on the same scenes. Only the swept quantity changes between train and test: the
grid, ranges and mixture stay those of the run's ``world``.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from ...evaluation import paired_bootstrap
from ...files import atomic_write_text
from ...pipeline import train_or_reuse, world_of
from ...planners import make_planner
from ...seeds import stream_generator
from ...world import coverage, sample_scenes
from .table import ROW_FILE, markdown_table

if TYPE_CHECKING:
    from ...config.types import Config

log = logging.getLogger(__name__)

AXES = ("n_robots", "density")
BASELINES = ("dg", "random")


@dataclass
class GeneralizationConfig:
    """``conf/evaluate/generalization.yaml`` (``experiment=generalization_*``), checked when built."""

    kind: str = "generalization"
    axis: str = "n_robots"  # n_robots (Table I) | density (Table II): what train and test vary
    test: list[float] = field(default_factory=lambda: [10, 20, 30])  # test values of the axis
    trials: int = 100  # test scenes per cell (paper: 1000)
    batch_size: int = 50  # scenes per planner call
    seed: int = 4321  # seed of the test scenes (independent of training data and model)
    baselines: list[str] = field(default_factory=lambda: ["dg"])  # also scored vs Expert
    cache_dir: str | None = None  # checkpoint cache (null: <data.cache_dir>/planners)

    def __post_init__(self) -> None:
        if self.axis not in AXES:
            raise ValueError(f"evaluate.axis={self.axis!r} is unknown; allowed: {list(AXES)}")
        if not self.test:
            raise ValueError("evaluate.test is empty; give at least one test value")
        if self.trials < 1 or self.batch_size < 1:
            raise ValueError("evaluate.trials and evaluate.batch_size must be >= 1")
        bad = [b for b in self.baselines if b not in BASELINES]
        if bad:
            raise ValueError(f"evaluate.baselines has {bad}; allowed: {list(BASELINES)}")
        cast = int if self.axis == "n_robots" else float
        self.test = [cast(v) for v in self.test]


GeneralizationOptions = GeneralizationConfig
"""Former name of :class:`GeneralizationConfig`."""


def train_value(config: Config, axis: str) -> float:
    """The value of ``axis`` that the planner of ``config`` is trained on."""
    return int(config.data.n_robots) if axis == "n_robots" else float(config.world.density)


def _test_generator(seed: int, axis: str, value: float) -> torch.Generator:
    code = int(value) if axis == "n_robots" else 1_000 + round(float(value) * 10_000)
    return stream_generator("generalization", seed, code)  # never the training chunks' seeds


@torch.no_grad()
def evaluate_cell(
    planner: Any, world: Any, n_robots: int, opts: GeneralizationConfig, value: float
) -> dict[str, Any]:
    """Coverage of D2CoPlan (and baselines) relative to Expert on one test setting."""

    scenes = sample_scenes(
        world, opts.trials, n_robots, _test_generator(opts.seed, opts.axis, value)
    )
    planners = {"expert": make_planner("expert", world), "d2coplan": planner}
    planners.update({b: make_planner(b, world, seed=opts.seed) for b in opts.baselines})
    cov: dict[str, list[torch.Tensor]] = {k: [] for k in planners}
    for i in range(0, opts.trials, opts.batch_size):
        part = scenes[i : i + opts.batch_size]
        for name, p in planners.items():
            cov[name].append(coverage(world, part, p(part)).double())
    c = {k: torch.cat(v) for k, v in cov.items()}
    expert = c["expert"].clamp_min(1)
    cell: dict[str, Any] = {
        "test": value,
        "n_robots": n_robots,
        "density": float(world.density),
        "trials": opts.trials,
        "expert_mean": float(c["expert"].mean()),
        "d2coplan_mean": float(c["d2coplan"].mean()),
        "ratio": float((c["d2coplan"] / expert).mean()),
        "ratio_std": float((c["d2coplan"] / expert).std()) if opts.trials > 1 else 0.0,
    }
    for b in opts.baselines:
        cell[f"{b}_ratio"] = float((c[b] / expert).mean())
        # D2CoPlan minus the baseline, in points of the Expert's coverage, paired over the scenes
        cell[f"minus_{b}"] = paired_bootstrap(100 * c["d2coplan"] / expert, 100 * c[b] / expert)
    return cell


def evaluate_row(
    config: Config, output_dir: str | Path, opts: GeneralizationConfig | None = None
) -> dict[str, Any]:
    """Train or reuse the planner of ``config``, score it on every test value, write ``row.json``
    (``opts``: the options to use instead of ``config.evaluate``)."""

    t0 = time.perf_counter()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    opts = opts or config.evaluate
    trained_on = train_value(config, opts.axis)
    reuse = train_or_reuse(config, cache_dir=opts.cache_dir)
    log.info("%s", reuse.describe())
    t_train = time.perf_counter() - t0
    world = world_of(config.world)
    cells = []
    for value in opts.test:
        if opts.axis == "n_robots":
            test_world, n = world, int(value)
        else:
            test_world = world_of({**world.to_dict(), "density": float(value)})
            n = int(config.data.n_robots)
        trusted = config.planner.trusted_modules
        planner = make_planner(
            "d2coplan", test_world, checkpoint=reuse.checkpoint, trusted_modules=trusted
        )
        cells.append(evaluate_cell(planner, test_world, n, opts, value))
        log.info("train %s -> test %s: %.4f", trained_on, value, cells[-1]["ratio"])
    row = {
        "axis": opts.axis,
        "train": trained_on,
        "cells": cells,
        "reuse": reuse.to_dict(),
        "train_metrics": {
            k: reuse.metrics.get(k)
            for k in ("best_val_loss", "test_accuracy", "coverage_ratio_vs_expert", "scale")
        },
        "options": asdict(opts),
        "world": world.to_dict(),
        "train_s": t_train,
        "eval_s": time.perf_counter() - t0 - t_train,
    }
    atomic_write_text(
        json.dumps(row, indent=2, sort_keys=True, default=str) + "\n", output_dir / ROW_FILE
    )
    return row


def run(config: Config, output_dir: str | Path) -> dict[str, Any]:
    """One job of the sweep: the row of the planner that ``config`` trains (``evaluate.kind``)."""
    row = evaluate_row(config, output_dir)
    print(markdown_table([row]), flush=True)
    return row
