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


# --- the same bits under load --------------------------------------------------------------------

#: the default planner (counts encoder, greedy layer) with 20 robots: a batch has ~900 edges, so the
#: backward of ``lin_dst(x)[dst]`` has > 32 768 elements, where torch's CPU kernel goes parallel
SAME_BITS = [*TINY_WORLD, "data.n_scenes=30", "data.n_robots=20", "data.fresh_per_epoch=null",
             "data.rollout_fraction=0",
             "train.epochs=1", "train.batch_size=8", "train.progress=false", "train.threads=2",
             "train.loss=cross_entropy"]  # fmt: skip


def _burner(seconds: float) -> subprocess.Popen:
    """A process that keeps one core busy for ``seconds`` and then stops by itself."""
    code = f"import time\nt = time.time()\nwhile time.time() - t < {seconds}: pass\n"
    return subprocess.Popen([sys.executable, "-c", code])


def test_same_seed_and_threads_give_the_same_bits_beside_a_cpu_burning_process(tmp_path: Path):
    """issue 24: one seed gave 0.9564 on a quiet machine and 0.9565 on a loaded one. Root cause:
    torch's parallel CPU kernel of index_put_(accumulate=True), the backward of x[index], adds in
    an order that depends on thread scheduling; the entry points now use deterministic kernels."""
    import torch

    from d2coplan.nn import load_model

    def train(name: str) -> tuple[dict, dict]:
        run = tmp_path / name
        cmd = [sys.executable, "-m", "d2coplan.train", *SAME_BITS, "train.logger=none",
               f"data.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={run}"]  # fmt: skip
        env = {k: v for k, v in ENV.items() if k != "OMP_NUM_THREADS"}
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        model, _ = load_model(run / "planner.pt")
        return json.loads((run / "metrics.json").read_text()), model.state_dict()

    quiet, w_quiet = train("quiet")
    burners = [_burner(120) for _ in range(3)]
    try:
        loaded, w_loaded = train("loaded")
    finally:
        for b in burners:
            b.kill()
            b.wait()
    assert all(torch.equal(w_quiet[k], w_loaded[k]) for k in w_quiet), "weights differ"
    for key in (
        "best_val_loss",
        "test_cross_entropy",
        "coverage_ratio_vs_expert",
        "final_train_loss",
    ):
        assert quiet[key] == loaded[key], key


def test_openmp_threads_sleep_instead_of_spinning_unless_the_user_says_otherwise():
    """issue 20: under load 4-6 two spinning OpenMP threads made an epoch 3.3 s -> 102 s."""
    code = "import d2coplan, os, torch; print(os.environ['OMP_WAIT_POLICY'])"
    env = {k: v for k, v in ENV.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "PASSIVE", out.stderr[-1000:]
    env["OMP_WAIT_POLICY"] = "ACTIVE"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "ACTIVE"


# --- sizes too big for the machine ---------------------------------------------------------------


def test_sizes_too_big_for_the_machine_are_refused_naming_the_key_before_allocating(tmp_path):
    """issue 24: world.grid=100000 and n_robots=10**6 failed in the allocator naming no key (the
    dataset command grew to 5.3 GB first); a forged gnn_features=[50000, 50000] allocated 10 GB."""
    import json as _json

    import torch

    from d2coplan.data import load_or_generate
    from d2coplan.memory import TooBigError, check_generation
    from d2coplan.nn import D2CoPlan, save_checkpoint
    from d2coplan.nn.checkpoint import load_model, read_checkpoint, write_checkpoint
    from d2coplan.world import WorldConfig

    huge = WorldConfig(grid=100_000, sensing_range=3, step=8, comm_range=10.0)
    with pytest.raises(TooBigError, match=r"world\.grid=100000 is too big for this machine"):
        load_or_generate(huge, 10, 5, cache_dir=tmp_path / "c1", progress=False)
    small = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0)
    with pytest.raises(TooBigError, match=r"n_robots=1000000 is too big .*allowed here: n_robots"):
        load_or_generate(small, 4000, 10**6, chunk=2000, cache_dir=tmp_path / "c2", progress=False)
    assert not (tmp_path / "c1").exists() and not (tmp_path / "c2").exists()
    paper_scale = WorldConfig(grid=2200, sensing_range=6, step=20, comm_range=20.0)
    check_generation(paper_scale, 1, 10_000, chunk=1)  # N = 10 000 on G = 2 200 still works

    proc = subprocess.run(
        [sys.executable, "-m", "d2coplan.data", "world.grid=100000", "n_scenes=10",
         f"cache_dir={tmp_path / 'c3'}"],
        cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode != 0 and "world.grid=100000 is too big" in proc.stderr
    assert not (tmp_path / "c3").exists()

    torch.manual_seed(0)
    model = D2CoPlan(grid=40, step=8, sensing_range=3, gnn_features=(16, 8))
    good = save_checkpoint(tmp_path / "planner.pt", model, extra={"world": small.to_dict()})
    ck = read_checkpoint(good, "planner")
    spec = _json.loads(_json.dumps(ck["spec"]))
    spec["gnn_features"] = [50000, 50000]
    forged = write_checkpoint(tmp_path / "forged.pt", "planner", ck["state"], spec, ck["extra"])
    with pytest.raises(TooBigError, match=r"gnn_features of the spec .*\[50000, 50000\] needs at"):
        load_model(forged)
    load_model(good)  # a true spec still loads
