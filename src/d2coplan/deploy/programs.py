"""A trained D2CoPlan cut into the programs one robot runs each decision.

Every graph layer of the batched network computes robot ``i``'s output from its own features and
what it can learn from its 1-hop neighbours ``j``; each exchange of that information is one message
round. The programs are *stages* split at the rounds:

* stage 0, ``encode(window [1, C, W, W], pos [1, 2] [, s_row [D], mask [D]]) -> (state [1, S_0],
  message [1, M_0])``;
* stage r >= 1, ``hop(state [1, S_{r-1}], messages [D, M_{r-1}], s_row [D], mask [D])
  -> (state [1, S_r], message [1, M_r])``, and the last stage returns ``(logits [1, A], action [1])``.

``messages`` holds the neighbours' messages of the previous round padded to a fixed
``D = max_neighbours`` rows (the same neighbour order in every round), ``s_row`` the robot's row of
the graph shift operator at those neighbours (``S_ij``; the spectral normalisation's ``lambda_max``
is a team quantity the robot is given, as in the batched planner) and ``mask`` which rows are real.
Padded rows are ignored whatever they hold. The state is the robot's own memory between rounds
(never sent): the layer's local part, then its cell and its window when a layer needs edge features.

What each layer sends (what the receiver needs, nothing more):

* :class:`~d2coplan.nn.GraphFilter` (K taps), split the way it computes: ``F_out <= F_in`` (Horner:
  ``z_k = x H_k`` locally, ``K`` rounds of ``m <- z_k + S m``, messages of ``F_out`` floats) or
  ``F_out > F_in`` (``K`` rounds of ``t_k = S t_{k-1}``, messages of ``F_in`` floats); ``TAGConv``
  (``normalize=False``) like the second;
* :class:`~d2coplan.nn.OffsetConv`: ``B x_j`` and the sender's cell (the receiver computes the edge
  features, the pair overlaps of :class:`~d2coplan.nn.PairOverlaps`, from its own window and that
  cell); :class:`~d2coplan.nn.GreedyConv` also the sender's action guess ``softmax(W_p x_j)``;
* ``GCNConv``: ``x_j W`` and ``deg_j^{-1/2}`` (the sender's degree, from its own row of S);
* ``GATConv``: ``x_j W`` and the sender's attention term ``a_src . x_j W``; with ``edge_dim``
  also the sender's cell (the receiver computes the edge features as for ``OffsetConv`` and adds
  ``a_edge . W_e e_ji`` to each incoming edge's logit, and its self-loop's from the loop attribute
  that PyG fills in, by default the mean of the incoming edge features);
* ``SAGEConv``: ``x_j``.

The library's shift operators have no self-loops (``S_ii = 0``), so a robot never receives its own
message; a robot without neighbours computes what the batched planner gives an isolated robot.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch_geometric.nn import GCNConv, TAGConv

from ..nn.graph_filter import GraphFilter
from ..nn.model import D2CoPlan
from .config import MAX_NEIGHBOURS
from .robot import payload_bytes

__all__ = ["MAX_NEIGHBOURS", "ExportError", "StageInfo", "message_bytes", "robot_stages"]
from .layer_math import (
    ExportError,
    StageInfo,
    _aggregate,
    _check_exportable,
    _combine,
    _EdgeFeatures,
    _encode,
    _needs_edges,
    _payload,
    _uses_edges,
)


def _schedule(model: D2CoPlan) -> list[list[tuple[str, int, int]]]:
    """The per-robot computation as stages of local steps; a new stage starts at each round."""
    stages: list[list[tuple[str, int, int]]] = [[("encode", -1, 0)]]
    for li, layer in enumerate(model.gnn):
        if isinstance(layer, GraphFilter) and layer.out_channels <= layer.in_channels:
            kk = int(layer.K)
            stages[-1].append(("horner_init", li, kk))
            for k in range(kk - 1, -1, -1):
                stages.append([("horner_add", li, k)])
            stages[-1].append(("finish_horner", li, 0))
        elif isinstance(layer, GraphFilter | TAGConv):
            kk = int(layer.K)
            stages[-1].append(("taps_init", li, 0))
            for k in range(1, kk + 1):
                stages.append([("taps_add", li, k)])
            stages[-1].append(
                ("finish_taps" if isinstance(layer, GraphFilter) else "finish_tag", li, 0)
            )
        else:
            stages[-1].append(("send", li, 0))
            stages.append([("recv", li, 0)])
    stages[-1].append(("head", -1, 0))
    return stages


class RobotStage(nn.Module):
    """One per-robot program (see the module docstring for its inputs and outputs)."""

    def __init__(
        self,
        model: D2CoPlan,
        steps: list[tuple[str, int, int]],
        final: bool,
        ctx_in: str = "none",
        ctx_out: str = "none",
        max_neighbours: int = MAX_NEIGHBOURS,
    ) -> None:
        super().__init__()
        self.steps, self.final = list(steps), final
        kinds = {kind for kind, _, _ in self.steps}
        # hold only the parts this stage runs, so that each saved program carries only its weights
        self.encoder = model.encoder if "encode" in kinds else None
        self.head = model.head if "head" in kinds else None
        used = sorted({li for kind, li, _ in self.steps if li >= 0})
        self.layers = nn.ModuleDict({str(li): model.gnn[li] for li in used})
        self.edge_layers = {li for li in used if _uses_edges(model.gnn[li])}
        self.window = 2 * model.half + 1
        # the robot's own context in its state: "win" (cell + window) while a later round reads
        # edge features, else "none"
        self.ctx_in, self.ctx_out, self.d = ctx_in, ctx_out, int(max_neighbours)
        self.edges = _EdgeFeatures(model.edges) if _needs_edges(model) else None
        widths = {"none": 0, "win": 2 + self.window * self.window}
        self.ctx = widths[ctx_in]
        self.f_out = [int(layer.out_channels) for layer in model.gnn]
        self.needs_rows = any(kind == "send" for kind, _, _ in self.steps)

    def _run(
        self,
        core: torch.Tensor | None,
        ctx: torch.Tensor | None,
        h: torch.Tensor | None,
        nb: torch.Tensor | None,
        s_row: torch.Tensor | None,
        mask: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Apply this stage's local steps; returns ``(state, message)`` or ``(logits, action)``."""
        cur: torch.Tensor | None = None
        for kind, li, k in self.steps:
            layer = self.layers[str(li)] if li >= 0 else None
            if kind == "encode":
                continue
            if kind == "horner_init":
                assert isinstance(layer, GraphFilter) and h is not None
                f_out, k1 = layer.out_channels, layer.K + 1
                w = layer.weight.permute(1, 0, 2).reshape(layer.in_channels, k1 * f_out)
                core = h @ w
                cur = core[:, layer.K * f_out :]
            elif kind == "horner_add":
                assert (
                    core is not None and nb is not None and s_row is not None and mask is not None
                )
                f_out = self.f_out[li]
                cur = core[:, k * f_out : (k + 1) * f_out] + _aggregate(nb, s_row, mask)
            elif kind == "finish_horner":
                assert isinstance(layer, GraphFilter) and cur is not None
                h = F.relu(cur + layer.bias if layer.bias is not None else cur)
                core = cur = None
            elif kind == "taps_init":
                assert h is not None
                core, cur = h, h
            elif kind == "taps_add":
                assert (
                    core is not None and nb is not None and s_row is not None and mask is not None
                )
                cur = _aggregate(nb, s_row, mask)
                core = torch.cat([core, cur], dim=1)
            elif kind == "finish_taps":
                assert isinstance(layer, GraphFilter) and core is not None
                k1 = layer.K + 1
                out = core @ layer.weight.reshape(k1 * layer.in_channels, layer.out_channels)
                h = F.relu(out + layer.bias if layer.bias is not None else out)
                core = cur = None
            elif kind == "finish_tag":
                assert isinstance(layer, TAGConv) and core is not None
                f_in = layer.in_channels
                out = layer.lins[0](core[:, :f_in])
                for kk, lin in enumerate(layer.lins[1:], start=1):
                    out = out + lin(core[:, kk * f_in : (kk + 1) * f_in])
                if layer.bias is not None:
                    out = out + layer.bias
                h = F.relu(out)
                core = cur = None
            elif kind == "send":
                assert layer is not None and h is not None
                core = h
                cur = _payload(layer, h, s_row, mask)
                if li in self.edge_layers and self.ctx_out == "win":
                    assert ctx is not None  # the receiver computes the edge features from it
                    cur = torch.cat([cur, ctx[:, :2]], dim=1)
            elif kind == "recv":
                assert layer is not None and core is not None and nb is not None
                assert s_row is not None and mask is not None
                edge_attr = None
                if li in self.edge_layers:
                    assert ctx is not None and self.edges is not None and self.ctx_in == "win"
                    nb, nb_pos = nb[:, :-2], nb[:, -2:]
                    win = ctx[:, 2:].reshape(1, 1, self.window, self.window)
                    edge_attr = self.edges(win, ctx[:, :2], nb_pos)
                    ctx = ctx if self.ctx_out == "win" else None
                h = F.relu(_combine(layer, core, nb, s_row, mask, edge_attr))
                core = cur = None
            elif kind == "head":
                assert h is not None and self.head is not None
                logits = self.head(h)
                return logits, logits.argmax(-1)
            else:  # pragma: no cover - the schedule only makes the kinds above
                raise AssertionError(kind)
        assert core is not None and cur is not None
        state = (
            torch.cat([core, ctx], dim=1) if ctx is not None and self.ctx_out != "none" else core
        )
        return state, cur

    def _context(self, window: torch.Tensor, pos: torch.Tensor) -> torch.Tensor | None:
        if self.ctx_out != "win":
            return None
        return torch.cat([pos, window[:, 0].reshape(1, -1)], dim=1)


