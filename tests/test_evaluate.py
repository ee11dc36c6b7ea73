"""``python -m d2coplan.evaluate``: the scaling experiment writes its CSV, markdown and figures."""

from __future__ import annotations

import csv
import os
import subprocess
import sys

import pytest
import torch
from hydra import compose

from conftest import TINY_TRAIN, TINY_WORLD
from d2coplan.configs import register_configs
from d2coplan.world import WorldConfig, sample_scenes

register_configs()


def test_evaluate_command_writes_csv_png_and_markdown(tmp_path):
    run = tmp_path / "eval"
    overrides = [
        *TINY_WORLD,
        "evaluate.n_robots=[4,6]",
        "evaluate.trials=3",
        "evaluate.timing_trials=1",
        # no planner.checkpoint: a tiny D2CoPlan is trained first (evaluate.train_if_missing)
        *TINY_TRAIN,
        "data.n_scenes=20",
        f"data.cache_dir={tmp_path / 'cache'}",
        f"hydra.run.dir={run}",
    ]
    proc = subprocess.run(
        [sys.executable, "-m", "d2coplan.evaluate", *overrides],
        cwd=tmp_path,
        env=dict(os.environ, HYDRA_FULL_ERROR="1"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = list(csv.DictReader((run / "scaling.csv").open()))
    assert {(int(r["n_robots"]), r["planner"]) for r in rows} == {
        (n, p) for n in (4, 6) for p in ("expert", "dg", "random", "d2coplan", "expert_loop")
    }
    for r in rows:
        assert float(r["covered_q1"]) <= float(r["covered_median"]) <= float(r["covered_q3"])
        for conv in ("team_s", "per_robot_s", "paper_s"):
            assert float(r[conv]) > 0
        if r["planner"] in ("expert", "expert_loop"):
            assert float(r["ratio_vs_expert"]) == 1.0
    trials = list(csv.DictReader((run / "scaling_trials.csv").open()))
    assert len(trials) == 2 * 5 * 3
    for name in ("fig4_expert_scaling.png", "fig5_dg_scaling.png", "runtime_conventions.png"):
        assert (run / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (run / "scaling.md").read_text()
    assert "| 6 | d2coplan |" in md and "paper s" in md
    assert "| 4 | dg |" in proc.stdout  # the table is printed
    assert (run / "train" / "planner.pt").is_file() and (run / "evaluate.json").is_file()


def test_unknown_kind_and_planner_error_clearly(hydra_conf, tmp_path):
    from d2coplan.evaluate import run

    cfg = compose("config", overrides=["evaluate.kind=nope"])
    with pytest.raises(ValueError, match=r"unknown evaluate.kind='nope'; allowed: \[.*'scaling'"):
        run(cfg, tmp_path)
    cfg = compose("config", overrides=["evaluate.planners=[expert,greedy]"])
    with pytest.raises(ValueError, match="greedy"):
        run(cfg, tmp_path)
    cfg = compose("config", overrides=["evaluate.train_if_missing=false"])
    with pytest.raises(ValueError, match="planner.checkpoint=PATH"):
        run(cfg, tmp_path)


def test_classical_planners_only_without_a_checkpoint(hydra_conf, tmp_path):
    from d2coplan.evaluate import run

    cfg = compose(
        "config",
        overrides=[
            "evaluate.planners=[expert,dg,random]",
            "evaluate.n_robots=[5]",
            "evaluate.trials=4",
            "evaluate.timing_trials=2",
        ],
    )
    rows = run(cfg, tmp_path)["rows"]
    by = {r["planner"]: r for r in rows}
    assert by["expert"]["ratio_vs_expert"] == 1.0
    assert by["random"]["covered_mean"] < by["dg"]["covered_mean"]
    assert (tmp_path / "fig5_dg_scaling.png").is_file()


def test_dg_per_robot_subproblems_reproduce_dg():
    """The per-robot timing solves each robot's own neighbourhood greedy; it must pick DG's action."""
    from d2coplan.planners import DecentralizedGreedy
    from d2coplan.planners.greedy import greedy_assign
    from d2coplan.world import adjacency, footprints

    world = WorldConfig()
    scenes = sample_scenes(world, 3, 12, torch.Generator().manual_seed(1))
    dg = DecentralizedGreedy(world)(scenes)
    fp = footprints(world, scenes)
    hood = adjacency(world, scenes.robots) | torch.eye(12, dtype=torch.bool)
    for b in range(3):
        for i in range(12):
            members = hood[b, i].nonzero().squeeze(1)
            ego = (members == i).nonzero()[0]
            acts = greedy_assign(scenes.targets[b : b + 1], fp[b : b + 1, members], ego=ego)
            assert acts[0, ego].item() == dg[b, i].item()
