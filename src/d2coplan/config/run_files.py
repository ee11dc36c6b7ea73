"""The ``.hydra/`` files of a run folder across starts: kept from the start that made the run,
compared with a resume's composed config (:func:`check_resume_config`), put back after a refused
start (:func:`restore_run_files`)."""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..files import atomic_write_bytes
from ..paths import LAST_FILE
from ..run_config import RUN_FILES, config_diff
from .loader import plain_config


def _first(hydra_dir: Any, name: str) -> Any:
    """``.hydra/<stem>.first.yaml``: the copy of ``name`` from the start that made the run."""
    return hydra_dir / name.replace(".yaml", ".first.yaml")


def restore_run_files(output_dir: Any) -> None:
    """Put back the ``.hydra/`` files kept by :func:`check_resume_config` (after a refused start,
    whose Hydra rewrote them), so the folder still describes the run that wrote it."""
    hydra_dir = Path(output_dir) / ".hydra"
    for name in RUN_FILES:
        if _first(hydra_dir, name).is_file():
            shutil.copyfile(_first(hydra_dir, name), hydra_dir / name)


def check_resume_config(
    output_dir: Any,
    cfg: Any,
    resume: bool,
    may_change: Sequence[str],
    last: str = LAST_FILE,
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
    diff = config_diff(plain_config(kept), plain_config(cfg), may_change)
    if diff:
        if write:
            restore_run_files(out)
        raise ValueError(
            f"cannot resume the run in {out}: it was made with other settings "
            f"({'; '.join(diff)}). A resume may change only {list(may_change)}; resume with the "
            "original settings, or start a new run (another hydra.run.dir)"
        )
    keep()
