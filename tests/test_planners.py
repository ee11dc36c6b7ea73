"""Batched planners against the loop references, brute-force optima and invariants."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from d2coplan.planners import (
    DecentralizedGreedy,
    Expert,
    RandomPlanner,
    greedy_assign,
    make_planner,
)
from d2coplan.planners.reference import dg_ref, expert_ref, optimum_ref, random_ref
from d2coplan.world import N_ACTIONS, Scenes, WorldConfig, coverage, footprints, sample_scenes

PAPER = WorldConfig()
SMALL = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0)
# a tiny grid with sparse targets makes exact ties (and all-zero rounds) frequent
TIES = WorldConfig(grid=20, sensing_range=2, step=4, comm_range=6.0, density=0.02)


@pytest.mark.parametrize("cfg", [PAPER, SMALL, TIES], ids=["paper", "small", "ties"])
@pytest.mark.parametrize("n", [1, 2, 5, 13, 50])
def test_expert_and_dg_match_loop_reference(cfg: WorldConfig, n: int) -> None:
    g = torch.Generator().manual_seed(100 + n)
    n_scenes = 24 if n <= 13 else 6
    s = sample_scenes(cfg, n_scenes, n, g)
    assert torch.equal(Expert(cfg)(s), expert_ref(cfg, s))
    assert torch.equal(DecentralizedGreedy(cfg)(s), dg_ref(cfg, s))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 12),
    density=st.sampled_from([0.005, 0.05, 0.3, 1.0]),
)
def test_expert_and_dg_match_reference_hypothesis(seed: int, n: int, density: float) -> None:
    cfg = WorldConfig(grid=24, sensing_range=2, step=5, comm_range=7.0, density=density)
    s = sample_scenes(cfg, 3, n, torch.Generator().manual_seed(seed))
    assert torch.equal(Expert(cfg)(s), expert_ref(cfg, s))
    assert torch.equal(DecentralizedGreedy(cfg)(s), dg_ref(cfg, s))


def test_chunking_does_not_change_actions() -> None:
    s = sample_scenes(PAPER, 37, 20, torch.Generator().manual_seed(5))
    assert torch.equal(Expert(PAPER, chunk=5)(s), Expert(PAPER)(s))
    assert torch.equal(DecentralizedGreedy(PAPER, chunk=7)(s), DecentralizedGreedy(PAPER)(s))


def test_random_matches_loop_reference_and_is_seeded() -> None:
    s = sample_scenes(SMALL, 40, 7, torch.Generator().manual_seed(0))
    a = RandomPlanner(SMALL, seed=3)(s)
    assert torch.equal(a, random_ref(s, seed=3))
    assert torch.equal(a, RandomPlanner(SMALL, seed=3)(s))
    assert not torch.equal(a, RandomPlanner(SMALL, seed=4)(s))
    assert a.min() >= 0 and a.max() < N_ACTIONS and len(a.unique()) == N_ACTIONS


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_expert_is_at_least_half_the_optimum(n: int) -> None:
    cfg = WorldConfig(grid=33, sensing_range=3, step=6, comm_range=10.0, density=0.3)
    s = sample_scenes(cfg, 4 if n < 5 else 2, n, torch.Generator().manual_seed(n))
    got = coverage(cfg, s, Expert(cfg)(s))
    for b in range(s.batch_size[0]):
        opt = optimum_ref(cfg, s.targets[b].numpy(), s.robots[b].numpy())
        assert 2 * int(got[b]) >= opt
        assert int(got[b]) <= opt


def test_dg_equals_expert_when_everyone_talks() -> None:
    cfg = WorldConfig(comm_range=1000.0)
    s = sample_scenes(cfg, 20, 15, torch.Generator().manual_seed(9))
    assert torch.equal(DecentralizedGreedy(cfg)(s), Expert(cfg)(s))


def test_dg_isolated_robot_takes_its_own_best_action() -> None:
    cfg = WorldConfig(comm_range=0.0)
    s = sample_scenes(cfg, 10, 6, torch.Generator().manual_seed(2))
    fp = footprints(cfg, s)
    acts = DecentralizedGreedy(cfg)(s)
    for b in range(10):
        for i in range(6):
            counts = [
                int(s.targets[b, r0 : r1 + 1, c0 : c1 + 1].sum())
                for r0, r1, c0, c1 in fp[b, i].tolist()
            ]
            assert acts[b, i] == max(range(N_ACTIONS), key=lambda a, c=counts: (c[a], -a))


def test_expert_ties_go_to_lowest_robot_then_action() -> None:
    # two robots on one cell in a uniform field: robot 0 takes the first best move (up, action 1),
    # robot 1 then the best remaining one (down ties with left/right; down has the lowest index)
    t = torch.ones(1, 100, 100, dtype=torch.bool)
    s = Scenes(targets=t, robots=torch.tensor([[[50, 50], [50, 50]]]), batch_size=[1])
    assert Expert(PAPER)(s).tolist() == [[1, 2]]
    empty = Scenes(targets=~t, robots=torch.tensor([[[50, 50], [10, 10]]]), batch_size=[1])
    assert Expert(PAPER)(empty).tolist() == [[0, 0]]


def test_expert_beats_dg_beats_random_on_average() -> None:
    s = sample_scenes(PAPER, 64, 20, torch.Generator().manual_seed(11))
    e = coverage(PAPER, s, Expert(PAPER)(s)).float().mean()
    d = coverage(PAPER, s, DecentralizedGreedy(PAPER)(s)).float().mean()
    r = coverage(PAPER, s, RandomPlanner(PAPER)(s)).float().mean()
    assert e >= d > r


def test_greedy_inactive_robots_keep_action_zero() -> None:
    s = sample_scenes(SMALL, 5, 6, torch.Generator().manual_seed(1))
    active = torch.tensor([[True, False, True, False, True, False]]).expand(5, -1)
    acts = greedy_assign(s.targets, footprints(SMALL, s), active=active)
    assert (acts[:, 1::2] == 0).all()


def test_make_planner_unknown_name() -> None:
    with pytest.raises(
        ValueError,
        match=r"unknown planner 'greedy'; allowed: \['d2coplan', 'dg', 'expert', 'expert_loop', 'random'\]",
    ):
        make_planner("greedy", PAPER)
    assert isinstance(make_planner("dg", PAPER), DecentralizedGreedy)
