"""``comm.delay`` (issue 23): a neighbour's message is d steps old, closed loop."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch_geometric.data import Batch

from d2coplan.envs import CoverageEnv, D2CoPlanPolicy, DecentralizedPolicy
from d2coplan.envs.comm import SENT_KEY
from d2coplan.hydra_config import compose_config
from d2coplan.pipeline import build_model
from d2coplan.planners import DecentralizedGreedy
from d2coplan.world import CommConfig, WorldConfig, footprints, to_edge_index

pytestmark = pytest.mark.usefixtures("one_thread")

SMALL = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=14.0)
OPTIONS = {  # the default recipe (one round) and a two-layer K = 2 graph filter (four rounds)
    "greedy": ["planner.gnn.features=[16,12]"],
    "graph_filter": ["planner/gnn/layer=graph_filter", "planner.gnn.features=[16,12]",
                     "planner.gnn.k_hops=2"],
}  # fmt: skip
N, B, T = 7, 3, 6


def model_of(name: str):
    torch.manual_seed(3)
    return build_model(compose_config(OPTIONS[name]).planner, SMALL).eval()


def env_of(delay: int | None, covered_once: bool = False, drop: float = 0.0) -> CoverageEnv:
    comm = None if delay is None else CommConfig(drop, rounds=4, delay=delay)
    return CoverageEnv(
        num_envs=B, n_robots=N, world=SMALL, max_steps=T, seed=2, comm=comm,
        covered_once=covered_once,
    )  # fmt: skip


def scripted(env: CoverageEnv, policy=None) -> list:
    """Tensordicts of ``T`` steps under seeded random actions (or ``policy``'s)."""
    g = torch.Generator().manual_seed(9)
    td, out = env.reset(), []
    for _ in range(T):
        if policy is None:
            td["agents", "action"] = torch.randint(0, 5, (B, N), generator=g)
        else:
            td = policy(td)
        out.append(td.clone())
        td = env.step(td)["next"]
    return out


def test_bad_delay_is_refused() -> None:
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match=r"comm\.delay=.* is out of range; allowed: an int"):
            CommConfig(delay=bad)


@pytest.mark.parametrize("d", [1, 2])
def test_the_env_sends_the_observation_of_step_t_minus_d(d: int) -> None:
    plain, late = scripted(env_of(None, True)), scripted(env_of(d, True))
    assert all(SENT_KEY not in td.keys(True) for td in plain)
    for t, td in enumerate(late):
        then = plain[max(t - d, 0)]["agents"]  # before d steps exist: step 0
        sent = td[SENT_KEY]
        assert set(sent.keys()) == set(then.keys()) - {"heard", "action", "reward"}
        for k in sent.keys():  # noqa: SIM118 (iterating a TensorDict walks its batch)
            assert torch.equal(sent[k], then[k]), (t, k)
        assert torch.equal(td["agents", "position"], plain[t]["agents", "position"])
    moved = [not torch.equal(td[SENT_KEY, "position"], td["agents", "position"]) for td in late]
    assert any(moved[d:]) and not any(moved[:1])  # the test can tell old from new
    env = env_of(d)
    assert env.observation_spec.is_in(late[-1].select(*env.observation_spec.keys(True, True)))


def reference_logits(model, now, then) -> torch.Tensor:
    """Loop over receivers: robot i (step t) hears its neighbours of step t, each as it was at
    t - d; the senders run their own graph of t - d. The plain network on one small graph each."""
    out = torch.zeros(B, N, 5)
    for b in range(B):
        shift_now, shift_then = now["graph_shift"][b], then["graph_shift"][b]
        for i in range(N):
            s = torch.zeros(N + 1, N + 1)  # nodes: the N senders of then, then robot i of now
            s[:N, :N] = shift_then
            s[N, :N] = shift_now[i]
            s[N, N] = shift_now[i, i]  # a self-loop (if any) is robot i's state of now
            s[N, i] = 0.0  # robot i does not hear its own old self
            ei, w = to_edge_index(s[None])
            win = torch.cat([then["window"][b], now["window"][b, i : i + 1]])[:, None].float()
            pos = torch.cat([then["position"][b], now["position"][b, i : i + 1]])
            batch = Batch(local_window=win, pos=pos, edge_index=ei, edge_weight=w)
            with torch.no_grad():
                out[b, i] = model(batch)[N]
    return out


@pytest.mark.parametrize("name", sorted(OPTIONS))
@pytest.mark.parametrize("d", [1, 2])
def test_the_policy_uses_each_neighbours_state_of_step_t_minus_d(name: str, d: int) -> None:
    model = model_of(name)
    policy = D2CoPlanPolicy(model, SMALL)
    late = scripted(env_of(d))
    for t in (0, 1, T - 1):
        td = late[t]
        got = policy(td.clone())["agents", "logits"]
        ref = reference_logits(model, td["agents"], td[SENT_KEY])
        assert torch.allclose(got, ref, atol=1e-5), (t, (got - ref).abs().max())
    # the old messages matter: the same step with fresh messages differs once robots moved
    td = late[T - 1]
    fresh = td.clone().exclude(SENT_KEY)
    assert not torch.allclose(policy(fresh)["agents", "logits"], got, atol=1e-5)


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_delay_zero_gives_todays_actions(name: str) -> None:
    model = model_of(name)
    today = scripted(env_of(None), D2CoPlanPolicy(model, SMALL))
    zero = scripted(env_of(0), D2CoPlanPolicy(model, SMALL))
    late = scripted(env_of(2), D2CoPlanPolicy(model, SMALL))
    for a, b in zip(today, zero, strict=True):
        assert SENT_KEY not in b.keys(True)
        assert torch.equal(a["agents", "logits"], b["agents", "logits"])
        assert torch.equal(a["agents", "action"], b["agents", "action"])
    assert any(
        not torch.equal(a["agents", "logits"], c["agents", "logits"])
        for a, c in zip(today, late, strict=True)
    )


