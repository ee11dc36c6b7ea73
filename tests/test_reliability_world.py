"""Reliability of the world and the planners on bad input: ill-typed configs, mutated scenes, B = 0."""

from __future__ import annotations

import math

import pytest
import torch

from d2coplan.nn import D2CoPlan
from d2coplan.planners import DecentralizedGreedy, Expert, RandomPlanner
from d2coplan.planners.learned import LearnedPlanner
from d2coplan.world import (
    N_ACTIONS,
    Scenes,
    WorldConfig,
    coverage,
    footprints,
    local_map_masks,
    local_maps,
    sample_scenes,
)

SMALL = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0)


# --- WorldConfig: wrong types and non-finite values are refused at construction -----------------


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"density": "0.1"}, TypeError, r"density='0\.1' .*real number in \(0, 1\].*str"),
        ({"density": float("nan")}, ValueError, r"density=nan .*\(0, 1\]"),
        ({"density": True}, TypeError, r"density=True .*\(0, 1\].*bool"),
        ({"comm_range": float("nan")}, ValueError, r"comm_range=nan .*finite.*>= 0"),
        ({"comm_range": float("inf")}, ValueError, r"comm_range=inf .*finite.*>= 0"),
        ({"comm_range": "20"}, TypeError, r"comm_range='20' .*>= 0.*str"),
        ({"comm_range": True}, TypeError, r"comm_range=True"),
        ({"flip_prob": float("nan")}, ValueError, r"flip_prob=nan .*\[0, 1\]"),
        ({"flip_prob": "0.5"}, TypeError, r"flip_prob='0\.5' .*\[0, 1\]"),
        ({"sigmas": (20.0, float("nan"))}, ValueError, r"sigmas.*nan.*finite.*> 0"),
        ({"sigmas": (20.0, math.inf)}, ValueError, r"sigmas.*inf.*finite.*> 0"),
        ({"sigmas": "2030"}, TypeError, r"sigmas='2030' .*list of finite numbers"),
        ({"sigmas": (20.0, "30")}, TypeError, r"sigmas.*'30'.*number"),
        ({"sigmas": (20.0, True)}, TypeError, r"sigmas.*True.*number"),
        ({"sigmas": 20.0}, TypeError, r"sigmas=20\.0 .*list of finite numbers"),
        ({"grid": True}, TypeError, r"grid=True .*int"),
        ({"step": 8.0}, TypeError, r"step=8\.0 .*int"),
        ({"history": False}, TypeError, r"history=False .*int"),
        ({"max_speed": "2"}, TypeError, r"max_speed='2' .*int"),
        ({"graph_shift": 1}, TypeError, r"graph_shift=1 .*spectral"),
        ({"moving": "yes"}, TypeError, r"moving='yes' .*bool"),
        ({"moving": 1}, TypeError, r"moving=1 .*bool"),
        ({"shared_velocity": None}, TypeError, r"shared_velocity=None .*bool"),
    ],
)
def test_world_config_refuses_wrong_types_and_non_finite(
    kwargs: dict, error: type[Exception], pattern: str
) -> None:
    with pytest.raises(error, match=pattern):
        WorldConfig(**kwargs)


def test_world_config_still_accepts_ints_for_floats_and_keeps_the_cache_view() -> None:
    # an int where a float is expected is a number: accepted, and stored as given (cache keys)
    cfg = WorldConfig(comm_range=20, density=1, flip_prob=0, sigmas=[20, 30])
    assert cfg.to_dict()["comm_range"] == 20 and cfg.to_dict()["density"] == 1
    assert cfg.sigmas == (20.0, 30.0)
    assert WorldConfig.from_dict(WorldConfig().to_dict()) == WorldConfig()


# --- Scenes mutated after construction are validated where they are used ------------------------


def _mutated(value: int) -> Scenes:
    s = sample_scenes(SMALL, 2, 3, torch.Generator().manual_seed(0))
    s.robots[1, 2, 0] = value  # in place: __post_init__ does not run again
    return s


