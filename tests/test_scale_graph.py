"""Big-world graph paths: cell-list neighbours, Lanczos lambda_max and the sparse shift operator
against the dense references (cdist adjacency, eigvalsh, graph_shift)."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from d2coplan.data import graph_batch
from d2coplan.world import (
    WorldConfig,
    adjacency,
    cell_list_pairs,
    graph_shift,
    lambda_max,
    neighbor_edges,
    padded_neighbors,
    sample_scenes,
    scene_offsets,
    shift_operator,
    sparse_graph_shift,
    sparse_shift_operator,
    to_edge_index,
)
from d2coplan.world.neighbors import dense_pairs


def _dense_edges(adj: torch.Tensor) -> torch.Tensor:
    """Reference edge list from a dense bool adjacency ``[B, N, N]`` (target-major order)."""
    n = adj.shape[-1]
    b, i, j = adj.nonzero(as_tuple=True)
    return torch.stack([b * n + j, b * n + i])


def _border_scene(radius: float, g: int, n: int, seed: int) -> torch.Tensor:
    """Robots on bucket borders (multiples of the cell side) and pairs at exactly ``radius``."""
    gen = torch.Generator().manual_seed(seed)
    side = max(radius, 1.0)
    k = max(1, int((g - 1) // side))
    on_border = (torch.randint(0, k + 1, (n, 2), generator=gen).double() * side).floor().long()
    r = on_border.clamp(0, g - 1)
    # Pythagorean partners at distance exactly radius when it is an integer
    ri = int(radius)
    if ri == radius and ri > 0:
        for a, bb in ((0, ri), (ri, 0), (3 * ri // 5, 4 * ri // 5)):
            if a * a + bb * bb == ri * ri and r.shape[0] >= 2:
                i = int(torch.randint(0, n - 1, (1,), generator=gen))
                r[i + 1] = (r[i] + torch.tensor([a, bb])).clamp(0, g - 1)
    return r


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 60),
    b=st.integers(1, 4),
    radius=st.sampled_from([0.0, 0.5, 1.0, 5.0, 7.5, 10.0, 20.0, 25.0, 1000.0]),
    border=st.booleans(),
)
def test_cell_list_equals_dense_cdist(
    seed: int, n: int, b: int, radius: float, border: bool
) -> None:
    g = 60
    gen = torch.Generator().manual_seed(seed)
    if border:
        robots = torch.stack([_border_scene(radius, g, n, seed + i) for i in range(b)])
    else:
        robots = torch.randint(0, g, (b, n, 2), generator=gen)
    cfg = WorldConfig(grid=g, comm_range=radius, step=5, sensing_range=2)
    want = _dense_edges(adjacency(cfg, robots))
    got = cell_list_pairs(robots, radius)
    assert torch.equal(got, want)
    assert torch.equal(neighbor_edges(cfg, robots, "cells"), want)
    assert torch.equal(neighbor_edges(cfg, robots, "dense"), want)


def test_cell_list_distance_exactly_comm_range_is_inclusive() -> None:
    # (0,0)-(12,16) and (0,0)-(0,20) are at exactly 20 (and both on bucket borders of side 20);
    # (0,0)-(0,21) and (20, 20)-(40, 41) are just out
    robots = torch.tensor([[[0, 0], [12, 16], [0, 20], [0, 21], [20, 20], [40, 41], [40, 40]]])
    cfg = WorldConfig()
    got = cell_list_pairs(robots, 20.0)
    assert torch.equal(got, dense_pairs(cfg, robots))
    pairs = {tuple(p) for p in got.T.tolist()}
    assert (1, 0) in pairs and (2, 0) in pairs and (0, 1) in pairs
    assert (3, 0) not in pairs and (5, 4) not in pairs and (6, 4) not in pairs
    assert (6, 5) in pairs and (0, 0) not in pairs


def test_cell_list_on_paper_scenes_and_chunked_expansion() -> None:
    cfg = WorldConfig(grid=300)
    s = sample_scenes(cfg, 3, 300, torch.Generator().manual_seed(0))
    s.robots[0, :6] = torch.tensor([[0, 0], [20, 0], [40, 0], [0, 20], [20, 20], [299, 299]])
    want = _dense_edges(adjacency(cfg, s))
    assert want.shape[1] > 0
    assert torch.equal(cell_list_pairs(s.robots, 20.0), want)
    # a tiny expansion budget runs robot by robot and must give the same list
    assert torch.equal(cell_list_pairs(s.robots, 20.0, max_pairs=7), want)
    assert torch.equal(neighbor_edges(cfg, s), want)  # auto: N = 300 > 256 uses the cell list
    # scene offsets: edges of scene k are the slice [off[k], off[k+1])
    off = scene_offsets(want, 3, 300)
    for k in range(3):
        part = want[:, off[k] : off[k + 1]]
        assert ((part // 300) == k).all()
        assert part.shape[1] == int(adjacency(cfg, s)[k].sum())


def test_padded_neighbors_are_adjacency_rows() -> None:
    cfg = WorldConfig()
    s = sample_scenes(cfg, 2, 40, torch.Generator().manual_seed(3))
    adj = adjacency(cfg, s)
    table = padded_neighbors(neighbor_edges(cfg, s, "cells"), 80)
    hood = (adj | torch.eye(40, dtype=torch.bool)).reshape(80, 40)
    for i in range(80):
        row = table[i][table[i] >= 0]
        want = hood[i].nonzero().squeeze(1) + (i // 40) * 40
        assert torch.equal(row, want)


def _edges_of(a: torch.Tensor) -> torch.Tensor:
    return _dense_edges(a.bool())


@pytest.mark.parametrize(
    "shape", ["random", "disconnected", "no_edges", "single", "path", "complete", "star"]
)
def test_lambda_max_equals_eigvalsh(shape: str) -> None:
    gen = torch.Generator().manual_seed(7)
    if shape == "random":
        cfg = WorldConfig(grid=200)
        adj = adjacency(cfg, sample_scenes(cfg, 5, 150, gen))
    elif shape == "disconnected":
        # two far-apart clusters of different sizes, plus isolated robots
        r = torch.cat(
            [
                torch.randint(0, 15, (12, 2), generator=gen),
                torch.randint(0, 10, (5, 2), generator=gen) + 200,
                torch.tensor([[100, 100], [300, 10]]),
            ]
        )
        adj = adjacency(WorldConfig(grid=400), r[None])
    elif shape == "no_edges":
        adj = torch.zeros(3, 9, 9, dtype=torch.bool)
    elif shape == "single":
        adj = torch.zeros(2, 1, 1, dtype=torch.bool)
    elif shape == "path":  # bipartite: lambda_min = -lambda_max
        n = 64
        adj = torch.zeros(1, n, n, dtype=torch.bool)
        ar = torch.arange(n - 1)
        adj[0, ar, ar + 1] = adj[0, ar + 1, ar] = True
    elif shape == "complete":
        adj = ~torch.eye(30, dtype=torch.bool)[None]
    else:
        adj = torch.zeros(1, 20, 20, dtype=torch.bool)
        adj[0, 0, 1:] = adj[0, 1:, 0] = True
    b, n = adj.shape[:2]
    want = torch.linalg.eigvalsh(adj.double())[..., -1].clamp_min(0)
    got = lambda_max(_edges_of(adj), b, n)
    assert torch.allclose(got, want, rtol=1e-10, atol=1e-10), (got, want)
    if shape == "path":
        assert abs(float(got[0]) - 2 * math.cos(math.pi / 65)) < 1e-10


@pytest.mark.parametrize("kind", ["spectral", "symmetric"])
@pytest.mark.parametrize("grid,n,b", [(100, 20, 8), (100, 300, 2), (300, 300, 2), (40, 3, 4)])
def test_sparse_shift_operator_equals_dense(kind: str, grid: int, n: int, b: int) -> None:
    cfg = WorldConfig(grid=max(grid, 33), graph_shift=kind)
    s = sample_scenes(cfg, b, n, torch.Generator().manual_seed(grid + n))
    ei, ew = to_edge_index(shift_operator(cfg, s))
    for method in ("cells", "dense", "auto"):
        ei2, ew2 = sparse_shift_operator(cfg, s, method)
        assert torch.equal(ei2, ei)
        assert torch.allclose(ew2, ew, rtol=1e-6, atol=0)
    adj = adjacency(cfg, s)
    w = sparse_graph_shift(_edges_of(adj), b, n, kind)
    dense = graph_shift(adj, kind)
    assert torch.allclose(w, dense[adj], rtol=1e-6)


def test_sparse_graph_shift_unknown_kind() -> None:
    with pytest.raises(ValueError, match=r"graph_shift='laplacian' is unknown"):
        sparse_graph_shift(torch.zeros(2, 0, dtype=torch.long), 1, 3, "laplacian")


@pytest.mark.parametrize("kind", ["spectral", "symmetric"])
def test_graph_batch_sparse_path_equals_dense(kind: str) -> None:
    cfg = WorldConfig(grid=300, graph_shift=kind)
    s = sample_scenes(cfg, 2, 300, torch.Generator().manual_seed(5))
    x = torch.zeros(2, 300, 1, 53, 53)
    dense = graph_batch(cfg, s.robots, local_window=x, sparse=False)
    sparse = graph_batch(cfg, s.robots, local_window=x, sparse=True)
    auto = graph_batch(cfg, s.robots, local_window=x)  # N = 300 > 256: sparse
    assert torch.equal(sparse.edge_index, dense.edge_index)
    assert torch.allclose(sparse.edge_weight, dense.edge_weight, rtol=1e-6, atol=0)
    assert torch.equal(auto.edge_index, sparse.edge_index)
    assert torch.equal(auto.edge_weight, sparse.edge_weight)


def test_graph_batch_large_n_never_builds_dense(monkeypatch: pytest.MonkeyPatch) -> None:
    import d2coplan.batch as batch_mod

    def boom(*args, **kwargs):
        raise AssertionError("dense N x N shift operator built at large N")

    cfg = WorldConfig(grid=400)
    s = sample_scenes(cfg, 1, 400, torch.Generator().manual_seed(6))
    want = graph_batch(cfg, s.robots, local_window=torch.zeros(1, 400, 1, 53, 53), sparse=False)
    monkeypatch.setattr(batch_mod, "shift_operator", boom)
    got = graph_batch(cfg, s.robots, local_window=torch.zeros(1, 400, 1, 53, 53))
    assert torch.equal(got.edge_index, want.edge_index)
    with pytest.raises(AssertionError, match="dense"):
        graph_batch(cfg, s.robots[:, :200], local_window=torch.zeros(1, 200, 1, 53, 53))


def test_lambda_max_with_near_equal_components_and_large_components() -> None:
    # a scene whose two largest components have nearly equal top eigenvalues: one Lanczos over
    # the whole scene stalled here (residual test on a mixed eigenvector)
    cfg = WorldConfig(grid=1000)
    s = sample_scenes(cfg, 1, 2000, torch.Generator().manual_seed(3000))
    want = torch.linalg.eigvalsh(adjacency(cfg, s).double())[..., -1]
    got = lambda_max(cell_list_pairs(s.robots, 20.0), 1, 2000)
    assert torch.allclose(got, want, rtol=1e-10, atol=0)
    # components larger than dense_max go through Lanczos: a giant component, and dense_max=4
    # sends medium ones there too
    for grid, n, dmax in ((100, 600, 64), (300, 300, 4)):
        cfg = WorldConfig(grid=grid)
        s = sample_scenes(cfg, 2, n, torch.Generator().manual_seed(grid))
        want = torch.linalg.eigvalsh(adjacency(cfg, s).double())[..., -1]
        got = lambda_max(cell_list_pairs(s.robots, 20.0), 2, n, dense_max=dmax)
        assert torch.allclose(got, want, rtol=1e-10, atol=0)


def _components_ref(adj: torch.Tensor) -> list[int]:
    """Smallest node id of each node's component, by breadth-first search."""
    n = adj.shape[0]
    label = [-1] * n
    for s in range(n):
        if label[s] < 0:
            label[s], todo = s, [s]
            while todo:
                u = todo.pop()
                for v in adj[u].nonzero().squeeze(1).tolist():
                    if label[v] < 0:
                        label[v] = s
                        todo.append(v)
    return label


def test_connected_components_match_bfs() -> None:
    from d2coplan.world.graph import connected_components

    cfg = WorldConfig(grid=200)
    s = sample_scenes(cfg, 1, 150, torch.Generator().manual_seed(8))
    adj = adjacency(cfg, s)
    got = connected_components(_dense_edges(adj), 150)
    assert got.tolist() == _components_ref(adj[0])
    assert 1 < len(set(got.tolist())) < 150  # several components, not all singletons
