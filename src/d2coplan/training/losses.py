"""Imitation losses of the static planner: cross-entropy vs the Expert's labels (the paper) and
the expected regret of the action distribution under the Expert's per-action gains."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import nn

from .config import TrainConfig

LossFn = Callable[[Any], tuple[torch.Tensor, int, int]]
"""``loss_fn(batch) -> (mean loss, n_correct, n_total)`` over the ``n_total`` labels of a batch."""


def logits_cross_entropy(logits: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, int, int]:
    """``(mean cross-entropy, n_correct, n_total)`` of logits ``[n, A]`` against labels ``y [n]``."""
    loss = nn.functional.cross_entropy(logits, y)
    return loss, int((logits.argmax(-1) == y).sum()), int(y.numel())


#: Targets per unit of regret in :func:`regret_loss` (about one footprint's worth at paper density).
REGRET_SCALE = 32.0


def expected_regret(logits: torch.Tensor, gain: torch.Tensor) -> torch.Tensor:
    """Mean over robots of ``sum_a softmax(logits)_a (max_b gain_b - gain_a) / REGRET_SCALE``.

    ``logits``, ``gain``: ``[n, A]``; ``gain`` is the Expert's marginal gain of each action at the
    robot's turn, so the Expert's own choice (and every tie with it) has zero regret.
    """
    regret = (gain.max(dim=1, keepdim=True).values - gain) / REGRET_SCALE
    return (torch.softmax(logits, dim=1) * regret).sum(dim=1).mean()


def regret_loss(model: nn.Module, ce_weight: float = 0.2) -> LossFn:
    """``loss_fn``: ``(1 - ce_weight)`` x expected regret + ``ce_weight`` x cross-entropy vs
    ``batch.y``; batches must carry ``gain [n, A]`` (:meth:`SceneDataset.with_gains`)."""

    def loss_fn(batch: Any) -> tuple[torch.Tensor, int, int]:
        gain = getattr(batch, "gain", None)
        if gain is None:
            raise ValueError("train.loss=regret needs batches with the Expert's gains (batch.gain)")
        logits = model(batch)
        ce, correct, total = logits_cross_entropy(logits, batch.y)
        loss = (1 - ce_weight) * expected_regret(logits, gain) + ce_weight * ce
        return loss, correct, total

    return loss_fn


def planner_loss(model: nn.Module, train: TrainConfig) -> LossFn:
    """The static planner's imitation loss named by ``train.loss`` (:data:`LOSSES`)."""
    if train.loss == "regret":
        return regret_loss(model, float(train.ce_weight))
    return cross_entropy_loss(model)


def cross_entropy_loss(model: nn.Module) -> LossFn:
    """``loss_fn`` for a planner: cross-entropy of ``model(batch)`` logits ``[n, A]`` vs ``batch.y``."""

    def loss_fn(batch: Any) -> tuple[torch.Tensor, int, int]:
        return logits_cross_entropy(model(batch), batch.y)

    return loss_fn
