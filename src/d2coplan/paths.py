"""Where the Hydra configs live: ``conf/`` inside the package (shipped with every install)."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGED_CONFIG_DIR = Path(__file__).resolve().parent / "conf"
"""The config tree installed with the package (mirrors the code tree)."""

#: ``$D2COPLAN_CONFIG_DIR`` when set (a folder used instead of the packaged one), else the package's.
#: That folder is trusted code: the ``_target_``s its YAML names are imported and called.
CONFIG_DIR = Path(os.environ.get("D2COPLAN_CONFIG_DIR", PACKAGED_CONFIG_DIR))


def resolve_path(path: str | os.PathLike | None) -> Path | None:
    """Absolute path of ``path``, relative to the launch directory (never Hydra's run dir)."""
    if path is None:
        return None
    try:
        from hydra.utils import to_absolute_path

        return Path(to_absolute_path(str(path)))
    except ValueError:  # Hydra not initialised: relative to the process cwd
        return Path(path).resolve()
