"""``frozen``: the planner is pre-trained (or given) and frozen; only the DMP learns, from the
unweighted action cross-entropy against Expert labels, through the frozen planner."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..nn.dmp import DMPPlanner
from ..training import TrainConfig
from .base import RegimeConfig, RegimeContext, Trained, fit_stage, freeze
from .losses import chain_action_loss
from .stages import pretrain_planner


@dataclass
class FrozenConfig(RegimeConfig):
    """``conf/regime/frozen.yaml``; ``pretrain`` may be null when ``planner.checkpoint`` is given."""

    _target_: str = "d2coplan.regimes.frozen.train"
    name: str = "frozen"
    pretrain: TrainConfig | None = (
        None  # planner on true next-step maps (skipped with a checkpoint)
    )
    action_train: TrainConfig = field(default_factory=TrainConfig)  # DMP through the frozen planner


def train(ctx: RegimeContext) -> Trained:
    """Planner pre-trained (or given) then frozen; DMP parameters only <- the action loss."""
    planner = ctx.pretrained_planner
    if planner is None:
        if ctx.options.pretrain is None:
            raise ValueError("regime=frozen without planner.checkpoint needs regime.pretrain")
        planner = pretrain_planner(ctx)
    freeze(planner)
    if not ctx.learned_mapper:  # a fixed mapper (examples/custom_mapper): nothing to train
        return Trained(None, planner)
    torch.manual_seed(ctx.seed + 1)
    chain = DMPPlanner(ctx.make_dmp(), planner)
    fit_stage(
        ctx,
        "action_train",
        chain,
        chain_action_loss(chain),
        ctx.options.action_train,
        params=list(chain.dmp.parameters()),
        train_modules=[chain.dmp],
    )
    return Trained(chain.dmp, planner)
