"""A trained D2CoPlan cut into the programs one robot runs each decision.

The batched network computes, for every graph-filter layer, ``y = sum_k S^k x H_k + b`` over the
whole team. Robot ``i`` only needs its own row of that: ``(S m)_i = sum_j S_ij m_j`` over its
neighbours ``j``, so each multiplication by ``S`` is one message round in which every robot sends
one vector and sums its neighbours' vectors with the weights of its row of ``S``. A layer with
``K`` taps costs ``K`` rounds, the network ``sum_l K_l`` rounds.

Each layer is split the way :class:`~d2coplan.nn.GraphFilter` computes it, so that the robot does the
same arithmetic as the batched forward:

* ``F_out <= F_in`` (Horner): ``z_k = x H_k`` locally, then ``m = z_K`` and ``K`` rounds of
  ``m <- z_k + S m``; messages have ``F_out`` floats and the robot keeps ``z`` as its state;
* ``F_out > F_in`` (taps): ``K`` rounds of ``t_k = S t_{k-1}`` with ``t_0 = x``, then
  ``[t_0 .. t_K] H``; messages have ``F_in`` floats and the robot keeps the taps as its state.

The programs are *stages* split at the message rounds:

* stage 0, ``encode(window [1, C, W, W], pos [1, 2]) -> (state [1, S_0], message [1, M_0])``;
* stage r >= 1, ``hop(state [1, S_{r-1}], messages [D, M_{r-1}], s_row [D], mask [D])
  -> (state [1, S_r], message [1, M_r])``, and the last stage returns
  ``(logits [1, A], action [1])`` instead.

``messages`` holds the neighbours' messages of the previous round padded to a fixed
``D = max_neighbours`` rows, ``s_row`` the robot's row of the graph shift operator at those
neighbours (``S_ij``; the spectral normalisation's ``lambda_max`` is a team quantity the robot is
given, as in the batched planner) and ``mask`` which rows are real. Padded rows are ignored whatever
they hold. The library's shift operators have no self-loops (``S_ii = 0``), so a robot never adds its
own message; a robot without neighbours keeps its ``k = 0`` tap, as in the batched planner.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from ..nn.encoder import CropMapEncoder, FullMapEncoder, MapEncoder, window_maps
from ..nn.graph_filter import GraphFilter
from ..nn.model import D2CoPlan

#: Default padded neighbour count ``D`` (the paper world at N = 50 has at most ~15 neighbours).
MAX_NEIGHBOURS = 32


@dataclass(frozen=True)
class StageInfo:
    """What one stage reads and writes: widths of its state and message (0 = final stage)."""

    name: str
    in_state: int  # width of the state it reads (0 for encode)
    in_message: int  # width of each neighbour message it reads (0 for encode)
    out_state: int  # width of the state it writes (logits width for the final stage)
    out_message: int  # width of the message it sends (0 for the final stage)
    final: bool


def _check_exportable(model: D2CoPlan) -> None:
    """Raise a clear error unless ``model`` is made of parts the per-robot programs know."""
    if not isinstance(model.encoder, CropMapEncoder | FullMapEncoder):
        raise TypeError(
            f"per-robot export knows the crop and full encoders, got {type(model.encoder).__name__}"
        )
    for layer in model.gnn:
        if type(layer) is not GraphFilter:
            raise TypeError(
                f"per-robot export needs graph-filter layers (d2coplan.nn.GraphFilter), got "
                f"{type(layer).__name__}; other PyG layers are not split into message rounds"
            )


def _encode(encoder: nn.Module, window: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
    """The model's encoder on one robot: ``[1, C, W, W], [1, 2] -> [1, F]`` (full encoder: dense)."""
    if isinstance(encoder, CropMapEncoder):
        return encoder(window, pos)
    # the sparse first block checks its input with a data-dependent branch; the dense path is the
    # same computation (the encoder's own docstring) and exports
    return MapEncoder.forward(encoder, window_maps(window, pos, encoder.grid), None)


def _horner(layer: GraphFilter) -> bool:
    """Whether ``layer`` runs its taps by Horner's rule (``F_out <= F_in``), as GraphFilter does."""
    return layer.out_channels <= layer.in_channels


