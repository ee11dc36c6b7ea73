"""The planner a regime starts from, when it reuses a pre-trained one (``separate``, ``frozen``).

In order: ``planner.checkpoint`` when given; else, with ``regime.pretrain_source=static`` (the
default), the static planner that ``python -m d2coplan.train`` trains with the same ``planner``,
``data``, ``train``, ``world`` (targets standing still) and ``seed``, trained once and then reused
from the checkpoint cache (:func:`d2coplan.reuse.train_or_reuse`); else none, and the regime
pre-trains its planner on its episodes' next-step truth maps (``regime.pretrain``).
"""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING, Any

from torch import nn

if TYPE_CHECKING:
    from ..configs import Config
    from ..world import WorldConfig

log = logging.getLogger(__name__)

PRETRAIN_SOURCES = ("static", "episodes")
"""``regime.pretrain_source``: the static planner of the run's config, or the regime's own
pre-training on its episodes."""


def starting_planner(
    config: Config, world: WorldConfig, regime: Any | None = None
) -> tuple[nn.Module | None, dict[str, Any]]:
    """``(planner or None, where it came from)`` for the regime ``regime`` (default: the run's)."""
    from ..paths import resolve_path
    from ..pipeline import load_planner
    from . import REGIMES

    planner = config.planner
    trusted = getattr(planner, "trusted_modules", ())
    if planner.checkpoint:
        path = resolve_path(planner.checkpoint)
        return load_planner(path, world, trusted), {"source": "checkpoint", "path": str(path)}
    regime = config.regime if regime is None else regime
    source = getattr(regime, "pretrain_source", "episodes")
    if source != "static" or not REGIMES[regime.name].uses_pretrained_planner:
        return None, {"source": "episodes"}
    from ..reuse import train_or_reuse

    still = dataclasses.replace(config.world, moving=False)
    r = train_or_reuse(dataclasses.replace(config, world=still, evaluate=None), label="static")
    log.info("%s", r.describe())
    info = {"source": "static", "key": r.key, "reused": r.reused, "trained_s": r.trained_s}
    info["coverage_ratio_vs_expert"] = r.metrics.get("coverage_ratio_vs_expert")
    return load_planner(r.checkpoint, world, trusted), info
