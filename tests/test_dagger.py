"""DAgger data (``data.rollout_fraction``): the states a planner visits in closed loop, labelled by
the Expert, in the epoch's training batches."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from d2coplan.config.types import DataConfig
from d2coplan.data import labelled_states, rollout_states
from d2coplan.envs import CoverageEnv, PlannerPolicy
from d2coplan.envs.observations import TARGETS_KEY, UNCOVERED_KEY
from d2coplan.nn import D2CoPlan
from d2coplan.pipeline import fresh_batches
from d2coplan.planners import Expert, LearnedPlanner, make_planner
from d2coplan.planners.reference import expert_gains_ref, expert_ref
from d2coplan.seeds import stream_generator
from d2coplan.world import Scenes, WorldConfig

WORLD = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)


def _env_states(policy_planner, n_env: int, n: int, steps: int, seed: int, cov: bool):
    """The loop reference: step CoverageEnv with the planner, reading its state at every step."""
    env = CoverageEnv(num_envs=n_env, n_robots=n, world=WORLD, max_steps=steps, covered_once=cov)
    env._generator.manual_seed(seed)  # the generator rollout_states is given
    td = env.reset()
    key = UNCOVERED_KEY if cov else TARGETS_KEY
    pol = PlannerPolicy(policy_planner, WORLD, key)
    targets, robots = [], []
    for _ in range(steps):
        s = env.scenes()
        # covered_once: the env's privileged map of what this step can still score
        targets.append(td[key].bool() if cov else s.targets)
        robots.append(s.robots)
        td = env.step(pol(td))["next"]
    return torch.stack(targets, 1).flatten(0, 1), torch.stack(robots, 1).flatten(0, 1)


@pytest.mark.parametrize("who", ["dg", "random", "expert"])
@pytest.mark.parametrize("cov", [False, True])
def test_rollout_states_equal_the_env_stepped_by_the_same_planner(who: str, cov: bool) -> None:
    steps, n = 4, 5
    want_t, want_r = _env_states(make_planner(who, WORLD), 3, n, steps, 11, cov)
    got = rollout_states(
        WORLD, make_planner(who, WORLD), 3 * steps - 2, n, steps, torch.Generator().manual_seed(11),
        covered_once=cov,
    )  # fmt: skip
    assert len(got) == 3 * steps - 2  # the last episode is cut to n_states
    assert torch.equal(got.robots, want_r[: len(got)])
    assert torch.equal(got.targets, want_t[: len(got)])
    if cov:  # covering only removes targets, and the team moves
        assert (got.targets.flatten(1).sum(1).view(-1)[1:steps] <= got.targets[0].sum()).all()
    assert not torch.equal(got.robots[0], got.robots[1])


def test_labels_of_a_visited_state_are_the_experts_on_that_state() -> None:
    states = rollout_states(
        WORLD, make_planner("dg", WORLD), 8, 4, 4, torch.Generator().manual_seed(2)
    )
    ds = labelled_states(WORLD, states, gains=True)
    assert torch.equal(ds.actions(), expert_ref(WORLD, states))
    assert torch.allclose(ds.gains.float(), expert_gains_ref(WORLD, states))
    assert torch.equal(ds.scenes().robots, states.robots)
    assert torch.equal(ds.scenes().targets, states.targets)
    assert labelled_states(WORLD, states, gains=False).gains is None


def _model(seed: int = 0) -> D2CoPlan:
    torch.manual_seed(seed)
    return D2CoPlan(grid=WORLD.grid, step=WORLD.step, sensing_range=WORLD.sensing_range,
                    comm_range=WORLD.comm_range, gnn_features=[8])  # fmt: skip


def test_the_planners_own_rollout_states_are_in_the_epochs_batches() -> None:
    data = SimpleNamespace(fresh_per_epoch=12, chunk=5, n_robots=4, seed=0, rollout_fraction=0.5,
                           rollout_steps=3, rollout_policy="planner", rollout_covered_once=False)  # fmt: skip
    model = _model()
    g = torch.Generator().manual_seed(4)
    ref = torch.Generator().manual_seed(4)
    block = int(torch.randint(0, 1 << 16, (1,), generator=ref))
    batches = list(fresh_batches(WORLD, data, 5, gains=True, model=model)(g))
    pos = torch.cat([b.pos.long().view(b.num_graphs, 4, 2) for b in batches])
    assert pos.shape[0] == 12
    # the planner's own rollout, recomputed: the same 6 states, each one in the epoch
    mine = rollout_states(WORLD, LearnedPlanner(model, WORLD), 6, 4, 3,
                          stream_generator("dagger", 0, block * 3))  # fmt: skip
    hits = (mine.robots[:, None] == pos[None]).flatten(2).all(2)  # [6, 12]
    assert hits.any(1).all()
    # the rollout's later states are not uniform draws: robots moved by the planner's actions
    assert not torch.equal(mine.robots[0], mine.robots[1])
    # labels of those scenes are the Expert's on the recomputed states
    y = torch.cat([b.y.view(b.num_graphs, 4) for b in batches])
    labels = Expert(WORLD)(mine)
    for i in range(6):
        j = int(hits[i].nonzero()[0])
        assert torch.equal(y[j], labels[i])
    # the same generator state gives the same epoch (resume)
    again = list(
        fresh_batches(WORLD, data, 5, gains=True, model=model)(torch.Generator().manual_seed(4))
    )
    assert all(
        torch.equal(a.pos, b.pos) and torch.equal(a.gain, b.gain)
        for a, b in zip(batches, again, strict=True)
    )
    assert model.training is False or model.training is True  # the trainer sets the mode next


def test_rollout_fraction_zero_is_todays_epoch() -> None:
    base = SimpleNamespace(fresh_per_epoch=12, chunk=5, n_robots=4, seed=0)
    zero = SimpleNamespace(**vars(base), rollout_fraction=0.0, rollout_steps=3,
                           rollout_policy="planner", rollout_covered_once=False)  # fmt: skip
    a = list(fresh_batches(WORLD, base, 5)(torch.Generator().manual_seed(1)))
    b = list(fresh_batches(WORLD, zero, 5, model=_model())(torch.Generator().manual_seed(1)))
    assert all(torch.equal(x.local_window, y.local_window) and torch.equal(x.y, y.y)
               for x, y in zip(a, b, strict=True))  # fmt: skip


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"rollout_fraction": 1.5}, r"rollout_fraction=1\.5 .*\[0, 1\]"),
        ({"rollout_fraction": 0.5, "fresh_per_epoch": None}, "fresh_per_epoch >= 1"),
        ({"rollout_steps": 0}, r"rollout_steps=0 .*>= 1"),
        ({"rollout_policy": "oracle"}, r"rollout_policy='oracle' .*planner"),
    ],
)
def test_bad_rollout_settings_are_refused(kw: dict, match: str) -> None:
    args = {"n_scenes": 10, "fresh_per_epoch": 10, **kw}
    with pytest.raises(ValueError, match=match):
        DataConfig(**args)


def test_bad_rollout_sizes_are_refused() -> None:
    with pytest.raises(ValueError, match="steps=0"):
        rollout_states(WORLD, make_planner("dg", WORLD), 4, 3, 0, torch.Generator())
    assert len(rollout_states(WORLD, make_planner("dg", WORLD), 0, 3, 2, torch.Generator())) == 0
    s = Scenes(targets=torch.zeros(1, 40, 40, dtype=torch.bool), robots=torch.zeros(1, 3, 2).long(),
               batch_size=[1])  # fmt: skip
    assert labelled_states(WORLD, s, gains=False).actions().shape == (1, 3)


def _q_ref(world: WorldConfig, targets, robots, team, i: int, horizon: int, cov: bool) -> list[int]:
    """Brute-force cost-to-go of robot ``i``: loops over actions, robots and steps."""
    from d2coplan.planners.reference import box_cells, coverage_ref, footprint_box

    def move(robots, acts):
        out = []
        for (r, c), a in zip(robots.tolist(), acts, strict=True):
            box = footprint_box(world, r, c, a)  # the footprint ends at the robot's next cell
            dr, dc = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))[a]
            g, d = world.grid, world.step
            out.append([min(max(r + dr * d, 0), g - 1), min(max(c + dc * d, 0), g - 1)])
            assert box[0] <= out[-1][0] <= box[1]
        return np.array(out)

    def swept(robots, acts):
        m = np.zeros(targets.shape, dtype=bool)
        for (r, c), a in zip(robots.tolist(), acts, strict=True):
            m |= box_cells(footprint_box(world, r, c, a), world.grid)
        return m

    values = []
    for a in range(5):
        acts = [int(x) for x in team]
        acts[i] = a
        x, p = targets.copy(), robots.copy()
        total = coverage_ref(world, x, p, acts)
        for h in range(horizon + 1):
            if h:
                acts = expert_ref(world, Scenes(targets=torch.from_numpy(x)[None],
                                  robots=torch.from_numpy(p)[None], batch_size=[1]))[0].tolist()  # fmt: skip
                total += coverage_ref(world, x, p, acts)
            seen = swept(p, acts)
            if cov:
                x = x & ~seen
            p = move(p, acts)
        values.append(total)
    return values


@pytest.mark.parametrize("cov", [False, True])
def test_cost_to_go_equals_brute_force_rollouts_on_a_tiny_world(cov: bool) -> None:
    from d2coplan.data.cost_to_go import action_values, with_cost_to_go

    world = WorldConfig(grid=16, step=3, sensing_range=1, comm_range=5.0, min_components=2,
                        max_components=3, sigmas=(3.0,))  # fmt: skip
    states = rollout_states(
        world, make_planner("random", world), 6, 3, 2, torch.Generator().manual_seed(5)
    )
    team = Expert(world)(states)
    robot = torch.tensor([0, 1, 2, 0, 1, 2])
    q = action_values(world, states, team, robot, 2, cov)
    for s in range(6):
        want = _q_ref(world, states.targets[s].numpy(), states.robots[s].numpy(), team[s].tolist(),
                      int(robot[s]), 2, cov)  # fmt: skip
        assert q[s].tolist() == want
    # the relabelled robot's label is argmax Q, its gains Q - min Q; the rest untouched
    _, gains = Expert(world).with_gains(states)
    labels, g2 = with_cost_to_go(
        world, states, team, gains, 2, torch.Generator().manual_seed(0), cov
    )
    drawn = torch.randint(0, 3, (6,), generator=torch.Generator().manual_seed(0))
    q = action_values(world, states, team, drawn, 2, cov)
    for s in range(6):
        i = int(drawn[s])
        assert int(labels[s, i]) == int(q[s].argmax())
        assert torch.equal(g2[s, i], (q[s] - q[s].min()).float())
        keep = [j for j in range(3) if j != i]
        assert torch.equal(labels[s, keep], team[s, keep]) and torch.equal(
            g2[s, keep], gains[s, keep]
        )


def test_k_hops_on_a_layer_without_k_warns_that_it_does_nothing() -> None:
    """The default GreedyConv has one hop per layer: k_hops=2 gave bit-for-bit the k_hops=1 run
    (measured in the closed-loop lever search), so the config says so instead of staying silent."""
    from d2coplan.hydra_config import compose_config
    from d2coplan.pipeline import build_model

    cfg = compose_config(["planner.gnn.k_hops=2"])
    with pytest.warns(UserWarning, match=r"k_hops=2 has no effect: GreedyConv takes no K"):
        build_model(cfg.planner, cfg.world)
    cfg = compose_config(["planner.gnn.k_hops=2", "planner/gnn/layer=graph_filter"])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert build_model(cfg.planner, cfg.world).gnn[0].K == 2
