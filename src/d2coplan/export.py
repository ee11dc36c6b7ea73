"""Write a trained planner as the programs one robot runs each decision (ONNX and ``torch.export``).

Usage::

    python -m d2coplan.export planner.checkpoint=PATH [out=DIR] [max_neighbours=32]
        [formats=torch,onnx]

``out`` defaults to ``robot_programs/`` beside the checkpoint. See :mod:`d2coplan.deploy.programs`
for what each program reads and writes, and ``<out>/manifest.json`` for the exported shapes.
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .deploy.programs import MAX_NEIGHBOURS
from .deploy.writer import FORMATS, export_planner
from .nn.checkpoint import load_model

KEYS = ("planner.checkpoint", "out", "max_neighbours", "formats")
USAGE = (
    "usage: python -m d2coplan.export planner.checkpoint=PATH [out=DIR] "
    f"[max_neighbours={MAX_NEIGHBOURS}] [formats={','.join(FORMATS)}]"
)


def parse_args(argv: Sequence[str]) -> dict[str, Any]:
    """``key=value`` arguments to ``{"checkpoint", "out", "max_neighbours", "formats"}``."""
    got: dict[str, str] = {}
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep:
            raise ValueError(f"argument {arg!r} is not key=value\n{USAGE}")
        if key not in KEYS:
            raise ValueError(f"unknown key {key!r}; allowed: {list(KEYS)}\n{USAGE}")
        got[key] = value
    if not got.get("planner.checkpoint"):
        raise ValueError(f"planner.checkpoint=PATH is required\n{USAGE}")
    checkpoint = Path(got["planner.checkpoint"])
    try:
        max_nb = int(got.get("max_neighbours", MAX_NEIGHBOURS))
    except ValueError:
        raise ValueError(f"max_neighbours={got['max_neighbours']!r} is not an integer") from None
    formats = [f for f in got.get("formats", ",".join(FORMATS)).split(",") if f]
    out = Path(got["out"]) if got.get("out") else checkpoint.parent / "robot_programs"
    return {"checkpoint": checkpoint, "out": out, "max_neighbours": max_nb, "formats": formats}


def main(argv: Sequence[str] | None = None) -> Path:
    """Export the checkpoint's planner; returns the manifest's path."""
    args = parse_args(sys.argv[1:] if argv is None else argv)
    model, extra = load_model(args["checkpoint"])
    digest = hashlib.sha256(args["checkpoint"].read_bytes()).hexdigest()
    meta = {"checkpoint": str(args["checkpoint"]), "checkpoint_sha256": digest}
    if "world_config" in extra:
        meta["world_config"] = extra["world_config"]
    path = export_planner(model, args["out"], args["max_neighbours"], args["formats"], meta)
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    if any(a in ("-h", "--help") for a in sys.argv[1:]):
        print(USAGE)
        sys.exit(0)
    try:
        main()
    except ValueError as err:
        print(err, file=sys.stderr)
        sys.exit(2)
