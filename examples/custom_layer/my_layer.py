"""A user-written graph layer: edge-weighted mean of the neighbours plus a skip connection.

``y_i = x_i W_self + (sum_j w_ji x_j / sum_j w_ji) W_nbr + b``; a robot without neighbours keeps
``x_i W_self + b``.
"""

from __future__ import annotations

import torch
from torch import nn
from torch_geometric.nn import MessagePassing


class MyLayer(MessagePassing):
    """Edge-weighted neighbour mean + skip: ``x [n, F_in], edge_index [2, E], edge_weight [E] -> [n, F_out]``."""

    def __init__(self, in_channels: int, out_channels: int, bias: bool = True, **kwargs) -> None:
        kwargs.setdefault("aggr", "add")
        super().__init__(**kwargs)
        self.in_channels, self.out_channels = in_channels, out_channels
        self.lin_self = nn.Linear(in_channels, out_channels, bias=bias)
        self.lin_nbr = nn.Linear(in_channels, out_channels, bias=False)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Re-initialise both linear maps."""
        super().reset_parameters()
        self.lin_self.reset_parameters()
        self.lin_nbr.reset_parameters()

    def forward(
        self, x: torch.Tensor, edge_index: torch.Tensor, edge_weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Node features ``[n, F_out]``."""
        if edge_weight is None:
            edge_weight = x.new_ones(edge_index.shape[1])
        total = self.propagate(edge_index, x=x, edge_weight=edge_weight)
        weight_sum = x.new_zeros(x.shape[0]).index_add_(0, edge_index[1], edge_weight)
        mean = total / weight_sum.clamp(min=1e-12)[:, None]
        return self.lin_self(x) + self.lin_nbr(mean)

    def message(self, x_j: torch.Tensor, edge_weight: torch.Tensor) -> torch.Tensor:
        """Weighted neighbour features ``[E, F_in]``."""
        return edge_weight.view(-1, 1) * x_j

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.in_channels}, {self.out_channels})"
