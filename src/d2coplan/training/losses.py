"""Imitation losses of the static planner: cross-entropy vs the Expert's labels (the paper) and
the expected regret of the action distribution under the Expert's per-action gains.

``train.comm_drop = p > 0`` trains under the lossy radio of :mod:`d2coplan.world.comm`: every
batch draws, per message round of the network (:func:`~d2coplan.nn.message_rounds`), a keep-mask
over the batch's directed edges (each message lost independently with probability ``p``) from
torch's global RNG, which the Trainer seeds (``seed + rank``) and stores for a bit-exact resume,
and hands them to the model as ``edge_masks``. ``p = 0`` draws nothing: today's loss exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import nn

from ..nn import check_lossy, message_rounds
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


def edge_drops(model: nn.Module, edge_index: torch.Tensor, drop: float) -> list[torch.Tensor]:
    """Keep-masks bool ``[E]``, one per message round of ``model``, over ``edge_index [2, E]``:
    each edge's message lost independently with probability ``drop`` (torch's global RNG)."""
    if not 0.0 <= float(drop) < 1.0:
        raise ValueError(f"drop={drop!r} is out of range; allowed: [0, 1)")
    u = torch.rand(message_rounds(model), edge_index.shape[1], device=edge_index.device)
    return list(u >= float(drop))


def _logits(model: nn.Module, drop: float) -> Callable[[Any], torch.Tensor]:
    """``batch -> logits [n, A]``: with ``drop > 0``, under freshly drawn edge masks."""
    if drop == 0:
        return model
    net = getattr(model, "module", model)  # the network inside a DDP wrapper
    check_lossy(net)  # before any work: the layers must model lost messages

    def logits(batch: Any) -> torch.Tensor:
        return model(batch, edge_masks=edge_drops(net, batch.edge_index, drop))

    return logits


def regret_loss(model: nn.Module, ce_weight: float = 0.2, comm_drop: float = 0.0) -> LossFn:
    """``loss_fn``: ``(1 - ce_weight)`` x expected regret + ``ce_weight`` x cross-entropy vs
    ``batch.y``; batches must carry ``gain [n, A]`` (:meth:`SceneDataset.with_gains`);
    ``comm_drop``: messages lost per round (:func:`edge_drops`)."""
    forward = _logits(model, float(comm_drop))

    def loss_fn(batch: Any) -> tuple[torch.Tensor, int, int]:
        gain = getattr(batch, "gain", None)
        if gain is None:
            raise ValueError("train.loss=regret needs batches with the Expert's gains (batch.gain)")
        logits = forward(batch)
        ce, correct, total = logits_cross_entropy(logits, batch.y)
        loss = (1 - ce_weight) * expected_regret(logits, gain) + ce_weight * ce
        return loss, correct, total

    return loss_fn


def planner_loss(model: nn.Module, train: TrainConfig, lossless: bool = False) -> LossFn:
    """The static planner's imitation loss named by ``train.loss`` (:data:`LOSSES`), under
    ``train.comm_drop``'s lost messages unless ``lossless`` (validation)."""
    drop = 0.0 if lossless else float(train.comm_drop)
    if train.loss == "regret":
        return regret_loss(model, float(train.ce_weight), drop)
    return cross_entropy_loss(model, drop)


def cross_entropy_loss(model: nn.Module, comm_drop: float = 0.0) -> LossFn:
    """``loss_fn`` for a planner: cross-entropy of ``model(batch)`` logits ``[n, A]`` vs ``batch.y``;
    ``comm_drop``: messages lost per round (:func:`edge_drops`)."""
    forward = _logits(model, float(comm_drop))

    def loss_fn(batch: Any) -> tuple[torch.Tensor, int, int]:
        return logits_cross_entropy(forward(batch), batch.y)

    return loss_fn
