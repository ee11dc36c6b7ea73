"""Write the per-robot programs of a D2CoPlan as ONNX and ``torch.export`` files plus a manifest.

``<out>/manifest.json`` names every stage, its inputs and outputs (name, shape, dtype), its files and
the message sizes; ``<out>/torch/<stage>.pt2`` are ``torch.export`` programs
(``torch.export.load(path).module()``), ``<out>/onnx/<stage>.onnx`` ONNX models (opset of the
``torch.onnx`` dynamo exporter, weights inside the file). Neighbour inputs are padded to a fixed
``max_neighbours`` with a mask (see :mod:`d2coplan.deploy.programs`).

Why these formats: ``torch.export`` is the torch-native one because TorchScript is deprecated in
torch 2.x (``torch.jit.script`` warns), and because the ONNX exporter of torch 2.13 itself goes
through ``torch.export``: both files come from the same traced graph. ONNX runs without torch
(onnxruntime: 20-50 us per stage on this CPU), which is what a robot's computer would carry.
Fixed shapes (padding + mask) rather than a dynamic neighbour axis: an isolated robot has zero
neighbours, and ``torch.export`` specialises sizes 0 and 1, so a fixed ``D`` is the shape that
exports cleanly and runs every team.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import os
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from ..io import atomic_write_text
from ..nn.model import D2CoPlan
from .programs import MAX_NEIGHBOURS, example_inputs, message_bytes, robot_stages

MANIFEST = "manifest.json"
FORMAT = "d2coplan-robot-programs-v1"
FORMATS = ("torch", "onnx")


def stage_io(info: Any) -> tuple[list[str], list[str]]:
    """Input and output names of one stage."""
    inputs = ["window", "pos"] if info.name == "encode" else ["state", "messages", "s_row", "mask"]
    outputs = ["logits", "action"] if info.final else ["next_state", "message"]
    return inputs, outputs


def _describe(names: list[str], tensors: Iterable[torch.Tensor]) -> list[dict[str, Any]]:
    return [
        {"name": n, "shape": list(t.shape), "dtype": str(t.dtype).removeprefix("torch.")}
        for n, t in zip(names, tensors, strict=True)
    ]


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence the exporters' chatter (missing torchvision ops, deprecation notes, progress)."""
    loggers = [logging.getLogger(n) for n in ("torch.onnx", "torch.export", "torch._export")]
    levels = [lg.level for lg in loggers]
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        for lg in loggers:
            lg.setLevel(logging.ERROR)
        try:
            yield
        finally:
            for lg, lv in zip(loggers, levels, strict=True):
                lg.setLevel(lv)


def _require_onnx() -> None:
    """Raise a clear error when the ONNX exporter's packages are missing."""
    import importlib.util

    missing = [m for m in ("onnx", "onnxscript") if importlib.util.find_spec(m) is None]
    if missing:
        raise ImportError(
            f"exporting ONNX needs {missing}: pip install 'd2coplan[deploy]' (or pass formats=torch)"
        )


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def export_planner(
    model: D2CoPlan,
    out: str | os.PathLike,
    max_neighbours: int = MAX_NEIGHBOURS,
    formats: Iterable[str] = FORMATS,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``model``'s per-robot programs into ``out``; returns the manifest's path."""
    formats = tuple(formats)
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ValueError(f"formats={list(formats)} is invalid; allowed: a subset of {FORMATS}")
    if int(max_neighbours) < 1:
        raise ValueError(f"max_neighbours={max_neighbours} is out of range; allowed: >= 1")
    if "onnx" in formats:
        _require_onnx()
    out = Path(out)
    model = model.eval()
    stages, infos = robot_stages(model)
    entries = []
    for stage, info in zip(stages, infos, strict=True):
        args = example_inputs(model, info, max_neighbours)
        in_names, out_names = stage_io(info)
        with torch.no_grad():
            outs = stage(*args)
        entry: dict[str, Any] = {
            **asdict(info),
            "inputs": _describe(in_names, args),
            "outputs": _describe(out_names, outs),
            "files": {},
        }
        with _quiet(), torch.no_grad():
            if "torch" in formats:
                path = out / "torch" / f"{info.name}.pt2"
                path.parent.mkdir(parents=True, exist_ok=True)
                torch.export.save(torch.export.export(stage, args), str(path))
                entry["files"]["torch"] = {
                    "path": str(path.relative_to(out)),
                    "sha256": _sha256(path),
                }
            if "onnx" in formats:
                path = out / "onnx" / f"{info.name}.onnx"
                path.parent.mkdir(parents=True, exist_ok=True)
                torch.onnx.export(
                    stage,
                    args,
                    str(path),
                    input_names=in_names,
                    output_names=out_names,
                    dynamo=True,
                    external_data=False,
                    verbose=False,
                )
                entry["files"]["onnx"] = {
                    "path": str(path.relative_to(out)),
                    "sha256": _sha256(path),
                }
        entries.append(entry)
    manifest = {
        "format": FORMAT,
        "formats": list(formats),
        "max_neighbours": int(max_neighbours),
        "window": 2 * model.half + 1,
        "in_channels": model.in_channels,
        "n_actions": model.n_actions,
        "grid": model.grid,
        "gnn_features": model.gnn_features,
        "k_hops": [int(layer.K) for layer in model.gnn],
        "message_rounds": len(infos) - 1,
        "message_floats": [i.out_message for i in infos if i.out_message],
        "message_bytes_per_decision": message_bytes(infos),
        "conventions": {
            "window": "the robot's local map as an egocentric W x W window (float 0/1 targets "
            "inside its plus-shaped footprint union, zero off the grid), see d2coplan.world.windows",
            "pos": "the robot's (row, col) cell as float",
            "messages": "neighbours' messages of the previous round, rows in any fixed order, "
            "padded to max_neighbours",
            "s_row": "S_ij of those neighbours (graph shift operator row; lambda_max is given)",
            "mask": "true for real rows; padded rows are ignored",
        },
        "stages": entries,
        "extra": dict(extra or {}),
    }
    out.mkdir(parents=True, exist_ok=True)
    path = out / MANIFEST
    atomic_write_text(json.dumps(manifest, indent=2) + "\n", path)
    return path
