"""The communication graph: adjacency, graph shift operator and PyG edge lists (pure torch).

Two paths give the same operator: the dense one (``adjacency`` -> ``graph_shift`` ->
``to_edge_index``, O(N^2) memory and a dense ``eigvalsh``, the reference) and the sparse one
(:func:`sparse_shift_operator`: cell-list edges, ``lambda_max`` by Lanczos on the edge list, or the
locally computable D^-1/2 A D^-1/2), which never builds ``N x N``.

Which a robot can compute: ``spectral`` divides by the whole graph's largest eigenvalue, a team
quantity no robot knows; ``symmetric`` needs each neighbour's degree (one number in its message);
``degree`` (D^-1 A, the mean over the neighbours) needs only the robot's own neighbour count.
All three have spectral radius <= 1 (``degree``: every row of a non-isolated robot sums to 1).
"""

from __future__ import annotations

import torch

from .config import GRAPH_SHIFTS as SHIFTS
from .config import WorldConfig
from .neighbors import adjacency, neighbor_edges
from .scenes import Scenes


def graph_shift(adj: torch.Tensor, kind: str = "spectral") -> torch.Tensor:
    """Normalised graph shift operator S from a bool adjacency ``[B, N, N]``: float ``[B, N, N]``.

    ``spectral`` divides by the largest eigenvalue (spectral radius 1, or all zero without edges);
    ``symmetric`` is D^-1/2 A D^-1/2 and ``degree`` D^-1 A, ``S_ij = 1 / deg_i`` (isolated robots
    get zero rows).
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
    elif kind == "degree":
        deg = a.sum(-1, keepdim=True)
        s = a / deg.clamp(min=1)
    else:
        raise ValueError(f"graph_shift={kind!r} is unknown; allowed: {SHIFTS}")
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


def _spmv(edge_index: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``(A x)_i = sum over edges j -> i of x_j`` for a binary edge list: ``x [n, k] -> [n, k]``."""
    return torch.zeros_like(x).index_add_(0, edge_index[1], x[edge_index[0]])


def connected_components(edge_index: torch.Tensor, n_nodes: int) -> torch.Tensor:
    """Each node's component, labelled by its smallest node id: long ``[n_nodes]``.

    Min-label propagation over a symmetric edge list ``[2, E]`` with pointer jumping.
    """
    labels = torch.arange(n_nodes, device=edge_index.device)
    src, dst = edge_index[0], edge_index[1]
    while True:
        new = labels.scatter_reduce(0, dst, labels[src], reduce="amin")
        new = new[new]  # jump: a label's own label is in the same component and not larger
        if torch.equal(new, labels):
            return labels
        labels = new


def _lanczos_top(
    edge_index: torch.Tensor, start: torch.Tensor, tol: float, krylov: int, max_restarts: int
) -> torch.Tensor:
    """Largest eigenvalue of each group's block of a symmetric binary matrix: float64 ``[C]``.

    ``start [C, S]`` is nonnegative (zero on padding); edges index the flat ``C * S`` nodes and
    stay inside their group. Lanczos with full reorthogonalisation, restarted from the top Ritz
    vector until every group's residual ``|A y - theta y| <= tol * max(theta, 1)``.
    """
    c, sz = start.shape
    dev = start.device
    m = max(1, min(krylov, sz))
    y = start.to(torch.float64)
    lam = torch.zeros(c, dtype=torch.float64, device=dev)
    todo = torch.ones(c, dtype=torch.bool, device=dev)
    for _ in range(max_restarts):
        y = y / y.norm(dim=1, keepdim=True).clamp_min(1e-300)
        q = torch.zeros(m + 1, c, sz, dtype=torch.float64, device=dev)
        alpha = torch.zeros(c, m, dtype=torch.float64, device=dev)
        beta = torch.zeros(c, m, dtype=torch.float64, device=dev)
        q[0] = y
        for k in range(m):
            w = _spmv(edge_index, q[k].reshape(c * sz, 1)).view(c, sz)
            alpha[:, k] = (w * q[k]).sum(1)
            for _ in range(2):  # full reorthogonalisation, twice is enough
                coef = torch.einsum("kbn,bn->kb", q[: k + 1], w)
                w = w - torch.einsum("kb,kbn->bn", coef, q[: k + 1])
            bk = w.norm(dim=1)
            # an invariant subspace (breakdown): the Ritz values are exact; stop extending
            live = bk > 1e-10 * alpha[:, : k + 1].abs().amax(1).clamp_min(1.0)
            beta[:, k] = torch.where(live, bk, torch.zeros_like(bk))
            q[k + 1] = torch.where(live[:, None], w / bk.clamp_min(1e-300)[:, None], 0.0)
        t = torch.diag_embed(alpha) + torch.diag_embed(beta[:, :-1], 1)
        theta, vecs = torch.linalg.eigh(t + torch.diag_embed(beta[:, :-1], -1))
        top, vec = theta[:, -1], vecs[:, :, -1]
        ritz = torch.einsum("bm,mbn->bn", vec, q[:m])
        res = _spmv(edge_index, ritz.reshape(c * sz, 1)).view(c, sz) - top[:, None] * ritz
        lam = torch.where(todo, top, lam)
        todo = todo & (res.norm(dim=1) > tol * top.abs().clamp_min(1.0))
        if not bool(todo.any()):
            return lam
        # restart from the Ritz vector, kept positive on the group (the Perron vector is)
        y = torch.where(start > 0, ritz.abs() + 1e-3 * ritz.abs().amax(1, keepdim=True), 0.0)
    raise RuntimeError(f"lambda_max: Lanczos did not reach tol={tol} in {max_restarts} restarts")


