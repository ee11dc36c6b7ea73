"""Training regimes for the map predictor and the planner (SPEC "The map predictor (DMP)").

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

from collections.abc import Callable
from typing import NamedTuple

from . import frozen, joint, separate
from .base import (
    MovingDataConfig,
    RegimeConfig,
    RegimeContext,
    Trained,
    fit_stage,
    freeze,
)
from .losses import chain_action_loss, map_loss, truth_action_loss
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


class Regime(NamedTuple):
    """A registry entry: the config schema, the train function and what the regime reuses."""

    config: type[RegimeConfig]
    train: Callable[[RegimeContext], Trained]
    uses_pretrained_planner: bool  # reuses a planner pre-trained on true maps (shareable)


REGIMES: dict[str, Regime] = {
    "separate": Regime(separate.SeparateConfig, separate.train, True),
    "joint": Regime(joint.JointConfig, joint.train, False),
    "frozen": Regime(frozen.FrozenConfig, frozen.train, True),
}
"""``regime=<name>`` -> its entry (the ConfigStore schema is ``regime/<name>_schema``)."""


def register(name: str, config: type[RegimeConfig], train, uses_pretrained_planner: bool) -> None:
    """Add a regime (a user's own, e.g. from ``examples/custom_regime``) to :data:`REGIMES`."""
    REGIMES[name] = Regime(config, train, uses_pretrained_planner)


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
