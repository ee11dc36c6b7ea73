"""``frozen``: the planner is pre-trained (or given) and frozen; only the DMP learns, from the
unweighted action cross-entropy against Expert labels, through the frozen planner. With
``restarts`` > 1 several DMP initialisations learn so, and one is kept: by ``restart_pick``, the
lowest validation loss (``val_loss``) or the most targets the chain covers over seeded validation
episodes in closed loop (``episodes``: the context's ``score_chain``, which the entry point gives;
the chain's coverage varies with the initialisation: docs/results.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..data.cache import check_int_arg
from ..nn.dmp import DMPPlanner
from ..training import TrainConfig
from .base import RegimeConfig, RegimeContext, Trained, fit_stage, freeze
from .losses import chain_action_loss
from .stages import pretrain_planner

RESTART_PICKS = ("val_loss", "episodes")
"""``regime.restart_pick``: the restart with the lowest validation loss, or the one whose chain
covers most over ``pick_episodes`` seeded validation episodes (moving targets, no
``covered_once``)."""


@dataclass
class FrozenConfig(RegimeConfig):
    """``conf/regime/frozen.yaml``; ``pretrain`` may be null when ``planner.checkpoint`` is given."""

    _target_: str = "d2coplan.regimes.frozen.train"
    name: str = "frozen"
    pretrain: TrainConfig | None = (
        None  # planner on true next-step maps (skipped with a checkpoint)
    )
    action_train: TrainConfig = field(default_factory=TrainConfig)  # DMP through the frozen planner
    # DMP initialisations trained (action_train each, seeds seed + 1 + r); one is kept by
    # restart_pick
    restarts: int = 1
    restart_pick: str = "val_loss"  # val_loss | episodes (closed-loop validation episodes)
    pick_episodes: int = 32  # restart_pick=episodes: seeded episodes (regime.data.n_robots robots)
    pick_steps: int = 20  # restart_pick=episodes: steps per episode
    pick_seed: int = 4242  # restart_pick=episodes: their seed (not the benchmark's 777)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int_arg("regime.restarts", self.restarts, 1)
        if self.restart_pick not in RESTART_PICKS:
            raise ValueError(
                f"regime.restart_pick={self.restart_pick!r} is unknown; allowed: "
                f"{list(RESTART_PICKS)}"
            )
        check_int_arg("regime.pick_episodes", self.pick_episodes, 1)
        check_int_arg("regime.pick_steps", self.pick_steps, 1)


def picks_by_episodes(ctx: RegimeContext) -> bool:
    """Whether the kept restart is chosen on closed-loop episodes; raises (before any training)
    when that needs the context's ``score_chain`` and it has none."""
    o = ctx.options
    if o.restart_pick != "episodes" or int(o.restarts) < 2 or not ctx.learned_mapper:
        return False
    if ctx.score_chain is None:
        raise ValueError(
            f"regime.restart_pick=episodes with regime.restarts={o.restarts} needs the context's "
            "score_chain (python -m d2coplan.train gives d2coplan.experiments.dmp.chain_coverage);"
            " set regime.restart_pick=val_loss to keep the lowest validation loss"
        )
    return True


def pick_scores(ctx: RegimeContext, planner: torch.nn.Module, dmps: list) -> list[float]:
    """Each restart's chain coverage: mean targets per validation episode (``restart_pick=episodes``,
    scored by the context's ``score_chain``)."""
    o = ctx.options
    args = (int(ctx.data.n_robots), int(o.pick_steps), int(o.pick_episodes), int(o.pick_seed))
    return [float(ctx.score_chain(ctx.world, planner, d, *args)) for d in dmps]


def train(ctx: RegimeContext) -> Trained:
    """Planner pre-trained (or given) then frozen; DMP parameters only <- the action loss."""
    by_episodes = picks_by_episodes(ctx)  # a missing scorer fails here, before any training
    planner = ctx.pretrained_planner
    if planner is None:
        if ctx.options.pretrain is None:
            raise ValueError("regime=frozen without planner.checkpoint needs regime.pretrain")
        planner = pretrain_planner(ctx)
    freeze(planner)
    if not ctx.learned_mapper:  # a fixed mapper (examples/custom_mapper): nothing to train
        return Trained(None, planner)
    runs = []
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
        runs.append((result.best_val_loss, chain.dmp, ctx.stages[name]))
    if by_episodes:  # the most covered targets (the first on a tie)
        scores = pick_scores(ctx, planner, [d for _, d, _ in runs])
        best = max(range(len(runs)), key=lambda i: scores[i])
    else:  # the lowest validation loss (the first on a tie)
        best = min(range(len(runs)), key=lambda i: runs[i][0])
    if ctx.options.restarts > 1:  # the kept restart's record is the stage's (metrics.json)
        ctx.stages["action_train"] = {
            **runs[best][2],
            "restart": best,
            "restarts": ctx.options.restarts,
            "restart_pick": "episodes" if by_episodes else "val_loss",
        }
        if by_episodes:
            ctx.stages["action_train"]["pick_coverage"] = scores
    return Trained(runs[best][1], planner)
