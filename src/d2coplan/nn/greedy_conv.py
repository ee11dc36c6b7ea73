"""A greedy-shaped graph layer: OffsetConv plus the gain a robot expects to lose to each neighbour.

The Expert assigns robots greedily: robot i loses, for each of its actions ``a``, the targets that
an earlier neighbour ``j`` already covers, ``O_ij(a, b_j)``, where ``O_ij`` are the exact pair
overlaps of :class:`~d2coplan.nn.counts.PairOverlaps` (``edge_attr[:, start : start + A*A]``).
``GreedyConv`` lets every robot guess its own action distribution ``p_j = softmax(W_p x_j)`` and
adds, to the :class:`~d2coplan.nn.offset_conv.OffsetConv` message, the expected loss

    l_i(a) = sum_j g_ij sum_b O_ij(a, b) p_j(b),   g_ij = sigmoid(w_g . relu(A x_i + B x_j + C e_ij))

(``g_ij`` learns whether ``j`` goes first), mapped linearly into the output:
``y_i = W_s x_i + W_m sum_j m_ij + W_l l_i + b``. An isolated robot still gets ``W_s x_i + b``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .offset_conv import OffsetConv


class GreedyConv(OffsetConv):
    """``x [n, F_in], edge_index [2, E], edge_attr [E, D] -> [n, F_out]`` with expected-overlap term.

    ``overlap_start`` is where the ``A*A`` overlaps (``a``-major: receiver action first) begin in
    ``edge_attr``; ``PairOverlaps`` puts them after the offset and the distance (3).
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        edge_dim: int = 28,
        hidden: int | None = None,
        aggr: str | list[str] = "sum",
        n_actions: int = 5,
        overlap_start: int = 3,
        **kwargs,
    ) -> None:
        if edge_dim < overlap_start + n_actions * n_actions:
            raise ValueError(
                f"edge_dim={edge_dim} cannot hold {n_actions}x{n_actions} overlaps from "
                f"overlap_start={overlap_start}"
            )
        self.n_actions, self.overlap_start = int(n_actions), int(overlap_start)
        super().__init__(in_channels, out_channels, edge_dim, hidden, aggr, **kwargs)
        self.lin_pol = nn.Linear(in_channels, self.n_actions)
        self.lin_gate = nn.Linear(self.hidden, 1)
        self.lin_lost = nn.Linear(self.n_actions, out_channels, bias=False)
        for m in (self.lin_pol, self.lin_gate, self.lin_lost):
            nn.init.xavier_normal_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)

    def forward(
        self,
        x: torch.Tensor,
        edge_index: torch.Tensor,
        edge_weight: torch.Tensor | None = None,
        edge_attr: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Node features ``x [n, F_in]`` over ``edge_index [2, E]`` with ``edge_attr [E, D]``: ``[n, F_out]``."""
        if edge_attr is None or edge_attr.shape[-1] != self.edge_dim:
            got = None if edge_attr is None else edge_attr.shape[-1]
            raise ValueError(f"GreedyConv needs edge_attr [E, {self.edge_dim}], got width {got}")
        src, dst = edge_index[0], edge_index[1]
        a = self.n_actions
        p = torch.softmax(self.lin_pol(x), dim=-1)  # [n, A]
        h = F.relu(self.lin_dst(x)[dst] + self.lin_src(x)[src] + self.lin_edge(edge_attr))
        msg = self.lin_msg(h)  # [E, hidden]
        gate = torch.sigmoid(self.lin_gate(h))  # [E, 1]
        ov = edge_attr[:, self.overlap_start : self.overlap_start + a * a].view(-1, a, a)
        lost = gate * torch.bmm(ov, p[src].unsqueeze(-1)).squeeze(-1)  # [E, A]
        both = torch.cat([msg, lost], dim=1)
        agg = self.aggr_module(both, dst, dim_size=x.shape[0])  # [n, (hidden + A) * n_aggr]
        width = self.hidden + a
        parts = agg.view(x.shape[0], -1, width)
        msg_agg = parts[..., : self.hidden].reshape(x.shape[0], -1)
        lost_agg = parts[:, 0, self.hidden :]  # the first aggregation (sum by default)
        return self.lin_self(x) + self.lin_out(msg_agg) + self.lin_lost(lost_agg)
