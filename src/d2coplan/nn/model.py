"""D2CoPlan: a composition of an encoder, message-passing layers and an action head.

``D2CoPlan(encoder=..., layer=..., head=...)`` takes each part as a factory (a class, a
keyword-only ``functools.partial``, Hydra's ``_partial_: true``, or a stored spec dict) and builds
it with the sizes known only at build time:

* encoder: ``encoder(in_channels=, grid=, step=, sensing_range=) -> nn.Module`` with ``out_features``
  and ``forward(windows [n, C, W, W], pos [n, 2]) -> [n, F]``;
* layer: ``layer(in_channels, out_channels[, K=k_hops]) -> MessagePassing``, called as
  ``layer(x, edge_index[, edge_weight][, edge_attr])`` by what its ``forward`` takes;
* head: ``head(in_features, n_actions) -> nn.Module``;
* edges (optional): ``edges(step=, sensing_range=, comm_range=) -> nn.Module`` with
  ``out_features`` and ``forward(windows, pos, edge_index) -> edge_attr [E, D]`` (e.g. the
  neighbour's offset and the exact footprint overlaps, :class:`~d2coplan.nn.counts.PairOverlaps`),
  computed once per forward for the layers whose ``forward`` takes ``edge_attr``. ``None`` gives
  such layers the neighbour's offset and distance (``PairOverlaps(overlaps=False)``); ``False``
  gives no edge features at all (``planner/gnn/edges=none``).

A conv built around an ``nn`` module (``GINEConv``...) without one gets a default MLP
(:func:`~d2coplan.nn.layer_args.build_layer`).

The old keyword form (``encoder="full" | "crop"``, ``encoder_channels=``, ``head_hidden=``...) keeps
working: it is translated into the same partials.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from torch_geometric.nn.dense.linear import Linear as PygLinear

from .counts import CountEncoder, PairOverlaps
from .dropout import dropout as fast_dropout
from .encoder import CropMapEncoder, FullMapEncoder, node_windows
from .graph_filter import GraphFilter
from .greedy_conv import GreedyConv
from .head import ActionHead
from .layer_args import build_layer
from .lossy import lossy_layer, split_rounds
from .offset_conv import OffsetConv
from .specs import from_spec, plain_data, register, to_spec

ENCODERS = {"full": FullMapEncoder, "crop": CropMapEncoder, "counts": CountEncoder}
"""The shipped encoders by their short names (``planner/encoder/<name>.yaml``)."""

register("encoder", FullMapEncoder, "full")
register("encoder", CropMapEncoder, "crop")
register("encoder", CountEncoder, "counts")
register("layer", GraphFilter, "d2coplan.nn.GraphFilter")
register("layer", OffsetConv)
register("layer", GreedyConv)
register("head", ActionHead)
register("edges", PairOverlaps)

Factory = Callable[..., nn.Module]


def accepts(fn: Callable, name: str) -> bool:
    """Whether ``fn``'s signature has a parameter ``name``."""
    try:
        return name in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


def _target(factory: Any) -> Any:
    while isinstance(factory, functools.partial):
        factory = factory.func
    return factory


def _factory(part: Any, kind: str, trusted: Iterable[str]) -> Factory:
    """A factory from a class, a partial, or a spec dict / import-path string (checked)."""
    if isinstance(part, str):
        return from_spec(part, kind, trusted)
    if isinstance(part, Mapping):  # a spec dict, or a config node of one
        return from_spec(plain_data(part), kind, trusted)
    if callable(part):
        return part
    raise TypeError(f"{kind} must be a class, a partial or a spec dict, got {type(part).__name__}")


