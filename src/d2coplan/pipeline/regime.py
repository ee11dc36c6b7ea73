"""Regime runs: the planner a regime starts from, and ``python -m d2coplan.train mapper=dmp``.

The planner a regime reuses (``separate``, ``frozen``) is, in order: ``planner.checkpoint`` when
given; else, with ``regime.pretrain_source=static`` (the default), the static planner that
``python -m d2coplan.train`` trains with the same ``planner``, ``data``, ``train``, ``world``
(targets standing still) and ``seed``, trained once and then reused from the model cache
(:func:`d2coplan.pipeline.cache.train_or_reuse`); else none, and the regime pre-trains its planner
on its episodes' next-step truth maps (``regime.pretrain``).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from .. import distributed
from ..evaluation import paired_bootstrap
from ..paths import resolve_checkpoint
from ..planners import load_planner
from ..regimes import REGIMES, RegimeContext, format_metrics, make_context, run_context
from .cache import train_or_reuse
from .planner import build_model, resolve_device, world_of, write_metrics

if TYPE_CHECKING:
    from ..config.types import Config
    from ..world import WorldConfig

log = logging.getLogger(__name__)


def starting_planner(
    config: Config, world: WorldConfig, regime: Any | None = None
) -> tuple[nn.Module | None, dict[str, Any]]:
    """``(planner or None, where it came from)`` for the regime ``regime`` (default: the run's)."""

    planner = config.planner
    trusted = getattr(planner, "trusted_modules", ())
    if planner.checkpoint:
        path = resolve_checkpoint(planner.checkpoint)
        return load_planner(path, world, trusted), {"source": "checkpoint", "path": str(path)}
    regime = config.regime if regime is None else regime
    source = getattr(regime, "pretrain_source", "episodes")
    if source != "static" or not REGIMES[regime.name].uses_pretrained_planner:
        return None, {"source": "episodes"}

    still = dataclasses.replace(config.world, moving=False)
    data = static_data(config.data, getattr(regime, "static_data", None) or {})
    static = dataclasses.replace(config, world=still, data=data, evaluate=None)
    r = train_or_reuse(static, label="static")
    log.info("%s", r.describe())
    info = {"source": "static", "key": r.key, "reused": r.reused, "trained_s": r.trained_s}
    info["coverage_ratio_vs_expert"] = r.metrics.get("coverage_ratio_vs_expert")
    return load_planner(r.checkpoint, world, trusted), info


def static_data(data: Any, fields: dict[str, Any]) -> Any:
    """The run's data config with ``regime.static_data``'s fields set (unknown fields raise,
    naming them and the allowed ones)."""
    known = {f.name for f in dataclasses.fields(data)}
    bad = sorted(set(fields) - known)
    if bad:
        raise ValueError(
            f"regime.static_data has unknown fields {bad}; allowed: the data fields {sorted(known)}"
        )
    return dataclasses.replace(data, **fields)


def config_context(
    cfg: Config,
    world: WorldConfig,
    regime: Any,
    mapper: Any,
    output_dir: str | Path,
    data: Any = None,
    pretrained: nn.Module | None = None,
    score_chain: Callable[..., float] | None = None,
) -> RegimeContext:
    """The :class:`~d2coplan.regimes.RegimeContext` of ``regime`` and ``mapper`` on the run's
    planner (built fresh on ``world``), train config, seed and device (``score_chain``: see
    :attr:`~d2coplan.regimes.RegimeContext.score_chain`)."""
    planner = cfg.planner
    return make_context(
        world,
        regime,
        mapper,
        lambda: build_model(planner, world),
        output_dir,
        train=cfg.train,
        seed=int(cfg.seed),
        device=resolve_device(str(cfg.device)),
        data=data,
        pretrained_planner=pretrained,
        score_chain=score_chain,
    )


def run_regime(
    cfg: Any,
    output_dir: str | Path,
    data: Any = None,
    score_chain: Callable[..., float] | None = None,
) -> dict[str, Any]:
    """``python -m d2coplan.train mapper=dmp regime=<name>``: train, score, write ``metrics.json``
    (``score_chain``: a chain's closed-loop coverage, for ``regime.restart_pick=episodes``)."""
    if distributed.requested_world_size() > 1:
        raise ValueError(
            f"mapper={cfg.mapper.name} trains in one process; data-parallel training "
            "(torchrun, hydra.launcher.tasks_per_node>1) covers mapper=oracle only: "
            "run it in one process"
        )

    world = world_of(cfg.world)
    pretrained, source = starting_planner(cfg, world)
    if cfg.train.threads:
        torch.set_num_threads(int(cfg.train.threads))
    ctx = config_context(
        cfg, world, cfg.regime, cfg.mapper, output_dir, data, pretrained, score_chain
    )
    metrics, _, per = run_context(ctx)
    metrics["pretrained_planner"] = source
    ci = paired_bootstrap(per["dmp_d2coplan"], per["dmp_dg"], seed=int(cfg.seed))
    metrics["dmp_d2coplan_minus_dmp_dg"] = ci
    write_metrics(metrics, output_dir)
    logging.getLogger(__name__).info("regime %s: %s", cfg.regime.name, format_metrics(metrics))
    return metrics
