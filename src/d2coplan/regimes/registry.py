"""The regime registry: ``regime=<name>`` -> its config schema and train function."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from . import frozen, joint, separate
from .base import RegimeConfig, RegimeContext, Trained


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
