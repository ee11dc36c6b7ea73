"""The vectorized marginal reward against the old per-robot loop, and rewards vs team coverage."""

from __future__ import annotations

import pytest
import torch

from d2coplan.envs import ACTION_KEY, CoverageEnv, marginal_gains
from d2coplan.world import (
    N_ACTIONS,
    Scenes,
    WorldConfig,
    box_mask,
    chosen_footprints,
    sample_scenes,
)

SMALL = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0)
MOVING = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0, moving=True)


def marginal_loop(boxes: torch.Tensor, scoring: torch.Tensor) -> torch.Tensor:
    """The env's old marginal reward: a loop over robots, each gaining what robots 0..i-1 left
    (``scoring`` bool or target counts: a cell holding k targets adds k)."""
    seen = torch.zeros(scoring.shape, dtype=torch.bool)
    gains = []
    for i in range(boxes.shape[1]):
        m = box_mask(boxes[:, i], scoring.shape[-1])
        gains.append(((m & ~seen) * scoring).flatten(1).sum(1, dtype=torch.long))
        seen |= m
    return torch.stack(gains, dim=1)


@pytest.mark.parametrize("n_robots", [1, 3, 20])
@pytest.mark.parametrize("world", [SMALL, WorldConfig()], ids=["small", "paper"])
def test_marginal_gains_equal_the_loop(world: WorldConfig, n_robots: int) -> None:
    gen = torch.Generator().manual_seed(n_robots)
    s = sample_scenes(world, 16, n_robots, gen)
    g = world.grid
    s.robots[0] = 0  # all robots on one corner cell ...
    s.robots[1, :, 0] = g - 1  # a whole team on the bottom border
    if n_robots > 1:
        s.robots[2, 1] = s.robots[2, 0]  # two robots share a cell
    acts = torch.randint(0, N_ACTIONS, (16, n_robots), generator=gen)
    acts[0] = 0  # ... all stay: identical boxes, only robot 0 gains
    boxes = chosen_footprints(world, s, acts)
    counts = s.targets * torch.randint(1, 5, s.targets.shape, generator=gen, dtype=torch.uint8)
    half = s.targets & (torch.rand(s.targets.shape, generator=gen) < 0.5)
    for scoring in (s.targets, half, counts):
        got = marginal_gains(boxes, scoring)
        want = marginal_loop(boxes, scoring)
        assert got.dtype == torch.long and torch.equal(got, want)
        team = (box_mask(boxes, g).any(1) * scoring).flatten(1).sum(1)
        assert torch.equal(got.sum(1), team)
    assert (marginal_gains(boxes, s.targets)[0, 1:] == 0).all()
    empty = torch.zeros_like(s.targets)
    assert torch.equal(marginal_gains(boxes, empty), torch.zeros(16, n_robots, dtype=torch.long))


@pytest.mark.parametrize("covered_once", [False, True], ids=["every-step", "covered-once"])
@pytest.mark.parametrize("world", [SMALL, MOVING], ids=["static", "moving"])
def test_env_marginal_reward_is_the_loop_and_sums_to_team(
    world: WorldConfig, covered_once: bool
) -> None:
    b, n, steps = 4, 6, 8
    gen = torch.Generator().manual_seed(5)
    acts = [torch.randint(0, N_ACTIONS, (b, n), generator=gen) for _ in range(steps)]
    kw = {"num_envs": b, "n_robots": n, "world": world, "max_steps": steps, "seed": 3}
    marg = CoverageEnv(reward="marginal", covered_once=covered_once, **kw)
    team = CoverageEnv(reward="team", covered_once=covered_once, **kw)
    tm, tt = marg.reset(), team.reset()
    for t, a in enumerate(acts):
        targets, scoring, _ = marg._scoring_targets()  # what this step scores (X_{t+1})
        scenes = Scenes(targets=targets, robots=marg.scenes().robots, batch_size=[b])
        want = marginal_loop(chosen_footprints(world, scenes, a), scoring)
        tm = marg.step(tm.set(ACTION_KEY, a))["next"]
        tt = team.step(tt.set(ACTION_KEY, a))["next"]
        gain = tm["agents", "reward"][..., 0]
        assert torch.equal(gain.long(), want), f"step {t}"
        assert torch.equal(gain.sum(1), tt["agents", "reward"][:, 0, 0]), f"step {t}"
        assert torch.equal(tm["agents", "position"], tt["agents", "position"])
