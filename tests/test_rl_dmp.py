"""RL behind a regime run's DMP: the actor starts as the DMP -> planner chain, the DMP stays frozen."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from torch import nn
from torchrl.envs.utils import check_env_specs

from d2coplan.data.moving import episodes_to_batch
from d2coplan.envs import CoverageEnv
from d2coplan.nn.checkpoint import save_checkpoint, write_checkpoint
from d2coplan.nn.dmp import DMP, DMPPlanner
from d2coplan.planners import make_planner
from d2coplan.rl.actor import GreedyPolicy, imitation_net
from d2coplan.rl.belief import BeliefPolicy, chain_map
from d2coplan.rl.checkpoints import imitation_files, load_rl_planner
from d2coplan.rl.env import make_env
from d2coplan.rl.ppo import PLANNER, train_rl
from d2coplan.world import Scenes, local_map_masks, to_edge_index
from d2coplan.world.motion import sample_episodes
from d2coplan.world.windows import window_half, windows_to_maps
from rl_helpers import WORLD, tiny_model, tiny_rl_config

MOVING = dataclasses.replace(WORLD, moving=True)


def tiny_dmp(seed: int = 0) -> DMP:
    """A cropped DMP with spread-out weights and biases (so that wrong crops would show)."""
    torch.manual_seed(seed)
    dmp = DMP(in_channels=MOVING.history, window=window_half(MOVING))
    for p in dmp.parameters():
        nn.init.normal_(p, std=0.4)
    return dmp.eval()


def regime_run(path, seed: int = 0):
    """A directory laid out like a regime run's: ``planner.pt`` and ``dmp.pt``."""
    path.mkdir(parents=True, exist_ok=True)
    world = {"world": MOVING.to_dict()}
    save_checkpoint(path / "planner.pt", tiny_model(seed), extra=world)
    dmp = tiny_dmp(seed)
    write_checkpoint(path / "dmp.pt", "dmp", dmp.state_dict(), dmp.spec, world)
    return path


def test_actor_at_reset_is_the_regime_chain_on_the_same_episodes(one_thread):
    """At reset every robot's history is an episode sample's: without the reach mask the actor's
    logits are those of the regime's DMPPlanner on the dataset batch of the same episodes."""
    model, dmp = tiny_model(), tiny_dmp()
    env = CoverageEnv(num_envs=3, n_robots=5, world=MOVING, seed=4)
    td = env.reset()
    greedy = GreedyPolicy(imitation_net(model, MOVING, False, dmp=dmp, reach=False), False)
    got = greedy(td.clone())["agents", "logits"].reshape(15, -1)
    ep = sample_episodes(MOVING, 3, 5, torch.Generator().manual_seed(4))
    want = DMPPlanner(dmp, model)(episodes_to_batch(MOVING, ep))
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)
    assert len(set(want.argmax(-1).tolist())) > 1  # not a constant policy


@pytest.mark.parametrize("covered_once", [False, True])
def test_actor_in_closed_loop_equals_the_dense_chain(covered_once, one_thread):
    """Over a rollout (robots moving, at borders, covered cells filling), the windowed chain equals
    a second path: history windows of the uncovered targets written back to full maps, the dense
    DMP, kept within max_speed of an uncovered target of the map at t (a max-pool on the grid),
    then the planner on those probability maps."""
    model, dmp = tiny_model(), tiny_dmp()
    net = imitation_net(model, MOVING, covered_once, dmp=dmp)
    env = CoverageEnv(
        num_envs=4, n_robots=5, world=MOVING, max_steps=5, covered_once=covered_once, seed=2
    )
    td = env.rollout(5, GreedyPolicy(net, covered_once)).reshape(-1)  # [20] decisions
    got = td["agents", "logits"].reshape(100, -1)
    pos = td["agents", "position"].long()  # [20, 5, 2]
    seen = td["agents", "window_history"].float()
    if covered_once:
        seen = seen - td["agents", "covered_history"].float()
        assert td["agents", "covered_history"].any() and seen.min() >= 0
    hist = windows_to_maps(MOVING, seen, pos)
    g, v = MOVING.grid, MOVING.max_speed
    mask = local_map_masks(MOVING, pos).reshape(100, 1, g, g)
    prob = dmp.occupancy(hist.reshape(100, -1, g, g), mask)
    now = (hist[:, :, -1:] > 0).float().reshape(100, 1, g, g)
    reach = torch.nn.functional.max_pool2d(now, 2 * v + 1, stride=1, padding=v) > 0
    prob = prob * reach
    assert 0 < int((prob > 0).sum()) < int(mask.sum())  # the reach mask keeps some cells, not all
    if covered_once:
        cov = windows_to_maps(MOVING, td["agents", "covered_window"][:, :, None].float(), pos)
    from torch_geometric.data import Batch

    edge_index, edge_weight = to_edge_index(td["agents", "graph_shift"])
    batch = Batch(x=prob, pos=pos.reshape(100, 2).float(), edge_index=edge_index)
    batch.edge_weight = edge_weight
    if covered_once:  # the widened net's extra (covered) channel has zero weights at init
        batch.x = torch.cat([prob, cov.reshape(prob.shape)], 1)
    want = net.model(batch)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("train_dmp", [False, True])
