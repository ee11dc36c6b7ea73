"""The closed-loop benchmark: its Expert-per-step episodes equal a hand-written loop."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from omegaconf import OmegaConf

from d2coplan.experiments.closed_loop import (
    ClosedLoopConfig,
    baseline_policies,
    episode_rewards,
    imitation_policy,
    run,
)
from d2coplan.planners import Expert, make_planner
from d2coplan.rl.checkpoints import load_imitation
from d2coplan.world import (
    Scenes,
    chosen_footprints,
    count_dtype,
    next_cells,
    sample_scenes,
    union_mask,
)
from d2coplan.world.motion import move_targets, sample_velocities, target_counts, target_positions
from rl_helpers import WORLD, tiny_checkpoint, tiny_rl_config


def _hand_loop(
    covered_once: bool, episodes: int, robots: int, steps: int, seed: int
) -> torch.Tensor:
    """Expert replanning every step on what is still worth covering: total per episode [E]."""
    gen = torch.Generator().manual_seed(seed)
    scenes = sample_scenes(WORLD, episodes, robots, gen)
    targets, pos = scenes.targets, scenes.robots
    covered = torch.zeros_like(targets)
    expert, total = Expert(WORLD), torch.zeros(episodes, dtype=torch.float64)
    for _ in range(steps):
        worth = targets & ~covered if covered_once else targets
        now = Scenes(targets=worth, robots=pos, batch_size=[episodes])
        act = expert(now)
        seen = union_mask(chosen_footprints(WORLD, now, act), WORLD.grid)
        total += (seen & worth).flatten(1).sum(1).double()
        covered |= seen & targets
        cells = next_cells(WORLD, pos)
        pos = cells.gather(2, act[..., None, None].expand(-1, -1, 1, 2)).squeeze(2)
    return total


@pytest.mark.parametrize("covered_once", [False, True])
def test_expert_per_step_equals_a_hand_written_loop(covered_once, one_thread):
    pol = baseline_policies(WORLD, covered_once, ["expert"])["expert"]
    got = episode_rewards(WORLD, pol, 4, 6, covered_once, 5, seed=11).sum(1)
    want = _hand_loop(covered_once, 5, 4, 6, 11)
    assert torch.equal(got, want)
    assert want.min() > 0


def test_covered_once_counts_less_than_recounting(one_thread):
    pol = baseline_policies(WORLD, False, ["expert"])["expert"]
    again = episode_rewards(WORLD, pol, 4, 6, False, 5, seed=11).sum(1)
    once = _hand_loop(True, 5, 4, 6, 11)
    assert (once <= again).all() and (once < again).any()


def test_benchmark_writes_table_and_plot(tmp_path, one_thread):
    from d2coplan.rl.ppo import PLANNER, train_rl

    ck = tiny_checkpoint(tmp_path / "planner.pt")
    train_rl(tiny_rl_config(ck, collector=tiny_rl_config(ck).collector), tmp_path / "rl")
    cfg = OmegaConf.create(
        {
            "world": WORLD.to_dict(),
            "planner": {"checkpoint": str(ck)},
            "evaluate": {
                "episodes": 4,
                "n_robots": [3],
                "steps": [2, 3],
                "moving": [False, True],
                "covered_once": [False, True],
                "settings": [{"n_robots": 2, "steps": 4, "moving": False, "covered_once": True}],
                "rl_checkpoint": str(tmp_path / "rl" / PLANNER),
                "n_boot": 50,
            },
        }
    )
    out = run(cfg, tmp_path / "bench")
    assert len(out["results"]) == 9
    first, extra = out["results"][0], out["results"][-1]
    assert set(first["mean"]) == {"random", "dg", "expert", "imitation", "rl"}
    assert first["ratio"]["expert"] == pytest.approx(100.0)
    assert set(first["diff"]) == {"random", "dg", "expert", "imitation"}
    # with rl, the imitation planner's own intervals too: the same pairs seen from imitation
    assert set(first["diff_imitation"]) == {"random", "dg", "expert"}
    for o, d in first["diff_imitation"].items():
        ratio = first["ratio"]
        assert d["mean"] == pytest.approx(ratio["imitation"] - ratio[o], abs=1e-6)
    assert "ceiling" not in first  # without covered_once nothing bounds the coverage
    assert extra["setting"] == "N=2, static, T=4, covered_once=True"
    targets = sample_scenes(WORLD, 4, 2, torch.Generator().manual_seed(777)).targets
    assert extra["ceiling"]["targets"] == pytest.approx(
        float(targets.flatten(1).sum(1).double().mean())
    )
    for name, m in extra["mean"].items():
        assert extra["ceiling"]["ratio"][name] == pytest.approx(
            100 * m / extra["ceiling"]["targets"]
        )
        assert m <= extra["ceiling"]["targets"]
    text = (tmp_path / "bench" / "closed_loop.md").read_text()
    assert "N=3, moving, T=3, covered_once=True" in text and "% of targets" in text
    assert "imitation−dg: " in text and "rl−imitation: " in text
    dump = json.loads((tmp_path / "bench" / "closed_loop.json").read_text())
    per = dump["per_step_pct"][first["setting"]]
    assert per["expert"] == pytest.approx([100.0, 100.0]) and len(per["dg"]) == 2
    assert (tmp_path / "bench" / "closed_loop_coverage.png").stat().st_size > 0


def test_final_evaluation_states_the_ceiling_of_covered_once(tmp_path, one_thread):
    """With covered_once on static scenes no planner covers more targets than the scenes hold."""
    from d2coplan.rl.ppo import train_rl

    ck = tiny_checkpoint(tmp_path / "planner.pt")
    cfg = tiny_rl_config(ck, covered_once=True, eval_episodes=6, max_steps=8, n_robots=4)
    ev = train_rl(cfg, tmp_path / "rl")["evaluation"]
    scenes = sample_scenes(WORLD, 6, 4, torch.Generator().manual_seed(cfg.eval_seed))
    total = float(scenes.targets.flatten(1).sum(1).double().mean())
    assert ev["ceiling"]["targets"] == pytest.approx(total)
    assert all(v <= total for v in ev["mean"].values())
    assert ev["ceiling"]["ratio"] == pytest.approx(100 * total / ev["mean"]["expert"])


# --------------------------------------------------------------------------- every planner
def _loop_reference(world, name, planner, covered_once, episodes, robots, steps, seed):
    """Closed-loop coverage per episode [E] by a plain loop over the world functions.

    Independent of the env: sample the episodes from one generator, step the robots by the
    planner's actions, score the swept footprints on the targets at t + 1 (only never-covered
    targets with ``covered_once``), move the targets (moving worlds), move the robots. What the
    planner is shown is what its policy reads: the Expert the privileged map (covered_once: the
    cells that step scores), DG the team's windows (covered_once: minus what the team covered),
    the learned planner the windows' occupancy (minus covered cells)."""
    gen = torch.Generator().manual_seed(seed)
    scenes = sample_scenes(world, episodes, robots, gen)
    pos, g = scenes.robots, world.grid
    total = torch.zeros(episodes, dtype=torch.float64)
    if world.moving:
        cells, valid = target_positions(scenes.targets)
        vel = sample_velocities(world, episodes, cells.shape[1], gen)
        covered = torch.zeros_like(valid)

        def at(step, keep):
            tau = torch.tensor([world.history - 1 + step])
            where = move_targets(world, cells, vel, tau)[:, 0]
            return target_counts(g, where, keep).to(count_dtype(world)), where
    else:
        covered = torch.zeros_like(scenes.targets)
    for t in range(steps):
        if world.moving:
            now, _ = at(t, valid)
            score_map, nxt = at(t + 1, valid & ~covered if covered_once else valid)
            left_now = at(t, valid & ~covered)[0]
            seen_now = {
                "expert": score_map if covered_once else now,
                "dg": left_now if covered_once else now,
                "random": now,
                "d2coplan": (now > 0) & ~((now - left_now) > 0) if covered_once else now > 0,
            }[name]
        else:
            targets = scenes.targets
            score_map = targets & ~covered if covered_once else targets
            seen_now = score_map
        act = planner(Scenes(targets=seen_now, robots=pos, batch_size=[episodes]))
        swept = union_mask(
            chosen_footprints(
                world, Scenes(targets=score_map, robots=pos, batch_size=[episodes]), act
            ),
            g,
        )
        total += (swept * score_map).flatten(1).sum(1).double()
        if covered_once:
            if world.moving:
                hit = swept.flatten(1).gather(1, nxt[..., 0] * g + nxt[..., 1])
                covered |= hit & valid
            else:
                covered |= swept & scenes.targets
        step = next_cells(world, pos)
        pos = step.gather(2, act[..., None, None].expand(-1, -1, 1, 2)).squeeze(2)
    return total


