"""What every regime shares: its config, the context it runs in, freezing, and one training stage.

A regime says which parameters learn from which loss. Its config is a :class:`RegimeConfig`
subclass whose :class:`~d2coplan.training.TrainConfig` fields are its stages (``pretrain``,
``map_train``, ``action_train``...); the run-level settings (seed, resume, logger, progress,
device) come from the run, not from the stages.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..data.moving import MovingDataset
from ..nn.dmp import DMP
from ..training import TrainConfig, fit
from ..world import WorldConfig
from .histories import check_policy

PRETRAIN_SOURCES = ("static", "episodes")
"""``regime.pretrain_source``: the static planner of the run's config, or the regime's own
pre-training on its episodes."""


DATA_SOURCES = ("static", "closed_loop")
"""``regime.data.source``: episodes of robots standing still during the history
(:func:`~d2coplan.data.moving.generate_moving`) or states of closed-loop env episodes
(:mod:`d2coplan.regimes.histories`)."""


@dataclass
class MovingDataConfig:
    """The moving-target dataset of a regime (Expert-labelled on the next step, cached)."""

    n_scenes: int = 1000  # episodes generated (60/20/20 train/val/test)
    n_robots: int = 20  # robots per episode
    seed: int = 0  # dataset seed
    chunk: int = 500  # episodes labelled at a time (part of the cache key)
    cache_dir: str | None = None  # cache folder (None: in memory only)
    source: str = (
        "static"  # static: robots stand still during the history | closed_loop: env episodes
    )
    steps: int = 20  # closed_loop: steps per rolled episode (one state per step)
    policy: str = "expert"  # closed_loop: who drives the robots (expert | dg)
    covered_once: bool = False  # closed_loop: each target counts once; states keep the uncovered

    def __post_init__(self) -> None:
        if self.source not in DATA_SOURCES:
            raise ValueError(
                f"regime.data.source={self.source!r} is unknown; allowed: {list(DATA_SOURCES)}"
            )
        if self.source == "closed_loop":
            check_policy(self.policy, self.steps)
        elif self.covered_once:
            raise ValueError(
                "regime.data.covered_once=true needs episodes; set regime.data.source=closed_loop "
                f"(got source={self.source!r})"
            )


@dataclass
class RegimeConfig:
    """``conf/regime/<name>.yaml``: the dataset, the stages (subclass fields) and scoring."""

    _target_: str = "???"  # the regime's train(ctx) function
    name: str = "???"  # registry key (d2coplan.regimes.REGIMES)
    data: MovingDataConfig = field(default_factory=MovingDataConfig)
    eval_scenes: int | None = None  # test episodes scored (None: the whole test split)
    eval_batch_size: int = 16  # episodes per planner call while scoring
    pretrain_source: str = "static"  # separate/frozen without planner.checkpoint: static | episodes
    # pretrain_source=static: data fields set for that planner only (the run's data otherwise)
    static_data: dict = field(default_factory=dict)
    # DMP + DG's belief threshold, chosen among these by DMP + DG's coverage on the validation
    # episodes (empty: mapper.threshold)
    dg_thresholds: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        for t in self.dg_thresholds:
            if not 0.0 <= float(t) < 1.0:
                raise ValueError(
                    f"regime.dg_thresholds holds {t!r}, out of range; allowed: values in [0, 1)"
                )

        if self.pretrain_source not in PRETRAIN_SOURCES:
            raise ValueError(
                f"regime.pretrain_source={self.pretrain_source!r} is unknown; allowed: "
                f"{list(PRETRAIN_SOURCES)}"
            )

    def stages(self) -> dict[str, TrainConfig]:
        """The regime's training stages by name (the fields holding a TrainConfig)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, TrainConfig):
                out[f.name] = v
        return out