class EncodeStage(RobotStage):
    """Stage 0: ``window [1, C, W, W], pos [1, 2] -> (state [1, S], message [1, M])``."""

    def forward(self, window: torch.Tensor, pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Encode the robot's window and run its layer steps up to the first message round."""
        assert self.encoder is not None
        h = _encode(self.encoder, window, pos)
        return self._run(None, self._context(window, pos), h, None, None, None)


class EncodeRowStage(RobotStage):
    """Stage 0 of a planner whose first message needs the robot's row of S (GCN's degree)."""

    def forward(
        self, window: torch.Tensor, pos: torch.Tensor, s_row: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Encode the robot's window and run its layer steps up to the first message round."""
        assert self.encoder is not None
        h = _encode(self.encoder, window, pos)
        return self._run(None, self._context(window, pos), h, None, s_row, mask)


class HopStage(RobotStage):
    """Stage r >= 1: ``state, messages [D, M], s_row [D], mask bool [D] -> (state, message)``."""

    def forward(
        self, state: torch.Tensor, messages: torch.Tensor, s_row: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Read the neighbours' messages of the last round, then run to the next round."""
        # padded rows may hold anything: they never reach an output
        messages = torch.where(mask[:, None], messages, torch.zeros_like(messages))
        s_row = torch.where(mask, s_row, torch.zeros_like(s_row))
        ctx = state[:, state.shape[1] - self.ctx :] if self.ctx else None
        core = state[:, : state.shape[1] - self.ctx]
        return self._run(core, ctx, None, messages, s_row, mask)


def robot_stages(
    model: D2CoPlan, max_neighbours: int = MAX_NEIGHBOURS
) -> tuple[list[RobotStage], list[StageInfo]]:
    """The per-robot programs of ``model`` (eval mode) and what each reads and writes.

    Raises :class:`ExportError` naming the part of the planner that cannot be split per robot.
    """
    model = model.eval()
    _check_exportable(model)
    plan = _schedule(model)
    stages: list[RobotStage] = []
    infos: list[StageInfo] = []
    prev_state = prev_msg = 0
    d = int(max_neighbours)
    edge_stages = [
        i
        for i, st in enumerate(plan)
        for k, li, _ in st
        if k == "recv" and _uses_edges(model.gnn[li])
    ]
    # a robot keeps its cell and window while a later round reads edge features, and every
    # edge-layer message carries the sender's cell: the receiver computes the edge features of
    # each such round from the cells that arrived in it (a lost message loses only that round)
    kinds = ["win" if edge_stages and i < edge_stages[-1] else "none" for i in range(len(plan))]
    for i, steps in enumerate(plan):
        final = i == len(plan) - 1
        if i == 0:
            cls = (
                EncodeRowStage
                if any(k == "send" and isinstance(model.gnn[li], GCNConv) for k, li, _ in steps)
                else EncodeStage
            )
        else:
            cls = HopStage
        ctx_in = "none" if i == 0 else kinds[i - 1]
        stage = cls(model, steps, final, ctx_in, kinds[i], d).eval()
        names = ("window", "pos") if cls is EncodeStage else ("window", "pos", "s_row", "mask")
        if cls is HopStage:
            names = ("state", "messages", "s_row", "mask")
        info = StageInfo(
            "encode" if i == 0 else f"hop{i}", prev_state, prev_msg, 0, 0, final, names
        )
        with torch.no_grad():
            outs = stage(*example_inputs(model, info, d))
        out_state, out_msg = int(outs[0].shape[-1]), 0 if final else int(outs[1].shape[-1])
        cell = any(k == "send" and _uses_edges(model.gnn[li]) for k, li, _ in steps)
        info = StageInfo(info.name, prev_state, prev_msg, out_state, out_msg, final, names, cell)
        stages.append(stage)
        infos.append(info)
        prev_state, prev_msg = out_state, out_msg
    return stages, infos


def example_inputs(
    model: D2CoPlan, info: StageInfo, max_neighbours: int = MAX_NEIGHBOURS
) -> tuple[torch.Tensor, ...]:
    """Inputs of the right shapes and dtypes for tracing one stage."""
    d = int(max_neighbours)
    w = model.half * 2 + 1
    made = {
        "window": torch.zeros(1, model.in_channels, w, w),
        "pos": torch.zeros(1, 2),
        "state": torch.zeros(1, info.in_state),
        "messages": torch.zeros(d, info.in_message),
        "s_row": torch.zeros(d),
        "mask": torch.zeros(d, dtype=torch.bool),
    }
    names = info.inputs or (
        ("window", "pos") if info.name == "encode" else ("state", "messages", "s_row", "mask")
    )
    return tuple(made[n] for n in names)


def message_bytes(infos: list[StageInfo], dtype: str = "float32", header: int = 0) -> int:
    """Bytes one robot broadcasts per decision: every round's message in ``dtype`` (float32,
    float16, or int8 with a float32 scale and the cell as int16; :func:`~.robot.payload_bytes`)
    plus ``header`` bytes per round (2: the sender's int16 id, as DG's message counts it)."""
    sent = [i for i in infos if i.out_message]
    return sum(payload_bytes(i.out_message, i.cell, dtype) + header for i in sent)