@pytest.mark.parametrize("covered_once", [False, True])
@pytest.mark.parametrize("moving", [False, True])
def test_every_planner_equals_a_loop_reference(tmp_path, moving, covered_once, one_thread):
    """random, dg, expert and a tiny learned planner: the scorer's episodes equal the loop's."""
    world = dataclasses.replace(WORLD, moving=moving)
    ck = tiny_checkpoint(tmp_path / "planner.pt")
    e, n, t, seed = 3, 4, 5, 21
    policies = baseline_policies(world, covered_once, ["random", "dg", "expert"], seed=seed)
    policies["d2coplan"] = imitation_policy(load_imitation(ck, world), world, covered_once)
    got = {
        k: episode_rewards(world, p, n, t, covered_once, e, seed).sum(1)
        for k, p in policies.items()
    }
    for name in policies:
        planner = make_planner(name, world, seed=seed, checkpoint=str(ck))
        want = _loop_reference(world, name, planner, covered_once, e, n, t, seed)
        assert torch.equal(got[name], want), (name, got[name], want)
    assert got["expert"].min() > 0
    assert (got["random"] < got["expert"]).any()


# --------------------------------------------------------------------------- settings
def test_default_settings_are_the_cross_product_then_the_headroom_ones():
    opts = ClosedLoopConfig()
    assert opts.n_robots == [20] and opts.steps == [10, 20]
    assert [(s.n_robots, s.steps, s.moving, s.covered_once) for s in opts.settings] == [
        (5, 5, False, True),
        (10, 3, False, True),
    ]
    assert ClosedLoopConfig(n_robots=7).n_robots == [7]  # the former int schema: one team size


