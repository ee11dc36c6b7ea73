"""``TrainConfig``: one schedule for the ``train`` group, :func:`~d2coplan.training.fit` and regime stages."""

from __future__ import annotations

import math
from dataclasses import dataclass

LOGGERS = ("csv", "tensorboard", "wandb", "none")
LOSSES = ("cross_entropy", "regret")
"""Imitation losses of the static planner (:func:`~d2coplan.training.planner_loss`)."""


def _count(name: str, value: object, low: int, optional: bool = False) -> None:
    """Raise naming ``train.<name>``, the value and the range unless an int ``>= low`` (or None)."""
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"train.{name}={value!r} must be an int >= {low}")
    if value < low:
        raise ValueError(f"train.{name}={value} is out of range; allowed: >= {low}")


def _real(name: str, value: object, low: float, strict: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"train.{name}={value!r} must be a number")
    v = float(value)
    ok = math.isfinite(v) and (v > low if strict else v >= low)
    if not ok:
        rng = f"finite and {'>' if strict else '>='} {low:g}"
        raise ValueError(f"train.{name}={value} is out of range; allowed: {rng}")
    return v


@dataclass
class TrainConfig:
    """Adam + cosine annealing schedule (``conf/train/*.yaml`` and every regime stage hold these keys).

    Every value is checked at construction, naming the key, the value and the allowed range, so a
    schedule that cannot train is refused before any work is done.
    """

    epochs: int = 10  # passes over the training batches; the best-validation weights are kept
    batch_size: int = 64  # scenes (or episodes) per batch; all their robots form one graph batch
    lr: float = 5e-3  # Adam learning rate at the start of the cosine schedule
    weight_decay: float = 1e-5  # Adam weight decay
    lr_min: float = 1e-6  # learning rate at the end of the run (cosine annealing, one step/epoch)
    resume: bool = False  # continue from out_dir/last.pt when it exists
    logger: str = "csv"  # torchrl logger: csv | tensorboard | wandb | none
    progress: bool = True  # progress bar
    eval_trials: int | None = None  # test scenes scored after training (None: the whole split)
    eval_batch_size: int = 256  # scenes per planner call while scoring
    threads: int | None = None  # torch intra-op threads (None: torch's default)
    train_scenes: int | None = None  # use only the first k training scenes (None: all)
    val_scenes: int | None = None  # use only the first k validation scenes (None: all)
    loss: str = "cross_entropy"  # static planner: cross_entropy (paper) | regret (LOSSES)
    ce_weight: float = 0.2  # loss=regret: weight of the cross-entropy beside the expected regret
    closed_loop_episodes: int = 32  # python -m d2coplan.train's closed-loop line: episodes (0: off)
    closed_loop_steps: int = 20  # its episode length T (static, data.n_robots robots, vs DG)
    comm_drop: float = 0.0  # static planner: each message of each round lost with this probability
    # in the training loss (lossy radio, d2coplan.world.comm); validation and scoring keep all

    def __post_init__(self) -> None:
        _count("epochs", self.epochs, 0)
        _count("batch_size", self.batch_size, 1)
        lr = _real("lr", self.lr, 0.0, strict=True)
        _real("weight_decay", self.weight_decay, 0.0, strict=False)
        lr_min = _real("lr_min", self.lr_min, 0.0, strict=False)
        if lr_min > lr:
            raise ValueError(f"train.lr_min={self.lr_min} is out of range; allowed: [0, lr={lr}]")
        if self.logger not in LOGGERS:
            raise ValueError(f"train.logger={self.logger!r} is unknown; allowed: {list(LOGGERS)}")
        _count("eval_trials", self.eval_trials, 1, optional=True)
        _count("eval_batch_size", self.eval_batch_size, 1)
        _count("threads", self.threads, 1, optional=True)
        _count("train_scenes", self.train_scenes, 1, optional=True)
        _count("val_scenes", self.val_scenes, 1, optional=True)
        if self.loss not in LOSSES:
            raise ValueError(f"train.loss={self.loss!r} is unknown; allowed: {list(LOSSES)}")
        _count("closed_loop_episodes", self.closed_loop_episodes, 0)
        if self.closed_loop_episodes == 1:  # a paired interval needs two episodes
            raise ValueError(
                "train.closed_loop_episodes=1 is out of range; allowed: 0 (no closed-loop line) "
                "or >= 2"
            )
        _count("closed_loop_steps", self.closed_loop_steps, 1)
        w = _real("ce_weight", self.ce_weight, 0.0, strict=False)
        if w > 1:
            raise ValueError(f"train.ce_weight={self.ce_weight} is out of range; allowed: [0, 1]")
        drop = _real("comm_drop", self.comm_drop, 0.0, strict=False)
        if drop >= 1:  # every message lost: nothing left to train the graph layers on
            raise ValueError(f"train.comm_drop={self.comm_drop} is out of range; allowed: [0, 1)")
