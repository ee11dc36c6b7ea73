"""Checkpoint format: ``{"format", "model_kwargs", "state_dict", "extra"}`` written atomically."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from torch import nn

from .model import D2CoPlan

FORMAT = "d2coplan-checkpoint-v1"


def save_checkpoint(path: str | os.PathLike, model: D2CoPlan, extra: dict | None = None) -> Path:
    """Write ``model_kwargs`` (layer as import path + kwargs), ``state_dict`` and ``extra`` to ``path``.

    Written to a temp file in the same folder, then ``os.replace``d, so a reader never sees half a
    file. ``extra`` should hold plain values (e.g. ``world_config`` as ``WorldConfig.to_dict()``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "model_kwargs": model.model_kwargs,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "extra": dict(extra or {}),
    }
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_state_dict_checked(model: nn.Module, state_dict: dict, source: str = "checkpoint") -> None:
    """``load_state_dict(strict=True)`` with an error naming the first missing/unexpected/misshaped key."""
    own = model.state_dict()
    missing = [k for k in own if k not in state_dict]
    unexpected = [k for k in state_dict if k not in own]
    if missing or unexpected:
        raise ValueError(
            f"{source} does not fit the model: missing keys {missing[:5]}, unexpected keys "
            f"{unexpected[:5]}"
        )
    for k, v in own.items():
        got = state_dict[k]
        if tuple(got.shape) != tuple(v.shape):
            raise ValueError(
                f"{source} does not fit the model: key {k!r} has shape {list(got.shape)} in the "
                f"{source} but {list(v.shape)} in the model (trained with other model_kwargs, e.g. "
                "another grid?)"
            )
    model.load_state_dict(state_dict, strict=True)


def load_model(
    path: str | os.PathLike, map_location: str | torch.device = "cpu"
) -> tuple[D2CoPlan, dict]:
    """Rebuild the ``D2CoPlan`` a checkpoint was saved from: ``(model in eval mode, extra)``."""
    payload: dict[str, Any] = torch.load(path, map_location=map_location, weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path} is not a d2coplan checkpoint (expected format {FORMAT!r})")
    model = D2CoPlan(**payload["model_kwargs"])
    load_state_dict_checked(model, payload["state_dict"], source=f"checkpoint {path}")
    return model.eval(), payload["extra"]