@pytest.mark.parametrize(
    ("kw", "error", "match"),
    [
        (
            {"n_robots": [4, 0]},
            ValueError,
            r"evaluate\.n_robots\[1\]=0 is out of range; allowed: >= 1",
        ),
        ({"n_robots": [4.5]}, TypeError, r"evaluate\.n_robots\[0\]=4\.5 must be an int >= 1"),
        ({"n_robots": "20"}, TypeError, r"evaluate\.n_robots='20' must be a list of ints"),
        (
            {"settings": [{"n_robots": 5, "steps": 0, "moving": False, "covered_once": True}]},
            ValueError,
            r"evaluate\.settings\[0\]\.steps=0 is out of range; allowed: >= 1",
        ),
        (
            {"settings": [{"n_robots": 5}, {"robots": 5, "steps": 3}]},
            ValueError,
            r"evaluate\.settings\[1\] has unknown key\(s\) \['robots'\]; allowed: \['n_robots'",
        ),
        (
            {"settings": [{"n_robots": 5, "moving": "yes"}]},
            TypeError,
            r"evaluate\.settings\[0\]\.moving='yes' must be a bool",
        ),
        ({"settings": [5]}, TypeError, r"evaluate\.settings\[0\]=5 must be a mapping with keys"),
        ({"n_robots": [], "settings": []}, ValueError, r"leave no setting to run"),
    ],
)
def test_settings_validation_names_key_value_and_range(kw, error, match):
    with pytest.raises(error, match=match):
        ClosedLoopConfig(**kw)


def test_settings_compose_from_the_command_line(hydra_conf):
    from hydra import compose
    from hydra.errors import ConfigCompositionException

    from d2coplan.hydra_config import load

    over = [
        "experiment=closed_loop",
        "evaluate.n_robots=[4,10,20,50]",
        "evaluate.settings=[{n_robots:3,steps:2,moving:true,covered_once:true}]",
    ]
    opts = load(compose("config", overrides=over)).evaluate
    assert opts.n_robots == [4, 10, 20, 50]
    assert [(s.n_robots, s.steps, s.moving, s.covered_once) for s in opts.settings] == [
        (3, 2, True, True)
    ]
    with pytest.raises(ConfigCompositionException):  # a misspelt key of a setting
        compose("config", overrides=["experiment=closed_loop", "evaluate.settings=[{robots:3}]"])
    with pytest.raises(ValueError, match=r"evaluate\.settings\[0\]\.n_robots=0 is out of range"):
        load(
            compose(
                "config", overrides=["experiment=closed_loop", "evaluate.settings=[{n_robots:0}]"]
            )
        )


