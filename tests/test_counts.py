"""Moving targets are counted (docs/conventions.md): a cell holding k targets adds k to coverage,
to every greedy gain and to the env's reward; bool occupancy is one target per cell."""

from __future__ import annotations

import pytest
import torch

from d2coplan.data.cache import digest_key
from d2coplan.data.moving import moving_cache_key, moving_config
from d2coplan.envs import ACTION_KEY, CoverageEnv
from d2coplan.mappers import DMPMapperConfig
from d2coplan.planners import DecentralizedGreedy, Expert
from d2coplan.planners.greedy import initial_values
from d2coplan.planners.reference import dg_ref, expert_ref, footprint_box
from d2coplan.world import (
    N_ACTIONS,
    Scenes,
    WorldConfig,
    check_scenes,
    count_dtype,
    coverage,
    footprints,
    local_maps,
    max_targets_per_cell,
    sample_episodes,
    sample_scenes,
)

SMALL = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0)
MOVING = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0, moving=True)


def _one_robot_scene(targets: torch.Tensor) -> Scenes:
    """One robot in the middle of SMALL's grid (its up box holds rows 9..23, down 17..31)."""
    return Scenes(targets=targets[None], robots=torch.tensor([[[20, 20]]]), batch_size=[1])


def _three_vs_two() -> torch.Tensor:
    """Counts: 3 targets in one cell only the up box sees, 1 + 1 in two cells only down sees."""
    t = torch.zeros(40, 40, dtype=torch.uint8)
    t[10, 20] = 3  # up box only (rows 9..23 with the robot's 13x13 stay box 17..23)
    t[30, 19] = t[30, 21] = 1  # down box only
    return t


def test_a_cell_with_three_targets_adds_three_to_coverage_and_to_the_expert_gain() -> None:
    s = _one_robot_scene(_three_vs_two())
    up, down = torch.tensor([[1]]), torch.tensor([[2]])
    assert coverage(SMALL, s, up).item() == 3 and coverage(SMALL, s, down).item() == 2
    gains = initial_values(s.targets, footprints(SMALL, s))[0, 0]
    assert gains[1].item() == 3 and gains[2].item() == 2 and gains[0].item() == 0
    # occupancy would see 1 vs 2 and go down; counting goes up, like the loop reference
    assert Expert(SMALL)(s).item() == 1 and expert_ref(SMALL, s).item() == 1
    assert DecentralizedGreedy(SMALL)(s).item() == 1
    occ = _one_robot_scene(_three_vs_two() > 0)
    assert Expert(SMALL)(occ).item() == 2 and coverage(SMALL, occ, up).item() == 1
    assert local_maps(SMALL, s)[0, 0, 10, 20].item() == 3.0


def test_greedy_after_a_pick_subtracts_the_counts_it_covered() -> None:
    # robot 0 stays on a cell holding 4 targets (ties: lowest robot, lowest action); robot 1's left
    # box (cols 13..27) holds the same 4, its right box (cols 21..35) 3 others: it must go right
    t = torch.zeros(40, 40, dtype=torch.long)
    t[20, 20] = 4
    t[20, 33] = 3
    robots = torch.tensor([[[20, 20], [20, 24]]])
    s = Scenes(targets=t[None], robots=robots, batch_size=[1])
    got = Expert(SMALL)(s)
    assert got.tolist() == [[0, 4]] and torch.equal(got, expert_ref(SMALL, s))
    assert coverage(SMALL, s, got).item() == 7  # the 4 once, then the 3: no double counting


@pytest.mark.parametrize("n", [1, 3, 8])
@pytest.mark.parametrize("seed", [0, 1])
def test_occupancy_and_counts_agree_with_one_target_per_cell(n: int, seed: int) -> None:
    s = sample_scenes(SMALL, 6, n, torch.Generator().manual_seed(seed))
    for dtype in (torch.uint8, torch.int16, torch.int32, torch.long):
        c = Scenes(targets=s.targets.to(dtype), robots=s.robots, batch_size=[6])
        acts = Expert(SMALL)(s)
        assert torch.equal(Expert(SMALL)(c), acts)
        assert torch.equal(DecentralizedGreedy(SMALL)(c), DecentralizedGreedy(SMALL)(s))
        assert torch.equal(coverage(SMALL, c, acts), coverage(SMALL, s, acts))
        assert torch.equal(local_maps(SMALL, c), local_maps(SMALL, s))


