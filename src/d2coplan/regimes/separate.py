"""``separate``: the planner learns on ground-truth maps, the DMP on the map loss; composed after."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..training import TrainConfig
from .base import RegimeConfig, RegimeContext, Trained
from .stages import pretrain_planner, train_dmp_on_maps


@dataclass
class SeparateConfig(RegimeConfig):
    """``conf/regime/separate.yaml``."""

    _target_: str = "d2coplan.regimes.separate.train"
    name: str = "separate"
    pretrain: TrainConfig = field(default_factory=TrainConfig)  # planner on true next-step maps
    map_train: TrainConfig = field(default_factory=TrainConfig)  # DMP on the weighted map loss


def train(ctx: RegimeContext) -> Trained:
    """Planner on ground-truth maps (or the given one); DMP on the map loss; composed afterwards."""
    planner = ctx.pretrained_planner
    if planner is None:
        planner = pretrain_planner(ctx)
    dmp = train_dmp_on_maps(ctx)
    return Trained(dmp, planner)
