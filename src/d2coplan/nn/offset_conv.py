"""An offset-aware graph layer: each message sees both robots' features and where the sender is.

``OffsetConv`` computes, for an edge ``j -> i`` with edge features ``e_ij`` (at least the offset
``(p_j - p_i) / comm_range``; :class:`~d2coplan.nn.counts.PairOverlaps` adds the distance and the
exact footprint overlaps),

    m_ij = W_2 relu(A x_i + B x_j + C e_ij + b_1)
    y_i  = W_s x_i + W_m aggr_j m_ij + b

with ``aggr`` a sum (default) or ``["sum", "max"]`` concatenated. A robot without neighbours gets
``W_s x_i + b`` (its output never depends on other robots). ``A x`` and ``B x`` are computed once
per node, so the per-edge cost is one gather-add, one ``C e`` and one ``W_2``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch_geometric.nn import MessagePassing


class OffsetConv(MessagePassing):
    """Edge-conditioned message passing: ``x [n, F_in], edge_index [2, E], edge_attr [E, D] -> [n, F_out]``.

    ``hidden`` is the message width (default ``out_channels``); ``edge_weight`` is accepted for the
    D2CoPlan layer contract and ignored (the offsets carry the geometry).
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        edge_dim: int = 2,
        hidden: int | None = None,
        aggr: str | list[str] = "sum",
        **kwargs,
    ) -> None:
        aggr_list = [aggr] if isinstance(aggr, str) else list(aggr)
        super().__init__(aggr=aggr_list if len(aggr_list) > 1 else aggr_list[0], **kwargs)
        self.in_channels, self.out_channels, self.edge_dim = in_channels, out_channels, edge_dim
        self.hidden = int(hidden or out_channels)
        self.lin_dst = nn.Linear(in_channels, self.hidden, bias=True)
        self.lin_src = nn.Linear(in_channels, self.hidden, bias=False)
        self.lin_edge = nn.Linear(edge_dim, self.hidden, bias=False)
        self.lin_msg = nn.Linear(self.hidden, self.hidden, bias=False)
        self.lin_self = nn.Linear(in_channels, out_channels, bias=True)
        self.lin_out = nn.Linear(self.hidden * len(aggr_list), out_channels, bias=False)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Xavier-normal weights, zero biases."""
        super().reset_parameters()
        for m in (self.lin_dst, self.lin_src, self.lin_edge, self.lin_msg, self.lin_self):
            nn.init.xavier_normal_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        nn.init.xavier_normal_(self.lin_out.weight)

    def forward(
        self,
        x: torch.Tensor,
        edge_index: torch.Tensor,
        edge_weight: torch.Tensor | None = None,
        edge_attr: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Node features ``x [n, F_in]`` over ``edge_index [2, E]`` with ``edge_attr [E, D]``: ``[n, F_out]``."""
        if edge_attr is None:
            raise ValueError("OffsetConv needs edge_attr [E, edge_dim] (neighbour offsets)")
        if edge_attr.shape[-1] != self.edge_dim:
            raise ValueError(
                f"edge_attr has {edge_attr.shape[-1]} features, the layer was built with "
                f"edge_dim={self.edge_dim}"
            )
        agg = self.propagate(
            edge_index, x=(self.lin_src(x), self.lin_dst(x)), edge_attr=edge_attr, size=None
        )
        return self.lin_self(x) + self.lin_out(agg)

    def message(
        self, x_j: torch.Tensor, x_i: torch.Tensor, edge_attr: torch.Tensor
    ) -> torch.Tensor:
        """Per-edge message ``[E, hidden]`` from sender ``x_j``, receiver ``x_i`` and ``edge_attr``."""
        return self.lin_msg(F.relu(x_i + x_j + self.lin_edge(edge_attr)))

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}({self.in_channels}, {self.out_channels}, "
            f"edge_dim={self.edge_dim}, hidden={self.hidden}, aggr={self.aggr})"
        )
