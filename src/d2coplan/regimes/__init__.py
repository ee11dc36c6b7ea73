"""Training regimes for the map predictor and the planner (docs/conventions.md).

One small module per regime, each a config dataclass (its stages are
:class:`~d2coplan.training.TrainConfig` fields) and a ``train(ctx) -> Trained`` function that says
which parameters learn from which loss:

* ``separate`` -- planner on ground-truth next-step maps, DMP on the weighted map loss, composed;
* ``joint`` -- DMP and planner together, from scratch, on the action loss through the chain;
* ``frozen`` -- planner pre-trained (or given) and frozen; only the DMP learns, through it.

Adding a regime is a module with its config and ``train``, one entry in :data:`REGIMES` and
``conf/regime/<name>.yaml`` opting into ``<name>_schema`` (see ``examples/custom_regime``).
"""

from __future__ import annotations

from .base import (
    MovingDataConfig,
    RegimeConfig,
    RegimeContext,
    Trained,
    fit_stage,
    freeze,
)
from .losses import chain_action_loss, map_loss, truth_action_loss
from .registry import REGIMES, Regime, register
from .run import (
    DMP_FILE,
    METRICS_FILE,
    PER_SCENE_FILE,
    PLANNER_FILE,
    format_metrics,
    load_dmp,
    make_context,
    run_context,
    save_trained,
)
from .stages import pretrain_planner, train_dmp_on_maps

__all__ = [
    "DMP_FILE",
    "METRICS_FILE",
    "PER_SCENE_FILE",
    "PLANNER_FILE",
    "REGIMES",
    "MovingDataConfig",
    "Regime",
    "RegimeConfig",
    "RegimeContext",
    "Trained",
    "chain_action_loss",
    "fit_stage",
    "format_metrics",
    "freeze",
    "load_dmp",
    "make_context",
    "map_loss",
    "pretrain_planner",
    "register",
    "run_context",
    "save_trained",
    "train_dmp_on_maps",
    "truth_action_loss",
]
