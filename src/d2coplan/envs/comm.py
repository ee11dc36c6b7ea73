"""What the policies read of a lossy radio: ``("agents", "heard")`` (:mod:`d2coplan.world.comm`)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

HEARD_KEY = ("agents", "heard")


def heard_of(tensordict: TensorDictBase) -> torch.Tensor | None:
    """``("agents", "heard")`` bool ``[M, N, R, N]`` over flattened leading dims, None without it."""
    heard = tensordict.get(HEARD_KEY, None)
    if heard is None:
        return None
    n = heard.shape[-1]
    return heard.reshape(-1, n, heard.shape[-2], n).bool()


def round_masks(heard: torch.Tensor, edge_index: torch.Tensor, rounds: int) -> list[torch.Tensor]:
    """Per round ``r < rounds``, which edges ``j -> i`` of ``edge_index [2, E]`` (node ``b N + i``)
    arrived: bool ``[E]``, from ``heard [M, N, R, N]``."""
    m, n, r = heard.shape[0], heard.shape[1], heard.shape[2]
    if rounds > r:
        raise ValueError(
            f"the planner takes {rounds} message rounds but ('agents', 'heard') holds {r}; build "
            f"the env with CommConfig(rounds >= {rounds})"
        )
    src, dst = edge_index[0], edge_index[1]
    got = heard.to(edge_index.device).reshape(m * n, r, n)[dst, :, src % n]  # [E, R]
    return [got[:, k] for k in range(rounds)]


SENT_KEY = ("agents", "sent")
"""With ``comm.delay = d > 0``: each robot's observation entries of step ``t - d`` (what its
messages of step ``t`` are computed from), the ``("agents", ...)`` keys but ``heard``."""


class DelayLine:
    """The last ``d + 1`` observations of every env: ``line(agents, fresh) -> agents of t - d``.

    ``agents``: the ``("agents", ...)`` TensorDict ``[B, N]`` of step ``t``; ``fresh`` bool ``[B]``
    (None: all), the envs that just reset: their line is refilled with this observation, so
    before ``d`` steps exist the oldest available one (step 0) comes out.
    """

    def __init__(self, delay: int) -> None:
        if isinstance(delay, bool) or not isinstance(delay, int) or delay < 1:
            raise ValueError(f"delay={delay!r} is out of range; allowed: an int >= 1")
        self.delay = delay
        self.line: TensorDictBase | None = None  # [B, d + 1, N], oldest first

    def __call__(self, agents: TensorDictBase, fresh: torch.Tensor | None) -> TensorDictBase:
        """Push step ``t``'s ``agents [B, N]``; the entries of step ``t - d``: ``[B, N]``."""
        now = agents.exclude("heard", "sent")
        b, n = now.batch_size
        full = now.unsqueeze(1).expand(b, self.delay + 1, n).clone()
        if self.line is None or fresh is None or bool(fresh.all()):
            self.line = full
        else:
            self.line = torch.cat([self.line[:, 1:], now.unsqueeze(1)], dim=1)
            if bool(fresh.any()):
                self.line[fresh] = full[fresh]
        return self.line[:, 0].clone()


def delayed_graph(
    now: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None],
    then: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None],
    masks: list[torch.Tensor] | None,
    rounds: int,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None, list[torch.Tensor]]:
    """One graph of ``2 n`` nodes from ``(node, pos, edge_index, edge_weight)`` of step ``t``
    (``now``, nodes ``[0, n)``: the receivers) and of step ``t - d`` (``then``, nodes
    ``[n, 2n)``: the senders). The senders run their own graph of ``t - d`` among themselves (their
    hidden state of every round is the one of then); receiver ``i`` hears sender ``j`` over the
    edges ``j -> i`` of step ``t``, kept in each of the ``rounds`` rounds by ``masks`` (bool
    ``[E]`` each; None: all), and nothing from the receivers (but a self-loop).
    -> ``(node, pos, edge_index, edge_weight, masks)`` of the ``2 n``-node graph."""
    (x_now, p_now, e_now, w_now), (x_then, p_then, e_then, w_then) = now, then
    n = x_now.shape[0]
    src = torch.where(e_now[0] == e_now[1], e_now[0], e_now[0] + n)  # a self-loop stays current
    edge_index = torch.cat([e_then + n, torch.stack([src, e_now[1]])], dim=1)
    weight = None if w_now is None or w_then is None else torch.cat([w_then, w_now])
    keep = torch.ones(e_then.shape[1], dtype=torch.bool, device=e_then.device)
    if masks is None:
        masks = [torch.ones(e_now.shape[1], dtype=torch.bool, device=e_now.device)] * rounds
    out = [torch.cat([keep, m.to(keep.device)]) for m in masks]
    return torch.cat([x_now, x_then]), torch.cat([p_now, p_then]), edge_index, weight, out