@dataclass
class RegimeContext:
    """What a regime runs with; built by the loader from a config, or by hand (tests, notebooks)."""

    world: WorldConfig
    data: MovingDataset
    options: RegimeConfig
    dmp_options: Any  # the mapper's config (DMPMapperConfig, or a registered mapper's)
    make_planner: Callable[[], nn.Module]  # a fresh, untrained D2CoPlan
    output_dir: Path
    seed: int = 0
    logger: str = "csv"
    progress: bool = False
    resume: bool = False
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    pretrained_planner: nn.Module | None = None  # reused instead of pre-training
    # (world, planner, dmp, n_robots, steps, episodes, seed) -> the chain's mean episode coverage
    # in closed loop: regime=frozen's restart_pick=episodes (given by the entry point, which may
    # import the closed-loop policies; this layer may not)
    score_chain: Callable[..., float] | None = None
    timings: dict[str, float] = field(default_factory=dict)
    stages: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def learned_mapper(self) -> bool:
        """Whether the mapper has parameters to train (its config has ``make_dmp``, as the DMP's)."""
        return callable(getattr(self.dmp_options, "make_dmp", None))

    def make_dmp(self) -> DMP:
        """A fresh DMP for the world's history length."""
        if not self.learned_mapper:
            name = getattr(self.dmp_options, "name", type(self.dmp_options).__name__)
            raise ValueError(
                f"mapper={name} has no parameters to train (its config has no make_dmp); "
                "regime=frozen runs it with the pre-trained planner"
            )
        return self.dmp_options.make_dmp(self.world).to(self.device)

    def split(self, name: str, limit: int | None) -> torch.Tensor:
        """Episode indices of split ``name``, the first ``limit`` only when set."""
        idx = self.data.split(name)
        return idx if limit is None else idx[: max(1, int(limit))]


@dataclass
class Trained:
    """A regime's result: the DMP (``None`` for a mapper without parameters) and the planner."""

    dmp: DMP | None
    planner: nn.Module


def freeze(module: nn.Module) -> nn.Module:
    """No gradient, eval mode (no dropout): the module is a fixed function from here on. Left-over
    gradients of its own training are dropped, so any gradient seen later is a leak."""
    module.requires_grad_(False)
    for p in module.parameters():
        p.grad = None
    return module.eval()


def fit_stage(
    ctx: RegimeContext,
    stage: str,
    model: nn.Module,
    loss_fn,
    opts: TrainConfig,
    record: str | None = None,
    **kw: Any,
):
    """Train ``model`` on stage ``stage`` of the regime (into ``output_dir/<record>``, ``record``
    defaulting to ``stage``); records timings and the stage's result under ``record``."""
    record = record or stage
    if opts.loss != "cross_entropy":
        raise ValueError(
            f"regime.{stage}.loss={opts.loss!r}: regime stages train with their own losses; "
            "allowed: cross_entropy (train.loss=regret is for the static planner only)"
        )
    if opts.comm_drop != 0:
        raise ValueError(
            f"regime.{stage}.comm_drop={opts.comm_drop!r}: regime stages train without lost "
            "messages; allowed: 0 (train.comm_drop is for the static planner only)"
        )
    train_idx = ctx.split("train", opts.train_scenes)
    val_idx = ctx.split("val", opts.val_scenes)
    bs = int(opts.batch_size)
    run = dataclasses.replace(opts, resume=ctx.resume, logger=ctx.logger, progress=ctx.progress)
    t0 = time.perf_counter()
    result = fit(
        model,
        loss_fn,
        lambda g: ctx.data.batches(train_idx, bs, shuffle=True, generator=g),
        lambda: ctx.data.batches(val_idx, bs),
        run,
        ctx.output_dir / record,
        device=ctx.device,
        seed=ctx.seed,
        **kw,
    )
    ctx.timings[f"{record}_s"] = time.perf_counter() - t0
    ctx.stages[record] = {
        "best_val_loss": result.best_val_loss,
        "best_epoch": result.best_epoch,
        "epochs": opts.epochs,
        "n_train": len(train_idx),
        "n_val": len(val_idx),
        "final_val_accuracy": result.history[-1]["val_accuracy"] if result.history else math.nan,
    }
    return result
