"""Reinforcement-learning fine-tuning of D2CoPlan in TorchRL (``python -m d2coplan.rl``)."""

from __future__ import annotations

from .actor import (
    D2CoPlanNet,
    GreedyPolicy,
    imitation_net,
    make_actor,
    make_critic,
    widen_model,
)

__all__ = [
    "D2CoPlanNet",
    "GreedyPolicy",
    "imitation_net",
    "make_actor",
    "make_critic",
    "widen_model",
]
