"""The closed-loop benchmark: its Expert-per-step episodes equal a hand-written loop."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from d2coplan.experiments.closed_loop import baseline_policies, episode_rewards, run
from d2coplan.planners import Expert
from d2coplan.world import Scenes, chosen_footprints, next_cells, sample_scenes, union_mask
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
                "n_robots": 3,
                "steps": [2, 3],
                "moving": [False, True],
                "covered_once": [False, True],
                "rl_checkpoint": str(tmp_path / "rl" / PLANNER),
                "n_boot": 50,
            },
        }
    )
    out = run(cfg, tmp_path / "bench")
    assert len(out["results"]) == 8
    first = out["results"][0]
    assert set(first["mean"]) == {"random", "dg", "expert", "imitation", "rl"}
    assert first["ratio"]["expert"] == pytest.approx(100.0)
    assert set(first["diff"]) == {"random", "dg", "expert", "imitation"}
    text = (tmp_path / "bench" / "closed_loop.md").read_text()
    assert "moving, T=3, covered_once=True" in text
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


def _bench(tmp_path, planner_ck=None, **evaluate):
    """A tiny closed-loop config (2 episodes x 1 setting) with ``evaluate`` overrides."""
    ev = {"episodes": 2, "n_robots": 3, "steps": [2], "moving": [False], "covered_once": [False],
          "planners": ["random", "dg", "expert"], "n_boot": 10, **evaluate}  # fmt: skip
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