def test_ppo_behind_the_dmp_keeps_it_frozen_bit_for_bit(tmp_path, train_dmp, one_thread):
    run = regime_run(tmp_path / "regime")
    cfg = tiny_rl_config(run, world=MOVING.to_dict(), covered_once=True, train_dmp=train_dmp)
    check_env_specs(make_env(cfg, MOVING, 2, 0, 0.1))
    train_rl(cfg, tmp_path / "rl")
    net, extra = load_rl_planner(tmp_path / "rl" / PLANNER)
    assert extra["dmp_spec"] == tiny_dmp().spec and net.dmp is not None
    before, after = tiny_dmp().state_dict(), net.dmp.state_dict()
    same = all(torch.equal(before[k], after[k]) for k in before)
    assert same != train_dmp  # frozen: unchanged bit for bit; train_dmp: it learned
    old, new = tiny_model().state_dict(), net.model.state_dict()
    assert any(not torch.equal(old[k], new[k]) for k in old if new[k].shape == old[k].shape)


def test_dmp_files_are_checked_before_any_work(tmp_path):
    run = regime_run(tmp_path / "regime")
    assert imitation_files(run, None, MOVING) == (run / "planner.pt", run / "dmp.pt")
    assert imitation_files(run, None, WORLD) == (run / "planner.pt", None)  # static: no DMP
    with pytest.raises(ValueError, match="moving=true"):
        imitation_files(run / "planner.pt", run / "dmp.pt", WORLD)
    with pytest.raises(FileNotFoundError, match="dmp_checkpoint="):
        imitation_files(run, tmp_path / "nope.pt", MOVING)
    with pytest.raises(ValueError, match="history"):
        imitation_net(tiny_model(), dataclasses.replace(MOVING, history=2), False, dmp=tiny_dmp())


def test_closed_loop_runs_the_imitation_planner_behind_the_dmp_on_moving_settings(tmp_path):
    from omegaconf import OmegaConf

    from d2coplan.experiments.closed_loop import _learned, closed_loop_options

    run = regime_run(tmp_path / "regime")
    cfg = OmegaConf.create({"planner": {"checkpoint": str(run / "planner.pt")}})
    opts = closed_loop_options({"planners": ["imitation"], "dmp_checkpoint": str(run / "dmp.pt")})
    moving = _learned(cfg, MOVING, opts, False)["imitation"]
    static = _learned(cfg, WORLD, opts, False)["imitation"]
    assert moving.net.dmp is not None and static.net.dmp is None
    env = CoverageEnv(num_envs=2, n_robots=5, world=MOVING, seed=1)
    td = env.reset()
    want = GreedyPolicy(imitation_net(tiny_model(), MOVING, False, dmp=tiny_dmp()), False)
    assert torch.equal(moving(td.clone())["agents", "logits"], want(td.clone())["agents", "logits"])


def test_closed_loop_from_the_command_line_config(tmp_path, one_thread):
    """``python -m d2coplan.evaluate experiment=closed_loop`` with the typed config: the imitation
    planner from planner.checkpoint, behind evaluate.dmp_checkpoint on moving settings."""
    from d2coplan.evaluate import run as evaluate
    from d2coplan.hydra_config import compose

    run = regime_run(tmp_path / "regime")
    world = [f"world.{k}={getattr(WORLD, k)}" for k in ("grid", "step", "sensing_range")]
    cfg = compose(
        [
            "experiment=closed_loop",
            *world,
            f"world.comm_range={WORLD.comm_range}",
            f"planner.checkpoint={run / 'planner.pt'}",
            f"evaluate.dmp_checkpoint={run / 'dmp.pt'}",
            "evaluate.planners=[dg,imitation]",
            "evaluate.episodes=3",
            "evaluate.n_robots=[4]",
            "evaluate.steps=[2]",
            "evaluate.covered_once=[false]",
            "evaluate.n_boot=20",
            "evaluate.settings=[]",
        ]
    )
    out = evaluate(cfg, tmp_path / "out")
    assert [r["setting"] for r in out["results"]] == [
        "N=4, static, T=2, covered_once=False",
        "N=4, moving, T=2, covered_once=False",
    ]
    static, moving = out["results"]
    assert set(static["mean"]) == {"dg", "imitation"}
    assert set(moving["mean"]) == {"dg", "imitation", "dmp_dg"}  # DG on the same DMP's belief


