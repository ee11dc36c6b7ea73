"""Evaluation experiments: ``d2coplan.experiments.<kind>.run(cfg, output_dir) -> dict``.

``python -m d2coplan.evaluate evaluate=<kind>`` imports the module named by ``cfg.evaluate.kind``
and calls its ``run``; adding an experiment is adding a module here and a ``conf/evaluate`` option.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path
from typing import Any


def available() -> list[str]:
    """Names of the experiment modules in this package."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def run(kind: str, cfg: Any, output_dir: str | Path) -> dict:
    """Import ``d2coplan.experiments.<kind>`` and return its ``run(cfg, output_dir)``."""
    if kind not in available():
        raise ValueError(f"unknown evaluate.kind={kind!r}; allowed: {available()}")
    module = importlib.import_module(f"{__name__}.{kind}")
    if not hasattr(module, "run"):
        raise AttributeError(f"d2coplan.experiments.{kind} has no run(cfg, output_dir) function")
    return module.run(cfg, Path(output_dir))


__all__ = ["available", "run"]
