"""Env-native policies: decentralized ones run with the privileged group removed, and give the
same actions as the planners on the same scenes (D2CoPlan: exactly LearnedPlanner's)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from d2coplan.envs import (
    ACTION_KEY,
    LOGITS_KEY,
    NEXT_TARGETS_KEY,
    OBSERVATIONS,
    PRIVILEGED,
    TARGETS_KEY,
    UNCOVERED_KEY,
    CoverageEnv,
    D2CoPlanPolicy,
    DecentralizedPolicy,
    PlannerPolicy,
    RandomPolicy,
)
from d2coplan.nn import D2CoPlan
from d2coplan.planners import DecentralizedGreedy, Expert, RandomPlanner
from d2coplan.planners.learned import LearnedPlanner
from d2coplan.world import Scenes, WorldConfig

SMALL = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0)
MOVING = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0, moving=True)
WORLDS = pytest.mark.parametrize("world", [SMALL, MOVING], ids=["static", "moving"])


class AgentsOnly(TensorDictModuleBase):
    """Call ``policy`` on the tensordict with the privileged group deleted; copy its outputs back."""

    def __init__(self, policy: TensorDictModuleBase) -> None:
        super().__init__()
        assert not any(
            (k[0] if isinstance(k, tuple) else k) == PRIVILEGED for k in policy.in_keys
        ), policy.in_keys
        self.policy = policy
        self.in_keys = list(policy.in_keys)
        self.out_keys = list(policy.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        blind = tensordict.exclude(PRIVILEGED)
        assert PRIVILEGED not in set(blind.keys())
        out = self.policy(blind)
        for k in self.out_keys:
            tensordict.set(k, out.get(k))
        return tensordict


def make_env(world: WorldConfig, obs: str = "window", **kw) -> CoverageEnv:
    kw = {"num_envs": 4, "n_robots": 6, "max_steps": 5, "seed": 0, **kw}
    return CoverageEnv(world=world, obs=obs, **kw)


def tiny_model(world: WorldConfig, encoder: str = "full", in_channels: int = 1) -> D2CoPlan:
    torch.manual_seed(0)
    return D2CoPlan(
        grid=world.grid,
        in_channels=in_channels,
        encoder=encoder,
        gnn_features=(16, 8),
        step=world.step,
        sensing_range=world.sensing_range,
    )


def scenes_of(td: TensorDictBase, key=TARGETS_KEY) -> Scenes:
    """The scenes of a rollout's frames ``[B, T]`` (or ``[B]``), leading dims flattened."""
    targets = td.get(key)
    g = targets.shape[-1]
    robots = td["agents", "position"]
    n = robots.shape[-2]
    return Scenes(
        targets=targets.reshape(-1, g, g),
        robots=robots.reshape(-1, n, 2).long(),
        batch_size=[targets.reshape(-1, g, g).shape[0]],
    )


# --------------------------------------------------------------------------- no privileged keys


@pytest.mark.parametrize("obs", OBSERVATIONS)
@WORLDS
def test_decentralized_policies_run_without_the_privileged_group(
    world: WorldConfig, obs: str
) -> None:
    """DG, Random and D2CoPlan roll out on agents' keys only, with the planners' own actions."""
    dg, model = DecentralizedGreedy(world), tiny_model(world)
    learned = LearnedPlanner(model, world)
    policies = {
        "dg": (DecentralizedPolicy(dg, world, obs), dg),
        "random": (RandomPolicy(seed=4), RandomPlanner(world, seed=4)),
        "d2coplan": (D2CoPlanPolicy(model, world, obs), learned),
    }
    for name, (policy, planner) in policies.items():
        env = make_env(world, obs)
        r = env.rollout(5, AgentsOnly(policy))
        assert r.batch_size == (4, 5) and r[ACTION_KEY].dtype == torch.long
        got = r[ACTION_KEY].reshape(-1, 6)
        if name == "random":  # same stream, one call per step of the [B] batch
            want = torch.cat([planner(scenes_of(r[:, t])) for t in range(5)]).view(5, 4, 6)
            want = want.transpose(0, 1).reshape(-1, 6)
        else:
            want = planner(scenes_of(r))
        assert torch.equal(got, want), f"{name} differs from its planner"
        assert len(set(got.flatten().tolist())) > 1, f"{name}: one action only"


def test_privileged_policies_fail_without_the_group() -> None:
    env = make_env(SMALL)
    with pytest.raises(AssertionError):
        AgentsOnly(PlannerPolicy(Expert(SMALL), SMALL))
    td = env.reset().exclude(PRIVILEGED)
    with pytest.raises(KeyError):
        PlannerPolicy(Expert(SMALL), SMALL)(td)


def test_oracle_and_covered_once_read_privileged_keys_explicitly() -> None:
    env = make_env(MOVING, covered_once=True)
    r = env.rollout(3, PlannerPolicy(Expert(MOVING), MOVING, NEXT_TARGETS_KEY))
    for key in (NEXT_TARGETS_KEY, UNCOVERED_KEY):
        assert PlannerPolicy(Expert(MOVING), MOVING, key).in_keys[0] == key
    assert torch.equal(r[ACTION_KEY].reshape(-1, 6), Expert(MOVING)(scenes_of(r, NEXT_TARGETS_KEY)))


