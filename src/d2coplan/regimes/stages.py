"""The stages regimes share: pre-train the planner on true maps, train the DMP on the map loss."""

from __future__ import annotations

import torch
from torch import nn

from ..nn.dmp import DMP
from .base import RegimeContext, fit_stage
from .losses import map_loss, truth_action_loss


def pretrain_planner(ctx: RegimeContext) -> nn.Module:
    """Planner parameters <- action cross-entropy on ground-truth next-step maps."""
    torch.manual_seed(ctx.seed)
    planner = ctx.make_planner().to(ctx.device)
    fit_stage(ctx, "pretrain", planner, truth_action_loss(planner), ctx.options.pretrain)
    return planner


def train_dmp_on_maps(ctx: RegimeContext) -> DMP:
    """DMP parameters <- weighted map cross-entropy (the planner is not involved)."""
    torch.manual_seed(ctx.seed + 1)
    dmp = ctx.make_dmp()
    weights = tuple(float(w) for w in ctx.dmp_options.loss_weights)
    fit_stage(ctx, "map_train", dmp, map_loss(dmp, weights), ctx.options.map_train)
    return dmp
