"""Run directories and runs (issue 24): one writer per run directory, trusted config targets,
sizes checked against the machine, zero robots, a missing DDP rank, and the same bits under load."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import TINY_TRAIN, TINY_WORLD
from d2coplan.runlock import LOCK_FILE, RunDirLocked, run_lock

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "1"}


def _train(run: Path, cache: Path, *extra: str, **popen) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "d2coplan.train", *TINY_WORLD, *TINY_TRAIN, "train.threads=1",
           "train.logger=none", f"data.cache_dir={cache}", f"hydra.run.dir={run}", *extra]  # fmt: skip
    return subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)


# --- one run directory, one writer ---------------------------------------------------------------


def test_the_run_lock_holds_pid_and_host_and_is_stale_when_its_pid_is_dead(tmp_path: Path):
    with run_lock(tmp_path) as path:
        held = json.loads(path.read_text())
        assert held["pid"] == os.getpid() and held["host"] == socket.gethostname()
        with pytest.raises(RunDirLocked, match=rf"in use by pid {os.getpid()} on host"):
            run_lock(tmp_path).__enter__()
    assert not (tmp_path / LOCK_FILE).exists()  # released
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / LOCK_FILE).write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname()}))
    with run_lock(tmp_path) as path:  # a killed run's lock is taken over
        assert json.loads(path.read_text())["pid"] == os.getpid()
    (tmp_path / LOCK_FILE).write_text(json.dumps({"pid": 1, "host": "elsewhere.example"}))
    with pytest.raises(RunDirLocked, match=r"host elsewhere\.example.*remove .*\.d2coplan\.lock"):
        run_lock(tmp_path).__enter__()


def test_a_second_training_into_a_live_runs_directory_is_refused(tmp_path: Path):
    """issue 24: two trainings into one hydra.run.dir both exited 0, one's checkpoints overwritten."""
    run, cache = tmp_path / "run", tmp_path / "cache"
    first = _train(run, cache)
    assert first.returncode == 0, first.stderr[-2000:]
    before = {f: (run / f).read_bytes() for f in ("last.pt", "metrics.json", ".hydra/config.yaml",
                                                   ".hydra/overrides.yaml")}  # fmt: skip
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:  # a live run of this host holds the directory
        lock = {"pid": live.pid, "host": socket.gethostname(), "started": "now", "command": "x"}
        (run / LOCK_FILE).write_text(json.dumps(lock))
        second = _train(run, cache, "seed=5", "train.epochs=2")
        assert second.returncode != 0
        assert f"is in use by pid {live.pid} on host {socket.gethostname()}" in second.stderr
        assert {f: (run / f).read_bytes() for f in before} == before  # nothing overwritten
    finally:
        live.kill()
        live.wait()
    third = _train(run, cache, "train.resume=true", "train.epochs=2")  # its PID is dead: stale
    assert third.returncode == 0, third.stderr[-2000:]
    assert not (run / LOCK_FILE).exists()


# --- config targets -------------------------------------------------------------------------------


def test_a_mapper_target_of_the_standard_library_fails_without_importing_it(tmp_path: Path):
    """issue 24: mapper._target_=this.Nothing imported ``this`` (printing its poem) and exited 0."""
    proc = _train(tmp_path / "run", tmp_path / "cache", "mapper._target_=this.Nothing")
    assert proc.returncode != 0
    assert "mapper._target_='this.Nothing' names the standard library module 'this'" in proc.stderr
    assert "Beautiful is better than ugly" not in proc.stdout + proc.stderr
    assert not (tmp_path / "cache").exists()  # nothing was generated


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        ("regime._target_=os.system", r"regime\._target_='os\.system' names the standard library"),
        ("mapper._target_=d2coplan.mappers.Nothing", r"is not what mapper=oracle is built from"),
        ("mapper._target_=my_plugin.Nothing", r"module 'my_plugin' has no 'Nothing'"),
    ],
)
def test_a_plugin_target_that_names_nothing_it_runs_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, override: str, pattern: str
):
    from d2coplan.hydra_config import compose_config

    (tmp_path / "my_plugin.py").write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match=pattern):
        compose_config([override])
