"""CoverageEnv observation options: specs, egocentric windows vs full maps, flat layout, and the
per-robot "already covered" channel against a hand-written loop."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torchrl.envs.utils import check_env_specs

from d2coplan.envs import (
    ACTION_KEY,
    OBSERVATIONS,
    PRIVILEGED,
    CoverageEnv,
    flat_size,
    split_observation,
)
from d2coplan.planners.reference import footprint_box
from d2coplan.world import N_ACTIONS, WorldConfig, sample_scenes
from d2coplan.world.motion import move_targets, sample_velocities, target_positions
from d2coplan.world.windows import plus_mask, window_half, window_size

SMALL = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0)
MOVING = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0, moving=True)
WORLDS = pytest.mark.parametrize("world", [SMALL, MOVING], ids=["static", "moving"])
_DIRS = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))


def make_env(world: WorldConfig, obs: str, **kw) -> CoverageEnv:
    kw = {"num_envs": 4, "n_robots": 5, "max_steps": 8, "seed": 0, **kw}
    return CoverageEnv(world=world, obs=obs, **kw)


def random_actions(steps: int, b: int, n: int, seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return [torch.randint(0, N_ACTIONS, (b, n), generator=g) for _ in range(steps)]


def episode(env: CoverageEnv, actions: list[torch.Tensor]) -> list:
    """The observation at every step: reset, then one per action (``next`` of each step)."""
    td = env.reset()
    out = [td.clone()]
    for a in actions:
        td = env.step(td.set(ACTION_KEY, a))["next"]
        out.append(td.clone())
    return out


def crop(full: torch.Tensor, r: int, c: int, half: int) -> torch.Tensor:
    """Reference crop of ``[..., G, G]`` around ``(r, c)`` by padding and slicing."""
    w = 2 * half + 1
    return F.pad(full.float(), (half, half, half, half))[..., r : r + w, c : c + w]


# --------------------------------------------------------------------------- specs and layout


@pytest.mark.parametrize("covered_once", [False, True], ids=["every-step", "covered-once"])
@pytest.mark.parametrize("num_envs", [1, 4])
@pytest.mark.parametrize("obs", OBSERVATIONS)
@WORLDS
def test_check_env_specs_every_option(
    world: WorldConfig, obs: str, num_envs: int, covered_once: bool
) -> None:
    env = make_env(world, obs, num_envs=num_envs, max_steps=3, covered_once=covered_once)
    check_env_specs(env, seed=1)


@WORLDS
def test_keys_dtypes_and_multi_agent_attributes(world: WorldConfig) -> None:
    b, n, g, h = 3, 6, world.grid, world.history
    w = window_size(world)
    keys = {}
    for obs in OBSERVATIONS:
        env = make_env(world, obs, num_envs=b, n_robots=n, covered_once=True)
        assert env.n_agents == n and env.group_map == {"agents": [f"agent_{i}" for i in range(n)]}
        td = env.reset()
        keys[obs] = set(td["agents"].keys())
        assert set(td[PRIVILEGED].keys()) == (
            {"targets", "uncovered_targets"} | ({"next_targets"} if world.moving else set())
        )
        assert not {"targets", "next_targets", "uncovered_targets"} & set(td.keys())
        pos = td["agents", "position"]
        assert pos.dtype == torch.float32 and torch.equal(pos, env.scenes().robots.float())
        if obs != "map":  # no per-robot full map anywhere
            assert all(tuple(v.shape[-2:]) != (g, g) for v in td["agents"].values())
    common = {"position", "adjacency", "graph_shift"}
    hist = {"window_history", "covered_history"} if world.moving else set()
    assert keys["window"] == common | {"window", "covered_window"} | hist
    assert keys["flat"] == common | {"observation"}
    map_hist = {"local_map_history"} if world.moving else set()
    assert keys["map"] == common | {"local_map", "covered_map"} | map_hist
    env = make_env(world, "window", num_envs=b, n_robots=n)
    td = env.reset()
    # static windows are bool occupancy, moving ones count targets (uint8 at v = 2)
    want_dtype = torch.uint8 if world.moving else torch.bool
    assert td["agents", "window"].dtype == want_dtype
    assert td["agents", "window"].shape == (b, n, w, w)
    if world.moving:
        assert td["agents", "window_history"].shape == (b, n, h, w, w)
        assert td["agents", "window_history"].dtype == torch.uint8
    flat = make_env(world, "flat", num_envs=b, n_robots=n).reset()["agents", "observation"]
    assert flat.dtype == torch.float32 and flat.shape == (b, n, flat_size(world, False))


def test_default_is_the_window_option() -> None:
    env = CoverageEnv(num_envs=2, n_robots=3, seed=0)
    td = env.reset()
    assert env.obs == "window" and td["agents", "window"].shape == (2, 3, 53, 53)
    with pytest.raises(
        ValueError, match=r"obs='crop' is unknown; allowed: \('window', 'flat', 'map'\)"
    ):
        CoverageEnv(obs="crop")


# --------------------------------------------------------------------------- windows vs full maps


@WORLDS
def test_window_is_the_local_map_cropped_around_the_robot(world: WorldConfig) -> None:
    """Same seed and actions: every window equals the map option's local map cropped at p_t
    (history channels too: in the frame of the current cell)."""
    b, n, steps = 4, 6, 6
    acts = random_actions(steps, b, n, seed=3)
    win = episode(make_env(world, "window", num_envs=b, n_robots=n), acts)
    full = episode(make_env(world, "map", num_envs=b, n_robots=n), acts)
    half, g = window_half(world), world.grid
    border = moved = 0
    for t, (tw, tm) in enumerate(zip(win, full, strict=True)):
        assert torch.equal(tw["agents", "position"], tm["agents", "position"])
        assert torch.equal(tw[PRIVILEGED, "targets"], tm[PRIVILEGED, "targets"])
        for e in range(b):
            for i in range(n):
                r, c = (int(x) for x in tw["agents", "position"][e, i])
                border += r in (0, g - 1) or c in (0, g - 1)
                want = crop(tm["agents", "local_map"][e, i], r, c, half)
                assert torch.equal(tw["agents", "window"][e, i].float(), want), (t, e, i)
                if world.moving:
                    want = crop(tm["agents", "local_map_history"][e, i], r, c, half)
                    got = tw["agents", "window_history"][e, i].float()
                    assert torch.equal(got, want), (t, e, i)
        if t and world.moving:  # robots moved, so the old windows are displaced in today's frame
            moved += int((tw["agents", "position"] != win[t - 1]["agents", "position"]).any())
    assert border > 0, "no robot on the border: the test would not cover clipping"
    if world.moving:
        assert moved > 0


def test_window_history_keeps_old_window_shifted() -> None:
    """A robot that moved up by one step sees its previous window displaced down by ``step``."""
    env = make_env(MOVING, "window", num_envs=2, n_robots=3)
    env.reset()
    env._state["robots"][:] = 20  # mid-grid, so nothing is clipped
    env._state["pos_hist"][:] = 20
    up = torch.ones(2, 3, dtype=torch.long)
    nxt = env.step(env._observe().set(ACTION_KEY, up))["next"]
    hist = nxt["agents", "window_history"]  # [B, N, H, W, W]
    half, s = window_half(MOVING), MOVING.step
    plus = plus_mask(MOVING)
    shifted = torch.zeros_like(plus)
    shifted[s:] = plus[:-s]  # old cell is `step` rows below the new one
    assert not (hist[:, :, -2] & ~shifted).any()  # nothing outside the old window
    assert not (hist[:, :, -1] & ~plus).any()
    assert hist[:, :, -2, half + s + 1 :].any()  # cells only the old window holds


@pytest.mark.parametrize("covered_once", [False, True])
@WORLDS
def test_flat_observation_splits_back_into_windows(world: WorldConfig, covered_once: bool) -> None:
    b, n = 3, 5
    acts = random_actions(4, b, n, seed=8)
    kw = {"num_envs": b, "n_robots": n, "covered_once": covered_once}
    win = episode(make_env(world, "window", **kw), acts)
    flat = episode(make_env(world, "flat", **kw), acts)
    for tw, tf in zip(win, flat, strict=True):
        parts = split_observation(world, tf["agents", "observation"], covered_once)
        assert torch.equal(parts["window"], tw["agents", "window"])
        torch.testing.assert_close(parts["position"], tw["agents", "position"])
        if world.moving:
            assert torch.equal(parts["window_history"], tw["agents", "window_history"])
        if covered_once:
            assert torch.equal(parts["covered_window"], tw["agents", "covered_window"])
        # covered_history (the DMP chain's input) is a window-layout key only
        skip = {"adjacency", "graph_shift", "reward", "covered_history"}
        assert set(parts) == (set(tw["agents"].keys()) - skip) | {"time_left"}


def test_flat_observation_carries_the_time_left() -> None:
    """issue 20: the flat layout had no time, so a critic on it could not see the episode's end."""
    b, n, steps = 3, 4, 5
    env = make_env(SMALL, "flat", num_envs=b, n_robots=n, max_steps=steps)
    for t, td in enumerate(episode(env, random_actions(steps, b, n, seed=3))):
        left = split_observation(SMALL, td["agents", "observation"], False)["time_left"]
        assert left.shape == (b, n, 1) and int(td["time"][0, 0]) == t  # steps counted by hand
        torch.testing.assert_close(left, torch.full((b, n, 1), (steps - t) / steps))
    assert float(left.max()) == 0.0  # the last observation: the episode is over


