"""Running a regime end to end: context, training, scoring, checkpoints and ``metrics.json``."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..data.moving import MovingDataset, load_or_generate_moving, moving_config
from ..files import atomic_write_json, atomic_write_text
from ..nn.checkpoint import read_checkpoint, save_checkpoint, write_checkpoint
from ..nn.dmp import DMP
from ..paths import (
    DMP_FILE,
    METRICS_FILE,
    PER_SCENE_FILE,
    PLANNER_FILE,
    RUN_NOTES_FILE,
    resolve_path,
    run_notes,
)
from ..training import TrainConfig
from ..world import WorldConfig
from .base import RegimeConfig, RegimeContext, Trained
from .histories import load_or_generate_closed_loop
from .registry import REGIMES
from .scoring import score


def make_context(
    world: WorldConfig,
    regime: RegimeConfig,
    mapper: Any,  # the mapper's config (a registered mapper's)
    make_planner: Callable[[], nn.Module],
    output_dir: str | Path,
    train: TrainConfig | None = None,
    seed: int = 0,
    device: torch.device | str = "cpu",
    data: MovingDataset | None = None,
    pretrained_planner: nn.Module | None = None,
    score_chain: Callable[..., float] | None = None,
) -> RegimeContext:
    """A :class:`RegimeContext` from typed parts; ``data`` reuses an already loaded dataset,
    ``score_chain`` scores a chain in closed loop (:attr:`RegimeContext.score_chain`)."""

    world = moving_config(world)
    train = train or TrainConfig(progress=False)
    d = regime.data
    t0 = time.perf_counter()
    if data is None:
        args = (world, d.n_scenes, d.n_robots, d.seed)
        kw = {
            "cache_dir": resolve_path(d.cache_dir),
            "chunk": d.chunk,
            "progress": bool(train.progress),
        }
        if d.source == "closed_loop":
            kw.update(steps=d.steps, policy=d.policy, covered_once=d.covered_once)
            data, _, _ = load_or_generate_closed_loop(*args, **kw)
        else:
            data, _, _ = load_or_generate_moving(*args, **kw)
    for split in ("train", "val", "test"):
        if len(data.split(split)) == 0:
            raise ValueError(f"regime.data.n_scenes={d.n_scenes} leaves an empty {split} split")
    ctx = RegimeContext(
        world=world,
        data=data,
        options=regime,
        dmp_options=mapper,
        make_planner=make_planner,
        output_dir=Path(output_dir),
        seed=int(seed),
        logger=str(train.logger),
        progress=bool(train.progress),
        resume=bool(train.resume),
        device=torch.device(device),
        pretrained_planner=None if pretrained_planner is None else pretrained_planner.to(device),
        score_chain=score_chain,
    )
    ctx.timings["data_s"] = time.perf_counter() - t0
    return ctx


def save_trained(ctx: RegimeContext, trained: Trained) -> dict[str, str]:
    """``dmp.pt`` (when the mapper learned one) and ``planner.pt`` in the output dir, in the one
    checkpoint format."""
    world = ctx.world.to_dict()
    out = {}
    d = trained.dmp
    if d is not None:
        dmp_path = ctx.output_dir / DMP_FILE
        state = {k: v.detach().cpu() for k, v in d.state_dict().items()}
        extra = {"world": world, "mapper": {"threshold": ctx.dmp_options.threshold}}
        write_checkpoint(dmp_path, "dmp", state, d.spec, extra)
        out["dmp_checkpoint"] = str(dmp_path)
    planner_path = ctx.output_dir / PLANNER_FILE
    save_checkpoint(planner_path, trained.planner, {"world": world})
    out["planner_checkpoint"] = str(planner_path)
    return out


def load_dmp(path: str | Path) -> DMP:
    """A DMP saved by :func:`save_trained` (checksummed; always a :class:`~d2coplan.nn.DMP`)."""
    ck = read_checkpoint(path, "dmp")
    dmp = DMP.from_spec(ck["spec"], source=f"checkpoint {path}")
    dmp.load_state_dict(ck["state"])
    return dmp


def run_context(ctx: RegimeContext) -> tuple[dict[str, Any], Trained, dict[str, list[float]]]:
    """Run the regime of ``ctx``, score it, write ``metrics.json`` (+ per-episode coverage)."""

    ctx.output_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    name = ctx.options.name
    trained = REGIMES[name].build(ctx)
    t1 = time.perf_counter()
    metrics, per = score(ctx, trained)
    ctx.timings["score_s"] = time.perf_counter() - t1
    ctx.timings["regime_s"] = t1 - t0
    last_stage = "action_train" if "action_train" in ctx.stages else "map_train"
    out: dict[str, Any] = {"regime": name, **metrics}
    out["best_val_loss"] = ctx.stages.get(last_stage, {}).get("best_val_loss", math.nan)
    out["stages"] = ctx.stages
    out["timings"] = ctx.timings
    out["planner_pretrained_elsewhere"] = ctx.pretrained_planner is not None
    out["scale"] = {
        "grid": ctx.world.grid,
        "n_scenes": len(ctx.data),
        "n_robots": ctx.data.n_robots,
        "n_test": len(ctx.data.split("test")),
        "shared_velocity": ctx.world.shared_velocity,
        "max_speed": ctx.world.max_speed,
        "history": ctx.world.history,
        "data_source": ctx.options.data.source,
        "threads": torch.get_num_threads(),
        "device": str(ctx.device),
    }
    out.update(save_trained(ctx, trained))
    atomic_write_json(out, ctx.output_dir / METRICS_FILE)
    atomic_write_text(json.dumps(per) + "\n", ctx.output_dir / PER_SCENE_FILE)
    atomic_write_text(run_notes(ctx.output_dir), ctx.output_dir / RUN_NOTES_FILE)
    return out, trained, per


HEADLINE = (
    "coverage_oracle_expert",
    "coverage_dmp_dg",
    "coverage_dmp_d2coplan",
    "ratio_dmp_dg",
    "ratio_dmp_d2coplan",
    "map_weighted_ce",
    "map_iou",
)
"""The headline metric keys of a regime run."""


def format_metrics(m: dict[str, Any]) -> str:
    """One-line summary of a regime's headline numbers."""
    return ", ".join(f"{k}={m[k]:.4g}" for k in HEADLINE if isinstance(m.get(k), float | int))
