"""Lossy radio (issue 23): one seeded drop model for the env, its policies and the robot runtime."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch_geometric.nn import TAGConv

from d2coplan.deploy import RobotPrograms, export_planner, run_team, team_dg
from d2coplan.envs import CoverageEnv, D2CoPlanPolicy, DecentralizedPolicy
from d2coplan.hydra_config import compose_config
from d2coplan.nn import GraphFilter, lossy_layer, message_rounds
from d2coplan.pipeline import build_model
from d2coplan.planners import DecentralizedGreedy
from d2coplan.world import (
    Channel,
    CommConfig,
    Scenes,
    WorldConfig,
    adjacency,
    coverage,
    shift_operator,
    sparse_shift_operator,
    to_edge_index,
)

pytestmark = pytest.mark.usefixtures("one_thread")

SMALL = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=14.0)
#: the default recipe (counts encoder, GreedyConv, pair overlaps), a K = 2 graph filter with both
#: splits (16 -> 12 Horner, 12 -> 20 taps) and a K = 2 TAGConv
OPTIONS = {
    "greedy": ["planner.gnn.features=[16,12]"],
    "graph_filter": [
        "planner/gnn/layer=graph_filter",
        "planner.gnn.features=[16,12,20]",
        "planner.gnn.k_hops=2",
    ],
    "tag": ["planner/gnn/layer=tag", "planner.gnn.features=[16,12]", "planner.gnn.k_hops=2"],
}


def model_of(name: str, seed: int = 3):
    torch.manual_seed(seed)
    model = build_model(compose_config(OPTIONS[name]).planner, SMALL).eval()
    g = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():  # nonzero biases: no tied logits
        for pname, p in model.named_parameters():
            if pname.endswith("bias"):
                p.copy_(torch.randn(p.shape, generator=g) * 0.3)
    return model


@pytest.fixture(scope="module", params=sorted(OPTIONS))
def model(request):
    return model_of(request.param)


def env_of(comm: CommConfig | None, seed: int = 0, **kw) -> CoverageEnv:
    kw = {"num_envs": 3, "n_robots": 9, "max_steps": 6, **kw}
    return CoverageEnv(world=SMALL, seed=seed, comm=comm, **kw)


def rollout(env: CoverageEnv, policy, steps: int) -> list:
    """The tensordicts of ``steps`` decisions (observation, heard, actions, logits)."""
    td, out = env.reset(), []
    for _ in range(steps):
        td = policy(td)
        out.append(td.clone())
        td = env.step(td)["next"]
    return out


def test_channel_is_seeded_a_subset_of_the_graph_and_monotone_in_drop() -> None:
    robots = torch.randint(0, 40, (5, 12, 2), generator=torch.Generator().manual_seed(0))
    adj = adjacency(SMALL, robots)
    heard = {p: Channel(CommConfig(p, rounds=3, seed=7))(adj) for p in (0.0, 0.2, 0.5, 1.0)}
    assert heard[0.0].shape == (5, 12, 3, 12)
    assert torch.equal(heard[0.0], adj[:, :, None].expand(-1, -1, 3, -1))  # drop 0: all arrive
    assert not heard[1.0].any()
    for lo, hi in ((0.0, 0.2), (0.2, 0.5)):  # common random numbers: more drop, fewer arrive
        assert not (heard[hi] & ~heard[lo]).any()
    frac = 1 - heard[0.5].sum() / heard[0.0].sum()
    assert 0.4 < float(frac) < 0.6, float(frac)
    again = Channel(CommConfig(0.5, rounds=3, seed=7))(adj)
    other = Channel(CommConfig(0.5, rounds=3, seed=8))(adj)
    assert torch.equal(again, heard[0.5]) and not torch.equal(other, heard[0.5])
    for bad in ({"drop": 1.5}, {"drop": -0.1}, {"rounds": 0}, {"seed": -1}):
        with pytest.raises(ValueError, match="out of range"):
            CommConfig(**bad)


def test_the_env_observes_heard_and_keeps_its_scene_stream() -> None:
    plain, lossy = env_of(None), env_of(CommConfig(0.3, rounds=2, seed=1))
    a, b = plain.reset(), lossy.reset()
    assert ("agents", "heard") not in a.keys(True)
    heard = b["agents", "heard"]
    assert heard.shape == (3, 9, 2, 9) and heard.dtype == torch.bool
    assert torch.equal(a["agents", "position"], b["agents", "position"])
    assert not (heard & ~b["agents", "adjacency"][:, :, None]).any()
    assert lossy.observation_spec.is_in(b.select(*lossy.observation_spec.keys(True, True)))
    # seeded: a reseeded env gives the same drops again
    lossy.set_seed(0)
    assert torch.equal(lossy.reset()["agents", "heard"], heard)


@pytest.mark.parametrize("kind", ["d2coplan", "dg"])
def test_drop_zero_gives_todays_actions(model, kind: str) -> None:
    rounds = message_rounds(model)
    if kind == "dg":
        make = lambda: DecentralizedPolicy(DecentralizedGreedy(SMALL), SMALL)  # noqa: E731
    else:
        make = lambda: D2CoPlanPolicy(model, SMALL)  # noqa: E731
    today = rollout(env_of(None), make(), 4)
    zero = rollout(env_of(CommConfig(0.0, rounds=rounds, seed=5)), make(), 4)
    lossy = rollout(env_of(CommConfig(0.5, rounds=rounds, seed=5)), make(), 4)
    changed = False
    for t, z, lo in zip(today, zero, lossy, strict=True):
        assert torch.equal(t["agents", "action"], z["agents", "action"])
        if kind == "d2coplan":
            assert torch.equal(t["agents", "logits"], z["agents", "logits"])
            changed |= not torch.equal(t["agents", "logits"], lo["agents", "logits"])
        else:
            changed |= not torch.equal(t["agents", "action"], lo["agents", "action"])
    assert changed  # drops reach the planner (this test could fail)


def alone_greedy(td) -> torch.Tensor:
    """Each robot's greedy alone: its action that covers most of the targets it sees."""
    targets, robots = td["privileged", "targets"], td["agents", "position"].long()
    b, n = robots.shape[:2]
    out = torch.zeros(b, n, dtype=torch.long)
    for s in range(b):
        for i in range(n):
            one = Scenes(
                targets=targets[s : s + 1], robots=robots[s : s + 1, i : i + 1], batch_size=[1]
            )
            gains = [int(coverage(SMALL, one, torch.tensor([[a]]))[0]) for a in range(5)]
            out[s, i] = int(np.argmax(gains))  # first maximum: lowest action
    return out


