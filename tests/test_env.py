"""CoverageEnv: TorchRL spec contract, seeding, partial reset, and rewards vs a reference loop."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from d2coplan.envs import ACTION_KEY, CoverageEnv, PlannerPolicy
from d2coplan.planners import DecentralizedGreedy, Expert, RandomPlanner
from d2coplan.world import (
    N_ACTIONS,
    Scenes,
    WorldConfig,
    coverage,
    coverage_mask,
    local_maps,
    sample_scenes,
)
from d2coplan.world.motion import (
    move_targets,
    sample_episodes,
    sample_velocities,
    target_counts,
    target_positions,
)

SMALL = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0)
MOVING = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=10.0, moving=True)
_DIRS = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))


def make_env(world: WorldConfig = SMALL, **kw) -> CoverageEnv:
    """A small env with the full-map observations (``obs="map"``); tests/test_env_*.py cover the
    window and flat options."""
    kw = {"num_envs": 4, "n_robots": 5, "max_steps": 6, "seed": 0, "obs": "map", **kw}
    return CoverageEnv(world=world, **kw)


def random_actions(steps: int, b: int, n: int, seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return [torch.randint(0, N_ACTIONS, (b, n), generator=g) for _ in range(steps)]


def step_env(env: CoverageEnv, actions: list[torch.Tensor]) -> list[TensorDict]:
    """Reset, then step the env with the given actions; the ``next`` tds of every step."""
    td = env.reset()
    out = []
    for a in actions:
        td[ACTION_KEY] = a
        td = env.step(td)
        out.append(td["next"].clone())
        td = td["next"]
    return out


def reference_episode(
    world: WorldConfig,
    n_envs: int,
    n_robots: int,
    seed: int,
    actions: list[torch.Tensor],
    covered_once: bool = False,
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Step the world by hand: team reward ``[B]`` and robot cells ``[B, N, 2]`` per step.

    Same sampling order as the env (scenes, then target list and velocities); the targets of step t
    are those at motion time ``H - 1 + t + 1`` (moving) or the drawn ones (static); robots move
    cell by cell with clipping. Moving targets are counted one by one (each target whose cell the
    team sees adds 1, so a cell holding k targets adds k).
    """
    gen = torch.Generator().manual_seed(seed)
    scenes = sample_scenes(world, n_envs, n_robots, gen)
    robots = scenes.robots.clone()
    if world.moving:
        pos, valid = target_positions(scenes.targets)
        vel = sample_velocities(world, n_envs, pos.shape[1], gen)
        steps = torch.arange(world.history, world.history + len(actions))
        traj = move_targets(world, pos, vel, steps)  # [B, T, M, 2]
    covered = torch.zeros(n_envs, pos.shape[1] if world.moving else 1, dtype=torch.bool)
    covered_cells = torch.zeros_like(scenes.targets)
    rewards, cells = [], []
    for t, a in enumerate(actions):
        if world.moving:
            targets = target_counts(world.grid, traj[:, t], valid)
            fresh = valid & ~covered if covered_once else valid  # per target, not per cell
        else:
            targets = scenes.targets
            fresh = targets & ~covered_cells
        now = Scenes(targets=targets, robots=robots.clone(), batch_size=[n_envs])
        if world.moving:
            seen = coverage_mask(world, now, a)
            p = traj[:, t]
            inside = seen.flatten(1).gather(1, p[..., 0] * world.grid + p[..., 1])
            rewards.append((inside & fresh).sum(1))
            covered |= inside & valid
        elif covered_once:
            seen = coverage_mask(world, now, a)
            rewards.append((seen & fresh).flatten(1).sum(1))
            if world.moving:
                p = traj[:, t]
                covered |= seen.flatten(1).gather(1, p[..., 0] * world.grid + p[..., 1]) & valid
            else:
                covered_cells |= seen
        else:
            rewards.append(coverage(world, now, a))
        for b in range(n_envs):
            for i in range(n_robots):
                dr, dc = _DIRS[int(a[b, i])]
                r = min(max(int(robots[b, i, 0]) + dr * world.step, 0), world.grid - 1)
                c = min(max(int(robots[b, i, 1]) + dc * world.step, 0), world.grid - 1)
                robots[b, i] = torch.tensor([r, c])
        cells.append(robots.clone())
    return rewards, cells