def test_baseline_dg_reads_a_flat_env(one_thread):
    """``obs="flat"``: DG reads the flat observation (no KeyError) and acts as on windows."""
    pol = baseline_policies(WORLD, True, ["dg"], obs="flat")["dg"]
    flat = episode_rewards(WORLD, pol, 4, 4, True, 3, seed=5, obs="flat")
    win = baseline_policies(WORLD, True, ["dg"])["dg"]
    assert torch.equal(flat, episode_rewards(WORLD, win, 4, 4, True, 3, seed=5))


def _bench(tmp_path, planner_ck=None, **evaluate):
    """A tiny closed-loop config (2 episodes x 1 setting) with ``evaluate`` overrides."""
    ev = {"episodes": 2, "n_robots": 3, "steps": [2], "moving": [False], "covered_once": [False],
          "planners": ["random", "dg", "expert"], "n_boot": 10, "settings": [],
          **evaluate}  # fmt: skip
    planner = {"checkpoint": None if planner_ck is None else str(planner_ck)}
    return OmegaConf.create({"world": WORLD.to_dict(), "planner": planner, "evaluate": ev})


def test_closed_loop_refuses_what_it_cannot_run_before_any_setting(tmp_path, one_thread, capsys):
    """issue 24: an RL checkpoint of another world ran with exit 0; requested planners without a
    checkpoint were dropped silently; a bad dmp_checkpoint failed after the static settings;
    reference=bogus was accepted; moving=[] ended in a matplotlib error."""
    import dataclasses

    from d2coplan.rl.ppo import PLANNER, train_rl

    ck = tiny_checkpoint(tmp_path / "planner.pt")
    other = dataclasses.replace(WORLD, comm_range=10.0)  # step 8 / sensing 3 / comm 10
    cfg = tiny_rl_config(None, init="scratch", world=other.to_dict())
    train_rl(dataclasses.replace(cfg, collector=dataclasses.replace(cfg.collector, iterations=2)),
             tmp_path / "rl_other")  # fmt: skip
    bad_dmp = tmp_path / "dmp.pt"
    bad_dmp.write_text("not a checkpoint")
    everything = ["random", "dg", "expert", "imitation", "rl"]
    for name, cfg, error, pattern in [
        ("rl of another world", _bench(tmp_path, ck, planners=everything,
         rl_checkpoint=str(tmp_path / "rl_other" / PLANNER)), ValueError,
         r"rl_checkpoint .* was trained for another world \(world\.comm_range: trained with 10\.0"),
        ("no checkpoints", _bench(tmp_path, planners=everything), ValueError,
         r"holds imitation but planner\.checkpoint is not set"),
        ("rl alone", _bench(tmp_path, planners=["rl"], reference="rl"), ValueError,
         r"holds rl but evaluate\.rl_checkpoint is not set"),
        ("bad dmp", _bench(tmp_path, ck, planners=["expert", "imitation"], moving=[False, True],
         dmp_checkpoint=str(bad_dmp)), Exception, r"dmp\.pt"),
        ("missing dmp", _bench(tmp_path, dmp_checkpoint=str(tmp_path / "nope.pt")),
         FileNotFoundError, r"evaluate\.dmp_checkpoint=.*nope\.pt does not exist"),
        ("reference", _bench(tmp_path, reference="bogus"), ValueError,
         r"evaluate\.reference='bogus' is unknown; allowed: \['random'"),
        ("moving", _bench(tmp_path, moving=[]), ValueError,
         r"evaluate\.moving=\[\] leaves nothing to run"),
    ]:  # fmt: skip
        capsys.readouterr()
        with pytest.raises(error, match=pattern):
            run(cfg, tmp_path / name)
        assert "T=2" not in capsys.readouterr().out, f"{name}: a setting ran before the refusal"
        assert not (tmp_path / name).exists(), name
    out = run(_bench(tmp_path), tmp_path / "ok")  # the baselines alone still run
    assert set(out["results"][0]["mean"]) == {"random", "dg", "expert"}
