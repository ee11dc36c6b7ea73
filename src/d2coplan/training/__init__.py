"""Training: one :class:`TrainConfig` schedule and the :class:`Trainer` every run uses (``fit``)."""

from .config import LOGGERS, TrainConfig
from .loop import (
    BEST,
    LAST,
    LOG_DIR,
    FitResult,
    LossFn,
    Trainer,
    cross_entropy_loss,
    fit,
    make_logger,
)

TrainOptions = TrainConfig
"""Former name of :class:`TrainConfig` (the seed is now an argument of :func:`fit`)."""

__all__ = [
    "BEST",
    "LAST",
    "LOGGERS",
    "LOG_DIR",
    "FitResult",
    "LossFn",
    "TrainConfig",
    "TrainOptions",
    "Trainer",
    "cross_entropy_loss",
    "fit",
    "make_logger",
]
