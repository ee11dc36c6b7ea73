"""World geometry against cell-by-cell brute force."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from d2coplan.planners.reference import box_cells, coverage_ref, footprint_box, neighbours_ref
from d2coplan.world import (
    N_ACTIONS,
    Scenes,
    WorldConfig,
    adjacency,
    coverage,
    footprints,
    graph_shift,
    local_maps,
    sample_scenes,
    shift_operator,
    to_edge_index,
)

PAPER = WorldConfig()
SMALL = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0)


def brute_footprint_mask(cfg: WorldConfig, r: int, c: int, a: int) -> np.ndarray:
    """Cells seen while moving: every cell within Chebyshev r_s of any cell on the straight path."""
    g, rs = cfg.grid, cfg.sensing_range
    dr, dc = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))[a]
    path = []
    for k in range(cfg.step + 1):
        pr, pc = r + dr * k, c + dc * k
        if not (0 <= pr < g and 0 <= pc < g):
            break
        path.append((pr, pc))
    m = np.zeros((g, g), dtype=bool)
    for i in range(g):
        for j in range(g):
            m[i, j] = any(max(abs(i - pr), abs(j - pc)) <= rs for pr, pc in path)
    return m


def special_robots(g: int) -> torch.Tensor:
    """Corners, border midpoints, centre and two robots on one cell: long [1, 9, 2]."""
    pts = [
        (0, 0),
        (0, g - 1),
        (g - 1, 0),
        (g - 1, g - 1),
        (0, g // 2),
        (g // 2, 0),
        (g // 2, g // 2),
    ]
    pts += [(3, 5), (3, 5)]
    return torch.tensor([pts], dtype=torch.long)


@pytest.mark.parametrize("cfg", [SMALL, WorldConfig(grid=33, sensing_range=6, step=20)])
def test_footprints_match_swept_cells(cfg: WorldConfig) -> None:
    robots = special_robots(cfg.grid)
    fp = footprints(cfg, robots)[0]
    for i, (r, c) in enumerate(robots[0].tolist()):
        for a in range(N_ACTIONS):
            box = tuple(fp[i, a].tolist())
            assert box == footprint_box(cfg, r, c, a)
            np.testing.assert_array_equal(
                box_cells(box, cfg.grid), brute_footprint_mask(cfg, r, c, a)
            )


def test_footprint_sizes_at_paper_values() -> None:
    fp = footprints(PAPER, torch.tensor([[[50, 50]]]))[0, 0]
    sizes = [(int(b[1] - b[0] + 1), int(b[3] - b[2] + 1)) for b in fp]
    assert sizes == [(13, 13), (33, 13), (33, 13), (13, 33), (13, 33)]


@pytest.mark.parametrize("seed", range(4))
def test_local_maps_are_targets_in_the_plus(seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    cfg = SMALL
    s = sample_scenes(cfg, 2, 5, g)
    s.robots[0] = special_robots(cfg.grid)[0, :5]
    maps = local_maps(cfg, s)
    assert maps.shape == (2, 5, cfg.grid, cfg.grid) and maps.dtype == torch.float32
    for b in range(2):
        t = s.targets[b].numpy()
        for i, (r, c) in enumerate(s.robots[b].tolist()):
            window = np.zeros_like(t)
            for a in range(N_ACTIONS):
                window |= brute_footprint_mask(cfg, r, c, a)
            np.testing.assert_array_equal(maps[b, i].numpy().astype(bool), t & window)


def test_local_map_plus_has_paper_arms() -> None:
    s = Scenes(
        targets=torch.ones(1, 100, 100, dtype=torch.bool),
        robots=torch.tensor([[[50, 50]]]),
        batch_size=[1],
    )
    m = local_maps(PAPER, s)[0, 0]
    assert int(m.sum()) == 53 * 13 * 2 - 13 * 13
    assert m[50].sum() == 53 and m[:, 50].sum() == 53


@pytest.mark.parametrize("n", [1, 3, 12])
def test_coverage_matches_brute_force(n: int) -> None:
    g = torch.Generator().manual_seed(n)
    for cfg in (SMALL, PAPER):
        s = sample_scenes(cfg, 6, n, g)
        acts = torch.randint(0, N_ACTIONS, (6, n), generator=g)
        got = coverage(cfg, s, acts)
        for b in range(6):
            want = coverage_ref(cfg, s.targets[b].numpy(), s.robots[b].numpy(), acts[b].tolist())
            assert int(got[b]) == want
        assert (got <= s.targets.flatten(1).sum(1)).all()


def test_coverage_overlap_counts_once_and_empty_scene() -> None:
    robots = torch.tensor([[[20, 20], [20, 20]]])
    full = Scenes(targets=torch.ones(1, 40, 40, dtype=torch.bool), robots=robots, batch_size=[1])
    same = coverage(SMALL, full, torch.tensor([[0, 0]]))
    assert int(same) == 7 * 7
    empty = Scenes(targets=torch.zeros(1, 40, 40, dtype=torch.bool), robots=robots, batch_size=[1])
    assert int(coverage(SMALL, empty, torch.tensor([[1, 4]]))) == 0
    assert local_maps(SMALL, empty).sum() == 0


def test_sampling_is_reproducible_and_dense_as_spec() -> None:
    a = sample_scenes(PAPER, 8, 20, torch.Generator().manual_seed(3))
    b = sample_scenes(PAPER, 8, 20, torch.Generator().manual_seed(3))
    c = sample_scenes(PAPER, 8, 20, torch.Generator().manual_seed(4))
    assert torch.equal(a.targets, b.targets) and torch.equal(a.robots, b.robots)
    assert not torch.equal(a.targets, c.targets)
    counts = a.targets.flatten(1).sum(1).float()
    # 1500 draws with replacement from a peaked density leave about 1350-1400 distinct cells
    assert 1250 <= counts.mean() <= 1450
    assert a.robots.min() >= 0 and a.robots.max() < 100


def test_adjacency_matches_distance_loop() -> None:
    g = torch.Generator().manual_seed(0)
    for cfg, n in ((PAPER, 30), (SMALL, 12), (PAPER, 1)):
        s = sample_scenes(cfg, 5, n, g)
        s.robots[0, :2] = torch.tensor([[0, 0], [0, 0]]) if n >= 2 else s.robots[0, :2]
        adj = adjacency(cfg, s)
        for b in range(5):
            nb = neighbours_ref(cfg, s.robots[b].numpy())
            want = np.zeros((n, n), dtype=bool)
            for i, js in enumerate(nb):
                want[i, js] = True
            np.testing.assert_array_equal(adj[b].numpy(), want)


def test_adjacency_threshold_is_inclusive() -> None:
    robots = torch.tensor([[[0, 0], [12, 16], [0, 21]]])  # distances 20, 21
    adj = adjacency(PAPER, robots)[0]
    assert adj[0, 1] and adj[1, 0] and not adj[0, 2]


@pytest.mark.parametrize("kind", ["spectral", "symmetric"])
def test_graph_shift_properties(kind: str) -> None:
    s = sample_scenes(PAPER, 16, 20, torch.Generator().manual_seed(1))
    adj = adjacency(PAPER, s)
    S = graph_shift(adj, kind).double()
    assert torch.allclose(S, S.transpose(1, 2))
    assert (torch.diagonal(S, dim1=1, dim2=2) == 0).all()
    assert ((S != 0) == adj).all()
    lam = torch.linalg.eigvalsh(S).abs().amax(-1)
    has_edges = adj.flatten(1).any(1)
    assert torch.allclose(lam[has_edges], torch.ones_like(lam[has_edges]), atol=1e-5)
    lone = torch.tensor([[[0, 0], [99, 99]]])
    assert (graph_shift(adjacency(PAPER, lone), kind) == 0).all()


def test_edge_index_offsets_in_a_batch() -> None:
    s = sample_scenes(PAPER, 4, 10, torch.Generator().manual_seed(2))
    S = shift_operator(PAPER, s)
    ei, ew = to_edge_index(S)
    dense = torch.zeros(40, 40)
    dense[ei[1], ei[0]] = ew
    assert torch.equal(torch.block_diag(*S), dense)
    # no edge crosses scenes
    assert ((ei[0] // 10) == (ei[1] // 10)).all()


def test_config_validation_names_field_and_range() -> None:
    with pytest.raises(ValueError, match=r"grid=20 .*grid >= 33"):
        WorldConfig(grid=20)
    with pytest.raises(ValueError, match=r"density=0.0 .*\(0, 1\]"):
        WorldConfig(density=0.0)
    with pytest.raises(ValueError, match=r"density=1.5"):
        WorldConfig(density=1.5)
    with pytest.raises(ValueError, match=r"sensing_range=-1"):
        WorldConfig(sensing_range=-1)
    with pytest.raises(ValueError, match=r"max_components=5 .*>= 10"):
        WorldConfig(max_components=5)
    with pytest.raises(ValueError, match=r"graph_shift='laplacian'"):
        WorldConfig(graph_shift="laplacian")
    with pytest.raises(TypeError, match="sensing_rang"):
        WorldConfig.from_dict({"sensing_rang": 3})
    with pytest.raises(ValueError, match=r"n_robots=-2 .*>= 1"):
        sample_scenes(PAPER, 3, -2)
    with pytest.raises(ValueError, match=r"n_scenes=-1"):
        sample_scenes(PAPER, -1, 3)


def test_scenes_validation() -> None:
    t = torch.zeros(2, 40, 40, dtype=torch.bool)
    with pytest.raises(ValueError, match="off the grid"):
        Scenes(targets=t, robots=torch.tensor([[[0, 40]], [[1, 1]]]), batch_size=[2])
    with pytest.raises(ValueError, match="off the grid"):
        Scenes(targets=t, robots=torch.tensor([[[-1, 0]], [[1, 1]]]), batch_size=[2])
    with pytest.raises(ValueError, match=r"robots must be \[B, N, 2\]"):
        Scenes(targets=t, robots=torch.zeros(2, 3, 3, dtype=torch.long), batch_size=[2])
    with pytest.raises(ValueError, match=r"targets must be \[B, G, G\]"):
        Scenes(
            targets=torch.zeros(2, 40, 39, dtype=torch.bool),
            robots=torch.zeros(2, 1, 2, dtype=torch.long),
            batch_size=[2],
        )
    with pytest.raises(TypeError, match="torch.bool"):
        Scenes(targets=t.float(), robots=torch.zeros(2, 1, 2, dtype=torch.long), batch_size=[2])
    s = Scenes(targets=t, robots=torch.zeros(2, 1, 2, dtype=torch.long), batch_size=[2])
    with pytest.raises(ValueError, match="grid 40 but the WorldConfig has grid=100"):
        local_maps(PAPER, s)
    with pytest.raises(ValueError, match=r"action 5 is out of range; allowed: \[0, 4\]"):
        coverage(SMALL, s, torch.tensor([[5], [0]]))
    with pytest.raises(ValueError, match="actions must have shape"):
        coverage(SMALL, s, torch.tensor([[0, 0], [0, 0]]))