@pytest.mark.parametrize("value", [40, -1, 10_000])
def test_scenes_moved_off_grid_after_construction_are_refused_where_used(value: int) -> None:
    s = _mutated(value)
    msg = rf"robot coordinate {value} is off the grid; allowed: \[0, 39\]"
    zeros = torch.zeros(2, 3, dtype=torch.long)
    for use in (
        lambda: footprints(SMALL, s),
        lambda: local_maps(SMALL, s),
        lambda: coverage(SMALL, s, zeros),
        lambda: local_map_masks(SMALL, s.robots),
        lambda: footprints(SMALL, s.robots),
        lambda: Expert(SMALL)(s),
        lambda: DecentralizedGreedy(SMALL)(s),
    ):
        with pytest.raises(ValueError, match=msg):
            use()


def test_scenes_with_fields_replaced_after_construction_are_refused() -> None:
    s = sample_scenes(SMALL, 2, 3, torch.Generator().manual_seed(0))
    s.robots = s.robots.float()
    with pytest.raises(TypeError, match="robots must be torch.long"):
        local_maps(SMALL, s)
    s = sample_scenes(SMALL, 2, 3, torch.Generator().manual_seed(0))
    s.targets = s.targets.float()
    with pytest.raises(TypeError, match="targets must be torch.bool"):
        coverage(SMALL, s, torch.zeros(2, 3, dtype=torch.long))


def test_valid_scenes_still_work_at_the_grid_border() -> None:
    s = sample_scenes(SMALL, 2, 3, torch.Generator().manual_seed(0))
    s.robots[0, 0] = torch.tensor([39, 0])
    fp = footprints(SMALL, s)
    assert fp.shape == (2, 3, N_ACTIONS, 4) and int(fp.max()) == 39 and int(fp.min()) == 0


# --- Empty batches (B = 0) -----------------------------------------------------------------------


def _empty(config: WorldConfig, n: int = 4) -> Scenes:
    g = config.grid
    return Scenes(
        targets=torch.zeros(0, g, g, dtype=torch.bool),
        robots=torch.zeros(0, n, 2, dtype=torch.long),
        batch_size=[0],
    )


@pytest.mark.parametrize("make", [Expert, DecentralizedGreedy, RandomPlanner])
def test_classical_planners_accept_an_empty_batch(make) -> None:
    out = make(SMALL)(_empty(SMALL))
    assert out.dtype == torch.long and out.shape == (0, 4)


def test_learned_planner_accepts_an_empty_batch() -> None:
    torch.manual_seed(0)
    model = D2CoPlan(grid=40, step=8, sensing_range=3, gnn_features=(16, 8))
    planner = LearnedPlanner(model, SMALL)
    out = planner(_empty(SMALL))
    assert out.dtype == torch.long and out.shape == (0, 4)
    assert planner.logits(_empty(SMALL)).shape == (0, 4, N_ACTIONS)
    # and a non-empty batch still plans
    s = sample_scenes(SMALL, 2, 4, torch.Generator().manual_seed(1))
    assert planner(s).shape == (2, 4)


def test_learned_planner_gives_empty_actions_for_scenes_without_robots() -> None:
    """issue 24: zero robots failed with ``step must be nonzero``."""
    torch.manual_seed(0)
    model = D2CoPlan(grid=40, step=8, sensing_range=3, gnn_features=(16, 8))
    planner = LearnedPlanner(model, SMALL)
    s = sample_scenes(SMALL, 3, 4, torch.Generator().manual_seed(1))
    none = Scenes(targets=s.targets, robots=s.robots[:, :0], batch_size=[3])
    out = planner(none)
    assert out.dtype == torch.long and out.shape == (3, 0)
    assert planner.logits(none).shape == (3, 0, N_ACTIONS)
    assert planner(s).shape == (3, 4)
