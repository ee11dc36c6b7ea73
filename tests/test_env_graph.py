"""``CoverageEnv(graph="none")``: no ``N x N`` matrices in the observation; the policies build the
same sparse graph from the positions and act exactly as on the dense observation."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from d2coplan.envs import ACTION_KEY, LOGITS_KEY, CoverageEnv, D2CoPlanPolicy, DecentralizedPolicy
from d2coplan.nn import D2CoPlan
from d2coplan.planners import DecentralizedGreedy
from d2coplan.world import WorldConfig

SMALL = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0)
MOVING = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0, moving=True)
GRAPH_KEYS = {("agents", "adjacency"), ("agents", "graph_shift")}


def _pair(world: WorldConfig, n_robots: int = 9, **kw) -> tuple[CoverageEnv, CoverageEnv]:
    kw = {"num_envs": 3, "n_robots": n_robots, "max_steps": 4, "seed": 5, "world": world, **kw}
    return CoverageEnv(graph="dense", **kw), CoverageEnv(graph="none", **kw)


@pytest.mark.parametrize("world", [SMALL, MOVING], ids=["static", "moving"])
def test_no_graph_observation_leaves_only_the_n_by_n_keys_out(world: WorldConfig) -> None:
    dense, sparse = _pair(world)
    a, b = dense.reset(), sparse.reset()
    keys_a = set(a.keys(include_nested=True, leaves_only=True))
    keys_b = set(b.keys(include_nested=True, leaves_only=True))
    assert keys_a - keys_b == GRAPH_KEYS and keys_b <= keys_a
    for k in keys_b:
        assert torch.equal(a[k], b[k]), k
    assert not GRAPH_KEYS & set(sparse.observation_spec.keys(True, True))
    check_env_specs(sparse)


@pytest.mark.parametrize("world", [SMALL, MOVING], ids=["static", "moving"])
def test_d2coplan_policy_acts_the_same_on_both_graphs(world: WorldConfig) -> None:
    torch.manual_seed(0)
    kw = {"grid": world.grid, "step": world.step, "sensing_range": world.sensing_range}
    model = D2CoPlan(**kw, encoder="crop", gnn_features=[12, 6], comm_range=world.comm_range)
    dense_env, sparse_env = _pair(world, n_robots=12)
    dense = D2CoPlanPolicy(model, world)
    sparse = D2CoPlanPolicy(model, world, graph="none")
    assert ("agents", "graph_shift") not in sparse.in_keys
    a, b = dense_env.reset(), sparse_env.reset()
    for _ in range(3):
        a, b = dense(a), sparse(b)
        torch.testing.assert_close(b[LOGITS_KEY], a[LOGITS_KEY], rtol=1e-5, atol=1e-6)
        assert torch.equal(a[ACTION_KEY], b[ACTION_KEY])
        a, b = dense_env.step(a)["next"], sparse_env.step(b)["next"]


def test_dg_policy_needs_no_graph_keys_and_a_bad_graph_is_refused() -> None:
    dense_env, sparse_env = _pair(SMALL)
    policy = DecentralizedPolicy(DecentralizedGreedy(SMALL), SMALL)
    a, b = policy(dense_env.reset()), policy(sparse_env.reset())
    assert torch.equal(a[ACTION_KEY], b[ACTION_KEY])
    with pytest.raises(
        ValueError, match=r"graph='sparse' is unknown; allowed: \('dense', 'none'\)"
    ):
        CoverageEnv(world=SMALL, graph="sparse")
    with pytest.raises(ValueError, match=r"graph='csr' is unknown"):
        D2CoPlanPolicy(
            D2CoPlan(grid=40, step=8, sensing_range=3, encoder="crop"), SMALL, graph="csr"
        )
