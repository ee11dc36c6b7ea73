"""Neighbour search without ``N x N``: a cell list (grid hashing) in torch, batched over scenes.

Robots are bucketed into square cells of side ``max(radius, 1)``; a robot's neighbours within
``radius`` can only sit in the 3 x 3 block of cells around its own, so only those buckets are
compared. Memory and time grow with the number of candidate pairs (about ``9 N^2 r^2 / G^2`` per
scene at uniform density), not with ``N^2``. The dense :func:`~d2coplan.world.adjacency` (cdist)
stays the reference; :func:`neighbor_edges` picks the cell list automatically above
:data:`SPARSE_MIN_ROBOTS` robots.

Edge lists follow :func:`~d2coplan.world.to_edge_index`: node ids are ``b * N + i``, an edge
``j -> i`` is the column ``(j, i)`` (source row 0, target row 1), sorted by target, then source.
"""

from __future__ import annotations

import torch

from .config import WorldConfig
from .scenes import Scenes

#: Above this many robots per scene, :func:`neighbor_edges` (``method="auto"``) uses the cell list.
SPARSE_MIN_ROBOTS = 256

#: The 3 x 3 block of cell offsets a robot's neighbours can lie in: long ``[9, 2]``.
_OFFSETS = torch.tensor([[dr, dc] for dr in (-1, 0, 1) for dc in (-1, 0, 1)], dtype=torch.long)


def _positions(robots: Scenes | torch.Tensor) -> torch.Tensor:
    return robots.robots if isinstance(robots, Scenes) else robots


def _within(pi: torch.Tensor, pj: torch.Tensor, radius: float) -> torch.Tensor:
    """Euclidean ``|pi - pj| <= radius`` in float64, as ``cdist`` computes it: bool ``[E]``."""
    d = (pi.to(torch.float64) - pj.to(torch.float64)).square().sum(-1).sqrt()
    return d <= float(radius)


def adjacency(config: WorldConfig, robots: Scenes | torch.Tensor) -> torch.Tensor:
    """Robots i != j are neighbours when their Euclidean distance is <= comm_range: bool ``[B, N, N]``."""
    r = robots.robots if isinstance(robots, Scenes) else robots
    pos = r.to(torch.float64)
    dist = torch.cdist(pos, pos)
    n = r.shape[-2]
    eye = torch.eye(n, dtype=torch.bool, device=r.device)
    return (dist <= float(config.comm_range)) & ~eye


def cell_list_pairs(
    positions: torch.Tensor, radius: float, max_pairs: int = 1 << 22
) -> torch.Tensor:
    """All ordered pairs ``i != j`` of one batch within Euclidean ``radius`` (inclusive), by cell list.

    ``positions [B, N, 2]`` (long cells or float); returns long ``[2, E]`` of flat node ids
    ``b * N + i``, column ``(j, i)`` = source, target, sorted by target then source. Candidate pairs
    are expanded ``max_pairs`` at a time, so peak memory stays bounded on dense scenes.
    """
    b, n = positions.shape[:2]
    dev = positions.device
    empty = torch.zeros(2, 0, dtype=torch.long, device=dev)
    if b * n == 0 or not float(radius) >= 0:
        return empty
    pos = positions.reshape(b * n, 2)
    side = max(float(radius), 1.0)
    lo = pos.amin(0)
    cell = torch.floor((pos - lo).to(torch.float64) / side).long()  # [BN, 2], >= 0
    ncell = int(cell.max()) + 3  # one empty ring on the far side for the +1 offsets
    cell = cell + 1  # and one on the near side for the -1 offsets
    scene = torch.arange(b, device=dev).repeat_interleave(n)
    key = (scene * ncell + cell[:, 0]) * ncell + cell[:, 1]
    sorted_key, order = torch.sort(key, stable=True)
    # for every robot and each of the 9 neighbouring cells: the run of robots bucketed there
    off = _OFFSETS.to(dev)
    nkey = (scene[:, None] * ncell + cell[:, None, 0] + off[:, 0]) * ncell + cell[:, None, 1]
    nkey = nkey + off[:, 1]  # [BN, 9]
    start = torch.searchsorted(sorted_key, nkey)
    count = torch.searchsorted(sorted_key, nkey, right=True) - start
    total = count.sum(1)  # candidates per robot
    out_src, out_dst = [], []
    i0 = 0
    csum = total.cumsum(0)
    while i0 < b * n:
        # the next robots whose candidates fit in max_pairs (at least one robot)
        base = int(csum[i0 - 1]) if i0 else 0
        i1 = int(torch.searchsorted(csum, base + max_pairs, right=True))
        i1 = min(max(i1, i0 + 1), b * n)
        cnt = count[i0:i1].reshape(-1)
        st = start[i0:i1].reshape(-1)
        tgt = torch.arange(i0, i1, device=dev).repeat_interleave(9)
        tgt = tgt.repeat_interleave(cnt)
        first = torch.cumsum(cnt, 0) - cnt  # offset of each run in the expanded list
        rank = torch.arange(int(cnt.sum()), device=dev) - first.repeat_interleave(cnt)
        src = order[st.repeat_interleave(cnt) + rank]
        keep = (src != tgt) & _within(pos[tgt], pos[src], radius)
        out_src.append(src[keep])
        out_dst.append(tgt[keep])
        i0 = i1
    src, dst = torch.cat(out_src), torch.cat(out_dst)
    # targets come in order already; sort sources within each target
    perm = torch.argsort(dst * (b * n) + src)
    return torch.stack([src[perm], dst[perm]])


