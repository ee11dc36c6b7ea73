"""Hydra launcher presets: they compose with their plugins and Optuna, and submitit runs a sweep."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose
from hydra.errors import ConfigCompositionException

from conftest import TINY_TRAIN, TINY_WORLD
from d2coplan.configs import config_dir, register_configs
from d2coplan.nn import read_checkpoint
from test_configs import test_every_key_has_a_comment as _check_comments

register_configs()
SUBMITIT = "hydra_plugins.hydra_submitit_launcher.submitit_launcher."
PRESETS = {
    "slurm_gpu": SUBMITIT + "SlurmLauncher",
    "local_submitit": SUBMITIT + "LocalLauncher",
    "local_joblib": "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher",
}


def test_every_preset_file_is_listed():
    on_disk = {p.stem for p in (config_dir() / "hydra" / "launcher").glob("*.yaml")}
    assert on_disk == set(PRESETS)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_composes_with_its_plugin_and_the_optuna_sweeper(hydra_conf, name):
    over = [f"hydra/launcher={name}", "hydra/sweeper=optuna_val"]
    cfg = compose("config", overrides=over, return_hydra_config=True)
    assert cfg.hydra.launcher._target_ == PRESETS[name]
    assert cfg.hydra.sweeper._target_.endswith("OptunaSweeper")
    assert cfg.hydra.sweeper.direction == "minimize"  # optuna_val's own values survive
    if name == "slurm_gpu":
        assert cfg.hydra.launcher.gpus_per_node == 1 and cfg.hydra.launcher.nodes == 1
        assert cfg.hydra.launcher.partition is None  # the user's cluster names it
    if name == "local_joblib":
        assert cfg.hydra.launcher.n_jobs == 2


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_table_one_runs_as_parallel_jobs_of_any_preset(hydra_conf, name):
    """README: Table I's three trainings as three jobs of a launcher, the table callback kept."""
    over = ["experiment=generalization_robots", f"hydra/launcher={name}"]
    cfg = compose("config", overrides=over, return_hydra_config=True)
    assert cfg.hydra.launcher._target_ == PRESETS[name]
    assert cfg.hydra.mode.name == "MULTIRUN"
    assert str(cfg.hydra.sweeper.params["data.n_robots"]) == "10,20,30"
    assert "generalization_table" in cfg.hydra.callbacks


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_keys_are_typed_by_the_plugin_schema(hydra_conf, name):
    with pytest.raises(ConfigCompositionException):
        compose(
            "config",
            overrides=[f"hydra/launcher={name}", "hydra.launcher.no_such_key=1"],
            return_hydra_config=True,
        )


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_key_has_a_comment(name):
    _check_comments(f"hydra/launcher/{name}.yaml")


def _submitit_sweep(tmp_path, *overrides: str) -> tuple[subprocess.CompletedProcess, Path]:
    """A tiny ``python -m d2coplan.train --multirun`` on the local submitit launcher."""
    sweep = tmp_path / "sweep"
    env = dict(os.environ, HYDRA_FULL_ERROR="1", OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "d2coplan.train",
            "--multirun",
            "hydra/launcher=local_submitit",
            *overrides,
            *TINY_WORLD,
            *TINY_TRAIN,
            "train.threads=1",
            f"data.cache_dir={tmp_path / 'cache'}",
            f"hydra.sweep.dir={sweep}",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    return proc, sweep


@pytest.mark.slow
def test_submitit_local_runs_a_two_job_sweep(tmp_path):
    proc, sweep = _submitit_sweep(tmp_path, "train.lr=1e-3,5e-3")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Submitit 'local' sweep" in proc.stderr + proc.stdout
    jobs = sorted(p.parent.name for p in sweep.glob("*/metrics.json"))
    assert jobs == ["0", "1"]
    lrs = sorted(read_checkpoint(sweep / j / "last.pt")["state"]["options"]["lr"] for j in jobs)
    assert lrs == [1e-3, 5e-3]
    # two submitit jobs, each in its own process, each with a result
    results = list((sweep / ".submitit").glob("*/*_result.pkl"))
    assert len(results) == 2 and len({r.parent.name for r in results}) == 2


@pytest.mark.slow
def test_submitit_tasks_per_node_2_trains_one_model_with_two_ddp_ranks(tmp_path):
    proc, sweep = _submitit_sweep(tmp_path, "hydra.launcher.tasks_per_node=2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(list(sweep.rglob("metrics.json"))) == 1  # one job, two tasks, rank 0 writes
    scale = json.loads((sweep / "0" / "metrics.json").read_text())["scale"]
    assert scale["world_size"] == 2 and scale["effective_batch_size"] == 16
    assert len(read_checkpoint(sweep / "0" / "last.pt")["state"]["ranks"]) == 2
    logs = [p.read_text() for p in (sweep / ".submitit").glob("*/*_log.out")]
    assert len(logs) == 2 and sum("| metric | value |" in t for t in logs) == 1
