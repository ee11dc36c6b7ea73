"""Graph-layer factories: build a layer from a callable, and name it as an import path + kwargs."""

from __future__ import annotations

import functools
import importlib
import inspect
from collections.abc import Callable
from typing import Any

from torch_geometric.nn import MessagePassing

LayerFactory = Callable[..., MessagePassing]


def _plain(value: Any) -> Any:
    """OmegaConf containers (Hydra's partial kwargs) to plain Python values."""
    if type(value).__module__.startswith("omegaconf"):
        from omegaconf import OmegaConf

        return OmegaConf.to_container(value, resolve=True)
    return value


def import_path(obj: Any) -> str:
    """``module.QualName`` of a class or function."""
    return f"{obj.__module__}.{obj.__qualname__}"


def resolve(path: str) -> Any:
    """Import ``package.module.Name`` (longest importable module prefix, then attributes)."""
    parts = path.split(".")
    for cut in range(len(parts) - 1, 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for name in parts[cut:]:
                obj = getattr(obj, name)
        except AttributeError as err:
            raise ImportError(f"cannot resolve {path!r}: {err}") from None
        return obj
    raise ImportError(f"cannot import any module of {path!r} (is it on PYTHONPATH?)")


def layer_spec(layer: LayerFactory | str | dict | None) -> dict[str, Any] | None:
    """A serialisable ``{"target": import path, "kwargs": {...}}`` for a layer factory (None: default)."""
    if layer is None:
        return None
    if isinstance(layer, str):
        return {"target": layer, "kwargs": {}}
    if isinstance(layer, dict):
        return {"target": str(layer["target"]), "kwargs": dict(layer.get("kwargs", {}))}
    kwargs: dict[str, Any] = {}
    while isinstance(layer, functools.partial):
        if layer.args:
            raise ValueError("layer partials may bind keyword arguments only")
        kwargs = {**{k: _plain(v) for k, v in layer.keywords.items()}, **kwargs}
        layer = layer.func
    return {"target": import_path(layer), "kwargs": kwargs}


def layer_factory(layer: LayerFactory | str | dict | None) -> tuple[LayerFactory | None, dict]:
    """The callable and the kwargs it binds, from a factory, an import path or a spec dict."""
    if layer is None:
        return None, {}
    if isinstance(layer, (str, dict)):
        spec = layer_spec(layer)
        assert spec is not None
        return resolve(spec["target"]), spec["kwargs"]
    bound: dict = {}
    f = layer
    while isinstance(f, functools.partial):
        bound = {**f.keywords, **bound}
        f = f.func
    return layer, bound


def accepts(fn: Callable, name: str) -> bool:
    """Whether ``fn``'s signature has a parameter ``name`` (or ``**kwargs`` for constructors)."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return name in params


def build_layer(
    layer: LayerFactory | str | dict, in_channels: int, out_channels: int, k_hops: int
) -> MessagePassing:
    """``layer(in_channels, out_channels, K=k_hops)`` where the layer takes ``K`` and it is unbound."""
    factory, bound = layer_factory(layer)
    assert factory is not None
    kw = dict(bound) if isinstance(layer, (str, dict)) else {}
    target = factory
    while isinstance(target, functools.partial):
        target = target.func
    if accepts(target, "K") and "K" not in bound:
        kw["K"] = k_hops
    return factory(in_channels, out_channels, **kw)
