"""The communication graph: adjacency, graph shift operator and PyG edge lists (pure torch)."""

from __future__ import annotations

import torch

from .config import WorldConfig
from .scenes import Scenes


def adjacency(config: WorldConfig, robots: Scenes | torch.Tensor) -> torch.Tensor:
    """Robots i != j are neighbours when their Euclidean distance is <= comm_range: bool ``[B, N, N]``."""
    r = robots.robots if isinstance(robots, Scenes) else robots
    pos = r.to(torch.float64)
    dist = torch.cdist(pos, pos)
    n = r.shape[-2]
    eye = torch.eye(n, dtype=torch.bool, device=r.device)
    return (dist <= float(config.comm_range)) & ~eye


def graph_shift(adj: torch.Tensor, kind: str = "spectral") -> torch.Tensor:
    """Normalised graph shift operator S from a bool adjacency ``[B, N, N]``: float ``[B, N, N]``.

    ``spectral`` divides by the largest eigenvalue (spectral radius 1, or all zero without edges);
    ``symmetric`` is D^-1/2 A D^-1/2 (isolated robots get zero rows).
    """
    a = adj.to(torch.float64)
    if kind == "spectral":
        if a.shape[-1] == 0:
            return a.float()
        lam = torch.linalg.eigvalsh(a)[..., -1]  # symmetric: eigenvalues ascending
        lam = torch.where(lam > 1e-9, lam, torch.ones_like(lam))
        s = a / lam[..., None, None]
    elif kind == "symmetric":
        deg = a.sum(-1)
        inv = torch.where(deg > 0, deg.clamp(min=1).rsqrt(), torch.zeros_like(deg))
        s = inv[..., :, None] * a * inv[..., None, :]
    else:
        raise ValueError(f"graph_shift={kind!r} is unknown; allowed: ('spectral', 'symmetric')")
    return s.float()


def shift_operator(config: WorldConfig, robots: Scenes | torch.Tensor) -> torch.Tensor:
    """Graph shift operator of the communication graph per ``config.graph_shift``: float ``[B, N, N]``."""
    return graph_shift(adjacency(config, robots), config.graph_shift)


def to_edge_index(shift: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Dense per-scene operator ``[B, N, N]`` to PyG ``edge_index [2, E]`` and ``edge_weight [E]``.

    Node ids are offset by ``b * N``; an edge ``j -> i`` (source row 0, target row 1) carries
    ``S[b, i, j]``, so PyG's sum aggregation at ``i`` computes ``(S x)_i``.
    """
    b, i, j = shift.nonzero(as_tuple=True)
    n = shift.shape[-1]
    edge_index = torch.stack([b * n + j, b * n + i])
    return edge_index, shift[b, i, j]
