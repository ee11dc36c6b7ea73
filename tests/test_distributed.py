"""Data-parallel training: shards, the single-process path unchanged, and a real 2-rank gloo run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from conftest import TINY_TRAIN, TINY_WORLD
from d2coplan import distributed
from d2coplan.configs import register_configs
from d2coplan.distributed import Dist
from d2coplan.nn import read_checkpoint

register_configs()
TINY = [*TINY_WORLD, *TINY_TRAIN, "train.threads=1"]


def test_shards_are_equal_disjoint_and_deterministic():
    index = torch.arange(100, 123)  # 23 scenes over 3 ranks: 7 each, 2 left out
    shards = [distributed.shard(index, Dist(rank=r, world_size=3)) for r in range(3)]
    assert [len(s) for s in shards] == [7, 7, 7]
    joined = torch.cat(shards)
    assert len(set(joined.tolist())) == 21 and set(joined.tolist()) <= set(index.tolist())
    assert torch.equal(shards[1], distributed.shard(index, Dist(rank=1, world_size=3)))
    assert torch.equal(distributed.shard(index, Dist()), index)  # one rank: all of it
    with pytest.raises(ValueError, match="world_size=4"):
        distributed.shard(torch.arange(3), Dist(rank=0, world_size=4))


def test_spread_parts_cover_the_split_once():
    index = torch.arange(50, 73)  # 23 validation scenes over 3 ranks: 8, 8, 7
    parts = [distributed.spread(index, Dist(rank=r, world_size=3)) for r in range(3)]
    assert [len(p) for p in parts] == [8, 8, 7]
    assert sorted(torch.cat(parts).tolist()) == index.tolist()  # every scene, exactly once
    assert torch.equal(distributed.spread(index, Dist()), index)
    assert distributed.all_sum([1.5, 2.0], Dist()) == [1.5, 2.0]  # one rank: as is


def test_without_torchrun_everything_is_one_rank(monkeypatch):
    for key in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(key, raising=False)
    assert not distributed.launched() and distributed.current() == Dist()
    with distributed.process_group(torch.device("cpu")) as (dist, dev):
        assert dist == Dist() and not dist.active and dist.is_main and dev.type == "cpu"
    assert distributed.hydra_overrides(["a=1"]) == ["a=1"]
    assert distributed.broadcast({"x": 1}, Dist()) == {"x": 1}


def test_ranks_other_than_0_write_no_hydra_folder_or_log(monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    out = distributed.hydra_overrides(["train.epochs=1"])
    assert out == ["train.epochs=1", "hydra.output_subdir=null", "hydra/job_logging=none"]
    mine = distributed.hydra_overrides(["hydra/job_logging=stdout"])
    assert mine == ["hydra/job_logging=stdout", "hydra.output_subdir=null"]
    monkeypatch.setenv("RANK", "0")
    assert distributed.hydra_overrides(["train.epochs=1"]) == ["train.epochs=1"]


def test_single_process_run_is_the_plain_fit_bit_for_bit(tmp_path, monkeypatch, hydra_conf):
    """Without torchrun, train_planner trains exactly what the pre-DDP recipe trained."""
    from hydra import compose

    from d2coplan.hydra_config import load
    from d2coplan.pipeline import build_model, load_dataset, train_planner, world_of
    from d2coplan.training import fit, planner_loss

    for key in ("RANK", "WORLD_SIZE"):
        monkeypatch.delenv(key, raising=False)
    over = [*TINY, "train.epochs=2", f"data.cache_dir={tmp_path / 'cache'}"]
    run = load(compose("config", overrides=over))
    world = world_of(run.world)
    metrics = train_planner(world, run.planner, run.data, run.train, tmp_path / "a", run.seed)
    assert metrics["scale"]["world_size"] == 1 and metrics["scale"]["backend"] is None
    assert metrics["scale"]["effective_batch_size"] == run.train.batch_size
    assert (
        metrics["scale"]["train_scenes_per_epoch"]
        == metrics["scale"]["train_scenes_per_rank"]
        == 18
    )

    # the recipe as it was before data parallelism: whole train split, model seeded by `seed`
    ds, _, _ = load_dataset(run.data, world, progress=False)
    if run.train.loss == "regret":  # the default loss reads the Expert's per-action gains
        ds = ds.with_gains()
    tr, va = ds.split("train"), ds.split("val")
    torch.manual_seed(run.seed)
    model = build_model(run.planner, world)
    bs = run.train.batch_size
    ref = fit(
        model,
        planner_loss(model, run.train),
        lambda g: ds.batches(tr, bs, shuffle=True, generator=g),
        lambda: ds.batches(va, bs),
        run.train,
        tmp_path / "b",
        seed=run.seed,
    )
    assert metrics["best_val_loss"] == ref.best_val_loss
    wa = read_checkpoint(tmp_path / "a" / "last.pt")["state"]
    wb = read_checkpoint(tmp_path / "b" / "last.pt")["state"]
    assert wa["world_size"] == 1 and "ranks" not in wa
    for k in wb["model"]:
        assert torch.equal(wa["model"][k], wb["model"][k]), k


def _run(args: list[str], cwd: Path, ranks: int | None) -> subprocess.CompletedProcess:
    env = dict(os.environ, HYDRA_FULL_ERROR="1", OMP_NUM_THREADS="1")
    for key in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(key, None)
    launch = [sys.executable, "-m", "d2coplan.train"]
    if ranks is not None:
        launch = [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--standalone",
            f"--nproc_per_node={ranks}",
            "-m",
            "d2coplan.train",
        ]
    return subprocess.run(
        [*launch, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=240
    )


def _val_loss(run: Path, overrides: list[str]) -> float:
    """The validation loss of ``run``'s best.pt on the whole validation split, in this process."""
    from d2coplan.hydra_config import compose_config, world_config
    from d2coplan.pipeline import build_model, load_dataset
    from d2coplan.training.losses import planner_loss

    cfg = compose_config(overrides)
    world = world_config(cfg.world)
    dataset, _, hit = load_dataset(cfg.data, world, progress=False)
    assert hit  # the scenes the run trained on
    val_idx = dataset.split("val")
    if cfg.train.val_scenes is not None:
        val_idx = val_idx[: cfg.train.val_scenes]
    if cfg.train.loss == "regret":
        dataset = dataset.with_gains()
    model = build_model(cfg.planner, world)
    model.load_state_dict(read_checkpoint(run / "best.pt")["state"]["model"])
    model.eval()
    loss_fn, total, n = planner_loss(model, cfg.train), 0.0, 0
    with torch.no_grad():
        for batch in dataset.batches(val_idx, int(cfg.train.batch_size)):
            loss, _, k = loss_fn(batch)
            total, n = total + float(loss) * int(k), n + int(k)
    return total / n


