"""Imperfect communication: one seeded model of lost messages, used by every planner here.

A decision takes ``R`` message rounds (DG: one, each neighbour's id, cell and window; D2CoPlan: one
per graph-layer round, :func:`~d2coplan.nn.message_rounds`). In every round each message from
robot ``j`` to a neighbour ``i`` is lost independently with probability ``drop``. The outcome is
``heard`` bool ``[B, N, R, N]``: ``heard[b, i, r, j]`` is True when robot ``i`` received robot
``j``'s message of round ``r`` (never for a non-neighbour, never ``i == j``). A robot aggregates only
what it heard: D2CoPlan masks the lost edges of that round, DG runs its greedy over the neighbours
it heard from (round 0).

The draws come from the channel's own generator (the env's scene stream is untouched) as one
uniform ``u [B, N, R, N]`` per decision, and ``heard = adjacency & (u >= drop)``: channels of the
same seed at different ``drop`` see the same ``u`` (common random numbers, so a higher ``drop``
loses a superset of the messages), and ``drop = 0`` keeps every message.

``delay = d`` (closed loop only): a neighbour's message is ``d`` steps old, computed from its cell
and window of step ``t - d`` (:class:`~d2coplan.envs.CoverageEnv` keeps the last ``d + 1``
observations; before ``d`` steps exist the oldest available one, step 0 of the episode, is sent).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class CommConfig:
    """``drop`` in [0, 1] (per message and round), ``rounds`` >= 1 message rounds per decision,
    ``seed`` >= 0 of the channel's generator, ``delay`` >= 0 steps of message age (closed loop)."""

    drop: float = 0.0
    rounds: int = 1
    seed: int = 0
    delay: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.drop, bool) or not 0.0 <= float(self.drop) <= 1.0:
            raise ValueError(f"comm.drop={self.drop!r} is out of range; allowed: 0 <= drop <= 1")
        if isinstance(self.rounds, bool) or not isinstance(self.rounds, int) or self.rounds < 1:
            raise ValueError(f"comm.rounds={self.rounds!r} is out of range; allowed: an int >= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"comm.seed={self.seed!r} is out of range; allowed: an int >= 0")
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 0:
            raise ValueError(f"comm.delay={self.delay!r} is out of range; allowed: an int >= 0")


def drop_messages(adj: torch.Tensor, drop: float, u: torch.Tensor) -> torch.Tensor:
    """Messages that arrive: ``adj`` bool ``[B, N, N]`` (``adj[b, i, j]``: ``i`` and ``j`` are
    neighbours), ``u`` uniform ``[B, N, R, N]`` -> ``heard`` bool ``[B, N, R, N]``."""
    if adj.dim() != 3 or u.dim() != 4 or u.shape[:2] != adj.shape[:2] or u.shape[3] != adj.shape[2]:
        raise ValueError(
            f"adj {list(adj.shape)} and u {list(u.shape)} do not fit; expected [B, N, N] and "
            "[B, N, R, N]"
        )
    return adj.bool()[:, :, None, :] & (u >= float(drop))


class Channel:
    """The seeded lossy radio of :class:`CommConfig`: ``channel(adj) -> heard [B, N, R, N]``."""

    def __init__(self, config: CommConfig, device: str | torch.device = "cpu") -> None:
        if not isinstance(config, CommConfig):
            raise TypeError(f"comm must be a CommConfig, got {type(config).__name__}")
        self.config = config
        self.generator = torch.Generator(device=device).manual_seed(config.seed)

    def __call__(self, adj: torch.Tensor) -> torch.Tensor:
        """One decision's arrivals over the neighbour graph ``adj`` bool ``[B, N, N]``:
        ``heard`` bool ``[B, N, R, N]``."""
        b, n = adj.shape[0], adj.shape[-1]
        u = torch.rand(
            b, n, self.config.rounds, n, generator=self.generator, device=self.generator.device
        )
        return drop_messages(adj.to(u.device), self.config.drop, u).to(adj.device)

    def __repr__(self) -> str:
        c = self.config
        return f"Channel(drop={c.drop}, rounds={c.rounds}, seed={c.seed}, delay={c.delay})"
