"""Honest resume: refuse a changed schedule, context or world size; stretch a longer schedule for real."""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import torch

from .config import TrainConfig

log = logging.getLogger(__name__)

FIXED = ("lr", "weight_decay", "lr_min", "batch_size", "comm_drop")
"""Schedule fields a resumed run must keep (``epochs`` may grow: the schedule is stretched)."""


def check_resumable(
    state: dict, path: Path, options: TrainConfig, context: dict[str, Any], world_size: int
) -> None:
    """Raise ``ValueError`` naming every field where the saved ``state`` and this run differ."""
    ws = int(state.get("world_size", 1))
    if ws != world_size:
        raise ValueError(
            f"cannot resume from {path}: it was written by a run of world_size={ws} "
            f"(torchrun --nproc_per_node={ws}) and this run has world_size={world_size}; resume "
            f"with {ws} ranks, or start a new run (another hydra.run.dir)"
        )
    saved = state.get("options", {})
    diff = [
        f"train.{k}: saved {saved[k]!r}, now {getattr(options, k)!r}"
        for k in FIXED
        if k in saved and saved[k] != getattr(options, k)
    ]
    old_ctx = state.get("context", {})
    diff += [
        f"{k}: saved {old_ctx.get(k)!r}, now {context.get(k)!r}"
        for k in sorted(set(old_ctx) | set(context))
        if old_ctx.get(k) != context.get(k)
    ]
    if diff:
        raise ValueError(
            f"cannot resume from {path}: the run was made with other settings ({'; '.join(diff)}). "
            "Resume with the original settings, or start a new run (another hydra.run.dir)"
        )


def stretched_schedule(
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.CosineAnnealingLR,
    options: TrainConfig,
    done: int,
) -> torch.optim.lr_scheduler.CosineAnnealingLR:
    """The loaded ``scheduler``, or, when ``options.epochs`` changed, a cosine schedule of the new
    length that continues after epoch ``done`` from the learning rate it has there."""
    epochs = max(1, options.epochs)
    if scheduler.T_max == epochs:
        return scheduler
    lr0, lr_min = options.lr, options.lr_min
    lr = lr_min + (lr0 - lr_min) * (1 + math.cos(math.pi * min(done, epochs) / epochs)) / 2
    log.info(
        "resuming with epochs=%d (the checkpoint was made for %d): the cosine schedule is "
        "stretched to the new length; learning rate %.3g from epoch %d",
        options.epochs,
        scheduler.T_max,
        lr,
        done + 1,
    )
    stretched = torch.optim.lr_scheduler.CosineAnnealingLR(
        optimizer, T_max=epochs, eta_min=lr_min, last_epoch=-1
    )
    stretched.last_epoch = done
    for group in optimizer.param_groups:
        group["lr"] = lr
        group["initial_lr"] = lr0
    stretched._last_lr = [lr for _ in optimizer.param_groups]
    return stretched
