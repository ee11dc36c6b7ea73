"""A run folder's config: what a resume may change, and the comparison of two plain configs.

Hydra rewrites ``.hydra/config.yaml``, ``overrides.yaml`` and ``hydra.yaml`` on every start, also
of a run that is then refused. :func:`~d2coplan.config.run_files.check_resume_config` keeps copies of the
files of the start that made the run (``config.first.yaml``...), compares a resume's composed
config with them against a short allow-list (:data:`TRAIN_RESUME_MAY_CHANGE`,
:data:`RL_RESUME_MAY_CHANGE`, with :func:`config_diff`) before any work, and
:func:`~d2coplan.config.run_files.restore_run_files` puts them back after a refusal.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

RUN_FILES = ("config.yaml", "overrides.yaml", "hydra.yaml")
"""The files Hydra rewrites in a run's ``.hydra/`` folder on every start."""
TRAIN_RESUME_MAY_CHANGE = (
    "train.epochs",
    "train.resume",
    "train.logger",
    "train.progress",
    "train.threads",
    "device",
    "data.cache_dir",
)
"""Keys of ``python -m d2coplan.train`` that a resumed run may change: how long, where it logs and
where it runs; everything else decides the numbers (loss, weights, seed, world, data...)."""
RL_RESUME_MAY_CHANGE = (
    "collector.iterations",
    "stop_after",
    "resume",
    "logger",
    "progress",
    "threads",
    "checkpoint_every",
)
"""Keys of ``python -m d2coplan.rl`` that a resumed run may change."""


def _flat(node: Any, prefix: str = "") -> dict[str, Any]:
    """``{dotted.key: leaf}`` of a nested container (lists are leaves)."""
    if isinstance(node, Mapping):
        out: dict[str, Any] = {}
        for k, v in node.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: node}


def config_diff(saved: Any, now: Any, may_change: Sequence[str]) -> list[str]:
    """``key: saved X, now Y`` for every key (at any depth) where the two configs differ, except
    the keys in ``may_change`` and those under them. Values are compared unresolved, as Hydra saves
    them in ``.hydra/config.yaml``; both are plain containers (:func:`~d2coplan.config.loader.
    plain_config` makes one of a composed config)."""
    a, b = _flat(saved), _flat(now)
    free = tuple(may_change)
    missing = object()

    def show(v: Any) -> str:
        return "(absent)" if v is missing else repr(v)

    return [
        f"{k}: saved {show(a.get(k, missing))}, now {show(b.get(k, missing))}"
        for k in sorted(set(a) | set(b))
        if a.get(k, missing) != b.get(k, missing)
        and not any(k == f or k.startswith(f + ".") for f in free)
    ]
