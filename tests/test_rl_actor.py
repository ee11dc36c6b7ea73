"""The trainable D2CoPlan actor: at init its greedy actions are the imitation planner's."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from d2coplan.envs import CoverageEnv, D2CoPlanPolicy
from d2coplan.planners.learned import LearnedPlanner
from d2coplan.rl.actor import (
    GreedyPolicy,
    first_conv,
    imitation_net,
    make_actor,
    make_critic,
)
from rl_helpers import WORLD, tiny_model


def _episode(covered_once: bool, policy) -> object:
    env = CoverageEnv(
        num_envs=6, n_robots=5, world=WORLD, max_steps=6, covered_once=covered_once, seed=3
    )
    return env.rollout(6, policy)


@pytest.mark.parametrize("covered_once", [False, True])
def test_greedy_actor_equals_the_imitation_planner_at_init(covered_once, one_thread):
    model = tiny_model()
    imitation = D2CoPlanPolicy(model, WORLD, covered_once=covered_once)
    td = _episode(covered_once, imitation)  # 36 decisions of 5 robots, covered windows filling
    if covered_once:
        assert td["agents", "covered_window"].any()
    want = imitation(td.clone())["agents", "action"]
    actor = make_actor(imitation_net(model, WORLD, covered_once), covered_once)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        got = actor(td.clone())
    assert torch.equal(got["agents", "action"], want)
    assert len(set(want.flatten().tolist())) > 1  # not a constant policy
    assert got["agents", "action_log_prob"].shape == want.shape
    greedy = GreedyPolicy(imitation_net(model, WORLD, covered_once), covered_once)
    assert torch.equal(greedy(td.clone())["agents", "action"], want)


def test_actor_equals_learned_planner_on_scenes(one_thread):
    model = tiny_model()
    td = _episode(False, D2CoPlanPolicy(model, WORLD))
    from d2coplan.world import Scenes

    scenes = Scenes(
        targets=td["privileged", "targets"].reshape(-1, WORLD.grid, WORLD.grid),
        robots=td["agents", "position"].reshape(-1, 5, 2).long(),
        batch_size=[36],
    )
    want = LearnedPlanner(model, WORLD)(scenes).view(6, 6, 5)
    got = GreedyPolicy(imitation_net(model, WORLD, False), False)(td.clone())["agents", "action"]
    assert torch.equal(got, want)


def test_the_covered_channel_starts_at_zero_and_can_change_actions(one_thread):
    model = tiny_model()
    net = imitation_net(model, WORLD, True)
    conv = first_conv(net.model)
    assert conv.weight.shape[1] == 2 and torch.all(conv.weight[:, 1] == 0)
    assert torch.equal(conv.weight[:, :1], first_conv(model).weight)
    td = _episode(True, D2CoPlanPolicy(model, WORLD, covered_once=True))
    before = GreedyPolicy(net, True)(td.clone())["agents", "action"]
    with torch.no_grad():
        conv.weight[:, 1] = 3.0 * torch.randn_like(conv.weight[:, 1])
    after = GreedyPolicy(net, True)(td.clone())["agents", "action"]
    assert not torch.equal(before, after)  # the equality above is not vacuous


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_critics_are_centralized_or_per_robot(algorithm, one_thread):
    td = _episode(True, D2CoPlanPolicy(tiny_model(), WORLD, covered_once=True))[:, 0]
    critic = make_critic(WORLD, 5, 6, True, algorithm=algorithm)
    v0 = critic(td.clone())["agents", "state_value"]
    assert v0.shape == (6, 5, 1)
    td2 = td.clone()
    td2["agents", "window"][:, 0] = ~td2["agents", "window"][:, 0]  # change robot 0 only
    v1 = critic(td2)["agents", "state_value"]
    others_changed = not torch.allclose(v0[:, 1:], v1[:, 1:])
    assert others_changed == (algorithm == "mappo")
    assert not torch.allclose(v0[:, 0], v1[:, 0])