# --------------------------------------------------------------------------- specs and shapes


@pytest.mark.parametrize("world", [SMALL, MOVING], ids=["static", "moving"])
@pytest.mark.parametrize("num_envs", [1, 4])
def test_check_env_specs(world: WorldConfig, num_envs: int) -> None:
    check_env_specs(make_env(world, num_envs=num_envs, max_steps=3), seed=1)


def test_check_env_specs_covered_once_marginal() -> None:
    check_env_specs(make_env(MOVING, covered_once=True, reward="marginal", max_steps=3), seed=2)


def test_default_constructor() -> None:
    env = CoverageEnv()
    assert env.batch_size == torch.Size([4])
    assert env.obs == "window" and env.n_agents == 20
    assert env.observation_spec["agents", "window"].shape == (4, 20, 53, 53)
    assert env.action_spec.shape == (4,)
    assert env.full_action_spec[ACTION_KEY].shape == (4, 20)


@pytest.mark.parametrize("world", [SMALL, MOVING], ids=["static", "moving"])
def test_rollout_shapes(world: WorldConfig) -> None:
    b, n, t, g = 3, 5, 4, world.grid
    env = make_env(world, num_envs=b, n_robots=n, max_steps=t)
    r = env.rollout(10, PlannerPolicy(RandomPlanner(world, 0), world))
    assert r.batch_size == (b, t)  # stops at truncation
    assert r["agents", "local_map"].shape == (b, t, n, g, g)
    assert r["agents", "position"].shape == (b, t, n, 2)
    assert r["agents", "action"].shape == (b, t, n)
    assert r["agents", "adjacency"].shape == (b, t, n, n)
    assert r["agents", "graph_shift"].shape == (b, t, n, n)
    assert r["next", "agents", "reward"].shape == (b, t, n, 1)
    assert r["privileged", "targets"].shape == (b, t, g, g)
    assert r["next", "done"].shape == (b, t, 1)
    assert r["next", "done"][:, -1].all() and not r["next", "done"][:, :-1].any()
    assert not r["next", "terminated"].any()
    if world.moving:
        assert r["agents", "local_map_history"].shape == (b, t, n, world.history, g, g)
        assert r["privileged", "next_targets"].shape == (b, t, g, g)


def test_observations_match_world() -> None:
    env = make_env()
    td = env.reset()
    scenes = env.scenes()
    torch.testing.assert_close(td["agents", "local_map"], local_maps(SMALL, scenes))
    assert torch.equal(td["agents", "position"], scenes.robots.float())
    assert torch.equal(td["privileged", "targets"], scenes.targets)


def test_observations_stay_in_spec() -> None:
    env = make_env(MOVING, max_steps=5, covered_once=True)
    r = env.rollout(17, PlannerPolicy(RandomPlanner(MOVING, 3), MOVING), break_when_any_done=False)
    assert r["next", "done"].sum() == 3 * env.num_envs  # auto-reset after every 5 steps
    spec = env.full_observation_spec
    for t in range(r.shape[1]):
        for td in (r[:, t], r[:, t]["next"]):
            assert spec.is_in(td.select(*spec.keys(True, True))), f"step {t} out of spec"
    assert env.full_action_spec.is_in(r[:, 0].select(ACTION_KEY))


# --------------------------------------------------------------------------- seeding and resets


def test_same_seed_same_episode() -> None:
    def run(seed: int) -> TensorDict:
        env = make_env(MOVING, seed=seed)
        return env.rollout(6, PlannerPolicy(RandomPlanner(MOVING, 0), MOVING))

    a, b, c = run(7), run(7), run(8)
    assert (a == b).all()
    assert not torch.equal(a["privileged", "targets"], c["privileged", "targets"])
    env = make_env(seed=7)
    first = env.reset()
    env.reset()
    env.set_seed(7)
    assert (env.reset() == first).all()


