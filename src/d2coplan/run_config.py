"""A run folder's config: a resume compares the whole composed config with the run's own.

Hydra rewrites ``.hydra/config.yaml``, ``overrides.yaml`` and ``hydra.yaml`` on every start, also
of a run that is then refused. :func:`check_resume_config` keeps copies of the files of the start
that made the run (``config.first.yaml``...), compares a resume's composed config with them
against a short allow-list (:data:`TRAIN_RESUME_MAY_CHANGE`, :data:`RL_RESUME_MAY_CHANGE`) before
any work, and :func:`restore_run_files` puts them back after a refusal.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from .hydra_config import plain_config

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
    them in ``.hydra/config.yaml``."""
    saved, now = plain_config(saved), plain_config(now)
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


def _first(hydra_dir: Any, name: str) -> Any:
    """``.hydra/<stem>.first.yaml``: the copy of ``name`` from the start that made the run."""
    return hydra_dir / name.replace(".yaml", ".first.yaml")


def restore_run_files(output_dir: Any) -> None:
    """Put back the ``.hydra/`` files kept by :func:`check_resume_config` (after a refused start,
    whose Hydra rewrote them), so the folder still describes the run that wrote it."""
    import shutil
    from pathlib import Path

    hydra_dir = Path(output_dir) / ".hydra"
    for name in RUN_FILES:
        if _first(hydra_dir, name).is_file():
            shutil.copyfile(_first(hydra_dir, name), hydra_dir / name)


def check_resume_config(
    output_dir: Any,
    cfg: Any,
    resume: bool,
    may_change: Sequence[str],
    last: str = "last.pt",
    write: bool = True,
) -> None:
    """One run folder, one config: refuse a resume whose config differs from the run's.

    A fresh start (``resume`` false, or no ``last`` file in the folder or a stage folder below it) keeps copies of the ``.hydra/`` files
    Hydra just wrote (``config.first.yaml``, ...). A resume compares the whole composed ``cfg`` with
    the kept ``config.first.yaml``: any difference outside ``may_change`` raises ``ValueError``
    naming every differing key with both values, before any data is made, and puts the kept
    ``.hydra/`` files back, so the folder still describes the run that wrote ``last``. An accepted
    resume becomes the kept config. ``write=False`` (DDP ranks other than 0) only checks.
    """
    from pathlib import Path

    from .io import atomic_write_bytes

    hydra_dir = Path(output_dir) / ".hydra"
    kept = _first(hydra_dir, "config.yaml")

    def keep() -> None:
        if write:
            for name in RUN_FILES:
                if (hydra_dir / name).is_file():
                    atomic_write_bytes((hydra_dir / name).read_bytes(), _first(hydra_dir, name))

    out = Path(output_dir)
    made = (out / last).is_file() or any(
        f.is_file() for f in out.glob(f"*/{last}")
    )  # regime stages
    if not resume or not made:
        keep()
        return
    if not kept.is_file():  # a run older than this check: fit() compares what last.pt holds
        return
    diff = config_diff(plain_config(kept), cfg, may_change)
    if diff:
        if write:
            restore_run_files(out)
        raise ValueError(
            f"cannot resume the run in {out}: it was made with other settings "
            f"({'; '.join(diff)}). A resume may change only {list(may_change)}; resume with the "
            "original settings, or start a new run (another hydra.run.dir)"
        )
    keep()
