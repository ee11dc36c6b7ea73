"""Regenerate the shipped default planner: ``python scripts/make_pretrained.py [overrides]``.

Runs ``python -m d2coplan.train`` (the default recipe; overrides pass through) into a temporary
folder, copies its ``planner.pt`` to ``src/d2coplan/weights/default_planner.pt`` and writes its
SHA-256 beside it. ``tests/test_pretrained.py`` fails when the shipped planner's spec is no longer
the default config's, so a change of default cannot leave it stale.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

WEIGHTS = Path(__file__).resolve().parents[1] / "src" / "d2coplan" / "weights"


def main(overrides: list[str]) -> None:
    """Train the default planner and ship it (with its SHA-256)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "d2coplan.train", f"hydra.run.dir={tmp}", *overrides]
        subprocess.run(cmd, check=True)
        WEIGHTS.mkdir(parents=True, exist_ok=True)
        target = WEIGHTS / "default_planner.pt"
        shutil.copyfile(Path(tmp) / "planner.pt", target)
    digest = hashlib.sha256(target.read_bytes()).hexdigest()
    target.with_suffix(".sha256").write_text(digest + "\n")
    print(f"wrote {target} (sha256 {digest})")


if __name__ == "__main__":
    main(sys.argv[1:])
