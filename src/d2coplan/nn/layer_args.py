"""Fitting the layer group's options to any graph layer class (a ``torch_geometric.nn`` conv or a
user's own ``MessagePassing``), so that ``planner.gnn.layer._target_=<class>`` works from any
layer option.

A layer option's keys are of two kinds:

* the library's own names, shared by the options: ``edge_dim`` (the width of the edge features)
  and ``hidden`` (a message / MLP width). ``edge_dim`` goes to a class whose constructor takes
  ``edge_dim`` and whose ``forward`` takes ``edge_attr``, set to the width of the edge features
  that ``planner.gnn.edges`` gives (a different configured value is an error); ``hidden`` goes to a
  class that takes it, builds the default ``nn`` below, and is not passed otherwise;
* the class's own arguments (``aggr``, ``heads``, ``normalize``...): passed when the constructor
  takes them (by name, or through ``**kwargs`` into ``MessagePassing``), an error otherwise.

Convs built around a module argument get a default one: ``GINConv``/``GINEConv``/``EdgeConv``
without ``nn`` get ``Linear(in, hidden) -> ReLU -> Linear(hidden, out)`` (``hidden`` defaults to
``out_channels``; ``EdgeConv``'s MLP reads ``2 * in`` features). The MLP is rebuilt from the
stored ``hidden`` when a checkpoint is loaded, so specs stay plain data.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Mapping
from typing import Any

from torch import nn
from torch_geometric.nn import EdgeConv, GINConv, GINEConv, MessagePassing

from .offset_conv import OffsetConv

LIBRARY_NAMES = ("edge_dim", "hidden")
"""Keys shared by the layer options, passed only to classes that use them."""

DEFAULT_NN_INPUT: dict[type, int] = {GINConv: 1, GINEConv: 1, EdgeConv: 2}
"""Convs that get a default ``nn`` MLP, and its input width in multiples of ``in_channels``."""

NEEDS_EDGE_ATTR: tuple[type, ...] = (OffsetConv, GINEConv)
"""Layers that cannot run without edge features (``planner/gnn/edges=none``)."""

_MESSAGE_PASSING_ARGS = frozenset(inspect.signature(MessagePassing.__init__).parameters) - {
    "self",
    "kwargs",
}


def _params(fn: Callable) -> dict[str, inspect.Parameter]:
    try:
        return dict(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        return {}


def accepted(cls: type) -> set[str]:
    """Keyword arguments ``cls``'s constructor takes (``MessagePassing``'s too through ``**kwargs``)."""
    params = _params(cls)
    names = {n for n, p in params.items() if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
    if any(p.kind is p.VAR_KEYWORD for p in params.values()) and issubclass(cls, MessagePassing):
        names |= _MESSAGE_PASSING_ARGS
    return names


def takes_edge_attr(cls: type) -> bool:
    """Whether ``cls.forward`` takes ``edge_attr``."""
    return "edge_attr" in _params(getattr(cls, "forward", None))


def default_nn(cls: type) -> bool:
    """Whether ``cls`` is built around an ``nn`` module that D2CoPlan supplies (see the module doc)."""
    return any(issubclass(cls, c) for c in DEFAULT_NN_INPUT) and "in_channels" not in _params(cls)


def layer_kwargs(
    cls: type, options: Mapping[str, Any], edge_dim: int | None, where: str = "planner.gnn.layer"
) -> dict[str, Any]:
    """The keyword arguments of ``cls`` from a layer option's ``options`` (``_target_`` and
    ``_partial_`` excluded), for edge features of width ``edge_dim`` (``None``: no edge features).

    Raises ``ValueError`` naming a key that ``cls`` cannot take, an ``edge_dim`` that disagrees
    with the edge features, or a class that D2CoPlan cannot call as ``layer(in, out)``.
    """
    name = cls.__name__
    params = _params(cls)
    names = accepted(cls)
    needs_nn = default_nn(cls)
    if not needs_nn and not {"in_channels", "out_channels"} <= set(params):
        raise ValueError(
            f"{where}._target_: {name}{inspect.signature(cls)} cannot be built as "
            "layer(in_channels, out_channels); D2CoPlan builds such layers and a default nn MLP for "
            f"{sorted(c.__name__ for c in DEFAULT_NN_INPUT)}; wrap others in your own class"
        )
    if edge_dim is None and issubclass(cls, NEEDS_EDGE_ATTR):
        raise ValueError(
            f"{where}: {name} needs edge features, but planner/gnn/edges=none gives none; use "
            "planner/gnn/edges=pair_overlaps or a layer without edge_attr (graph_filter, gcn, sage, "
            "tag, gat)"
        )
    wants_edges = edge_dim is not None and "edge_dim" in names and takes_edge_attr(cls)
    out: dict[str, Any] = {}
    for key, value in options.items():
        if key in ("_target_", "_partial_"):
            continue
        if key == "edge_dim":
            if wants_edges:
                if value is not None and int(value) != edge_dim:
                    raise ValueError(
                        f"{where}.edge_dim={value}, but planner.gnn.edges gives {edge_dim} features "
                        f"per edge; set {where}.edge_dim={edge_dim} (or leave it to the edges)"
                    )
                out[key] = edge_dim
        elif key == "hidden" and needs_nn and key not in names:
            out[key] = value  # D2CoPlan builds the default nn with this width
        elif key in names:
            out[key] = value
        elif key not in LIBRARY_NAMES:
            raise ValueError(
                f"{where}.{key}: {name} takes no argument {key!r}; it takes "
                f"{sorted(names - {'in_channels', 'out_channels', 'nn', 'K'})}"
            )
    if wants_edges and "edge_dim" not in out:
        out["edge_dim"] = edge_dim
    return out


def build_layer(
    factory: Callable[..., MessagePassing], in_channels: int, out_channels: int, **kw: Any
) -> MessagePassing:
    """``factory(in_channels, out_channels, **kw)``, or for a conv built around ``nn`` (see the
    module doc) ``factory(nn=MLP, **kw)`` with the MLP's width taken from a bound ``hidden``."""
    cls, bound = factory, {}
    while isinstance(cls, functools.partial):
        bound = {**cls.keywords, **bound}
        cls = cls.func
    if not isinstance(cls, type) or not default_nn(cls) or "nn" in bound:
        return factory(in_channels, out_channels, **kw)
    hidden = int(bound.pop("hidden", None) or out_channels)
    width = DEFAULT_NN_INPUT[next(c for c in DEFAULT_NN_INPUT if issubclass(cls, c))] * in_channels
    mlp = nn.Sequential(nn.Linear(width, hidden), nn.ReLU(), nn.Linear(hidden, out_channels))
    return cls(nn=mlp, **bound, **kw)
