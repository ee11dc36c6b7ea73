"""Big-world planner paths: the rounds Expert and the windowed DG against the loop references and
against the dense/sequential paths on the same scenes."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from d2coplan.planners import DecentralizedGreedy, Expert
from d2coplan.planners.greedy import greedy_assign, greedy_assign_rounds, interaction_pairs
from d2coplan.planners.reference import dg_ref, expert_ref
from d2coplan.world import Scenes, WorldConfig, footprints, sample_scenes

PAPER = WorldConfig()
SMALL = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0)
TIES = WorldConfig(grid=20, sensing_range=2, step=4, comm_range=6.0, density=0.02)


@pytest.mark.parametrize("cfg", [PAPER, SMALL, TIES], ids=["paper", "small", "ties"])
@pytest.mark.parametrize("n", [1, 2, 5, 13, 50])
def test_rounds_expert_and_windowed_dg_match_loop_reference(cfg: WorldConfig, n: int) -> None:
    s = sample_scenes(cfg, 6, n, torch.Generator().manual_seed(200 + n))
    assert torch.equal(Expert(cfg, engine="rounds")(s), expert_ref(cfg, s))
    assert torch.equal(DecentralizedGreedy(cfg, neighbors="cells")(s), dg_ref(cfg, s))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 14),
    grid=st.sampled_from([24, 40, 64]),
    density=st.sampled_from([0.005, 0.05, 0.3, 1.0]),
)
def test_rounds_expert_matches_reference_hypothesis(
    seed: int, n: int, grid: int, density: float
) -> None:
    cfg = WorldConfig(grid=grid, sensing_range=2, step=5, comm_range=7.0, density=density)
    s = sample_scenes(cfg, 3, n, torch.Generator().manual_seed(seed))
    assert torch.equal(Expert(cfg, engine="rounds")(s), expert_ref(cfg, s))
    assert torch.equal(DecentralizedGreedy(cfg)(s), dg_ref(cfg, s))


def test_rounds_ties_and_empty_maps() -> None:
    t = torch.ones(1, 100, 100, dtype=torch.bool)
    s = Scenes(targets=t, robots=torch.tensor([[[50, 50], [50, 50]]]), batch_size=[1])
    assert Expert(PAPER, engine="rounds")(s).tolist() == [[1, 2]]
    empty = Scenes(targets=~t, robots=torch.tensor([[[50, 50], [10, 10]]]), batch_size=[1])
    assert Expert(PAPER, engine="rounds")(empty).tolist() == [[0, 0]]


def test_interaction_pairs_cover_every_intersecting_candidate() -> None:
    cfg = WorldConfig(grid=200)
    s = sample_scenes(cfg, 2, 80, torch.Generator().manual_seed(4))
    fp = footprints(cfg, s)  # [2, 80, 5, 4]
    pairs = {tuple(p) for p in interaction_pairs(fp).T.tolist()}
    for b in range(2):
        f = fp[b]
        r0, r1, c0, c1 = (f[..., k] for k in range(4))  # [80, 5]
        meet = (
            (
                (r0[:, None, :, None] <= r1[None, :, None, :])
                & (r0[None, :, None, :] <= r1[:, None, :, None])
                & (c0[:, None, :, None] <= c1[None, :, None, :])
                & (c0[None, :, None, :] <= c1[:, None, :, None])
            )
            .any(-1)
            .any(-1)
        )
        meet.fill_diagonal_(False)
        for i, j in meet.nonzero().tolist():
            assert (b * 80 + j, b * 80 + i) in pairs


@pytest.mark.parametrize("seed", [0, 1])
def test_big_world_paths_equal_dense_paths_n300_g300(seed: int) -> None:
    cfg = WorldConfig(grid=300)
    s = sample_scenes(cfg, 2, 300, torch.Generator().manual_seed(seed))
    s.robots[0, :4] = torch.tensor([[0, 0], [0, 20], [299, 299], [150, 0]])  # borders, exact r_c
    fp = footprints(cfg, s)
    seq = greedy_assign(s.targets, fp)
    assert Expert(cfg).uses_rounds(300)
    assert torch.equal(Expert(cfg)(s), seq)
    assert torch.equal(greedy_assign_rounds(s.targets, fp), seq)
    dense = DecentralizedGreedy(cfg, dense=True)(s)
    assert torch.equal(DecentralizedGreedy(cfg)(s), dense)  # cell list + windows
    assert torch.equal(DecentralizedGreedy(cfg, neighbors="dense")(s), dense)
    assert torch.equal(DecentralizedGreedy(cfg, chunk=37)(s), dense)
    # DG differs from Expert here (sparse teams): the comparison is not vacuous
    assert not torch.equal(dense, seq)


def test_expert_engine_choice_and_unknown_engine() -> None:
    assert not Expert(PAPER).uses_rounds(20)  # paper scenes: everyone interacts, sequential
    assert Expert(WorldConfig(grid=700)).uses_rounds(1000)
    assert Expert(PAPER, engine="rounds").uses_rounds(2)
    with pytest.raises(ValueError, match=r"engine='fast' is unknown"):
        Expert(PAPER, engine="fast")
