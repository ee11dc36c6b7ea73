"""The K-tap graph filter of Li et al. 2020 (``gnn_pathplanning``): y = sum_k S^k x H_k + b."""

from __future__ import annotations

import warnings

import torch
from torch import nn
from torch_geometric.nn import MessagePassing
from torch_geometric.utils import spmm


def transposed_csr(
    edge_index: torch.Tensor, edge_weight: torch.Tensor | None, n: int
) -> torch.Tensor:
    """``adj_t [n, n]`` (CSR) with ``adj_t[i, j]`` = weight of edge ``j -> i`` (duplicates add up)."""
    col, row = edge_index[0], edge_index[1]
    if edge_weight is None:
        edge_weight = torch.ones(row.numel(), device=row.device)
    if row.numel() > 1 and bool((row[1:] < row[:-1]).any()):
        order = torch.argsort(row, stable=True)  # to_edge_index's lists are already row-sorted
        row, col, edge_weight = row[order], col[order], edge_weight[order]
    crow = torch.zeros(n + 1, dtype=torch.long, device=row.device)
    crow[1:] = torch.bincount(row, minlength=n).cumsum(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "sparse CSR support is in beta"
        return torch.sparse_csr_tensor(crow, col, edge_weight, size=(n, n))


class GraphFilter(MessagePassing):
    """K-tap graph filter ``y = sum_{k=0..K} S^k x H_k + b`` over a weighted edge list.

    ``x [n, F_in], edge_index [2, E], edge_weight [E] -> [n, F_out]``; ``weight[k]`` is ``H_k``
    (``[K+1, F_in, F_out]``). All taps are one fused GEMM, and the shifts run on whichever of
    ``F_in``/``F_out`` is smaller (``S^k (x H_k) = (S^k x) H_k``). A node without edges keeps
    ``x H_0 + b``. With ``csr=True`` an ``edge_index`` is turned into a CSR ``adj_t`` once per call
    and aggregated by sparse matmul (``message_and_aggregate``), much faster than PyG's scatter on
    CPU; ``csr=False`` uses ``message`` + sum aggregation.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        K: int = 1,
        bias: bool = True,
        csr: bool = True,
        **kwargs,
    ) -> None:
        kwargs.setdefault("aggr", "add")
        super().__init__(**kwargs)
        self.csr = csr
        if K < 0:
            raise ValueError(f"K={K} is out of range; allowed: >= 0")
        self.in_channels, self.out_channels, self.K = in_channels, out_channels, K
        self.weight = nn.Parameter(torch.empty(K + 1, in_channels, out_channels))
        self.bias = nn.Parameter(torch.empty(out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Xavier-normal taps, zero bias."""
        super().reset_parameters()
        for k in range(self.K + 1):
            nn.init.xavier_normal_(self.weight.data[k].T)
        if self.bias is not None:
            nn.init.zeros_(self.bias)

    def forward(
        self, x: torch.Tensor, edge_index: torch.Tensor, edge_weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Filter node features ``x [n, F_in]`` over ``edge_index [2, E]``: ``[n, F_out]``."""
        k1, f_out = self.K + 1, self.out_channels
        if self.csr and self.K > 0 and edge_index.layout == torch.strided:
            edge_index, edge_weight = transposed_csr(edge_index, edge_weight, x.shape[0]), None
        if self.out_channels <= self.in_channels:
            # z_k = x H_k in one GEMM, then Horner: z_0 + S (z_1 + S (z_2 + ...))
            z = x @ self.weight.permute(1, 0, 2).reshape(self.in_channels, k1 * f_out)
            out = z[:, self.K * f_out :]
            for k in range(self.K - 1, -1, -1):
                out = z[:, k * f_out : (k + 1) * f_out] + self.propagate(
                    edge_index, x=out, edge_weight=edge_weight
                )
        else:
            taps = [x]
            for _ in range(self.K):
                taps.append(self.propagate(edge_index, x=taps[-1], edge_weight=edge_weight))
            out = torch.cat(taps, dim=1) @ self.weight.reshape(k1 * self.in_channels, f_out)
        if self.bias is not None:
            out = out + self.bias
        return out

    def message(self, x_j: torch.Tensor, edge_weight: torch.Tensor | None) -> torch.Tensor:
        """Weighted neighbour features ``[E, F]``."""
        return x_j if edge_weight is None else edge_weight.view(-1, 1) * x_j

    def message_and_aggregate(self, adj_t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """``adj_t @ x``: the weighted sum over in-neighbours, ``[n, F]``."""
        return spmm(adj_t, x, reduce="sum")

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}({self.in_channels}, {self.out_channels}, K={self.K})"


def graph_filter_dense(
    x: torch.Tensor, S: torch.Tensor, weights: torch.Tensor, bias: torch.Tensor | None = None
) -> torch.Tensor:
    """Dense reference ``sum_k S^k x H_k + b``: ``x [B, N, F_in], S [B, N, N], weights [K+1, F_in,
    F_out] -> [B, N, F_out]``."""
    out = x.new_zeros(*x.shape[:-1], weights.shape[-1])
    sx = x
    for k in range(weights.shape[0]):
        if k > 0:
            sx = S @ sx
        out = out + sx @ weights[k]
    return out if bias is None else out + bias
