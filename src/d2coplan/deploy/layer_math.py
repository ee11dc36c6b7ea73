"""What a per-robot program computes layer by layer, and what can be exported: the checks that
refuse a part with one clear error, and the per-robot form of each layer (its aggregation over
the padded inbox, GCN's degrees, GAT's attention with the edge term, the edge features a robot
computes once from its neighbours' cells)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn
from torch_geometric.nn import GATConv, GCNConv, SAGEConv, TAGConv

from ..nn.counts import CountEncoder, PairOverlaps, integral_image
from ..nn.encoder import CropMapEncoder, FullMapEncoder, MapEncoder, window_maps
from ..nn.graph_filter import GraphFilter
from ..nn.greedy_conv import GreedyConv
from ..nn.model import D2CoPlan
from ..nn.offset_conv import OffsetConv

#: layers that exchange one message per layer and use the receiver-side combine below
ONE_ROUND = (GreedyConv, OffsetConv, GCNConv, GATConv, SAGEConv)


class ExportError(ValueError):
    """A part of the planner that the per-robot programs cannot express (named in the message)."""


@dataclass(frozen=True)
class StageInfo:
    """What one stage reads and writes: widths of its state and message (0 = final stage)."""

    name: str
    in_state: int  # width of the state it reads (0 for encode)
    in_message: int  # width of each neighbour message it reads (0 for encode)
    out_state: int  # width of the state it writes (logits width for the final stage)
    out_message: int  # width of the message it sends (0 for the final stage)
    final: bool
    inputs: tuple[str, ...] = ()  # names of its inputs, in order
    cell: bool = False  # its message ends with the sender's cell (2 integral floats)


def _aggr_names(layer: nn.Module) -> list[str]:
    aggr = layer.aggr
    names = [aggr] if isinstance(aggr, str) else list(aggr)
    out = []
    for a in names:
        a = {"add": "sum"}.get(str(a), str(a))
        if a not in ("sum", "mean", "max"):
            raise ExportError(
                f"layer {type(layer).__name__} with aggr={aggr!r} cannot be exported per robot; "
                "allowed aggregations: sum, mean, max"
            )
        out.append(a)
    return out


def _check_layer(layer: nn.Module, index: int) -> None:
    """Refuse, with one line naming the part, a layer option the programs cannot express."""
    name = f"planner.gnn layer {index} ({type(layer).__name__})"
    if isinstance(layer, GraphFilter):
        return
    if isinstance(layer, TAGConv):
        if layer.normalize:
            raise ExportError(
                f"{name}: TAGConv(normalize=True) is not exported; use normalize=false"
            )
        return
    if isinstance(layer, GCNConv):
        if not layer.normalize or not layer.add_self_loops or layer.cached:
            raise ExportError(
                f"{name}: only GCNConv(normalize, add_self_loops, not cached) exports"
            )
        return
    if isinstance(layer, GATConv):
        if getattr(layer, "res", None) is not None:
            raise ExportError(f"{name}: GATConv(residual=True) is not exported")
        if not layer.add_self_loops:
            raise ExportError(f"{name}: GATConv(add_self_loops=False) is not exported")
        if layer.lin_edge is not None:
            _loop_fill(layer, name)
        return
    if isinstance(layer, SAGEConv):
        if layer.project:
            raise ExportError(f"{name}: SAGEConv(project=True) is not exported")
        _aggr_names(layer)
        return
    if isinstance(layer, OffsetConv):
        _aggr_names(layer)
        return
    raise ExportError(
        f"{name} cannot be exported per robot; exportable layers: GraphFilter, GreedyConv, "
        "OffsetConv, TAGConv, GCNConv, GATConv, SAGEConv"
    )


def _check_exportable(model: D2CoPlan) -> None:
    """Raise :class:`ExportError` naming the first part the per-robot programs do not know."""
    if not isinstance(model.encoder, CropMapEncoder | FullMapEncoder | CountEncoder):
        raise ExportError(
            f"planner.encoder {type(model.encoder).__name__} cannot be exported per robot; "
            "exportable encoders: CountEncoder, CropMapEncoder, FullMapEncoder"
        )
    for i, layer in enumerate(model.gnn):
        _check_layer(layer, i)
    if _needs_edges(model) and not isinstance(model.edges, PairOverlaps):
        raise ExportError(
            f"planner.gnn.edges {type(model.edges).__name__} cannot be exported per robot; "
            "exportable: PairOverlaps"
        )


def _uses_edges(layer: nn.Module) -> bool:
    if isinstance(layer, GATConv):
        return layer.lin_edge is not None  # GATConv(edge_dim=...): edge features in its attention
    return isinstance(layer, OffsetConv)


#: GATConv's ``fill_value`` reductions (PyG's scatter of the incoming edge features), as ``_reduce``
LOOP_FILLS = {"mean": "mean", "add": "sum", "sum": "sum", "max": "max", "min": "min"}


def _loop_fill(layer: GATConv, name: str = "GATConv") -> str | float:
    """How the self-loop's edge feature is filled: a reduction of ``LOOP_FILLS`` or a constant."""
    fill = layer.fill_value
    if fill is None:
        return 1.0  # PyG: ones
    if isinstance(fill, bool):
        pass
    elif isinstance(fill, int | float):
        return float(fill)
    elif isinstance(fill, str) and fill in LOOP_FILLS:
        return LOOP_FILLS[fill]
    raise ExportError(
        f"{name}: GATConv(fill_value={fill!r}) is not exported; allowed: a number or one of "
        f"{', '.join(sorted(LOOP_FILLS))}"
    )


