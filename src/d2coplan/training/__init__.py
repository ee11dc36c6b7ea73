"""Training: one :class:`TrainConfig` schedule and the :class:`Trainer` every run uses (``fit``)."""

from .config import LOGGERS, LOSSES, TrainConfig
from .loop import BEST, LAST, LOG_DIR, FitResult, Trainer, fit, make_logger
from .losses import LossFn, cross_entropy_loss, expected_regret, planner_loss, regret_loss

TrainOptions = TrainConfig
"""Former name of :class:`TrainConfig` (the seed is now an argument of :func:`fit`)."""

__all__ = [
    "BEST",
    "LAST",
    "LOGGERS",
    "LOSSES",
    "LOG_DIR",
    "FitResult",
    "LossFn",
    "TrainConfig",
    "TrainOptions",
    "Trainer",
    "cross_entropy_loss",
    "expected_regret",
    "fit",
    "make_logger",
    "planner_loss",
    "regret_loss",
]
