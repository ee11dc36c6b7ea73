"""Regime losses: ``loss_fn(batch) -> (mean loss, n_correct, n_total)`` for :func:`~d2coplan.training.fit`."""

from __future__ import annotations

import copy

import torch
from torch import nn

from ..nn.dmp import DMP, DMPPlanner, weighted_map_loss
from ..training.losses import logits_cross_entropy


def truth_action_loss(planner: nn.Module):
    """Action cross-entropy of ``planner`` on the ground-truth next-step maps, target counts
    (``batch.truth_map``; the DMP's occupancy target ``batch.target_map`` is its 0/1 view)."""

    def loss_fn(batch):
        return _ce(planner(_with_x(batch, batch.truth_map)), batch.y)

    return loss_fn


def chain_action_loss(chain: DMPPlanner):
    """Unweighted action cross-entropy of DMP -> planner against the Expert labels."""

    def loss_fn(batch):
        return _ce(chain(batch), batch.y)

    return loss_fn


def map_loss(dmp: DMP, weights: tuple[float, float]):
    """Weighted (free:occupied) cross-entropy of the DMP's logits vs the next-step local occupancy
    (``batch.target_map``, ``counts > 0``), inside each robot's window; "correct" counts window
    cells classified right at probability 0.5."""

    def loss_fn(batch):
        logits = dmp(batch.x, batch.pos.long())
        loss = weighted_map_loss(logits, batch.target_map, weights, mask=batch.window)
        with torch.no_grad():
            pred = logits[:, 1:2] > logits[:, 0:1]
            right = (pred == (batch.target_map > 0)) & batch.window
        return loss, int(right.sum()), int(batch.window.sum())

    return loss_fn


def _with_x(batch, x: torch.Tensor):
    out = copy.copy(batch)
    out.x = x
    return out


def _ce(logits: torch.Tensor, y: torch.Tensor):
    return logits_cross_entropy(logits, y)