def dense_pairs(config: WorldConfig, robots: Scenes | torch.Tensor) -> torch.Tensor:
    """The same edge list as :func:`cell_list_pairs` from the dense ``adjacency`` (cdist): ``[2, E]``."""
    adj = adjacency(config, robots)
    n = adj.shape[-1]
    b, i, j = adj.nonzero(as_tuple=True)
    return torch.stack([b * n + j, b * n + i])


def neighbor_edges(
    config: WorldConfig, robots: Scenes | torch.Tensor, method: str = "auto"
) -> torch.Tensor:
    """Communication edges (distance <= ``comm_range``, no self-loops) of a batch: long ``[2, E]``.

    ``robots [B, N, 2]``; node ids ``b * N + i``, column ``(j, i)``, sorted by target then source.
    ``method``: ``dense`` (cdist, O(N^2)), ``cells`` (cell list) or ``auto`` (cells when
    ``N > SPARSE_MIN_ROBOTS``). Both give the same list.
    """
    pos = _positions(robots)
    if method == "auto":
        method = "cells" if pos.shape[-2] > SPARSE_MIN_ROBOTS else "dense"
    if method == "dense":
        return dense_pairs(config, pos)
    if method == "cells":
        return cell_list_pairs(pos, float(config.comm_range))
    raise ValueError(f"method={method!r} is unknown; allowed: ('auto', 'dense', 'cells')")


def scene_offsets(edge_index: torch.Tensor, n_scenes: int, n_robots: int) -> torch.Tensor:
    """Where each scene's edges start in a target-sorted edge list: long ``[B + 1]`` (CSR-style)."""
    scene = edge_index[1] // max(n_robots, 1)
    counts = torch.bincount(scene, minlength=n_scenes)
    out = torch.zeros(n_scenes + 1, dtype=torch.long, device=edge_index.device)
    out[1:] = counts.cumsum(0)
    return out


def padded_neighbors(
    edge_index: torch.Tensor, n_nodes: int, include_self: bool = True
) -> torch.Tensor:
    """Each node's neighbours (sources of its in-edges) as a padded table: long ``[n_nodes, M]``.

    Rows are sorted ascending; with ``include_self`` the node itself is merged in at its place;
    padding is ``-1``. ``M`` is the largest row (at least 1 with ``include_self``).
    """
    src, dst = edge_index[0], edge_index[1]
    dev = edge_index.device
    if include_self:
        self_ids = torch.arange(n_nodes, device=dev)
        src = torch.cat([src, self_ids])
        dst = torch.cat([dst, self_ids])
        perm = torch.argsort(dst * max(n_nodes, 1) + src)
        src, dst = src[perm], dst[perm]
    deg = torch.bincount(dst, minlength=n_nodes)
    m = int(deg.max()) if deg.numel() else 0
    first = torch.cumsum(deg, 0) - deg
    rank = torch.arange(dst.numel(), device=dev) - first[dst]
    table = torch.full((n_nodes, m), -1, dtype=torch.long, device=dev)
    table[dst, rank] = src
    return table
