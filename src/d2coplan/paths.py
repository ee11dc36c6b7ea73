"""Where the Hydra configs live (``conf/`` at the repository root, beside ``src/``)."""

from __future__ import annotations

import os
from pathlib import Path

#: ``conf/`` of the checkout this package was installed from (editable install), or
#: ``$D2COPLAN_CONFIG_DIR`` when set.
CONFIG_DIR = Path(
    os.environ.get("D2COPLAN_CONFIG_DIR", Path(__file__).resolve().parents[2] / "conf")
)
