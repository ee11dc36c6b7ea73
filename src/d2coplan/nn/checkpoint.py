"""The one checkpoint format: atomic, checksummed, and never able to run code.

A file holds ``{"format", "sha256", "payload"}`` where ``payload`` is the ``torch.save`` bytes of
``{"kind", "spec", "state", "extra"}``: ``kind`` says what it is (``planner``, ``dmp``,
``train_state``...), ``spec`` how to rebuild the module (plain data; targets are resolved only by
:func:`~d2coplan.nn.specs.resolve_target`), ``state`` its tensors (a ``state_dict`` or a trainer's
state) and ``extra`` plain metadata (world, metrics). Both layers load with ``weights_only=True``,
and the payload is only unpickled once its SHA-256 matches, so a flipped bit or a truncated file
gives one clear :class:`CheckpointError` naming the file.
"""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..files import atomic_save
from ..memory import check_widths
from .model import D2CoPlan

FORMAT = "d2coplan-checkpoint-v2"


class CheckpointError(ValueError):
    """A file that is not a valid, intact d2coplan checkpoint of the expected kind."""


def write_checkpoint(
    path: str | os.PathLike,
    kind: str,
    state: dict[str, Any],
    spec: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write one checkpoint atomically (temp file, fsync, rename) with the SHA-256 of its payload."""
    path = Path(path)
    buf = io.BytesIO()
    torch.save({"kind": kind, "spec": spec, "state": state, "extra": dict(extra or {})}, buf)
    payload = buf.getvalue()
    digest = hashlib.sha256(payload).hexdigest()
    atomic_save({"format": FORMAT, "sha256": digest, "payload": bytearray(payload)}, path)
    return path


def read_checkpoint(
    path: str | os.PathLike, kind: str | None = None, map_location: str | torch.device = "cpu"
) -> dict[str, Any]:
    """``{"kind", "spec", "state", "extra"}`` of an intact checkpoint (of ``kind`` when given)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist (or is not a file)")
    try:
        outer = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise CheckpointError(
            f"checkpoint {path} is not a readable d2coplan checkpoint (truncated, corrupted or "
            f"another kind of file): {type(err).__name__}"
        ) from None
    if not isinstance(outer, dict) or outer.get("format") != FORMAT:
        found = outer.get("format") if isinstance(outer, dict) else type(outer).__name__
        raise CheckpointError(
            f"{path} is not a d2coplan checkpoint of format {FORMAT!r} (found {found!r}; files of "
            "older d2coplan versions are not loaded: retrain, or load the state_dict yourself)"
        )
    payload = outer.get("payload")
    if not isinstance(payload, bytes | bytearray) or (
        hashlib.sha256(payload).hexdigest() != outer.get("sha256")
    ):
        raise CheckpointError(f"checkpoint {path} is corrupted: its SHA-256 does not match")
    try:
        inner = torch.load(io.BytesIO(bytes(payload)), map_location=map_location, weights_only=True)
    except Exception as err:  # only reachable with a forged checksum
        raise CheckpointError(f"checkpoint {path} payload is unreadable: {err}") from None
    if kind is not None and inner.get("kind") != kind:
        raise CheckpointError(
            f"checkpoint {path} holds a {inner.get('kind')!r}, expected a {kind!r} checkpoint"
        )
    return inner


def save_checkpoint(path: str | os.PathLike, model: D2CoPlan, extra: dict | None = None) -> Path:
    """Write a planner: its :attr:`~d2coplan.nn.D2CoPlan.spec`, ``state_dict`` and ``extra``."""
    if model.spec is None:
        raise ValueError("this D2CoPlan was built from a module instance; build it from factories")
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    return write_checkpoint(path, "planner", state, model.spec, extra)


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
                f"{source} but {list(v.shape)} in the model (trained with another spec, e.g. "
                "another grid?)"
            )
    model.load_state_dict(state_dict, strict=True)


def _check_spec_widths(spec: Any, state: Any, path: Any) -> None:
    """Refuse a spec whose graph-layer widths its own weights (or this machine) cannot hold."""

    feats = spec.get("gnn_features") if isinstance(spec, dict) else None
    if not isinstance(feats, list | tuple) or not all(
        isinstance(f, int) and not isinstance(f, bool) for f in feats
    ):
        return  # from_spec names what is wrong with it
    have = sum(t.numel() for t in state.values()) if isinstance(state, dict) else None
    check_widths(feats, f"gnn_features of the spec in checkpoint {path}", have=have)


def load_model(
    path: str | os.PathLike,
    map_location: str | torch.device = "cpu",
    trusted_modules: Iterable[str] = (),
) -> tuple[D2CoPlan, dict]:
    """Rebuild the ``D2CoPlan`` a checkpoint was saved from: ``(model in eval mode, extra)``.

    ``trusted_modules`` names the modules of your own components (e.g. ``["my_layer"]``) that the
    checkpoint's spec may use; nothing else outside the library and PyG's convs is ever imported.
    """
    ck = read_checkpoint(path, "planner", map_location)
    _check_spec_widths(ck["spec"], ck["state"], path)  # before the spec's layers are allocated
    model = D2CoPlan.from_spec(ck["spec"], trusted_modules=trusted_modules)
    load_state_dict_checked(model, ck["state"], source=f"checkpoint {path}")
    return model.eval(), ck["extra"]
