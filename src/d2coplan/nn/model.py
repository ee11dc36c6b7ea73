"""D2CoPlan: map encoder (CNN) -> graph layers over the communication graph -> action head."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from torch_geometric.nn.dense.linear import Linear as PygLinear

from .dropout import dropout as fast_dropout
from .encoder import CropMapEncoder, MapEncoder
from .graph_filter import GraphFilter
from .head import ActionHead
from .layers import LayerFactory, accepts, build_layer, layer_spec

ENCODERS = ("full", "crop")


class D2CoPlan(nn.Module):
    """The paper's planner network: ``batch (x [n, C, G, G], edge_index, edge_weight, pos) -> [n, A]``.

    ``layer`` is a factory ``layer(in_channels, out_channels, **kw) -> MessagePassing`` (a class, a
    ``functools.partial``, Hydra's ``_partial_: true``, or an import path string); default
    :class:`GraphFilter`. ``K=k_hops`` is passed only to layers that take ``K`` and ``edge_weight``
    only to layers whose ``forward`` takes it. ``sparse_first_conv`` lets the full encoder run its
    first block on the robot's window only (exact; maps must be zero outside the window).
    """

    def __init__(
        self,
        grid: int = 100,
        in_channels: int = 1,
        n_actions: int = 5,
        encoder: str = "full",
        encoder_channels: Sequence[int] = (4, 8, 16),
        kernel_size: int = 3,
        encoder_dropout: float = 0.2,
        gnn_features: Sequence[int] = (512, 128),
        k_hops: int = 1,
        layer: LayerFactory | str | dict | None = None,
        head_hidden: Sequence[int] = (),
        dropout: float = 0.2,
        step: int = 20,
        sensing_range: int = 6,
        sparse_first_conv: bool = True,
    ) -> None:
        super().__init__()
        if encoder not in ENCODERS:
            raise ValueError(f"encoder={encoder!r} is unknown; allowed: {ENCODERS}")
        self.model_kwargs: dict[str, Any] = {
            "grid": grid,
            "in_channels": in_channels,
            "n_actions": n_actions,
            "encoder": encoder,
            "encoder_channels": [int(c) for c in encoder_channels],
            "kernel_size": kernel_size,
            "encoder_dropout": float(encoder_dropout),
            "gnn_features": [int(f) for f in gnn_features],
            "k_hops": k_hops,
            "layer": layer_spec(layer),
            "head_hidden": [int(h) for h in head_hidden],
            "dropout": float(dropout),
            "step": step,
            "sensing_range": sensing_range,
            "sparse_first_conv": bool(sparse_first_conv),
        }
        self.grid, self.n_actions, self.dropout = grid, n_actions, float(dropout)
        self.encoder: nn.Module
        if encoder == "full":
            window = step + sensing_range if sparse_first_conv else None
            self.encoder = MapEncoder(
                in_channels, encoder_channels, kernel_size, encoder_dropout, grid, window=window
            )
        else:
            self.encoder = CropMapEncoder(
                in_channels,
                encoder_channels,
                kernel_size,
                encoder_dropout,
                grid,
                step,
                sensing_range,
            )
        sizes = (self.encoder.out_features, *(int(f) for f in gnn_features))
        self.gnn = nn.ModuleList(
            build_layer(GraphFilter if layer is None else layer, sizes[i], sizes[i + 1], k_hops)
            for i in range(len(sizes) - 1)
        )
        self._takes_weight = [accepts(g.forward, "edge_weight") for g in self.gnn]
        self._widths = sizes[1:]
        self.head = ActionHead(sizes[-1], n_actions, head_hidden)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Xavier-normal conv/linear weights and zero biases (SPEC); other layers keep their own init."""
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.Linear, PygLinear)):
                if isinstance(m.weight, nn.parameter.UninitializedParameter):
                    continue
                nn.init.xavier_normal_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, GraphFilter):
                m.reset_parameters()

    def features(self, batch: Any) -> torch.Tensor:
        """Node features after the GNN (before dropout and head): ``[n, gnn_features[-1]]``."""
        pos = getattr(batch, "pos", None)
        if pos is None and isinstance(self.encoder, CropMapEncoder):
            raise ValueError("the crop encoder needs batch.pos [n, 2] (robot cells)")
        h = self.encoder(batch.x, pos)
        edge_index = batch.edge_index
        edge_weight = getattr(batch, "edge_weight", None)
        for layer, takes_weight, width in zip(
            self.gnn, self._takes_weight, self._widths, strict=True
        ):
            h = layer(h, edge_index, edge_weight) if takes_weight else layer(h, edge_index)
            if h.shape[-1] != width:
                raise ValueError(
                    f"graph layer {layer} returned {h.shape[-1]} features, expected "
                    f"out_channels={width}; layers must output exactly out_channels (for GATConv "
                    "with heads > 1 set concat=False)"
                )
            h = F.relu(h)
        return h

    def forward(self, batch: Any) -> torch.Tensor:
        """Action logits ``[n, A]`` for every robot of a batch (``x``, ``edge_index``, ``pos``...)."""
        h = fast_dropout(self.features(batch), self.dropout, self.training)
        return self.head(h)
