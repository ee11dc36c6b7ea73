"""Late messages (``comm.delay``, issue 23) in the per-robot runtime: the same actions as the env."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from d2coplan.deploy import RobotPrograms, export_planner, run_team, team_dg
from d2coplan.envs import CoverageEnv, D2CoPlanPolicy, DecentralizedPolicy
from d2coplan.envs.comm import SENT_KEY
from d2coplan.hydra_config import compose_config
from d2coplan.nn import message_rounds
from d2coplan.pipeline import build_model
from d2coplan.planners import DecentralizedGreedy
from d2coplan.world import CommConfig
from test_comm_delay import OPTIONS, SMALL  # the same small world and networks

pytestmark = pytest.mark.usefixtures("one_thread")

N, B, T = 9, 2, 5


def exported(name: str, folder: Path):
    torch.manual_seed(3)
    model = build_model(compose_config(OPTIONS[name]).planner, SMALL).eval()
    g = torch.Generator().manual_seed(4)
    with torch.no_grad():  # nonzero biases: no tied logits
        for pname, p in model.named_parameters():
            if pname.endswith("bias"):
                p.copy_(torch.randn(p.shape, generator=g) * 0.3)
    export_planner(model, folder, max_neighbours=12, formats=["torch"])
    return model, RobotPrograms(folder, "torch")


def inputs(agents, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One scene's robot inputs from an ``("agents", ...)`` TensorDict ``[B, N]``."""
    win = agents["window"][b][:, None].float().numpy()
    return win, agents["position"][b].numpy(), agents["graph_shift"][b].numpy()


def late_episode(model, programs, d: int, drop: float) -> int:
    """Step the env with D2CoPlanPolicy under ``delay = d`` and drops; at every step the runtime's
    actions and logits equal the policy's, and the per-robot DG's equal DG's. The late messages
    are the senders' own decision of step ``t - d`` (every message of then arriving: the env's
    model), received over the drops of now. Returns how many robots changed action because their
    messages were late (the test can tell old from new)."""
    env = CoverageEnv(
        num_envs=B, n_robots=N, world=SMALL, max_steps=T, seed=5,
        comm=CommConfig(drop, rounds=message_rounds(model), seed=2, delay=d),
    )  # fmt: skip
    policy, dg = (
        D2CoPlanPolicy(model, SMALL),
        DecentralizedPolicy(DecentralizedGreedy(SMALL), SMALL),
    )
    td, changed = env.reset(), 0
    for t in range(T):
        td = policy(td)
        heard = td["agents", "heard"].numpy()
        dg_late = dg(td.clone())["agents", "action"]
        for b in range(B):
            late = run_team(programs, *inputs(td[SENT_KEY], b))  # the senders' team of then
            res = run_team(programs, *inputs(td["agents"], b), heard=heard[b], late=late)
            assert np.array_equal(res.actions, td["agents", "action"][b].numpy()), (t, b)
            ref = td["agents", "logits"][b].numpy()
            assert np.allclose(res.logits, ref, atol=1e-4, rtol=1e-4), (t, b)
            fresh = run_team(programs, *inputs(td["agents"], b), heard=heard[b])
            changed += int((fresh.actions != res.actions).sum())
            scene = env.scenes()[b : b + 1]
            then = td[SENT_KEY]
            cells_then = then["position"][b].long().numpy()
            wins_then = then["window"][b].numpy()
            acts, _ = team_dg(SMALL, scene, heard=heard[b, :, 0], late=(cells_then, wins_then))
            assert np.array_equal(acts, dg_late[b].numpy()), (t, b)
        td = env.step(td)["next"]
    return changed


@pytest.mark.parametrize(("name", "d"), [("greedy", 1), ("greedy", 2), ("graph_filter", 1)])
def test_runtime_equals_env_policy_under_late_messages_and_drops(
    name: str, d: int, tmp_path: Path
) -> None:
    model, programs = exported(name, tmp_path)
    assert late_episode(model, programs, d, 0.3) > 0


def test_late_messages_of_now_are_todays_decision_and_another_teams_are_refused(
    tmp_path: Path,
) -> None:
    model, programs = exported("greedy", tmp_path)
    td = CoverageEnv(num_envs=1, n_robots=N, world=SMALL, seed=0).reset()
    today = run_team(programs, *inputs(td["agents"], 0))
    zero = run_team(programs, *inputs(td["agents"], 0), late=today)  # d = 0: bit for bit
    assert np.array_equal(zero.logits, today.logits) and np.array_equal(zero.actions, today.actions)
    other = CoverageEnv(num_envs=1, n_robots=N - 1, world=SMALL, seed=0).reset()
    late = run_team(programs, *inputs(other["agents"], 0))
    with pytest.raises(ValueError, match=r"late holds messages .* expected 2 rounds"):
        run_team(programs, *inputs(td["agents"], 0), late=late)
    scene = CoverageEnv(num_envs=1, n_robots=N, world=SMALL, seed=0)
    scene.reset()
    bad = (np.zeros((N - 1, 2), np.int64), np.zeros((N - 1, 23, 23), bool))
    with pytest.raises(ValueError, match=r"late has cells \[8, 2\]"):
        team_dg(SMALL, scene.scenes()[0:1], late=bad)
