"""Write the per-robot programs of a D2CoPlan as ONNX and ``torch.export`` files plus a manifest.

``<out>/manifest.json`` names every stage, its inputs and outputs (name, shape, dtype), its files
and the message sizes, and records the world and the checkpoint's SHA-256 (``extra``);
``<out>/torch/<stage>.pt2`` are ``torch.export`` programs, ``<out>/onnx/<stage>.onnx`` ONNX models
(weights inside the file), and ``<out>/robot.py`` the runtime a robot runs them with (numpy +
onnxruntime, :mod:`d2coplan.deploy.robot`). Neighbour inputs are padded to a fixed
``max_neighbours`` with a mask (see :mod:`d2coplan.deploy.programs`).

Why these formats: ``torch.export`` is the torch-native one because TorchScript is deprecated in
torch 2.x, and the ONNX exporter of torch 2.13 itself goes through ``torch.export``: both files come
from the same traced graph. ONNX runs without torch (onnxruntime), which is what a robot's computer
would carry. Fixed shapes (padding + mask) rather than a dynamic neighbour axis: an isolated robot
has zero neighbours, and ``torch.export`` specialises sizes 0 and 1, so a fixed ``D`` is the shape
that exports cleanly and runs every team.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import shutil
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from ..files import atomic_write_text
from ..nn.model import D2CoPlan
from .config import MAX_NEIGHBOURS
from .programs import ExportError, example_inputs, message_bytes, robot_stages
from .robot import FORMAT, FORMATS, MANIFEST, MAX_NEIGHBOURS_LIMIT, MESSAGE_DTYPES, sha256

RUNTIME_FILE = "robot.py"


def stage_io(info: Any) -> tuple[list[str], list[str]]:
    """Input and output names of one stage."""
    outputs = ["logits", "action"] if info.final else ["next_state", "message"]
    return list(info.inputs), outputs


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
            f"exporting ONNX needs {missing}: pip install 'd2coplan[deploy]' (or pass formats=[torch])"
        )


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0] if text else ''}"


def export_planner(
    model: D2CoPlan,
    out: str | os.PathLike,
    max_neighbours: int = MAX_NEIGHBOURS,
    formats: Iterable[str] = FORMATS,
    extra: dict[str, Any] | None = None,
    message_dtype: str = "float32",
) -> Path:
    """Write ``model``'s per-robot programs into ``out``; returns the manifest's path.

    Raises :class:`~d2coplan.deploy.programs.ExportError` (one line naming the part or the stage)
    when the planner cannot be exported, ``ValueError`` for arguments out of range.
    ``message_dtype`` (float32, float16, int8 with a per-message scale) is how the runtime sends
    messages (:func:`~d2coplan.deploy.robot.transmit`); the programs compute in float32.
    """
    if message_dtype not in MESSAGE_DTYPES:
        raise ValueError(f"message_dtype={message_dtype!r} is unknown; allowed: {MESSAGE_DTYPES}")
    formats = tuple(formats)
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ValueError(
            f"formats={list(formats)} is invalid; allowed: a non-empty subset of {FORMATS}"
        )
    d = max_neighbours
    if isinstance(d, bool) or not isinstance(d, int) or not 1 <= d <= MAX_NEIGHBOURS_LIMIT:
        raise ValueError(f"max_neighbours={d} is out of range; allowed: 1..{MAX_NEIGHBOURS_LIMIT}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out={out} is a file; allowed: a folder (new or existing)")
    if "onnx" in formats:
        _require_onnx()
    model = model.eval()
    stages, infos = robot_stages(model, d)
    entries = []
    for stage, info in zip(stages, infos, strict=True):
        args = example_inputs(model, info, d)
        in_names, out_names = stage_io(info)
        with torch.no_grad():
            outs = stage(*args)
        entry: dict[str, Any] = {
            **{k: v for k, v in asdict(info).items() if k != "inputs"},
            "inputs": _describe(in_names, args),
            "outputs": _describe(out_names, outs),
            "files": {},
        }
        for fmt in formats:
            sub = "torch" if fmt == "torch" else "onnx"
            path = out / sub / f"{info.name}.{'pt2' if fmt == 'torch' else 'onnx'}"
            path.parent.mkdir(parents=True, exist_ok=True)
            try:
                with _quiet(), torch.no_grad():
                    if fmt == "torch":
                        torch.export.save(torch.export.export(stage, args), str(path))
                    else:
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
            except Exception as err:  # the exporters raise many kinds; one line names the stage
                parts = ", ".join(sorted({type(m).__name__ for m in stage.layers.values()})) or "-"
                raise ExportError(
                    f"stage {info.name} (layers: {parts}) cannot be exported as {fmt}: "
                    f"{_first_line(err)}"
                ) from None
            entry["files"][fmt] = {"path": path.relative_to(out).as_posix(), "sha256": sha256(path)}
        entries.append(entry)
    manifest = {
        "format": FORMAT,
        "formats": list(formats),
        "max_neighbours": d,
        "window": 2 * model.half + 1,
        "in_channels": model.in_channels,
        "n_actions": model.n_actions,
        "grid": model.grid,
        "gnn_features": model.gnn_features,
        "layers": [type(layer).__name__ for layer in model.gnn],
        "encoder": type(model.encoder).__name__,
        "message_rounds": len(infos) - 1,
        "message_floats": [i.out_message for i in infos if i.out_message],
        "message_dtype": message_dtype,
        # payload bytes in message_dtype; with_ids adds the sender's int16 id to every round, the
        # way DG's message (packed window bits, int16 cell and id) is counted
        "message_bytes_per_decision": message_bytes(infos, message_dtype),
        "message_bytes_per_decision_with_ids": message_bytes(infos, message_dtype, header=2),
        "conventions": {
            "window": "the robot's local map as an egocentric W x W window (float 0/1 targets "
            "inside its plus-shaped footprint union, zero off the grid), see d2coplan.world.windows",
            "pos": "the robot's (row, col) cell as float",
            "messages": "neighbours' messages of the previous round, padded to max_neighbours, "
            "rows in the same neighbour order in every round",
            "s_row": "S_ij of those neighbours (graph shift operator row; lambda_max is given)",
            "mask": "true for real rows; padded rows are ignored",
            "runtime": f"{RUNTIME_FILE}: python {RUNTIME_FILE} check <folder> <team.npz> "
            "(numpy + onnxruntime only)",
        },
        "stages": entries,
        "extra": dict(extra or {}),
    }
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(Path(__file__).with_name("robot.py"), out / RUNTIME_FILE)
    path = out / MANIFEST
    atomic_write_text(json.dumps(manifest, indent=2) + "\n", path)
    return path