def lambda_max(
    edge_index: torch.Tensor,
    n_scenes: int,
    n_robots: int,
    tol: float = 1e-12,
    krylov: int = 48,
    max_restarts: int = 200,
    dense_max: int = 64,
) -> torch.Tensor:
    """Largest eigenvalue of each scene's symmetric binary adjacency, from its edge list: float64 ``[B]``.

    ``edge_index [2, E]`` with node ids ``b * N + i`` and both directions of every edge. The
    adjacency is block-diagonal over connected components, so lambda_max is the largest of the
    components' own: components of at most ``dense_max`` robots (nearly all of them at the paper's
    densities) get a batched dense ``eigvalsh`` of their small block; larger ones Lanczos (see
    :func:`_lanczos_top`; a connected graph's top eigenvalue is simple, so the residual test
    converges, where near-equal eigenvalues of two components would stall it). No edges: 0.
    """
    b, n = n_scenes, n_robots
    dev = edge_index.device
    lam = torch.zeros(b, dtype=torch.float64, device=dev)
    if b == 0 or n == 0 or edge_index.shape[1] == 0:
        return lam
    labels = connected_components(edge_index, b * n)
    comp_ids, comp = torch.unique(labels, return_inverse=True)  # node -> component index
    n_comp = comp_ids.numel()
    size = torch.bincount(comp, minlength=n_comp)
    order = torch.argsort(comp, stable=True)
    first = torch.cumsum(size, 0) - size
    rank = torch.empty_like(comp)
    rank[order] = torch.arange(b * n, device=dev) - first[comp[order]]  # node's slot in its block
    lam_c = torch.zeros(n_comp, dtype=torch.float64, device=dev)
    src, dst = edge_index[0], edge_index[1]
    edge_comp = comp[dst]
    # size buckets: (lo, hi] -> blocks of side hi (dense) or of the largest size (Lanczos)
    bounds = [1, *[2**k for k in range(2, 64) if 2**k < dense_max], dense_max]
    buckets = [(lo, hi, True) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    if int(size.max()) > dense_max:
        buckets.append((dense_max, int(size.max()), False))
    for lo, hi, dense in buckets:
        sel = (size > lo) & (size <= hi)
        if not bool(sel.any()):
            continue
        slot = torch.full((n_comp,), -1, dtype=torch.long, device=dev)
        picked = sel.nonzero().squeeze(1)
        slot[picked] = torch.arange(picked.numel(), device=dev)
        e = slot[edge_comp] >= 0
        k = slot[edge_comp[e]]
        if dense:
            blocks = torch.zeros(picked.numel(), hi, hi, dtype=torch.float64, device=dev)
            blocks[k, rank[dst[e]], rank[src[e]]] = 1.0
            lam_c[picked] = torch.linalg.eigvalsh(blocks)[:, -1]
        else:
            local = torch.stack([k * hi + rank[src[e]], k * hi + rank[dst[e]]])
            start = (torch.arange(hi, device=dev) < size[picked, None]).double()
            lam_c[picked] = _lanczos_top(local, start, tol, krylov, max_restarts)
    lam.scatter_reduce_(0, comp_ids // n, lam_c, reduce="amax")
    return lam.clamp_min(0.0)


def sparse_graph_shift(
    edge_index: torch.Tensor, n_scenes: int, n_robots: int, kind: str = "spectral"
) -> torch.Tensor:
    """Weights of the normalised shift operator on a binary edge list: float ``[E]``.

    The same values as :func:`graph_shift` at the same edges: ``spectral`` divides by each scene's
    :func:`lambda_max` (Lanczos, no dense ``eigvalsh``), ``symmetric`` is ``1 / sqrt(d_i d_j)``,
    ``degree`` ``1 / d_i`` at the edge ``j -> i``.
    """
    src, dst = edge_index[0], edge_index[1]
    if kind == "spectral":
        lam = lambda_max(edge_index, n_scenes, n_robots)
        lam = torch.where(lam > 1e-9, lam, torch.ones_like(lam))
        w = 1.0 / lam[dst // max(n_robots, 1)]
    elif kind == "symmetric":
        deg = torch.bincount(dst, minlength=n_scenes * n_robots).to(torch.float64)
        w = (deg[src] * deg[dst]).rsqrt()
    elif kind == "degree":
        deg = torch.bincount(dst, minlength=n_scenes * n_robots).to(torch.float64)
        w = 1.0 / deg[dst]
    else:
        raise ValueError(f"graph_shift={kind!r} is unknown; allowed: {SHIFTS}")
    return w.float()


def sparse_shift_operator(
    config: WorldConfig, robots: Scenes | torch.Tensor, method: str = "auto"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Shift operator as PyG ``edge_index [2, E]``, ``edge_weight [E]`` without ``N x N`` at large N.

    Robots ``[B, N, 2]``; equals ``to_edge_index(shift_operator(config, robots))`` (same edges, same
    order, weights up to float rounding). ``method`` is :func:`~d2coplan.world.neighbors.neighbor_edges`'s.
    """
    r = robots.robots if isinstance(robots, Scenes) else robots
    b, n = r.shape[:2]
    edge_index = neighbor_edges(config, r, method)
    return edge_index, sparse_graph_shift(edge_index, b, n, config.graph_shift)
