"""The regime registry: ``regime=<name>`` -> its config schema and train function."""

from __future__ import annotations

from collections.abc import Callable

from ..registry import Entry, Registry
from . import frozen, joint, separate
from .base import RegimeConfig, RegimeContext, Trained

Regime = Entry
"""A regime's registry entry: ``config`` (its schema), ``build`` (``train(ctx) -> Trained``) and
the flag ``uses_pretrained_planner`` (it reuses a planner pre-trained on true maps)."""

REGIMES = Registry(
    "regime",
    {
        "separate": Entry(
            separate.SeparateConfig, separate.train, {"uses_pretrained_planner": True}
        ),
        "joint": Entry(joint.JointConfig, joint.train, {"uses_pretrained_planner": False}),
        "frozen": Entry(frozen.FrozenConfig, frozen.train, {"uses_pretrained_planner": True}),
    },
)
"""``regime=<name>`` -> its entry (the ConfigStore schema is ``regime/<name>_schema``)."""


def register(
    name: str,
    config: type[RegimeConfig],
    train: Callable[[RegimeContext], Trained],
    uses_pretrained_planner: bool,
) -> None:
    """Add a regime (a user's own, e.g. from ``examples/custom_regime``) to :data:`REGIMES`."""
    REGIMES.register(name, config, train, uses_pretrained_planner=uses_pretrained_planner)
