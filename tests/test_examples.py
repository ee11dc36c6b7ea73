"""The README's commands for users' own layers and sweeps, run as real subprocesses."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from conftest import TINY_TRAIN, TINY_WORLD

ROOT = Path(__file__).resolve().parents[1]
TINY = [*TINY_WORLD, *TINY_TRAIN, "train.eval_trials=6"]


def _train(
    *overrides: str, tmp: Path, pythonpath: str | None = None, flags: tuple[str, ...] = ()
) -> subprocess.CompletedProcess:
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    if pythonpath:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [
        sys.executable,
        "-m",
        "d2coplan.train",
        *flags,
        *TINY,
        f"data.cache_dir={tmp / 'cache'}",
        *overrides,
    ]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


def test_custom_layer_example_trains_from_the_command_line(tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc = _train(
        "hydra.searchpath=[file://examples/custom_layer/conf]",
        "planner/gnn/layer=my_layer",
        f"hydra.run.dir={run}",
        tmp=tmp_path,
        pythonpath="examples/custom_layer",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((run / "metrics.json").read_text())
    assert 0 <= metrics["test_accuracy"] <= 1
    from d2coplan.nn import read_checkpoint

    ckpt = read_checkpoint(metrics["checkpoint"], "planner")
    assert ckpt["spec"]["layer"]["_target_"] == "my_layer.MyLayer"


def test_multirun_over_k_hops_writes_one_dir_per_job(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    proc = _train(
        "planner.gnn.k_hops=1,2", f"hydra.sweep.dir={sweep}", tmp=tmp_path, flags=("--multirun",)
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    dirs = sorted(p.name for p in sweep.iterdir() if (p / "metrics.json").is_file())
    assert dirs == ["0", "1"]
    hops = [(sweep / d / ".hydra" / "overrides.yaml").read_text() for d in dirs]
    assert "planner.gnn.k_hops=1" in hops[0] and "planner.gnn.k_hops=2" in hops[1]
