"""Tables I/II as Hydra multiruns, the reproduction report, and train-or-reuse (tiny scale)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from d2coplan.configs import config_dir, register_configs
from d2coplan.hydra_config import load
from d2coplan.reuse import planner_key

register_configs()

# the tiny world and planner of tests/test_train.py: a few seconds per training
TINY = [
    "world.grid=40",
    "world.step=8",
    "world.sensing_range=3",
    "world.comm_range=12.0",
    "data.n_scenes=30",
    "train.epochs=1",
    "train.batch_size=8",
    "train.progress=false",
    "train.logger=none",
    "train.eval_trials=4",
    "planner/encoder=crop",
    "planner.gnn.features=[16,8]",
    "evaluate.trials=6",
    "evaluate.batch_size=6",
]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _evaluate(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "d2coplan.evaluate", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ENV)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cache")


def _cfg(*overrides: str):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return load(compose(config_name="config", overrides=list(overrides)))


def test_reuse_key_covers_what_determines_the_model() -> None:
    base = planner_key(_cfg())
    for o in (
        "train.epochs=9",
        "train.lr=0.001",
        "data.n_scenes=31",
        "data.n_robots=10",
        "data.seed=1",
        "world.density=0.25",
        "world.grid=60",
        "planner.gnn.features=[64,32]",
        "train.loss=cross_entropy",
        "train.ce_weight=0.5",
        "train.comm_drop=0.3",
        "seed=1",
    ):
        assert planner_key(_cfg(o)) != base, o
    for o in (
        "train.progress=false",
        "train.logger=none",
        "train.eval_trials=3",
        "data.cache_dir=/elsewhere",
        "planner.checkpoint=/some/planner.pt",
        "device=cuda",
    ):
        assert planner_key(_cfg(o)) == base, o


def _table(sweep: Path) -> dict:
    table = json.loads((sweep / "table.json").read_text())
    assert (sweep / "table.png").stat().st_size > 1000
    assert (sweep / "table.csv").is_file()
    for row in table["ratio"]:
        for v in row:
            assert v is not None and 0.0 < v <= 1.5, table["ratio"]
    return table


def test_generalization_sweeps_give_3x3_and_1x4_tables(tmp_path: Path, cache: Path) -> None:
    robots = _evaluate(
        "experiment=generalization_robots",
        *TINY,
        f"data.cache_dir={cache}",
        f"hydra.sweep.dir={tmp_path / 'robots'}",
    )
    t1 = _table(tmp_path / "robots")
    assert t1["train"] == [10, 20, 30] and t1["test"] == [10, 20, 30]
    assert [len(r) for r in t1["ratio"]] == [3, 3, 3]
    assert len({r["key"] for r in t1["reuse"]}) == 3  # three distinct trained planners
    assert (
        "Table I" in robots.stdout and "93.95" in robots.stdout
    )  # printed, with the paper's value
    assert sorted(p.parent.name for p in (tmp_path / "robots").glob("*/row.json")) == [
        "0",
        "1",
        "2",
    ]

    density = _evaluate(
        "experiment=generalization_density",
        *TINY,
        f"data.cache_dir={cache}",
        f"hydra.sweep.dir={tmp_path / 'density'}",
    )
    t2 = _table(tmp_path / "density")
    assert t2["train"] == [0.15] and t2["test"] == [0.05, 0.15, 0.25, 0.5]
    assert [len(r) for r in t2["ratio"]] == [4]
    # trained at 20 robots and 15 %: the same planner as Table I's middle row, so it is reused
    assert t2["reuse"][0]["key"] == t1["reuse"][1]["key"] and t2["reuse"][0]["reused"]
    assert "reused planner" in density.stdout + density.stderr
    assert "91.40" in (tmp_path / "density" / "table.md").read_text()


REPORT_TINY = ["experiment=report", "report=tiny"]


def _report(run_dir: Path, cache: Path) -> tuple[str, dict, str]:
    proc = _evaluate(*REPORT_TINY, f"data.cache_dir={cache}", f"hydra.run.dir={run_dir}")
    text = (run_dir / "REPORT.md").read_text()
    return text, json.loads((run_dir / "report.json").read_text()), proc.stdout


def test_report_has_every_section_and_a_second_run_trains_nothing(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    text, result, _ = _report(tmp_path / "run1", cache)
    for title in ("## Scale", "## Machine", "Fig. 4", "Table I", "Table II", "Fig. 6",
                  "## Closed loop", "## Trained and reused models"):  # fmt: skip
        assert title in text, title
    assert "did not run" not in text
    assert all(s["error"] is None for s in result["sections"].values()), result["sections"]
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(figures) >= 7
    for f in figures:
        assert (tmp_path / "run1" / f).stat().st_size > 1000, f
    assert "93.95" in text and "91.40" in text  # paper values next to ours
    assert torch_version() in text
    first = set(result["trained_now"])
    # three planners (10, 20, 30 robots), the compared one, the DMP regimes and the RL run
    assert len(first) == 6
    ckpts = sorted(p.name for p in (cache / "planners").iterdir())
    assert len(ckpts) == 4
    # report.compare (tiny: "wider", in scaling and Table II only) sits beside the first planner
    sections = result["sections"]
    assert set(sections["scaling"]["numbers"]["models"]) == {"D2CoPlan", "wider"}
    assert set(sections["table2"]["numbers"]["models"]) == {"D2CoPlan", "wider"}
    assert set(sections["table1"]["numbers"]["models"]) == {"D2CoPlan"}
    assert "| wider % | wider - DG |" in text and "**wider**" in text
    for label, ivs in sections["scaling"]["numbers"]["minus_dg_points"].items():
        assert set(ivs) == {"4", "8"}, label
        assert all(iv["low"] <= iv["mean"] <= iv["high"] for iv in ivs.values()), label
    assert "minus DG, points of the Expert's coverage" in text
    # closed loop: every planner on the same episodes, the RL run from the report's planner
    cl = sections["closed_loop"]["numbers"]
    assert len(cl["results"]) == 9  # static/moving x covered_once x T in {2, 3}, + 1 headroom
    assert all(
        {"random", "dg", "expert", "imitation", "rl"} <= set(r["mean"]) for r in cl["results"]
    )
    assert cl["rl"]["iterations"] == 2
    assert "figures/closed_loop_coverage.png" in text and "figures/rl_learning_curve.png" in text
    # the design card's chain (the frozen regime's DMP -> the planner) over whole episodes
    chain = sections["dmp"]["numbers"]["closed_loop"]
    assert [(r["n_robots"], r["steps"], r["moving"], r["covered_once"]) for r in chain] == [
        (20, 2, True, False),
        (3, 2, True, True),
    ]
    assert all({"dg", "expert", "imitation", "dmp_dg"} <= set(r["mean"]) for r in chain)
    assert "The chain in closed loop" in text and "figures/dmp_closed_loop.png" in text

    text2, result2, stdout2 = _report(tmp_path / "run2", cache)
    assert result2["trained_now"] == []
    assert {r["key"] for r in result2["reuse"]} == first
    assert "Trained now: 0; reused: 6." in text2
    assert "trained 0 model(s), reused 6" in stdout2
    assert sorted(p.name for p in (cache / "planners").iterdir()) == ckpts


def torch_version() -> str:
    import torch

    return torch.__version__


def test_a_failing_part_is_reported_not_dropped(tmp_path: Path, cache: Path) -> None:
    run_dir = tmp_path / "run"
    _evaluate(
        *REPORT_TINY,
        "report.parts=[table2]",
        "report.table2.test=[0.15,2.0]",  # density 2.0 is out of range: table2 raises
        f"data.cache_dir={cache}",
        f"hydra.run.dir={run_dir}",
        f"evaluate.docs_dir={tmp_path / 'docs'}",
    )
    text = (run_dir / "REPORT.md").read_text()
    assert "## Table II" in text and "This part did not run to the end" in text
    assert "density=2.0 is out of range" in text
    assert "## Table I:" not in text  # not asked for
    assert (tmp_path / "docs" / "REPORT.md").read_text() == text