def test_partial_reset_only_masked_envs() -> None:
    env = make_env(num_envs=4, max_steps=10)
    out = step_env(env, random_actions(3, 4, 5))
    before = env.scenes()
    td = out[-1]
    mask = torch.tensor([True, False, True, False])
    td["_reset"] = mask[:, None]
    after_td = env.reset(td)
    after = env.scenes()
    keep, new = ~mask, mask
    assert torch.equal(after.robots[keep], before.robots[keep])
    assert torch.equal(after.targets[keep], before.targets[keep])
    assert torch.equal(after_td["time"][:, 0], torch.tensor([0, 3, 0, 3]))
    for b in new.nonzero().flatten().tolist():
        assert not torch.equal(after.targets[b], before.targets[b])
    assert torch.equal(after_td["agents", "position"], after.robots.float())
    assert not after_td["done"].any()


def test_partial_reset_moving_keeps_history() -> None:
    env = make_env(MOVING, num_envs=3, max_steps=10)
    out = step_env(env, random_actions(2, 3, 5))
    hist = out[-1]["agents", "local_map_history"].clone()
    td = out[-1]
    td["_reset"] = torch.tensor([[False], [True], [False]])
    new = env.reset(td)
    assert torch.equal(new["agents", "local_map_history"][[0, 2]], hist[[0, 2]])
    assert not torch.equal(new["agents", "local_map_history"][1], hist[1])


# --------------------------------------------------------------------------- dynamics and rewards


@pytest.mark.parametrize("covered_once", [False, True], ids=["every-step", "covered-once"])
@pytest.mark.parametrize("world", [SMALL, MOVING], ids=["static", "moving"])
def test_reward_equals_reference_loop(world: WorldConfig, covered_once: bool) -> None:
    b, n, steps = 3, 5, 6
    acts = random_actions(steps, b, n, seed=11)
    env = make_env(world, num_envs=b, n_robots=n, max_steps=steps, covered_once=covered_once)
    out = step_env(env, acts)
    rewards, cells = reference_episode(world, b, n, 0, acts, covered_once=covered_once)
    for t in range(steps):
        r = out[t]["agents", "reward"]
        assert torch.equal(r[..., 0], r[:, :1, 0].expand(b, n)), "team reward is shared"
        assert torch.equal(r[:, 0, 0].long(), rewards[t]), f"reward of step {t}"
        assert torch.equal(out[t]["agents", "position"], cells[t].float()), f"robots, step {t}"
    if covered_once:  # a static target counts once, so staying put scores nothing the second time
        env = make_env(num_envs=b, n_robots=n, covered_once=True)
        stay = torch.zeros(b, n, dtype=torch.long)
        out = step_env(env, [stay, stay])
        assert (out[0]["agents", "reward"] > 0).any()
        assert (out[1]["agents", "reward"] == 0).all()


def test_static_targets_do_not_move() -> None:
    env = make_env(max_steps=5)
    r = env.rollout(5, PlannerPolicy(RandomPlanner(SMALL, 1), SMALL))
    assert (r["privileged", "targets"] == r["privileged", "targets"][:, :1]).all()
    assert (r["next", "privileged", "targets"] == r["privileged", "targets"]).all()


def test_moving_first_observation_is_an_episode_sample() -> None:
    """The env's warm-up reproduces :func:`sample_episodes`; next_targets is the next step."""
    env = make_env(MOVING, num_envs=3, seed=4)
    td = env.reset()
    ep = sample_episodes(MOVING, 3, 5, torch.Generator().manual_seed(4))
    torch.testing.assert_close(td["agents", "local_map_history"], ep.history(MOVING))
    assert torch.equal(td["privileged", "next_targets"], ep.counts[:, -1])
    assert torch.equal(td["privileged", "targets"], ep.counts[:, -2])
    nxt = env.step(td.set(ACTION_KEY, torch.zeros(3, 5, dtype=torch.long)))["next"]
    assert torch.equal(nxt["privileged", "targets"], ep.counts[:, -1])
    # robots stood still, so the history shifted by one step
    torch.testing.assert_close(
        nxt["agents", "local_map_history"][:, :, :-1], td["agents", "local_map_history"][:, :, 1:]
    )