def test_drop_one_is_every_robot_alone(model) -> None:
    env = env_of(CommConfig(1.0, rounds=message_rounds(model), seed=2))
    td = env.reset()
    assert td["agents", "adjacency"].any()  # there are neighbours to lose
    got = D2CoPlanPolicy(model, SMALL)(td.clone())
    alone = td.clone()
    alone["agents", "graph_shift"] = torch.zeros_like(alone["agents", "graph_shift"])
    del alone["agents", "heard"]
    ref = D2CoPlanPolicy(model, SMALL)(alone)
    assert torch.allclose(got["agents", "logits"], ref["agents", "logits"], atol=1e-6)
    assert torch.equal(got["agents", "action"], ref["agents", "action"])
    full = D2CoPlanPolicy(model, SMALL)(env_of(None).reset())
    assert not torch.allclose(full["agents", "logits"], ref["agents", "logits"], atol=1e-3)
    dg = DecentralizedPolicy(DecentralizedGreedy(SMALL), SMALL)(td.clone())
    assert torch.equal(dg["agents", "action"], alone_greedy(td))


def dense_rounds(layer, x, shift, masks):
    """Loop reference of a K-round layer with one masked dense ``S_r`` per round."""
    s = [shift * m for m in masks]
    if isinstance(layer, GraphFilter) and layer.out_channels <= layer.in_channels:
        z = [x @ layer.weight[k] for k in range(layer.K + 1)]
        out = z[layer.K]
        for r, k in enumerate(range(layer.K - 1, -1, -1)):
            out = z[k] + s[r] @ out
        return out + layer.bias
    taps = [x]
    for r in range(layer.K):
        taps.append(s[r] @ taps[-1])
    if isinstance(layer, GraphFilter):
        return sum(t @ layer.weight[k] for k, t in enumerate(taps)) + layer.bias
    return sum(lin(t) for lin, t in zip(layer.lins, taps, strict=True)) + layer.bias


