"""regime.data.source=closed_loop: the DMP's training histories are the env's window_history."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose

from d2coplan.data.moving import ClosedLoopDataset, MovingDataset, generate_moving
from d2coplan.envs import NEXT_TARGETS_KEY, CoverageEnv, PlannerPolicy
from d2coplan.hydra_config import load
from d2coplan.mappers import DMPMapperConfig
from d2coplan.nn import D2CoPlan
from d2coplan.planners import Expert
from d2coplan.regimes import MovingDataConfig, make_context
from d2coplan.regimes.frozen import FrozenConfig
from d2coplan.regimes.histories import (
    generate_closed_loop,
    load_or_generate_closed_loop,
    rollout_states,
)
from d2coplan.world import WorldConfig, local_map_masks
from d2coplan.world.windows import crop_windows, window_half, windows_to_maps

CFG = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0, moving=True)
N_ROBOTS = 4
E, T, SEED = 3, 6, 11


def _planner() -> D2CoPlan:
    return D2CoPlan(grid=40, gnn_features=(16, 8), step=8, sensing_range=3)


def _dataset(r: dict[str, torch.Tensor]) -> ClosedLoopDataset:
    return ClosedLoopDataset(CFG, r["counts"], r["robots"], r["labels"], past=r["past"])


def test_training_histories_equal_the_envs_window_history() -> None:
    """An env rolled on its own with the Expert on the next-step truth observes, at every step of
    every episode, exactly the histories (and next-step maps, labels) the DMP trains on."""
    r = rollout_states(CFG, E, N_ROBOTS, T, SEED)
    batch = _dataset(r).batch(torch.arange(E * T))
    env = CoverageEnv(E, N_ROBOTS, CFG, max_steps=T, seed=SEED)
    policy = PlannerPolicy(Expert(CFG), CFG, NEXT_TARGETS_KEY)
    td = env.reset()
    hist, nxt, pos, acts = [], [], [], []
    for _ in range(T):
        hist.append(td["agents", "window_history"])
        nxt.append(td[NEXT_TARGETS_KEY])
        pos.append(td["agents", "position"].long())
        acts.append(policy(td)["agents", "action"])
        td = env.step(td)["next"]
    hist = torch.stack(hist, 1).flatten(0, 1)  # [E T, N, H, W, W], episode-major
    nxt, pos = torch.stack(nxt, 1).flatten(0, 1), torch.stack(pos, 1).flatten(0, 1)
    acts = torch.stack(acts, 1).flatten(0, 1)
    s, h, g = E * T, CFG.history, CFG.grid
    # the robots moved during the histories: a static frame would not do
    assert (r["past"][:, :, 0] != r["past"][:, :, -1]).any()
    x = batch.x.view(s, N_ROBOTS, h, g, g)
    crops = crop_windows(x.flatten(0, 1), pos.flatten(0, 1)[:, None], window_half(CFG))
    assert torch.equal(crops.view_as(hist), hist.float())  # equal tensors, the robot's frame
    assert torch.equal(x, windows_to_maps(CFG, hist, pos).float())  # nothing outside the window
    still = local_map_masks(CFG, pos)[:, :, None] * r["counts"][:, None, :-1]
    assert not torch.equal(x, still.float())  # differs from histories observed from one cell
    truth = local_map_masks(CFG, pos)[:, :, None] * nxt[:, None, None]
    assert torch.equal(batch.truth_map, truth.reshape(s * N_ROBOTS, 1, g, g).float())
    assert torch.equal(batch.target_map, (batch.truth_map > 0).float())
    assert torch.equal(batch.y, acts.reshape(-1))
    assert torch.equal(r["window_history"], hist)


def test_covered_once_histories_are_the_chains_input() -> None:
    """With covered_once the states are the env's: histories ``window_history - covered_history``
    (what the chain's DMP reads), next-step maps the targets the step can still score, labels the
    Expert's on them; the covered targets are gone from the maps but were in the env's windows."""
    r = rollout_states(CFG, E, N_ROBOTS, T, SEED, covered_once=True)
    full = rollout_states(CFG, E, N_ROBOTS, T, SEED)
    batch = _dataset(r).batch(torch.arange(E * T))
    env = CoverageEnv(E, N_ROBOTS, CFG, max_steps=T, seed=SEED, covered_once=True)
    policy = PlannerPolicy(Expert(CFG), CFG, ("privileged", "uncovered_targets"))
    td = env.reset()
    hist, nxt, pos, acts, seen = [], [], [], [], []
    for _ in range(T):
        hist.append(td["agents", "window_history"] - td["agents", "covered_history"])
        seen.append(td["agents", "window_history"])
        nxt.append(td["privileged", "uncovered_targets"])
        pos.append(td["agents", "position"].long())
        acts.append(policy(td)["agents", "action"])
        td = env.step(td)["next"]
    hist, seen = torch.stack(hist, 1).flatten(0, 1), torch.stack(seen, 1).flatten(0, 1)
    nxt, pos = torch.stack(nxt, 1).flatten(0, 1), torch.stack(pos, 1).flatten(0, 1)
    acts = torch.stack(acts, 1).flatten(0, 1)
    s, h, g = E * T, CFG.history, CFG.grid
    assert torch.equal(r["window_history"], hist)
    assert not torch.equal(hist, seen) and (hist >= 0).all()  # the team did cover targets
    x = batch.x.view(s, N_ROBOTS, h, g, g)
    assert torch.equal(x, windows_to_maps(CFG, hist, pos).float())
    truth = local_map_masks(CFG, pos)[:, :, None] * nxt[:, None, None]
    assert torch.equal(batch.truth_map, truth.reshape(s * N_ROBOTS, 1, g, g).float())
    assert torch.equal(batch.y, acts.reshape(-1))
    assert (r["counts"] <= full["counts"]).all() and r["counts"].sum() < full["counts"].sum()
    first = torch.arange(E) * T  # each episode's first state: nothing covered yet
    assert torch.equal(r["counts"][first], full["counts"][first])


def test_static_robots_reduce_to_the_static_batch() -> None:
    """With past cells all equal to today's cell the closed-loop batch is the static one."""
    static = generate_moving(CFG, 6, N_ROBOTS, seed=2, chunk=6, progress=False)
    past = static.robots[:, :, None].repeat(1, 1, CFG.history, 1)
    still = ClosedLoopDataset(CFG, static.counts, static.robots, static.labels, past=past)
    a, b = static.batch(torch.arange(6)), still.batch(torch.arange(6))
    for k in ("x", "target_map", "truth_map", "window", "y", "pos"):
        assert torch.equal(getattr(a, k), getattr(b, k)), k


def test_source_static_is_todays_data_and_closed_loop_is_rolled(tmp_path: Path) -> None:
    """regime.data.source=static (the default) builds generate_moving's dataset bit for bit."""
    assert MovingDataConfig().source == "static"
    kw = {"n_scenes": 10, "n_robots": N_ROBOTS, "seed": 1, "chunk": 10}
    ctx = make_context(
        CFG, FrozenConfig(data=MovingDataConfig(**kw)), DMPMapperConfig(), _planner, tmp_path
    )
    want = generate_moving(CFG, 10, N_ROBOTS, seed=1, chunk=10, progress=False)
    assert type(ctx.data) is MovingDataset
    for k in ("counts", "robots", "labels"):
        assert torch.equal(getattr(ctx.data, k), getattr(want, k)), k
    a, b = ctx.data.batch(torch.arange(10)), want.batch(torch.arange(10))
    assert torch.equal(a.x, b.x) and torch.equal(a.target_map, b.target_map)
    cl = MovingDataConfig(**kw, source="closed_loop", steps=5)
    ctx = make_context(CFG, FrozenConfig(data=cl), DMPMapperConfig(), _planner, tmp_path)
    want = generate_closed_loop(CFG, 10, N_ROBOTS, seed=1, chunk=10, steps=5, progress=False)
    assert isinstance(ctx.data, ClosedLoopDataset)
    for k in ("counts", "robots", "labels", "past"):
        assert torch.equal(getattr(ctx.data, k), getattr(want, k)), k


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"source": "rollout"}, r"regime.data.source='rollout' is unknown; allowed"),
        ({"source": "closed_loop", "policy": "d2coplan"}, r"regime.data.policy='d2coplan'"),
        ({"source": "closed_loop", "steps": 0}, r"regime.data.steps=0 is out of range"),
        ({"covered_once": True}, r"regime.data.covered_once=true needs episodes"),
    ],
)
def test_bad_data_source_is_refused_naming_the_value(kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MovingDataConfig(**kw)


def test_closed_loop_cache_is_keyed_and_reloaded(tmp_path: Path) -> None:
    """A second call reads the file bit for bit; another policy or length is another file."""
    args = (CFG, 8, N_ROBOTS, 0, tmp_path)
    a, path, hit = load_or_generate_closed_loop(*args, chunk=8, steps=4, progress=False)
    b, path2, hit2 = load_or_generate_closed_loop(*args, chunk=8, steps=4, progress=False)
    assert not hit and hit2 and path == path2 and path.is_file()
    for k in ("counts", "robots", "labels", "past"):
        assert torch.equal(getattr(a, k), getattr(b, k)), k
    c, path3, hit3 = load_or_generate_closed_loop(
        *args, chunk=8, steps=4, policy="dg", progress=False
    )
    d, path4, _ = load_or_generate_closed_loop(*args, chunk=8, steps=3, progress=False)
    assert not hit3 and len({path, path3, path4}) == 3
    assert not torch.equal(a.past, c.past)  # DG drives the robots elsewhere
    e, path5, hit5 = load_or_generate_closed_loop(
        *args, chunk=8, steps=4, covered_once=True, progress=False
    )
    assert not hit5 and path5 not in {path, path3, path4}
    assert not torch.equal(a.counts, e.counts)  # only the targets still to cover
    assert d.past.shape == a.past.shape


def test_data_source_composes_and_a_bad_one_fails(hydra_conf) -> None:
    """The yaml's data block carries source/steps/policy; a bad source fails at load, named."""
    base = ["mapper=dmp", "data.cache_dir=null"]
    for name in ("frozen", "separate", "joint"):
        assert load(compose("config", overrides=[*base, f"regime={name}"])).regime.data.source == (
            "static"
        )
    cl = [*base, "regime=frozen", "regime.data.source=closed_loop", "regime.data.policy=dg"]
    data = load(compose("config", overrides=cl)).regime.data
    assert (data.source, data.policy, data.steps) == ("closed_loop", "dg", 20)
    with pytest.raises(Exception, match=r"regime.data.source='moving' is unknown"):
        load(compose("config", overrides=[*base, "regime=frozen", "regime.data.source=moving"]))
