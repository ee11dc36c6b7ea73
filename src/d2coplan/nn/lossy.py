"""Graph layers when messages get lost: every message round aggregates only the edges that arrived.

A D2CoPlan decision takes :func:`message_rounds` rounds, in the order of the per-robot programs
(:mod:`d2coplan.deploy.programs`): one per one-round layer (``GreedyConv``, ``OffsetConv``,
``GATConv``, ``SAGEConv``), ``K`` per ``GraphFilter`` and ``TAGConv``. :func:`lossy_layer` runs one
layer with a bool mask ``[E]`` per round over the batch's edges. A multi-round layer follows the
split the programs use, since with different edges per round the two orders differ:
``GraphFilter`` with ``F_out <= F_in`` runs Horner (``m <- z_k + S_r m``, round ``r`` shifting the
running sum), otherwise taps (``t_k = S_r t_{k-1}``); ``TAGConv`` runs taps. All rounds kept give
the layer's own output (up to float rounding of the sparse product).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import nn
from torch_geometric.nn import GCNConv, TAGConv

from .graph_filter import GraphFilter


def layer_rounds(layer: nn.Module) -> int:
    """Message rounds of one graph layer: ``K`` for GraphFilter and TAGConv, else 1."""
    if isinstance(layer, GraphFilter | TAGConv):
        return int(layer.K)
    return 1


def message_rounds(model: nn.Module) -> int:
    """Message rounds of one decision of a D2CoPlan network (its layers' rounds summed)."""
    return sum(layer_rounds(layer) for layer in model.gnn)


def _check_layer(layer: nn.Module) -> None:
    """Raise unless lost messages are modelled for ``layer``."""
    if isinstance(layer, GCNConv):
        raise ValueError(
            "lost messages are not modelled for GCNConv: its normalisation needs the sender's "
            "degree of the same round; use GraphFilter, TAGConv, GreedyConv, OffsetConv, GAT, SAGE"
        )
    if isinstance(layer, TAGConv) and layer.normalize:
        raise ValueError("lost messages are not modelled for TAGConv(normalize=True)")


def check_lossy(model: nn.Module) -> None:
    """Raise, naming the layer, unless every graph layer of ``model`` (``model.gnn``) models lost
    messages (before any work: e.g. ``train.comm_drop > 0``)."""
    gnn = getattr(model, "gnn", None)
    if not isinstance(gnn, nn.ModuleList):
        raise ValueError(
            f"lost messages need a D2CoPlan network (graph layers in .gnn), got "
            f"{type(model).__name__}"
        )
    for layer in gnn:
        _check_layer(layer)


def _edges(
    edge_index: torch.Tensor, edge_weight: torch.Tensor | None, keep: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor | None]:
    return edge_index[:, keep], None if edge_weight is None else edge_weight[keep]


def lossy_layer(
    layer: nn.Module,
    takes: tuple[bool, bool],
    h: torch.Tensor,
    edge_index: torch.Tensor,
    edge_weight: torch.Tensor | None,
    edge_attr: torch.Tensor | None,
    masks: Sequence[torch.Tensor],
) -> torch.Tensor:
    """One layer over ``h [n, F_in]`` with bool ``masks[r] [E]`` (edges of ``edge_index [2, E]``
    that arrived in the layer's round ``r``): ``[n, F_out]`` (before the ReLU)."""
    if len(masks) != layer_rounds(layer):
        raise ValueError(
            f"{type(layer).__name__} takes {layer_rounds(layer)} rounds, got {len(masks)}"
        )
    _check_layer(layer)
    if isinstance(layer, GraphFilter):
        k1, f_out, f_in = layer.K + 1, layer.out_channels, layer.in_channels
        if f_out <= f_in:
            z = h @ layer.weight.permute(1, 0, 2).reshape(f_in, k1 * f_out)
            out = z[:, layer.K * f_out :]
            for r, k in enumerate(range(layer.K - 1, -1, -1)):
                ei, w = _edges(edge_index, edge_weight, masks[r])
                out = z[:, k * f_out : (k + 1) * f_out] + layer.propagate(ei, x=out, edge_weight=w)
        else:
            taps = [h]
            for r in range(layer.K):
                ei, w = _edges(edge_index, edge_weight, masks[r])
                taps.append(layer.propagate(ei, x=taps[-1], edge_weight=w))
            out = torch.cat(taps, dim=1) @ layer.weight.reshape(k1 * f_in, f_out)
        return out + layer.bias if layer.bias is not None else out
    if isinstance(layer, TAGConv):
        out, x = layer.lins[0](h), h
        for r, lin in enumerate(layer.lins[1:]):
            ei, w = _edges(edge_index, edge_weight, masks[r])
            x = layer.propagate(ei, x=x, edge_weight=w)
            out = out + lin(x)
        return out + layer.bias if layer.bias is not None else out
    keep = masks[0]
    ei, w = _edges(edge_index, edge_weight, keep)
    kw: dict[str, Any] = {}
    if takes[1] and edge_attr is not None:
        kw["edge_attr"] = edge_attr[keep]
    return layer(h, ei, w, **kw) if takes[0] else layer(h, ei, **kw)


def split_rounds(model: nn.Module, masks: Sequence[torch.Tensor]) -> list[list[torch.Tensor]]:
    """Per layer, its rounds' edge masks, from one bool ``[E]`` per round of the decision."""
    need = message_rounds(model)
    if len(masks) < need:
        raise ValueError(
            f"the network takes {need} message rounds per decision but {len(masks)} edge masks "
            f"were given; give comm.rounds >= {need}"
        )
    out, r = [], 0
    for layer in model.gnn:
        k = layer_rounds(layer)
        out.append(list(masks[r : r + k]))
        r += k
    return out