@pytest.mark.slow
def test_two_rank_gloo_run_trains_resumes_and_refuses_another_world_size(tmp_path):
    common = [*TINY, f"data.cache_dir={tmp_path / 'cache'}"]
    run, ref = tmp_path / "run", tmp_path / "ref"
    first = _run([*common, f"hydra.run.dir={run}"], tmp_path, ranks=2)
    assert first.returncode == 0, first.stderr[-3000:]
    # rank 0 alone writes: one checkpoint, one metrics.json, one table on stdout
    assert [p.name for p in tmp_path.rglob("planner.pt")] == ["planner.pt"]
    assert len(list(tmp_path.rglob("metrics.json"))) == 1
    assert first.stdout.count("| metric | value |") == 1
    assert "effective batch 16" in first.stdout
    metrics = json.loads((run / "metrics.json").read_text())
    scale = metrics["scale"]
    assert scale["world_size"] == 2 and scale["backend"] == "gloo"
    assert scale["effective_batch_size"] == 2 * scale["batch_size"] == 16
    assert scale["train_scenes_per_rank"] == 9 and scale["train_scenes_per_epoch"] == 18  # 18 / 2
    state = read_checkpoint(run / "last.pt")["state"]
    assert state["world_size"] == 2 and state["epoch"] == 1
    gens = [r["generator"] for r in state["ranks"]]
    assert len(gens) == 2 and not torch.equal(gens[0], gens[1])  # each rank has its own RNG
    # each rank validated its part of the split: the summed loss is the whole split's
    assert state["history"][0]["val_loss"] == pytest.approx(_val_loss(run, common), rel=1e-5)

    # the same ranks continue the run: 2 epochs in all, the second one in this call, and the
    # weights equal those of an uninterrupted 2-epoch, 2-rank run
    resumed = _run(
        [*common, "train.epochs=2", "train.resume=true", f"hydra.run.dir={run}"], tmp_path, 2
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    again = json.loads((run / "metrics.json").read_text())["scale"]
    assert again["epochs"] == 2 and again["epochs_this_run"] == 1
    whole = _run([*common, "train.epochs=2", f"hydra.run.dir={ref}"], tmp_path, ranks=2)
    assert whole.returncode == 0, whole.stderr[-3000:]
    a, b = (read_checkpoint(d / "last.pt")["state"] for d in (run, ref))
    assert a["epoch"] == b["epoch"] == 2
    assert [h["val_loss"] for h in a["history"]] == [h["val_loss"] for h in b["history"]]
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k

    # another world size is refused, naming both
    other = _run(
        [*common, "train.epochs=3", "train.resume=true", f"hydra.run.dir={run}"], tmp_path, None
    )
    assert other.returncode != 0
    assert "world_size=2" in other.stderr and "world_size=1" in other.stderr
    assert read_checkpoint(run / "last.pt")["state"]["epoch"] == 2  # nothing was overwritten


def test_mapper_training_under_torchrun_is_refused_before_any_work(
    tmp_path, monkeypatch, hydra_conf
):
    from hydra import compose

    from d2coplan.hydra_config import load
    from d2coplan.pipeline import run_regime

    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "0")
    run = load(compose("config", overrides=[*TINY, "mapper=dmp"]))
    with pytest.raises(ValueError, match="mapper=dmp trains in one process"):
        run_regime(run, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank_zero_alone(tmp_path: Path, join_timeout: str) -> tuple[subprocess.Popen, int]:
    """Rank 0 of a 2-rank run whose rank 1 never starts."""
    port = _free_port()
    env = dict(os.environ, HYDRA_FULL_ERROR="1", OMP_NUM_THREADS="1", RANK="0", WORLD_SIZE="2",
               LOCAL_RANK="0", MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port),
               D2COPLAN_DDP_JOIN_TIMEOUT_S=join_timeout)  # fmt: skip
    env.pop("TORCHELASTIC_USE_AGENT_STORE", None)
    cmd = [sys.executable, "-m", "d2coplan.train", *TINY, f"data.cache_dir={tmp_path / 'cache'}",
           f"hydra.run.dir={tmp_path / 'run'}"]  # fmt: skip
    root = Path(__file__).resolve().parents[1]  # PYTHONPATH=src stays this checkout's
    # Ctrl-C as in a terminal: a suite started in the background (`nohup make test &`) inherits an
    # ignored SIGINT, which Python keeps, and the rank would never see the test's SIGINT
    return subprocess.Popen(cmd, cwd=root, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint), port  # fmt: skip