# --------------------------------------------------------------------------- the covered channel


def _hand_covered_windows(
    world: WorldConfig, n_envs: int, n_robots: int, seed: int, actions: list[torch.Tensor]
) -> list[torch.Tensor]:
    """Each robot's covered window at every step, by a loop over targets, robots and cells.

    Targets are identities (static: one per drawn cell); a target is covered once a chosen
    footprint swept from ``p_t`` holds its cell at ``t + 1``. Window cell ``[u, v]`` of robot i is
    True (static) or the number of covered targets (moving: targets are counted) when the grid cell
    ``p_t - h + (u, v)`` lies in its plus window and holds covered targets at ``t``.
    """
    gen = torch.Generator().manual_seed(seed)
    scenes = sample_scenes(world, n_envs, n_robots, gen)
    g, hw, w = world.grid, window_half(world), window_size(world)
    plus = plus_mask(world).tolist()
    pos, valid = target_positions(scenes.targets)
    if world.moving:
        vel = sample_velocities(world, n_envs, pos.shape[1], gen)
        steps = torch.arange(world.history - 1, world.history + len(actions))
        traj = move_targets(world, pos, vel, steps).tolist()  # [B, T+1, M, 2]: t = 0 .. T
    valid = valid.tolist()
    robots = scenes.robots.tolist()
    covered = [[False] * len(valid[0]) for _ in range(n_envs)]
    out = []
    for t in range(len(actions) + 1):
        dtype = torch.uint8 if world.moving else torch.bool
        frame = torch.zeros(n_envs, n_robots, w, w, dtype=dtype)
        for e in range(n_envs):
            cells = traj[e][t] if world.moving else pos[e].tolist()
            hot: dict[tuple[int, int], int] = {}
            for k, c in enumerate(cells):
                if valid[e][k] and covered[e][k]:
                    hot[tuple(c)] = hot.get(tuple(c), 0) + 1
            for i in range(n_robots):
                r, c = robots[e][i]
                for u in range(w):
                    for v in range(w):
                        if plus[u][v] and (r - hw + u, c - hw + v) in hot:
                            frame[e, i, u, v] = hot[(r - hw + u, c - hw + v)]
        out.append(frame)
        if t == len(actions):
            break
        for e in range(n_envs):
            nxt = traj[e][t + 1] if world.moving else pos[e].tolist()
            boxes = [
                footprint_box(world, *robots[e][i], int(actions[t][e, i])) for i in range(n_robots)
            ]
            for k, (rr, cc) in enumerate(nxt):
                if valid[e][k] and any(
                    b0 <= rr <= b1 and c0 <= cc <= c1 for b0, b1, c0, c1 in boxes
                ):
                    covered[e][k] = True
            for i in range(n_robots):
                dr, dc = _DIRS[int(actions[t][e, i])]
                robots[e][i] = [
                    min(max(robots[e][i][0] + dr * world.step, 0), g - 1),
                    min(max(robots[e][i][1] + dc * world.step, 0), g - 1),
                ]
    return out