@pytest.mark.parametrize(
    "layer",
    [GraphFilter(6, 4, K=3), GraphFilter(4, 6, K=2), TAGConv(4, 5, K=2, normalize=False)],
    ids=["filter-horner", "filter-taps", "tag"],
)
def test_lossy_layer_equals_a_loop_reference(layer) -> None:
    torch.manual_seed(0)
    with torch.no_grad():
        if layer.bias is not None:
            layer.bias.normal_()
    n = 7
    shift = torch.rand(n, n) * (torch.rand(n, n) < 0.6)
    shift.fill_diagonal_(0)
    x = torch.randn(n, layer.in_channels)
    dst, src = shift.nonzero(as_tuple=True)
    edge_index, weight = torch.stack([src, dst]), shift[dst, src]
    keep = [torch.rand(src.numel()) < 0.6 for _ in range(layer.K)]
    dense = []
    for k in keep:
        m = torch.zeros(n, n)
        m[dst[k], src[k]] = 1.0
        dense.append(m)
    got = lossy_layer(layer, (True, False), x, edge_index, weight, None, keep)
    assert torch.allclose(got, dense_rounds(layer, x, shift, dense), atol=1e-5)
    every = [torch.ones_like(k) for k in keep]
    assert torch.allclose(
        lossy_layer(layer, (True, False), x, edge_index, weight, None, every),
        layer(x, edge_index, weight),
        atol=1e-5,
    )
    # rounds are not interchangeable: the same masks in the reverse order give another output
    rev = lossy_layer(layer, (True, False), x, edge_index, weight, None, keep[::-1])
    assert not torch.allclose(rev, got, atol=1e-4)


@pytest.fixture(scope="module")
def exported(model, tmp_path_factory) -> tuple[object, Path]:
    out = tmp_path_factory.mktemp("radio")
    export_planner(model, out, max_neighbours=12, formats=["torch"])
    return model, out


def test_runtime_equals_env_policy_under_the_same_drops(exported) -> None:
    model, folder = exported
    programs = RobotPrograms(folder, "torch")
    assert programs.n_stages - 1 == message_rounds(model)
    env = env_of(CommConfig(0.3, rounds=message_rounds(model), seed=11))
    dg_policy = DecentralizedPolicy(DecentralizedGreedy(SMALL), SMALL)
    td = env.reset()
    lost = 0
    for _ in range(2):  # closed loop: two decisions
        td = D2CoPlanPolicy(model, SMALL)(td)
        dg = dg_policy(td.clone())["agents", "action"]
        heard = td["agents", "heard"]
        lost += int((td["agents", "adjacency"][:, :, None] & ~heard).sum())
        scenes = env.scenes()
        for b in range(env.num_envs):
            win = td["agents", "window"][b][:, None].float().numpy()
            pos = td["agents", "position"][b].numpy()
            shift = td["agents", "graph_shift"][b].numpy()
            res = run_team(programs, win, pos, shift, heard=heard[b].numpy())
            assert np.array_equal(res.actions, td["agents", "action"][b].numpy())
            ref = td["agents", "logits"][b].numpy()
            assert np.allclose(res.logits, ref, atol=1e-4, rtol=1e-4)
            acts, _ = team_dg(SMALL, scenes[b : b + 1], heard=heard[b, :, 0].numpy())
            assert np.array_equal(acts, dg[b].numpy())
        td = env.step(td)["next"]
    assert lost > 0


def test_runtime_counts_only_the_bytes_that_arrived(exported) -> None:
    model, folder = exported
    programs = RobotPrograms(folder, "torch")
    rounds = message_rounds(model)
    td = env_of(CommConfig(0.4, rounds=rounds, seed=4)).reset()
    win = td["agents", "window"][0][:, None].float().numpy()
    pos, shift = td["agents", "position"][0].numpy(), td["agents", "graph_shift"][0].numpy()
    heard = td["agents", "heard"][0].numpy()
    res = run_team(programs, win, pos, shift, heard=heard)
    widths = [s["outputs"][1]["shape"][1] for s in programs.stages[:-1]]
    want = sum(heard[:, r].sum(-1) * 4 * w for r, w in enumerate(widths))
    assert np.array_equal(res.bytes_received, want)
    full = run_team(programs, win, pos, shift)
    zero = run_team(programs, win, pos, shift, heard=np.repeat(shift[:, None] > 0, rounds, 1))
    assert np.array_equal(full.actions, zero.actions) and np.array_equal(full.logits, zero.logits)
    with pytest.raises(ValueError, match="expected \\[N, R, N\\]"):
        run_team(programs, win, pos, shift, heard=heard[:, :0])


