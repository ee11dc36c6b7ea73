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