@pytest.mark.parametrize("covered_once", [False, True])
def test_marginal_rewards_are_gains_in_index_order(covered_once: bool) -> None:
    b, n = 3, 5
    acts = random_actions(3, b, n, seed=5)
    team = step_env(make_env(num_envs=b, n_robots=n, covered_once=covered_once), acts)
    env = make_env(num_envs=b, n_robots=n, reward="marginal", covered_once=covered_once)
    td = env.reset()
    for t, a in enumerate(acts):
        scenes = env.scenes()
        td = env.step(td.set(ACTION_KEY, a))["next"]
        gain = td["agents", "reward"][..., 0]
        assert torch.equal(gain.sum(1), team[t]["agents", "reward"][:, 0, 0])
        if t == 0:  # no earlier coverage: gain of robot i = cover(0..i) - cover(0..i-1)
            prefix = [torch.zeros(b, dtype=torch.long)]
            for i in range(1, n + 1):
                sub = Scenes(targets=scenes.targets, robots=scenes.robots[:, :i], batch_size=[b])
                prefix.append(coverage(SMALL, sub, a[:, :i]))
            want = torch.stack([prefix[i + 1] - prefix[i] for i in range(n)], dim=1)
            assert torch.equal(gain.long(), want)


# --------------------------------------------------------------------------- policies


def test_planner_policy_flattens_leading_dims() -> None:
    env = make_env()
    r = env.rollout(3, PlannerPolicy(RandomPlanner(SMALL, 0), SMALL))
    policy = PlannerPolicy(Expert(SMALL), SMALL)
    out = policy(r.exclude(ACTION_KEY).clone())
    for t in range(3):
        scenes = Scenes(
            targets=r["privileged", "targets"][:, t],
            robots=r["agents", "position"][:, t].long(),
            batch_size=[4],
        )
        assert torch.equal(out[ACTION_KEY][:, t], Expert(SMALL)(scenes))


def test_planner_policy_rejects_bad_actions() -> None:
    env = make_env()
    bad = PlannerPolicy(lambda s: torch.full((s.batch_size[0], s.n_robots), 7), SMALL)
    with pytest.raises(ValueError, match="action 7 is out of range"):
        env.rollout(2, bad)


def test_expert_beats_dg_beats_random() -> None:
    """Cumulative team coverage over seeded episodes (printed; see the report)."""
    b, n, t = 8, 8, 5
    totals = {}
    for name, planner in (
        ("expert", Expert(SMALL)),
        ("dg", DecentralizedGreedy(SMALL)),
        ("random", RandomPlanner(SMALL, 0)),
    ):
        env = make_env(num_envs=b, n_robots=n, max_steps=t, seed=123)
        r = env.rollout(t, PlannerPolicy(planner, SMALL))
        totals[name] = r["next", "agents", "reward"][:, :, 0, 0].sum(1).mean().item()
    print("cumulative coverage per episode:", totals)
    assert totals["expert"] >= totals["dg"] >= totals["random"]
    assert totals["dg"] > 1.2 * totals["random"]