class D2CoPlan(nn.Module):
    """The paper's planner network: ``batch (local_window | x, pos, edge_index, edge_weight) -> [n, A]``.

    A batch carries each robot's egocentric window ``local_window [n, C, W, W]`` (from
    :func:`~d2coplan.data.scenes_to_batch`) or full maps ``x [n, C, G, G]`` that are zero outside the
    window (cropped here), robot cells ``pos [n, 2]`` and the graph shift operator as
    ``edge_index``/``edge_weight`` (optionally ``edge_attr`` for layers that take it).
    """

    def __init__(
        self,
        grid: int = 100,
        in_channels: int = 1,
        n_actions: int = 5,
        encoder: str | Factory | dict | nn.Module = "full",
        encoder_channels: Sequence[int] = (4, 8, 16),
        kernel_size: int = 3,
        encoder_dropout: float = 0.2,
        gnn_features: Sequence[int] = (512, 128),
        k_hops: int = 1,
        layer: Factory | str | dict | None = None,
        head_hidden: Sequence[int] = (),
        dropout: float = 0.2,
        step: int = 20,
        sensing_range: int = 6,
        sparse_first_conv: bool = True,
        head: Factory | dict | None = None,
        trusted_modules: Iterable[str] = (),
        edges: Factory | dict | bool | None = None,
        comm_range: float = 20.0,
    ) -> None:
        super().__init__()
        trusted = tuple(trusted_modules)
        if isinstance(encoder, str) and encoder in ENCODERS:
            kw = {"channels": [int(c) for c in encoder_channels], "kernel_size": int(kernel_size)}
            kw["dropout"] = float(encoder_dropout)
            if encoder == "full":
                kw["sparse_first_conv"] = bool(sparse_first_conv)
            encoder = functools.partial(ENCODERS[encoder], **kw)
        elif isinstance(encoder, str) and "." not in encoder:
            raise ValueError(f"encoder={encoder!r} is unknown; allowed: {sorted(ENCODERS)}")
        if head is None:
            head = functools.partial(ActionHead, hidden=[int(h) for h in head_hidden])
        self.grid, self.n_actions, self.dropout = int(grid), int(n_actions), float(dropout)
        self.half = int(step) + int(sensing_range)
        self.in_channels = int(in_channels)
        self.gnn_features = [int(f) for f in gnn_features]
        self.k_hops = int(k_hops)
        self.comm_range = float(comm_range)
        world = {"grid": self.grid, "step": int(step), "sensing_range": int(sensing_range)}
        if isinstance(encoder, nn.Module):
            self.encoder, enc_spec = encoder, None
        else:
            enc = _factory(encoder, "encoder", trusted)
            self.encoder, enc_spec = enc(in_channels=self.in_channels, **world), to_spec(enc)
        lay = _factory(GraphFilter if layer is None else layer, "layer", trusted)
        hd = _factory(head, "head", trusted)
        sizes = (int(self.encoder.out_features), *self.gnn_features)
        takes_k = accepts(_target(lay), "K") and "K" not in getattr(lay, "keywords", {})
        kk = {"K": self.k_hops} if takes_k else {}
        self.gnn = nn.ModuleList(
            build_layer(lay, sizes[i], sizes[i + 1], **kk) for i in range(len(sizes) - 1)
        )
        self._takes = [
            (accepts(g.forward, "edge_weight"), accepts(g.forward, "edge_attr")) for g in self.gnn
        ]
        self.edges: nn.Module | None = None
        self.edge_features = edges is not False  # False: none at all (planner/gnn/edges=none)
        edg_spec: dict[str, Any] | bool | None = None if self.edge_features else False
        if edges is None and any(a for _, a in self._takes):
            edges = functools.partial(PairOverlaps, overlaps=False)  # offset and distance
        if edges is not None and self.edge_features:
            edg = _factory(edges, "edges", trusted)
            geo = {"step": int(step), "sensing_range": int(sensing_range)}
            self.edges, edg_spec = edg(**geo, comm_range=self.comm_range), to_spec(edg)
        self._widths = sizes[1:]
        self.head = hd(sizes[-1], self.n_actions)
        self.spec: dict[str, Any] | None = None
        if enc_spec is not None:
            self.spec = {
                **world,
                "in_channels": self.in_channels,
                "n_actions": self.n_actions,
                "gnn_features": self.gnn_features,
                "k_hops": self.k_hops,
                "dropout": self.dropout,
                "encoder": enc_spec,
                "layer": to_spec(lay),
                "head": to_spec(hd),
                "edges": edg_spec,
                "comm_range": self.comm_range,
            }
        self.reset_parameters()

    @property
    def grid_free(self) -> bool:
        """Whether the weights run on any grid (the encoder says so, e.g. the crop encoder)."""
        return bool(getattr(self.encoder, "grid_free", False))

    @classmethod
    def from_spec(cls, spec: dict[str, Any], trusted_modules: Iterable[str] = ()) -> D2CoPlan:
        """Rebuild a network from :attr:`spec` (targets resolved by :func:`~d2coplan.nn.specs.resolve_target`)."""
        keys = {"grid", "step", "sensing_range", "in_channels", "n_actions", "gnn_features"}
        keys |= {"k_hops", "dropout", "encoder", "layer", "head", "edges", "comm_range"}
        if not isinstance(spec, dict) or set(spec) != keys:
            got = sorted(spec) if isinstance(spec, dict) else type(spec).__name__
            raise ValueError(f"not a D2CoPlan spec: expected keys {sorted(keys)}, got {got}")
        return cls(**spec, trusted_modules=trusted_modules)

    def reset_parameters(self) -> None:
        """Xavier-normal conv/linear weights and zero biases (authors' code); other layers keep their own init."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d | nn.Linear | PygLinear):
                if isinstance(m.weight, nn.parameter.UninitializedParameter):
                    continue
                nn.init.xavier_normal_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, GraphFilter):
                m.reset_parameters()

    def windows(self, batch: Any) -> torch.Tensor:
        """Each robot's egocentric window ``[n, C, W, W]`` (cropped from ``batch.x`` when needed)."""
        win = getattr(batch, "local_window", None)
        if win is not None:
            return win
        return node_windows(batch.x, batch.pos, self.half)

    def features(
        self, batch: Any, edge_masks: Sequence[torch.Tensor] | None = None
    ) -> torch.Tensor:
        """Node features after the GNN (before dropout and head): ``[n, gnn_features[-1]]``.

        ``edge_masks``: one bool ``[E]`` per message round (:func:`~d2coplan.nn.lossy.message_rounds`),
        the edges whose message arrived in that round (lost messages); None: every message arrives.
        """
        pos = getattr(batch, "pos", None)
        if pos is None:
            raise ValueError("D2CoPlan needs batch.pos [n, 2] (robot cells)")
        encoded = getattr(batch, "encoded", None)  # set by fixed_inputs
        windows = self.windows(batch) if encoded is None else None
        h = self.encoder(windows, pos) if encoded is None else encoded
        edge_index = batch.edge_index
        edge_weight = getattr(batch, "edge_weight", None)
        edge_attr = getattr(batch, "edge_attr", None) if self.edge_features else None
        if edge_attr is None and self.edges is not None:
            windows = self.windows(batch) if windows is None else windows
            edge_attr = self.edges(windows, pos, edge_index)
        rounds = None if edge_masks is None else split_rounds(self, edge_masks)
        for li, (layer, (w, a), width) in enumerate(
            zip(self.gnn, self._takes, self._widths, strict=True)
        ):
            kw: dict[str, Any] = {}
            if a and edge_attr is not None:
                kw["edge_attr"] = edge_attr
            if rounds is not None:
                h = lossy_layer(
                    layer, (w, a), h, edge_index, edge_weight, kw.get("edge_attr"), rounds[li]
                )
            elif w:
                h = layer(h, edge_index, edge_weight, **kw)
            else:
                h = layer(h, edge_index, **kw)
            if h.shape[-1] != width:
                raise ValueError(
                    f"graph layer {layer} returned {h.shape[-1]} features, expected "
                    f"out_channels={width}; layers must output exactly out_channels (for GATConv "
                    "with heads > 1 set concat=False)"
                )
            h = F.relu(h)
        return h

    def _input_parts(self) -> list[nn.Module]:
        """The modules that turn a batch into the GNN's inputs: the encoder (and the edge module)."""
        return [self.encoder] + ([self.edges] if self.edges is not None else [])

    def inputs_fixed(self) -> bool:
        """Whether the encoder and the edge module hold no state (no parameters, no persistent
        buffers): their outputs then depend on the batch alone (:meth:`fixed_inputs`)."""
        return all(len(m.state_dict()) == 0 for m in self._input_parts())

    @torch.no_grad()
    def fixed_inputs(self, batch: Any) -> Any:
        """``batch`` with the stateless encoder's output ``encoded [n, F]`` and the edge features
        ``edge_attr [E, D]`` computed once (as in eval mode) and its windows dropped, so that a
        batch scored every epoch skips them; :meth:`features` then gives the same bits."""
        if not self.inputs_fixed():
            raise ValueError("fixed_inputs needs an encoder and edge module without state")
        parts = self._input_parts()
        modes = [m.training for m in parts]
        for m in parts:
            m.train(False)
        try:
            windows, pos = self.windows(batch), batch.pos
            out = batch.clone()
            out.encoded = self.encoder(windows, pos)
            if self.edges is not None and getattr(batch, "edge_attr", None) is None:
                out.edge_attr = self.edges(windows, pos, batch.edge_index)
        finally:
            for m, mode in zip(parts, modes, strict=True):
                m.train(mode)
        for key in ("local_window", "x"):
            if getattr(out, key, None) is not None:
                del out[key]
        return out

    def forward(self, batch: Any, edge_masks: Sequence[torch.Tensor] | None = None) -> torch.Tensor:
        """Action logits ``[n, A]`` for every robot of a batch (``local_window``/``x``, ``pos``...);
        ``edge_masks`` as in :meth:`features`."""
        h = fast_dropout(self.features(batch, edge_masks), self.dropout, self.training)
        return self.head(h)