@pytest.mark.parametrize("n", [2, 5, 9])
@pytest.mark.parametrize("seed", [0, 3])
def test_expert_and_dg_on_count_scenes_equal_the_loop_references(n: int, seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    s = sample_scenes(SMALL, 4, n, gen)
    k = torch.randint(1, 6, s.targets.shape, generator=gen, dtype=torch.uint8)
    c = Scenes(targets=s.targets * k, robots=s.robots, batch_size=[4])
    assert int(c.targets.max()) > 1
    assert torch.equal(Expert(SMALL)(c), expert_ref(SMALL, c))
    assert torch.equal(DecentralizedGreedy(SMALL)(c), dg_ref(SMALL, c))


def test_expert_on_moving_next_step_counts_equals_the_loop_reference() -> None:
    ep = sample_episodes(MOVING, 3, 6, torch.Generator().manual_seed(8))
    truth = ep.next_scenes
    assert truth.targets.dtype == torch.uint8 and int(truth.targets.max()) > 1
    assert torch.equal(Expert(MOVING)(truth), expert_ref(MOVING, truth))
    assert torch.equal(DecentralizedGreedy(MOVING)(truth), dg_ref(MOVING, truth))


def test_scenes_refuse_negative_and_float_targets() -> None:
    robots = torch.zeros(1, 1, 2, dtype=torch.long)
    bad = torch.zeros(1, 4, 4, dtype=torch.int32)
    bad[0, 1, 1] = -2
    with pytest.raises(ValueError, match="counts must be >= 0"):
        Scenes(targets=bad, robots=robots, batch_size=[1])
    with pytest.raises(TypeError, match="bool occupancy or integer counts"):
        Scenes(targets=torch.zeros(1, 4, 4), robots=robots, batch_size=[1])
    ok = Scenes(targets=torch.zeros(1, 4, 4, dtype=torch.int32), robots=robots, batch_size=[1])
    ok.targets = bad  # changed after construction: check_scenes catches it where it is used
    with pytest.raises(ValueError, match="counts must be >= 0"):
        check_scenes(WorldConfig(grid=4, step=1, sensing_range=1), ok)


def test_count_bound_and_dtype() -> None:
    paper = WorldConfig(moving=True)
    assert max_targets_per_cell(paper) == 100 and count_dtype(paper) == torch.uint8
    assert max_targets_per_cell(WorldConfig()) == 1
    assert count_dtype(WorldConfig(moving=True, max_speed=5)) == torch.int16  # bound 484
    dense = WorldConfig(grid=30, step=4, sensing_range=2, moving=True, max_speed=5, density=0.5)
    assert max_targets_per_cell(dense) == 450  # capped by the 450 draws
    ep = sample_episodes(dense, 8, 2, torch.Generator().manual_seed(0))
    assert ep.counts.dtype == torch.int16
    assert 1 < int(ep.counts.max()) <= max_targets_per_cell(dense)


def test_moving_cache_key_moved_off_the_occupancy_format() -> None:
    old = digest_key(
        {
            "kind": "moving",
            "world": moving_config(MOVING).to_dict(),
            "n_scenes": 10,
            "n_robots": 4,
            "seed": 1,
            "chunk": 4,
        }
    )
    assert moving_cache_key(MOVING, 10, 4, 1, 4) != old


def test_dmp_belief_counts_a_believed_cell_once() -> None:
    ep = sample_episodes(MOVING, 2, 3, torch.Generator().manual_seed(1))
    mapper = DMPMapperConfig(threshold=0.0).build(MOVING)
    belief = mapper.belief(ep)
    assert belief.targets.dtype == torch.bool  # the DMP predicts occupancy


def _hand_team_reward(env: CoverageEnv, actions: torch.Tensor) -> list[int]:
    """Targets whose next-step cell lies in a chosen footprint, one by one (a loop over targets)."""
    s, w = env._state, env.world
    pos = env._positions_at(s, s["tau"] + 1).tolist()
    valid, robots = s["valid"].tolist(), s["robots"].tolist()
    out = []
    for e in range(env.num_envs):
        boxes = [footprint_box(w, *robots[e][i], int(actions[e, i])) for i in range(env.n_robots)]
        out.append(
            sum(
                1
                for k, (r, c) in enumerate(pos[e])
                if valid[e][k] and any(b0 <= r <= b1 and c0 <= c <= c1 for b0, b1, c0, c1 in boxes)
            )
        )
    return out


def test_env_reward_with_counts_equals_a_hand_loop() -> None:
    env = CoverageEnv(num_envs=3, n_robots=6, world=MOVING, max_steps=5, seed=2)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    merged = False
    for _ in range(5):
        a = torch.randint(0, N_ACTIONS, (3, 6), generator=gen)
        want = _hand_team_reward(env, a)
        targets, _, _ = env._scoring_targets()
        merged |= bool((targets > 1).any())
        td = env.step(td.set(ACTION_KEY, a))["next"]
        assert td["agents", "reward"][:, 0, 0].long().tolist() == want
    assert merged, "no cell held two targets: the test could not tell counts from occupancy"
