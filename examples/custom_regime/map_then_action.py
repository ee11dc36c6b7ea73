"""A custom regime: the DMP learns the map loss first, then the action loss through a frozen planner.

It shows the regime contract: a config dataclass (its ``TrainConfig`` fields are its stages) and
``train(ctx) -> Trained``, registered under a name. The shared pieces (``pretrain_planner``,
``train_dmp_on_maps``, ``freeze``, ``fit_stage``) do the work; the regime only says who learns
from which loss, in which order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from d2coplan.nn.dmp import DMPPlanner
from d2coplan.regimes import (
    RegimeConfig,
    RegimeContext,
    Trained,
    chain_action_loss,
    fit_stage,
    freeze,
    pretrain_planner,
    register,
    train_dmp_on_maps,
)
from d2coplan.training import TrainConfig


@dataclass
class MapThenActionConfig(RegimeConfig):
    """``conf/regime/map_then_action.yaml``."""

    _target_: str = "map_then_action.train"
    name: str = "map_then_action"
    pretrain: TrainConfig = field(default_factory=TrainConfig)  # planner on true next-step maps
    map_train: TrainConfig = field(default_factory=TrainConfig)  # DMP on the weighted map loss
    action_train: TrainConfig = field(default_factory=TrainConfig)  # DMP through the frozen planner


def train(ctx: RegimeContext) -> Trained:
    """Planner pre-trained and frozen; DMP on the map loss, then fine-tuned on the action loss."""
    planner = ctx.pretrained_planner or pretrain_planner(ctx)
    freeze(planner)
    dmp = train_dmp_on_maps(ctx)
    chain = DMPPlanner(dmp, planner)
    fit_stage(
        ctx,
        "action_train",
        chain,
        chain_action_loss(chain),
        ctx.options.action_train,
        params=list(dmp.parameters()),
        train_modules=[dmp],
    )
    return Trained(dmp, planner)


register("map_then_action", MapThenActionConfig, train, uses_pretrained_planner=True)
