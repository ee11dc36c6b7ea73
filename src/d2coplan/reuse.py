"""Former name of :mod:`d2coplan.pipeline.cache` (the model cache), kept as a public facade."""

from .pipeline.cache import (
    CACHE_VERSION,
    MANIFEST,
    METRICS_FILE,
    PLANNER_FILE,
    Reuse,
    cache_root,
    digest,
    planner_key,
    planner_key_payload,
    run_or_reuse,
    train_or_reuse,
)

__all__ = [
    "CACHE_VERSION",
    "MANIFEST",
    "METRICS_FILE",
    "PLANNER_FILE",
    "Reuse",
    "cache_root",
    "digest",
    "planner_key",
    "planner_key_payload",
    "run_or_reuse",
    "train_or_reuse",
]
