"""``joint``: DMP and planner learn together from scratch, from the action loss through the chain."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import torch

from ..nn.dmp import DMPPlanner
from ..training import TrainConfig
from .base import RegimeConfig, RegimeContext, Trained, fit_stage
from .losses import chain_action_loss

log = logging.getLogger(__name__)


@dataclass
class JointConfig(RegimeConfig):
    """``conf/regime/joint.yaml``."""

    _target_: str = "d2coplan.regimes.joint.train"
    name: str = "joint"
    action_train: TrainConfig = field(default_factory=TrainConfig)  # the chain, on the action loss


def train(ctx: RegimeContext) -> Trained:
    """DMP and planner from scratch; all their parameters <- the action loss through the chain."""
    if ctx.pretrained_planner is not None:
        log.warning("regime=joint trains the planner from scratch: planner.checkpoint is ignored")
    torch.manual_seed(ctx.seed)
    planner = ctx.make_planner().to(ctx.device)
    torch.manual_seed(ctx.seed + 1)
    chain = DMPPlanner(ctx.make_dmp(), planner)
    fit_stage(ctx, "action_train", chain, chain_action_loss(chain), ctx.options.action_train)
    return Trained(chain.dmp, chain.planner)