def _needs_edges(model: D2CoPlan) -> bool:
    return any(_uses_edges(layer) for layer in model.gnn)


def _encode(encoder: nn.Module, window: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
    """The model's encoder on one robot: ``[1, C, W, W], [1, 2] -> [1, F]`` (full encoder: dense)."""
    if isinstance(encoder, CropMapEncoder | CountEncoder):
        return encoder(window, pos)
    # the sparse first block checks its input with a data-dependent branch; the dense path is the
    # same computation (the encoder's own docstring) and exports
    return MapEncoder.forward(encoder, window_maps(window, pos, encoder.grid), None)


def _aggregate(messages: torch.Tensor, s_row: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``sum_j S_ij m_j`` over the real rows: ``[D, M], [D], bool [D] -> [1, M]``."""
    w = torch.where(mask, s_row, torch.zeros_like(s_row))
    return (w[:, None] * messages).sum(0, keepdim=True)


def _reduce(values: torch.Tensor, mask: torch.Tensor, how: str) -> torch.Tensor:
    """PyG's sum / mean / max / min aggregation of the real rows of ``[D, H]`` (empty: zeros):
    ``[1, H]``."""
    if how == "min":
        return -_reduce(-values, mask, "max")
    m = mask[:, None]
    if how == "max":
        big = torch.where(m, values, torch.full_like(values, float("-inf"))).amax(0, keepdim=True)
        return torch.where(m.any(0, keepdim=True), big, torch.zeros_like(big))
    total = torch.where(m, values, torch.zeros_like(values)).sum(0, keepdim=True)
    if how == "mean":
        count = mask.to(values.dtype).sum().clamp(min=1.0)
        return total / count
    return total


def _gcn_dinv(s_row: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``deg^{-1/2}`` of GCN's normalisation with its self-loop of weight 1: ``[1, 1]``."""
    w = torch.where(mask, s_row, torch.zeros_like(s_row))
    deg = w.sum().reshape(1, 1) + 1.0
    return deg.pow(-0.5)


class _EdgeFeatures(nn.Module):
    """:class:`PairOverlaps` for the edges ``j -> i`` into one robot: ``[D, 3 (+ 25)]``."""

    def __init__(self, edges: PairOverlaps) -> None:
        super().__init__()
        self.half, self.comm_range = edges.half, edges.comm_range
        self.scale, self.overlaps = edges.scale, edges.overlaps
        self.register_buffer("fp", edges.fp.clone(), persistent=False)

    def forward(
        self, window: torch.Tensor, pos: torch.Tensor, nb_pos: torch.Tensor
    ) -> torch.Tensor:
        off = nb_pos - pos
        feats = [off / self.comm_range, off.norm(dim=1, keepdim=True) / self.comm_range]
        if self.overlaps:
            feats.append(self._overlaps(window, pos, nb_pos) * self.scale)
        return torch.cat(feats, dim=1)

    def _overlaps(
        self, window: torch.Tensor, pos: torch.Tensor, nb_pos: torch.Tensor
    ) -> torch.Tensor:
        """PairOverlaps.overlap_counts for one receiver, with few ops (one gather for all corners)."""
        h = self.half
        side = 2 * h + 1
        e = nb_pos.shape[0]
        sat = integral_image(window[:, :1]).reshape(-1)  # [(S+1)^2]
        off = (nb_pos.round() - pos.round()).long()  # [D, 2]
        fp = self.fp  # [5, 4] inclusive (r0, r1, c0, c1) relative to the robot
        lo_i, hi_i = fp[:, None, None, [0, 2]], fp[:, None, None, [1, 3]]  # [5, 1, 1, 2]: i's a
        lo_j = fp[None, :, None, [0, 2]] + off[None, None]  # [1, 5, D, 2]: j's b, relative to i
        hi_j = fp[None, :, None, [1, 3]] + off[None, None]
        lo = (torch.maximum(lo_i, lo_j) + h).clamp(0, side)  # [5, 5, D, 2]
        hi = (torch.minimum(hi_i, hi_j) + (h + 1)).clamp(0, side)  # exclusive ends
        empty = (hi <= lo).any(-1)  # [5, 5, D]
        w = side + 1
        r0, c0, r1, c1 = lo[..., 0], lo[..., 1], hi[..., 0], hi[..., 1]
        idx = torch.stack([r1 * w + c1, r0 * w + c1, r1 * w + c0, r0 * w + c0])  # [4, 5, 5, D]
        v = sat.index_select(0, idx.reshape(-1)).view(4, 5, 5, e)
        total = v[0] - v[1] - v[2] + v[3]
        total = torch.where(empty, torch.zeros_like(total), total)
        return total.permute(2, 0, 1).reshape(e, 25)  # a-major per edge


def _payload(
    layer: nn.Module, h: torch.Tensor, s_row: torch.Tensor | None, mask: torch.Tensor | None
) -> torch.Tensor:
    """What robot ``j`` sends for a one-round layer, from its own features ``h [1, F_in]``."""
    if isinstance(layer, GreedyConv):
        return torch.cat([layer.lin_src(h), torch.softmax(layer.lin_pol(h), dim=-1)], dim=1)
    if isinstance(layer, OffsetConv):
        return layer.lin_src(h)
    if isinstance(layer, GCNConv):
        assert s_row is not None and mask is not None
        return torch.cat([layer.lin(h), _gcn_dinv(s_row, mask)], dim=1)
    if isinstance(layer, GATConv):
        lin = layer.lin if layer.lin is not None else layer.lin_src
        x = lin(h).view(1, layer.heads, layer.out_channels)
        alpha = (x * layer.att_src).sum(-1)
        return torch.cat([x.reshape(1, -1), alpha], dim=1)
    return h  # SAGEConv


def _combine(
    layer: nn.Module,
    h: torch.Tensor,
    nb: torch.Tensor,
    s_row: torch.Tensor,
    mask: torch.Tensor,
    edge_attr: torch.Tensor | None,
) -> torch.Tensor:
    """Robot ``i``'s output of a one-round layer ``[1, F_out]`` from ``h_i`` and its neighbours'
    payloads ``nb [D, P]`` (in the order of operations of the batched layer)."""
    if isinstance(layer, OffsetConv):
        assert edge_attr is not None
        hid = layer.hidden
        src = nb[:, :hid]
        if isinstance(layer, GreedyConv):
            a = layer.n_actions
            p = nb[:, hid : hid + a]
            z = F.relu(layer.lin_dst(h) + src + layer.lin_edge(edge_attr))
            msg = layer.lin_msg(z)
            gate = torch.sigmoid(layer.lin_gate(z))
            ov = edge_attr[:, layer.overlap_start : layer.overlap_start + a * a].view(-1, a, a)
            lost = gate * torch.bmm(ov, p.unsqueeze(-1)).squeeze(-1)
            both = torch.cat([msg, lost], dim=1)
            agg = torch.cat([_reduce(both, mask, how) for how in _aggr_names(layer)], dim=1)
            parts = agg.view(1, -1, hid + a)
            msg_agg = parts[..., :hid].reshape(1, -1)
            lost_agg = parts[:, 0, hid:]
            return layer.lin_self(h) + layer.lin_out(msg_agg) + layer.lin_lost(lost_agg)
        msg = layer.lin_msg(F.relu(layer.lin_dst(h) + src + layer.lin_edge(edge_attr)))
        agg = torch.cat([_reduce(msg, mask, how) for how in _aggr_names(layer)], dim=1)
        return layer.lin_self(h) + layer.lin_out(agg)
    if isinstance(layer, GCNConv):
        f = layer.out_channels
        xw_nb, dinv_nb = nb[:, :f], nb[:, f : f + 1]
        xw = layer.lin(h)
        dinv = _gcn_dinv(s_row, mask)
        w = torch.where(mask[:, None], dinv_nb * s_row[:, None] * dinv, torch.zeros_like(dinv_nb))
        out = (w * xw_nb).sum(0, keepdim=True) + (dinv * dinv) * xw
        return out + layer.bias if layer.bias is not None else out
    if isinstance(layer, GATConv):
        heads, c = layer.heads, layer.out_channels
        lin = layer.lin if layer.lin is not None else layer.lin_src
        x = lin(h).view(1, heads, c)
        a_src = (x * layer.att_src).sum(-1)  # [1, H]
        a_dst = (x * layer.att_dst).sum(-1)  # [1, H]
        x_nb = nb[:, : heads * c].view(-1, heads, c)
        a_nb = nb[:, heads * c : heads * c + heads]  # [D, H]
        e_nb, e_self = a_nb + a_dst, a_src + a_dst
        if layer.lin_edge is not None:
            assert edge_attr is not None
            fill = _loop_fill(layer)
            if isinstance(fill, str):  # PyG: scatter of the incoming edges' features (none: 0)
                loop_attr = _reduce(edge_attr, mask, fill)
            else:
                loop_attr = torch.full_like(edge_attr[:1], fill)
            both = layer.lin_edge(torch.cat([edge_attr, loop_attr], dim=0)).view(-1, heads, c)
            a_edge = (both * layer.att_edge).sum(-1)  # [D + 1, H]
            e_nb, e_self = e_nb + a_edge[:-1], e_self + a_edge[-1:]
        e_nb = F.leaky_relu(e_nb, layer.negative_slope)
        e_self = F.leaky_relu(e_self, layer.negative_slope)
        e_nb = torch.where(mask[:, None], e_nb, torch.full_like(e_nb, float("-inf")))
        top = torch.maximum(e_nb.amax(0, keepdim=True), e_self)
        p_nb, p_self = (e_nb - top).exp(), (e_self - top).exp()
        total = p_nb.sum(0, keepdim=True) + p_self + 1e-16
        out = (p_nb / total)[..., None] * x_nb
        out = out.sum(0, keepdim=True) + (p_self / total)[..., None] * x
        out = out.reshape(1, heads * c) if layer.concat else out.mean(dim=1)
        return out + layer.bias if layer.bias is not None else out
    assert isinstance(layer, SAGEConv)
    agg = torch.cat([_reduce(nb, mask, how) for how in _aggr_names(layer)], dim=1)
    out = layer.lin_l(agg)
    if layer.root_weight:
        out = out + layer.lin_r(h)
    if layer.normalize:
        out = F.normalize(out, p=2.0, dim=-1)
    return out