def _default_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_a_missing_rank_fails_within_the_join_timeout_naming_it_and_ctrl_c_stops_it(tmp_path):
    """issue 24: a DDP run with a missing rank hung silently for 60 minutes; SIGINT did not stop it."""
    import signal
    import socket
    import time

    proc, _ = _rank_zero_alone(tmp_path / "a", "3")
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode != 0
    assert "rank 0 of world_size=2: rank(s) [1] did not join within 3 s" in err, err[-2000:]
    assert time.monotonic() - t0 < 60
    assert not (tmp_path / "a" / "cache").exists()  # before any data was made

    proc, port = _rank_zero_alone(tmp_path / "b", "600")
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:  # rank 0 is waiting once it hosts the store
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        time.sleep(1.0)
        t1 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
        assert proc.returncode != 0 and time.monotonic() - t1 < 15
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_the_join_timeout_is_checked(monkeypatch):
    monkeypatch.setenv(distributed.JOIN_TIMEOUT_ENV, "soon")
    with pytest.raises(ValueError, match=r"D2COPLAN_DDP_JOIN_TIMEOUT_S='soon' .*finite and > 0"):
        distributed.join_timeout_s()
    monkeypatch.setenv(distributed.JOIN_TIMEOUT_ENV, "2.5")
    assert distributed.join_timeout_s() == 2.5