@pytest.mark.parametrize("covered_once", [False, True])
def test_dg_on_the_dmp_belief_equals_a_loop_over_robots_and_cells(covered_once, one_thread):
    """BeliefPolicy: every robot believes a target where the chain's map exceeds the threshold;
    DG plans on the cells some robot believes (a loop placing each window on the grid)."""
    dmp = tiny_dmp(1)
    env = CoverageEnv(
        num_envs=2, n_robots=4, world=MOVING, max_steps=4, covered_once=covered_once, seed=6
    )
    net = imitation_net(tiny_model(), MOVING, covered_once, dmp=dmp)
    dg = make_planner("dg", MOVING)
    policy = BeliefPolicy(dg, dmp, MOVING, covered_once, threshold=0.3)
    td = env.reset()
    h, g, believed = window_half(MOVING), MOVING.grid, 0
    for _ in range(3):
        pos = td["agents", "position"].long()
        hist = td["agents", "window_history"].reshape(8, MOVING.history, 2 * h + 1, -1)
        cov = td["agents", "covered_history"] if covered_once else None
        p = chain_map(dmp, hist, pos.reshape(8, 2), MOVING, cov, plus=net.plus)
        p = p.view(2, 4, 2 * h + 1, -1)
        known = torch.zeros(2, g, g, dtype=torch.bool)
        for e, i, u, v in (p > 0.3).nonzero().tolist():
            r, c = int(pos[e, i, 0]) - h + u, int(pos[e, i, 1]) - h + v
            known[e, r, c] = True  # the chain's map is zero off the grid
        believed += int(known.sum())
        want = dg(Scenes(targets=known, robots=pos, batch_size=[2]))
        got = policy(td.clone())["agents", "action"]
        assert torch.equal(got, want)
        td = env.step(td.set(("agents", "action"), got))["next"]
    assert believed > 0


def test_dg_on_the_belief_takes_the_runs_threshold(tmp_path) -> None:
    """experiment=closed_loop's dmp_dg thresholds at the dg_threshold its regime run chose (the
    metrics.json beside dmp.pt), and falls back to the given value without a usable one."""
    from d2coplan.experiments.closed_loop import run_dg_threshold

    dmp = tmp_path / "dmp.pt"
    assert run_dg_threshold(dmp, 0.5) == 0.5  # no metrics.json
    (tmp_path / "metrics.json").write_text(json.dumps({"dg_threshold": 0.2}))
    assert run_dg_threshold(dmp, 0.5) == 0.2
    for bad in ('{"dg_threshold": 1.5}', '{"dg_threshold": "0.2"}', "[1, 2]", "not json"):
        (tmp_path / "metrics.json").write_text(bad)
        assert run_dg_threshold(dmp, 0.4) == 0.4, bad


def test_chain_levers_benchmark_scores_the_chain_as_the_env_does(tmp_path, one_thread) -> None:
    """benchmarks/chain_levers.py on a tiny regime run: the chain's coverage is the env's score of
    the closed-loop benchmark's imitation policy behind that DMP (a second implementation), the
    same DMP twice differs by exactly 0, and covered_once coverage stays under the episodes' targets."""
    import importlib.util
    from pathlib import Path

    from d2coplan.evaluation import closed_loop as cl
    from d2coplan.experiments.closed_loop import imitation_policy

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "chain_levers.py"
    spec = importlib.util.spec_from_file_location("chain_levers", script)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    run = regime_run(tmp_path / "regime")
    dmp = run / "dmp.pt"
    args = [str(run / "planner.pt"), str(dmp), str(dmp), "--settings", "3,2,1;3,2,0"]
    records = bench.main([*args, "--episodes", "3", "--json", str(tmp_path / "out.json")])
    assert json.loads((tmp_path / "out.json").read_text())[0]["n_robots"] == 3
    model, own = tiny_model(), tiny_dmp()
    for rec in records:
        cov = rec["covered_once"]
        same = rec["diff"]["chain1-chain0"]
        assert same["mean"] == same["low"] == same["high"] == 0.0
        assert rec["ratio"]["expert"] == pytest.approx(100.0)
        per = {
            k: cl.episode_rewards(MOVING, p, 3, 2, cov, 3, 777).sum(1)
            for k, p in {
                "chain": imitation_policy(model, MOVING, cov, own),
                "expert": cl.baseline_policies(MOVING, cov, ["expert"], seed=777)["expert"],
            }.items()
        }
        want = float(per["chain"].mean()) * 100.0 / float(per["expert"].mean())
        assert rec["ratio"]["chain0"] == pytest.approx(want, rel=1e-9)
        if cov:
            top = float(cl.episode_targets(MOVING, 3, 3, 777).double().mean())
            assert all(
                v * float(per["expert"].mean()) / 100.0 <= top + 1e-9 for v in rec["ratio"].values()
            )
    with pytest.raises(ValueError, match=r"--settings entry '3,0,1'"):
        bench.settings("3,0,1")
