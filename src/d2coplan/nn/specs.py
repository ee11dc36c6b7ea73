"""Component specs: a factory as a plain ``{"_target_": path, **kwargs}`` dict, and the safe way back.

A checkpoint stores each part of the network (encoder, graph layer, head) as such a spec. Loading a
spec is the one place where a file names code, so :func:`resolve_target` follows one rule: a target
resolves only

* among the library's own registered classes (:data:`REGISTERED`),
* to a conv class exported by ``torch_geometric.nn`` (looked up by name, nothing imported), or
* inside a module the user names explicitly when loading (``trusted_modules``, for a user's layer),

and the class must subclass its kind's base (``MessagePassing`` for graph layers, ``nn.Module`` for
encoders and heads) before anything is called. A file alone can never make the library import or
call something it names.
"""

from __future__ import annotations

import functools
import importlib
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from torch import nn
from torch_geometric.nn import MessagePassing

KINDS: dict[str, type] = {
    "encoder": nn.Module,
    "layer": MessagePassing,
    "head": nn.Module,
    "edges": nn.Module,
}
"""Each component kind and the base class its targets must subclass."""

REGISTERED: dict[str, dict[str, type]] = {kind: {} for kind in KINDS}
"""``kind -> {import path: class}`` of the library's own components (filled by :func:`register`)."""


class UnsafeTargetError(ValueError):
    """A spec names a target outside what may be loaded (see the module docstring)."""


def import_path(obj: Any) -> str:
    """``module.QualName`` of a class or function."""
    return f"{obj.__module__}.{obj.__qualname__}"


def register(kind: str, cls: type, *aliases: str) -> type:
    """Make ``cls`` loadable as a ``kind`` component under its import path (and ``aliases``)."""
    if kind not in KINDS:
        raise ValueError(f"kind={kind!r} is unknown; allowed: {sorted(KINDS)}")
    if not issubclass(cls, KINDS[kind]):
        raise TypeError(f"{cls} must subclass {KINDS[kind].__name__} to be a {kind}")
    for name in (import_path(cls), *aliases):
        REGISTERED[kind][name] = cls
    return cls


def plain_data(value: Any) -> Any:
    """Mappings and sequences (config containers, tuples) to plain dicts and lists, recursively:
    what a checkpoint may hold."""
    if isinstance(value, str | bytes):
        return value
    if isinstance(value, Mapping):
        return {str(k): plain_data(v) for k, v in value.items()}
    if isinstance(value, Sequence):
        return [plain_data(v) for v in value]
    return value


def to_spec(factory: Callable[..., Any] | type) -> dict[str, Any]:
    """``{"_target_": import path, **bound keyword arguments}`` of a class or keyword-only partial."""
    kwargs: dict[str, Any] = {}
    f = factory
    while isinstance(f, functools.partial):
        if f.args:
            raise ValueError(f"{factory!r}: component partials may bind keyword arguments only")
        kwargs = {**{k: plain_data(v) for k, v in f.keywords.items()}, **kwargs}
        f = f.func
    if not isinstance(f, type):
        raise TypeError(f"{factory!r} is not a class or a partial of one; cannot store it")
    return {"_target_": import_path(f), **kwargs}


def _check_value(value: Any, where: str) -> None:
    """Spec arguments are plain data: numbers, strings, bools, None, lists and dicts of them."""
    if value is None or isinstance(value, bool | int | str):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise UnsafeTargetError(f"{where}={value} is not finite")
        return
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_value(v, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        if "_target_" in value:
            raise UnsafeTargetError(f"{where} holds a nested _target_, which is never resolved")
        for k, v in value.items():
            _check_value(v, f"{where}.{k}")
        return
    raise UnsafeTargetError(f"{where} holds a {type(value).__name__}; only plain data is allowed")


def _pyg_conv(name: str) -> type | None:
    """A conv class exported by ``torch_geometric.nn`` (by name; nothing is imported)."""
    import torch_geometric.nn as pyg_nn
    import torch_geometric.nn.conv as pyg_conv

    if name not in getattr(pyg_conv, "__all__", ()):
        return None
    return getattr(pyg_nn, name, None)


def resolve_target(path: str, kind: str, trusted_modules: Iterable[str] = ()) -> type:
    """The class a spec's ``_target_`` names, by the rule of this module, checked against ``kind``."""
    if kind not in KINDS:
        raise ValueError(f"kind={kind!r} is unknown; allowed: {sorted(KINDS)}")
    if not isinstance(path, str):
        raise UnsafeTargetError(f"{kind} _target_ must be a string, got {type(path).__name__}")
    cls: Any = REGISTERED[kind].get(path)
    if cls is None and kind == "layer" and path.startswith("torch_geometric.nn."):
        name = path.rsplit(".", 1)[-1]
        conv = _pyg_conv(name)
        short = (f"torch_geometric.nn.{name}", f"torch_geometric.nn.conv.{name}")
        if conv is not None and (path in short or import_path(conv) == path):
            cls = conv
    if cls is None:
        module, _, name = path.rpartition(".")
        trusted = set(trusted_modules)
        if module in trusted and name.isidentifier():
            cls = getattr(importlib.import_module(module), name, None)
            if cls is None:
                raise UnsafeTargetError(f"module {module!r} has no {name!r}")
        else:
            allowed = sorted(REGISTERED[kind])
            hint = " or a torch_geometric.nn conv class" if kind == "layer" else ""
            raise UnsafeTargetError(
                f"{kind} target {path!r} is not loadable: allowed are the registered {kind}s "
                f"{allowed}{hint}; for your own class name its module when loading "
                f"(trusted_modules=[{module!r}])"
            )
    if not isinstance(cls, type) or not issubclass(cls, KINDS[kind]):
        raise UnsafeTargetError(f"{kind} target {path!r} is not a {KINDS[kind].__name__} subclass")
    return cls


def from_spec(
    spec: dict[str, Any] | str, kind: str, trusted_modules: Iterable[str] = ()
) -> functools.partial:
    """A checked ``partial(cls, **kwargs)`` from a spec (a bare string is a target without kwargs)."""
    if isinstance(spec, str):
        spec = {"_target_": spec}
    if not isinstance(spec, dict):
        raise UnsafeTargetError(f"{kind} spec must be a dict, got {type(spec).__name__}")
    kwargs = {k: v for k, v in spec.items() if k not in ("_target_", "_partial_")}
    for k, v in kwargs.items():
        if not k.isidentifier():
            raise UnsafeTargetError(f"{kind} argument name {k!r} is not an identifier")
        _check_value(v, f"{kind}.{k}")
    cls = resolve_target(spec.get("_target_"), kind, trusted_modules)  # type: ignore[arg-type]
    return functools.partial(cls, **kwargs)