@pytest.mark.parametrize("obs", OBSERVATIONS)
def test_decentralized_dg_skips_covered_cells(obs: str) -> None:
    """Static covered_once: windows minus the covered channel = the privileged uncovered map."""
    dg = DecentralizedGreedy(SMALL)
    env = make_env(SMALL, obs, covered_once=True, max_steps=6)
    r = env.rollout(6, AgentsOnly(DecentralizedPolicy(dg, SMALL, obs, covered_once=True)))
    want = dg(scenes_of(r, UNCOVERED_KEY))
    assert torch.equal(r[ACTION_KEY].reshape(-1, 6), want)
    plain = dg(scenes_of(r, TARGETS_KEY))
    assert not torch.equal(want, plain), "covered cells never changed DG's choice"


# --------------------------------------------------------------------------- D2CoPlan == LearnedPlanner


@pytest.mark.parametrize("encoder", ["full", "crop"])
@pytest.mark.parametrize("obs", OBSERVATIONS)
def test_d2coplan_policy_equals_learned_planner_on_many_scenes(obs: str, encoder: str) -> None:
    """64 scenes with isolated robots and robots on the border and corners: same logits, same
    actions."""
    model = tiny_model(SMALL, encoder)
    learned = LearnedPlanner(model, SMALL)
    policy = D2CoPlanPolicy(model, SMALL, obs)
    env = make_env(SMALL, obs, num_envs=64, n_robots=7, seed=9)
    env.reset()
    g = SMALL.grid
    robots = env._state["robots"]
    robots[:16, 0] = torch.tensor([0, 0])
    robots[16:32, 1] = torch.tensor([g - 1, g - 1])
    robots[32:48, 2, 0] = 0
    robots[48:, 3, 1] = g - 1
    robots[:8, 4] = torch.tensor([g // 2, g - 1])
    td = env._observe()
    adj = td["agents", "adjacency"]
    assert (~adj.any(-1)).sum() >= 50, "too few isolated robots"
    assert adj.any(-1).sum() >= 50, "too few connected robots"
    pos = td["agents", "position"]
    assert ((pos == 0) | (pos == g - 1)).any(-1).sum() >= 64
    out = policy(td.exclude(PRIVILEGED))
    scenes = scenes_of(td)
    torch.testing.assert_close(out[LOGITS_KEY], learned.logits(scenes), rtol=0, atol=0)
    assert torch.equal(out[ACTION_KEY], learned(scenes))
    assert len(set(out[ACTION_KEY].flatten().tolist())) > 1


def test_d2coplan_policy_with_history_channels_agrees_across_options() -> None:
    """A network with H input channels reads ``window_history`` (or the map history / flat
    channels): the same logits from every option."""
    model = tiny_model(MOVING, "full", in_channels=MOVING.history)
    logits = {}
    for obs in OBSERVATIONS:
        policy = D2CoPlanPolicy(model, MOVING, obs)
        assert ("agents", "window_history") in policy.in_keys or obs != "window"
        env = make_env(MOVING, obs, seed=2)
        r = env.rollout(4, AgentsOnly(policy))
        logits[obs] = r[LOGITS_KEY]
    torch.testing.assert_close(logits["window"], logits["map"], rtol=0, atol=1e-6)
    torch.testing.assert_close(logits["window"], logits["flat"], rtol=0, atol=0)
    with pytest.raises(ValueError, match="in_channels=3"):
        D2CoPlanPolicy(model, SMALL)


def test_d2coplan_policy_in_a_collector() -> None:
    from torchrl.collectors import Collector
    from torchrl.envs import StepCounter, TransformedEnv

    model = tiny_model(SMALL, "crop")
    env = TransformedEnv(make_env(SMALL, num_envs=2, n_robots=4, max_steps=3), StepCounter())
    policy = AgentsOnly(D2CoPlanPolicy(LearnedPlanner(model, SMALL), SMALL))
    collector = Collector(
        env, policy, frames_per_batch=8, total_frames=16, auto_register_policy_transforms=False
    )
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    for batch in batches:
        assert batch[ACTION_KEY].shape == (2, 4, 4)
        assert env.full_action_spec.is_in(batch[:, 0].select(ACTION_KEY))
        want = LearnedPlanner(model, SMALL)(scenes_of(batch))
        assert torch.equal(batch[ACTION_KEY].reshape(-1, 4), want)


# --------------------------------------------------------------------------- devices


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_env_samples_and_steps_on_cuda() -> None:
    env = make_env(MOVING, device="cuda", covered_once=True)
    td = env.reset()
    assert td[TARGETS_KEY].is_cuda and env._generator.device.type == "cuda"
    assert all(v.is_cuda for v in env._state.values())
    model = tiny_model(MOVING).cuda()
    for policy in (
        PlannerPolicy(Expert(MOVING), MOVING),
        RandomPolicy(1),
        D2CoPlanPolicy(model, MOVING),
    ):
        r = env.rollout(3, policy)
        assert r[ACTION_KEY].is_cuda and r["next", "agents", "reward"].is_cuda


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_dg_policies_on_cuda() -> None:
    """DG's own device handling (its sub-problem index tensors) is owned by the planners module."""
    env = make_env(SMALL, device="cuda")
    dg = DecentralizedGreedy(SMALL)
    for policy in (PlannerPolicy(dg, SMALL), DecentralizedPolicy(dg, SMALL)):
        r = env.rollout(3, policy)
        assert r[ACTION_KEY].is_cuda