def greedy_reference(world, maps, cells, active, ego) -> int:
    """Brute-force DG greedy of one sub-problem: robot ``ego``'s action (ties: lowest robot, then
    lowest action), on ``maps`` bool ``[G, G]`` with robots at ``cells`` ``[N, 2]``."""
    boxes = footprints(world, cells[None])[0]  # [N, A, 4]
    left, todo = maps.clone(), [k for k in range(len(cells)) if active[k]]
    while True:
        best = None
        for k in todo:
            for a in range(5):
                r0, r1, c0, c1 = boxes[k, a].tolist()
                gain = int(left[r0 : r1 + 1, c0 : c1 + 1].sum())
                if best is None or gain > best[0]:
                    best = (gain, k, a)
        _, k, a = best
        if k == ego:
            return a
        r0, r1, c0, c1 = boxes[k, a].tolist()
        left[r0 : r1 + 1, c0 : c1 + 1] = False
        todo.remove(k)


def windows_on_grid(world, view, cell) -> torch.Tensor:
    """One robot's window ``[W, W]`` placed around ``cell`` on the grid (loop)."""
    g, h = world.grid, view.shape[-1] // 2
    out = torch.zeros(g, g, dtype=torch.bool)
    for a in range(view.shape[-2]):
        for b in range(view.shape[-1]):
            r, c = int(cell[0]) - h + a, int(cell[1]) - h + b
            if 0 <= r < g and 0 <= c < g and view[a, b]:
                out[r, c] = True
    return out


@pytest.mark.parametrize("d", [1, 2])
def test_dg_runs_its_greedy_over_the_neighbours_cells_and_windows_of_step_t_minus_d(d: int):
    env = env_of(d, covered_once=True)
    policy = DecentralizedPolicy(DecentralizedGreedy(SMALL), SMALL, covered_once=True)
    late = scripted(env)
    for t in (0, d, T - 1):
        td = late[t]
        got = policy(td.clone())["agents", "action"]
        now, then = td["agents"], td[SENT_KEY]
        vn = policy.view(td)[..., 0, :, :]
        vt = policy.view(TensorDict({"agents": then}, batch_size=[B]))[..., 0, :, :]
        for b in range(B):
            cn, ct = now["position"][b].long(), then["position"][b].long()
            for i in range(N):
                hood = now["adjacency"][b, i].clone()
                maps = windows_on_grid(SMALL, vn[b, i], cn[i])
                for j in hood.nonzero().flatten().tolist():
                    maps |= windows_on_grid(SMALL, vt[b, j], ct[j])
                cells = ct.clone()
                cells[i] = cn[i]
                hood[i] = True
                assert int(got[b, i]) == greedy_reference(SMALL, maps, cells, hood, i), (t, b, i)


def test_dg_with_fresh_messages_on_the_late_path_gives_todays_actions() -> None:
    policy = DecentralizedPolicy(DecentralizedGreedy(SMALL), SMALL, covered_once=True)
    plain = scripted(env_of(None, covered_once=True), policy)
    late, differs = scripted(env_of(2, covered_once=True), policy), False
    for td, lt in zip(plain, late, strict=True):
        fresh = td.clone()
        fresh[SENT_KEY] = td["agents"].exclude("action", "reward")  # sent of step t: d = 0
        assert torch.equal(policy(fresh)["agents", "action"], td["agents", "action"])
        differs |= not torch.equal(lt["agents", "action"], td["agents", "action"])
    assert differs  # two-step-old messages change some robot's action


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_every_late_message_lost_is_every_robot_alone(name: str) -> None:
    """Drops apply to the late messages: at drop 1 a delay changes nothing."""
    model = model_of(name)
    for make in (
        lambda: D2CoPlanPolicy(model, SMALL),
        lambda: DecentralizedPolicy(DecentralizedGreedy(SMALL), SMALL),
    ):
        alone = scripted(env_of(0, drop=1.0), make())
        late = scripted(env_of(2, drop=1.0), make())
        lossless = scripted(env_of(2), make())
        for a, b in zip(alone, late, strict=True):
            assert SENT_KEY in b.keys(True)
            assert torch.equal(a["agents", "action"], b["agents", "action"])
            if ("agents", "logits") in a.keys(True):
                assert torch.allclose(a["agents", "logits"], b["agents", "logits"], atol=1e-5)
        assert any(
            not torch.equal(a["agents", "action"], c["agents", "action"])
            for a, c in zip(alone, lossless, strict=True)
        )