def degree_shift_ref(world: WorldConfig, robots: torch.Tensor) -> torch.Tensor:
    """Loop reference of ``graph_shift="degree"``: ``S_ij = 1 / |neighbours of i|``."""
    b, n = robots.shape[:2]
    out = torch.zeros(b, n, n)
    for s in range(b):
        for i in range(n):
            nb = [
                j
                for j in range(n)
                if j != i
                and float((robots[s, i] - robots[s, j]).float().norm()) <= world.comm_range
            ]
            for j in nb:
                out[s, i, j] = 1.0 / len(nb)
    return out


def test_degree_shift_equals_a_loop_reference_and_the_sparse_path() -> None:
    world = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=14.0, graph_shift="degree")
    robots = torch.randint(0, 40, (4, 11, 2), generator=torch.Generator().manual_seed(3))
    robots[0, 1] = robots[0, 0]  # a shared cell
    robots[1, 0] = torch.tensor([0, 0])
    robots[1, 1:] = torch.tensor([39, 39])  # an isolated robot: a zero row
    dense = shift_operator(world, robots)
    assert torch.allclose(dense, degree_shift_ref(world, robots), atol=1e-7)
    assert not dense[1, 0].any()
    has = dense.sum(-1) > 0
    assert torch.allclose(dense.sum(-1)[has], torch.ones(int(has.sum())))  # rows of a mean
    assert float(torch.linalg.eigvals(dense.double()).abs().max()) <= 1 + 1e-6
    ei, w = sparse_shift_operator(world, robots)
    ref_ei, ref_w = to_edge_index(dense)
    assert torch.equal(ei, ref_ei) and torch.allclose(w, ref_w, atol=1e-7)
    assert not torch.allclose(dense, shift_operator(SMALL, robots), atol=1e-3)  # not spectral


def test_runtime_equals_env_policy_with_the_degree_shift(tmp_path: Path) -> None:
    model = model_of("graph_filter")
    world = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=14.0, graph_shift="degree")
    export_planner(model, tmp_path, max_neighbours=12, formats=["torch"])
    programs = RobotPrograms(tmp_path, "torch")
    env = CoverageEnv(
        num_envs=2, n_robots=9, world=world, seed=1, comm=CommConfig(0.2, message_rounds(model), 3)
    )
    td = D2CoPlanPolicy(model, world)(env.reset())
    shift = td["agents", "graph_shift"]
    assert torch.allclose(shift, degree_shift_ref(world, td["agents", "position"]), atol=1e-7)
    for b in range(2):
        win = td["agents", "window"][b][:, None].float().numpy()
        res = run_team(
            programs,
            win,
            td["agents", "position"][b].numpy(),
            shift[b].numpy(),
            heard=td["agents", "heard"][b].numpy(),
        )
        assert np.array_equal(res.actions, td["agents", "action"][b].numpy())


def test_comms_benchmark_runs(tmp_path: Path) -> None:
    """benchmarks/comms.py runs end to end (tiny settings) on the shipped planner."""
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "comms.py"
    out = tmp_path / "comms.json"
    args = ["--scenes", "6", "--episodes", "2", "--steps", "3", "--drops", "0,0.5", "--delays", "1"]
    shipped = script.parents[1] / "src" / "d2coplan" / "weights" / "default_planner.pt"
    args += [
        "--dtype-scenes",
        "2",
        "--drop-trained",
        str(shipped),
        "--plot",
        str(tmp_path / "c.png"),
    ]
    run = subprocess.run(
        [sys.executable, str(script), *args, "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    res = json.loads(out.read_text())
    for part in ("one_step", "closed_loop"):
        assert set(res[part]) == {"0", "0.5", "alone"}
        zero = res[part]["0"]
        assert zero["loss_d2coplan"]["mean"] == 0.0 and zero["loss_dg"]["mean"] == 0.0
        assert zero["diff"]["mean"] == pytest.approx(zero["d2coplan"] - zero["dg"], abs=1e-6)
    assert "| alone |" in run.stdout
    assert set(res["delay"]) == {"1"} and "late messages" in run.stdout
    for part in ("one_step", "closed_loop", "delay"):  # the same weights twice: the same numbers
        for row in res[part].values():
            assert (
                row["drop_trained"] == row["d2coplan"] and row["diff_drop_trained"] == row["diff"]
            )
    size = res["dtype"]["bytes"]
    assert size["int8"] < size["float16"] < size["float32"] and size["dg"] == 358
    assert res["dtype"]["float32"]["vs_float32"]["mean"] == 0.0
    assert (tmp_path / "c.png").stat().st_size > 10_000