# --------------------------------------------------------------------------- argument checks


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"num_envs": 0}, ValueError, r"num_envs=0 is out of range; allowed: >= 1"),
        ({"n_robots": -2}, ValueError, r"n_robots=-2 is out of range; allowed: >= 1"),
        ({"max_steps": 0}, ValueError, r"max_steps=0 is out of range; allowed: >= 1"),
        ({"num_envs": 2.5}, TypeError, r"num_envs must be an int, got 2.5"),
        (
            {"reward": "shared"},
            ValueError,
            r"reward='shared' is unknown; allowed: \('team', 'marginal'\)",
        ),
        ({"covered_once": 1}, TypeError, r"covered_once must be a bool, got 1"),
        ({"seed": -1}, ValueError, r"seed=-1 is out of range; allowed: >= 0"),
        (
            {"world": {"grid": 40, "stepp": 8}},
            TypeError,
            r"unknown WorldConfig field\(s\): \['stepp'\]",
        ),
        ({"world": "paper"}, TypeError, r"world must be a WorldConfig or a mapping, got str"),
    ],
)
def test_bad_arguments_raise(kwargs: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        CoverageEnv(**kwargs)


def test_step_before_reset_raises() -> None:
    env = make_env()
    td = TensorDict({ACTION_KEY: torch.zeros(4, 5, dtype=torch.long)}, batch_size=[4])
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(td)


# ------------------------------------------------------------------ D2CoPlan and the experiment


def _tiny_checkpoint(path) -> None:
    from d2coplan.nn import D2CoPlan, save_checkpoint

    torch.manual_seed(0)
    model = D2CoPlan(
        grid=SMALL.grid, gnn_features=(16, 8), step=SMALL.step, sensing_range=SMALL.sensing_range
    )
    save_checkpoint(path, model, {"world_config": SMALL.to_dict()})


def test_learned_planner_as_policy(tmp_path) -> None:
    from d2coplan.planners.learned import LearnedPlanner

    _tiny_checkpoint(tmp_path / "planner.pt")
    planner = LearnedPlanner.from_checkpoint(tmp_path / "planner.pt", world_config=SMALL)
    env = make_env(num_envs=2, n_robots=4, max_steps=3)
    r = env.rollout(3, PlannerPolicy(planner, SMALL))
    assert r["agents", "action"].shape == (2, 3, 4)
    for t in range(3):
        scenes = Scenes(
            targets=r["privileged", "targets"][:, t],
            robots=r["agents", "position"][:, t].long(),
            batch_size=[2],
        )
        assert torch.equal(r["agents", "action"][:, t], planner(scenes))


def test_rollout_experiment_writes_table_and_figures(tmp_path, capsys) -> None:
    from d2coplan.experiments import rollout
    from d2coplan.hydra_config import compose_config, patched

    _tiny_checkpoint(tmp_path / "planner.pt")
    cfg = patched(
        compose_config(["experiment=rollout"]),
        {
            "seed": 0,
            "world": SMALL.to_dict(),
            "planner": {"name": "gnn", "checkpoint": str(tmp_path / "planner.pt")},
            "evaluate": {
                "kind": "rollout",
                "num_envs": 2,
                "n_robots": 4,
                "steps": 3,
                "snapshots": [0, 2],
            },
        },
    )
    res = rollout.run(cfg, tmp_path / "run")
    out = capsys.readouterr().out
    assert set(res["cumulative_coverage"]) == {"expert", "dg", "random", "d2coplan"}
    assert "| expert |" in out and "| d2coplan |" in out
    for f in ("rollout.md", "rollout.csv", "rollout_coverage.png", "rollout_episode.png"):
        assert (tmp_path / "run" / f).stat().st_size > 0
    # same episodes for every planner: the Expert's number equals a direct env rollout
    env = CoverageEnv(num_envs=2, n_robots=4, world=SMALL, max_steps=3, seed=1234)
    r = env.rollout(3, PlannerPolicy(Expert(SMALL), SMALL))
    want = r["next", "agents", "reward"][:, :, 0, 0].sum(1).double().mean().item()
    assert res["cumulative_coverage"]["expert"] == pytest.approx(want)
    cfg = patched(
        cfg, {"planner": {"checkpoint": None}, "evaluate": {"planners": ["random", "d2coplan"]}}
    )
    res = rollout.run(cfg, tmp_path / "run2")
    assert "d2coplan skipped" in capsys.readouterr().out
    assert set(res["cumulative_coverage"]) == {"random"}
    with pytest.raises(ValueError, match=r"unknown evaluate key\(s\) \['stepz'\]"):
        rollout.run(patched(cfg, {"evaluate": {"stepz": 3}}), tmp_path / "run3")


def test_rollout_experiment_config_composes() -> None:
    from hydra import compose, initialize_config_dir

    from d2coplan.configs import config_dir, register_configs
    from d2coplan.experiments.rollout import RolloutConfig
    from d2coplan.hydra_config import load

    register_configs()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("config", overrides=["experiment=rollout", "evaluate.steps=4"])
    opts = load(cfg).evaluate
    assert opts.kind == "rollout" and opts.steps == 4
    assert opts.planners == RolloutConfig().planners
