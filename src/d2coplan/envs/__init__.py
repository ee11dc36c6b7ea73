"""TorchRL environments: closed-loop coverage episodes, and planners as policies."""

from .coverage import (
    NEXT_TARGETS_KEY,
    OBSERVATIONS,
    PRIVILEGED,
    REWARDS,
    TARGETS_KEY,
    UNCOVERED_KEY,
    CoverageEnv,
    flat_size,
    marginal_gains,
    split_observation,
)
from .policy import (
    ACTION_KEY,
    GRAPH_SHIFT_KEY,
    LOGITS_KEY,
    POSITION_KEY,
    D2CoPlanPolicy,
    DecentralizedPolicy,
    PlannerPolicy,
    RandomPolicy,
)

__all__ = [
    "ACTION_KEY",
    "GRAPH_SHIFT_KEY",
    "LOGITS_KEY",
    "NEXT_TARGETS_KEY",
    "OBSERVATIONS",
    "POSITION_KEY",
    "PRIVILEGED",
    "REWARDS",
    "TARGETS_KEY",
    "UNCOVERED_KEY",
    "CoverageEnv",
    "D2CoPlanPolicy",
    "DecentralizedPolicy",
    "PlannerPolicy",
    "RandomPolicy",
    "flat_size",
    "marginal_gains",
    "split_observation",
]
