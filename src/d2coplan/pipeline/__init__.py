"""Typed library code behind the entry points, in three layers that import downward only.

* :mod:`~d2coplan.pipeline.planner` -- train, score and load a static planner
  (``python -m d2coplan.train``);
* :mod:`~d2coplan.pipeline.cache` -- the model cache: a planner or experiment trained once per
  config and seed, then reused (``train_or_reuse``, ``run_or_reuse``);
* :mod:`~d2coplan.pipeline.regime` -- the planner a regime starts from and the regime runs
  (``python -m d2coplan.train mapper=dmp regime=<name>``).

Nothing here reads Hydra configs: the loader turns the composed config into the typed
:class:`~d2coplan.configs.Config` first.
"""

from ..planners import load_planner
from .cache import Reuse, cache_root, planner_key, run_or_reuse, train_or_reuse
from .fresh import FRESH_EPOCHS, fresh_batches
from .planner import (
    METRICS_FILE,
    PLANNER_FILE,
    build_model,
    load_dataset,
    resolve_device,
    train_planner,
    world_of,
    write_metrics,
)
from .regime import config_context, run_regime, starting_planner

__all__ = [
    "FRESH_EPOCHS",
    "METRICS_FILE",
    "PLANNER_FILE",
    "Reuse",
    "build_model",
    "cache_root",
    "config_context",
    "fresh_batches",
    "load_dataset",
    "load_planner",
    "planner_key",
    "resolve_device",
    "run_or_reuse",
    "run_regime",
    "starting_planner",
    "train_or_reuse",
    "train_planner",
    "world_of",
    "write_metrics",
]