@WORLDS
def test_covered_channel_matches_hand_loop(world: WorldConfig) -> None:
    b, n, steps = 3, 4, 6
    acts = random_actions(steps, b, n, seed=21)
    env = make_env(world, "window", num_envs=b, n_robots=n, max_steps=steps, covered_once=True)
    got = episode(env, acts)
    want = _hand_covered_windows(world, b, n, 0, acts)
    assert not got[0]["agents", "covered_window"].any()  # nothing covered before the first step
    for t in range(steps + 1):
        cov = got[t]["agents", "covered_window"]
        assert torch.equal(cov, want[t]), f"covered channel at step {t}"
        # a covered cell is a target cell of the robot's own window (never more covered than held)
        assert not (cov.long() > got[t]["agents", "window"].long()).any()
    assert sum(int(want[t].sum()) for t in range(steps + 1)) > 20, "the loop saw too little"
    # the map option's channel holds the same cells
    full = episode(make_env(world, "map", num_envs=b, n_robots=n, covered_once=True), acts)
    half = window_half(world)
    for t in (1, steps):
        for e in range(b):
            for i in range(n):
                r, c = (int(x) for x in full[t]["agents", "position"][e, i])
                m = crop(full[t]["agents", "covered_map"][e, i], r, c, half)
                assert torch.equal(m, want[t][e, i].float())