def _aggregate(messages: torch.Tensor, s_row: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``sum_j S_ij m_j`` over the real rows: ``[D, M], [D], bool [D] -> [1, M]``."""
    w = torch.where(mask, s_row, torch.zeros_like(s_row))
    m = torch.where(mask[:, None], messages, torch.zeros_like(messages))
    return (w[:, None] * m).sum(0, keepdim=True)


class _Plan:
    """The per-robot computation as a flat list of local steps and message rounds."""

    def __init__(self, model: D2CoPlan) -> None:
        _check_exportable(model)
        self.model = model
        # stages: list of lists of (kind, layer, k) local steps; a new stage starts at each round
        self.stages: list[list[tuple[str, int, int]]] = [[("encode", -1, 0)]]
        self.info: list[StageInfo] = []
        for li, layer in enumerate(model.gnn):
            kk = layer.K
            if _horner(layer):
                self.stages[-1].append(("horner_init", li, kk))
                for k in range(kk - 1, -1, -1):
                    self.stages.append([("horner_add", li, k)])
                self.stages[-1].append(("finish_horner", li, 0))
            else:
                self.stages[-1].append(("taps_init", li, 0))
                for k in range(1, kk + 1):
                    self.stages.append([("taps_add", li, k)])
                self.stages[-1].append(("finish_taps", li, 0))
        self.stages[-1].append(("head", -1, 0))

    def widths(self, stage: int) -> tuple[int, int]:
        """``(state width, message width)`` after ``stage`` (the stage that ends in a round)."""
        kind, li, _ = self.stages[stage + 1][0]
        layer = self.model.gnn[li]
        if kind == "horner_add":
            return (layer.K + 1) * layer.out_channels, layer.out_channels
        # taps_add k: the state holds taps 0..k-1
        return self.stages[stage + 1][0][2] * layer.in_channels, layer.in_channels


class RobotStage(nn.Module):
    """One per-robot program (see the module docstring for its inputs and outputs)."""

    def __init__(self, model: D2CoPlan, plan: _Plan, index: int) -> None:
        super().__init__()
        self.steps = list(plan.stages[index])
        self.index, self.final = index, index == len(plan.stages) - 1
        # hold only the parts this stage runs, so that each saved program carries only its weights
        kinds = {kind for kind, _, _ in self.steps}
        self.encoder = model.encoder if "encode" in kinds else None
        self.head = model.head if "head" in kinds else None
        weighted = ("horner_init", "finish_horner", "finish_taps")
        used = sorted({li for kind, li, _ in self.steps if kind in weighted})
        self.layers = nn.ModuleDict({str(li): model.gnn[li] for li in used})
        self._weighted = frozenset(used)
        self.f_out = [int(layer.out_channels) for layer in model.gnn]

    def _run(
        self, state: torch.Tensor | None, cur: torch.Tensor | None, h: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Apply this stage's local steps; returns ``(state, message)`` or ``(logits, action)``."""
        for kind, li, k in self.steps:
            if kind == "encode":
                continue
            layer = self.layers[str(li)] if li in self._weighted else None
            if kind == "horner_init":
                assert layer is not None and h is not None
                f_out, k1 = layer.out_channels, layer.K + 1
                w = layer.weight.permute(1, 0, 2).reshape(layer.in_channels, k1 * f_out)
                state = h @ w
                cur = state[:, layer.K * f_out :]
            elif kind == "horner_add":
                assert state is not None and cur is not None
                f_out = self.f_out[li]
                cur = state[:, k * f_out : (k + 1) * f_out] + cur
            elif kind == "finish_horner":
                assert layer is not None and cur is not None
                h = F.relu(cur + layer.bias if layer.bias is not None else cur)
                state = cur = None
            elif kind == "taps_init":
                assert h is not None
                state, cur = h, h
            elif kind == "taps_add":
                assert state is not None and cur is not None
                state = torch.cat([state, cur], dim=1)
            elif kind == "finish_taps":
                assert layer is not None and state is not None
                k1 = layer.K + 1
                out = state @ layer.weight.reshape(k1 * layer.in_channels, layer.out_channels)
                h = F.relu(out + layer.bias if layer.bias is not None else out)
                state = cur = None
            elif kind == "head":
                assert h is not None and self.head is not None
                logits = self.head(h)
                return logits, logits.argmax(-1)
            else:  # pragma: no cover - the plan only makes the kinds above
                raise AssertionError(kind)
        assert state is not None and cur is not None
        return state, cur


class EncodeStage(RobotStage):
    """Stage 0: ``window [1, C, W, W], pos [1, 2] -> (state [1, S], message [1, M])``."""

    def forward(self, window: torch.Tensor, pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Encode the robot's window and run its layer steps up to the first message round."""
        assert self.encoder is not None
        h = _encode(self.encoder, window, pos)
        return self._run(None, None, h)


class HopStage(RobotStage):
    """Stage r >= 1: ``state, messages [D, M], s_row [D], mask bool [D] -> (state, message)``."""

    def forward(
        self, state: torch.Tensor, messages: torch.Tensor, s_row: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Sum the neighbours' messages with the robot's row of S, then run to the next round."""
        agg = _aggregate(messages, s_row, mask)
        return self._run(state, agg, None)


def robot_stages(model: D2CoPlan) -> tuple[list[RobotStage], list[StageInfo]]:
    """The per-robot programs of ``model`` (eval mode) and what each reads and writes."""
    model = model.eval()
    plan = _Plan(model)
    stages: list[RobotStage] = []
    infos: list[StageInfo] = []
    n = len(plan.stages)
    prev_state = prev_msg = 0
    for i in range(n):
        stage: RobotStage = (EncodeStage if i == 0 else HopStage)(model, plan, i)
        stages.append(stage.eval())
        if i == n - 1:
            out_state, out_msg = model.n_actions, 0
        else:
            out_state, out_msg = plan.widths(i)
        name = "encode" if i == 0 else f"hop{i}"
        infos.append(StageInfo(name, prev_state, prev_msg, out_state, out_msg, i == n - 1))
        prev_state, prev_msg = out_state, out_msg
    return stages, infos


def example_inputs(
    model: D2CoPlan, info: StageInfo, max_neighbours: int = MAX_NEIGHBOURS
) -> tuple[torch.Tensor, ...]:
    """Inputs of the right shapes and dtypes for tracing one stage."""
    if info.name == "encode":
        w = model.half * 2 + 1
        return torch.zeros(1, model.in_channels, w, w), torch.zeros(1, 2)
    d = int(max_neighbours)
    return (
        torch.zeros(1, info.in_state),
        torch.zeros(d, info.in_message),
        torch.zeros(d),
        torch.zeros(d, dtype=torch.bool),
    )


def message_bytes(infos: list[StageInfo], bytes_per_value: int = 4) -> int:
    """Bytes one robot broadcasts per decision: every round's message, float32 by default."""
    return sum(i.out_message for i in infos) * bytes_per_value
