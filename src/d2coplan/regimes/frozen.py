"""``frozen``: the planner is pre-trained (or given) and frozen; only the DMP learns, from the
unweighted action cross-entropy against Expert labels, through the frozen planner. With
``restarts`` > 1 several DMP initialisations learn so, and the lowest validation loss is kept (the
chain's coverage varies with the initialisation and follows that loss: docs/results.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..data.cache import check_int_arg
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
    # DMP initialisations trained (action_train each, seeds seed + 1 + r); the lowest validation
    # loss is kept
    restarts: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int_arg("regime.restarts", self.restarts, 1)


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
    best = None
    for r in range(int(ctx.options.restarts)):  # restart r: the DMP initialised from seed + 1 + r
        torch.manual_seed(ctx.seed + 1 + r)
        chain = DMPPlanner(ctx.make_dmp(), planner)
        name = "action_train" if ctx.options.restarts == 1 else f"action_train_restart{r}"
        result = fit_stage(
            ctx,
            "action_train",
            chain,
            chain_action_loss(chain),
            ctx.options.action_train,
            record=name,
            params=list(chain.dmp.parameters()),
            train_modules=[chain.dmp],
        )
        if best is None or result.best_val_loss < best[0]:
            best = (result.best_val_loss, r, chain.dmp, ctx.stages[name])
    if ctx.options.restarts > 1:  # the kept restart's record is the stage's (metrics.json)
        ctx.stages["action_train"] = {
            **best[3],
            "restart": best[1],
            "restarts": ctx.options.restarts,
        }
    return Trained(best[2], planner)
