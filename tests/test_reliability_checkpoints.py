"""Checkpoints cannot run code, are checksummed, and are used only with their world; resume is
honest; bad actions and missing files are refused (issue 11, the parts built on the house)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from conftest import TINY_TRAIN, TINY_WORLD
from d2coplan.nn import (
    CheckpointError,
    D2CoPlan,
    UnsafeTargetError,
    load_model,
    read_checkpoint,
    save_checkpoint,
    write_checkpoint,
)
from d2coplan.planners import LearnedPlanner
from d2coplan.run_config import RUN_FILES
from d2coplan.world import WorldConfig

ROOT = Path(__file__).resolve().parents[1]
WORLD = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)
EVIL = """import pathlib
pathlib.Path(__file__).with_name("IMPORTED").write_text("the checkpoint ran my code")
class Evil:
    def __init__(self, *a, **k):
        pathlib.Path(__file__).with_name("CALLED").write_text("called")
"""


def _model(encoder: str = "crop") -> D2CoPlan:
    torch.manual_seed(0)
    return D2CoPlan(grid=40, step=8, sensing_range=3, gnn_features=(8, 4), encoder=encoder)


def _evil_checkpoint(tmp: Path, kind: str, target: str) -> Path:
    """A checkpoint with a valid format and checksum whose spec names ``target`` for ``kind``."""
    model = _model()
    spec = json.loads(json.dumps(model.spec))
    spec[kind] = {"_target_": target, "pid": os.getpid(), "sig": 15}
    state = {k: v for k, v in model.state_dict().items()}
    return write_checkpoint(
        tmp / f"evil_{kind}.pt", "planner", state, spec, {"world": WORLD.to_dict()}
    )


@pytest.fixture()
def evil_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A folder holding evil_mod.py, on sys.path and as the working directory (python -m does that)."""
    (tmp_path / "evil_mod.py").write_text(EVIL)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    sys.modules.pop("evil_mod", None)


@pytest.mark.parametrize(
    ("kind", "target"),
    [
        ("layer", "evil_mod.Evil"),
        ("encoder", "evil_mod.Evil"),
        ("head", "evil_mod.Evil"),
        ("layer", "builtins.print"),
        ("encoder", "os.kill"),
        ("layer", "torch_geometric.nn.conv.evil"),
    ],
)
def test_a_checkpoint_cannot_import_or_call_what_it_names(evil_dir, kind, target, capsys):
    path = _evil_checkpoint(evil_dir, kind, target)
    for load in (load_model, LearnedPlanner.from_checkpoint):
        with pytest.raises(UnsafeTargetError, match="not loadable"):
            load(path)
    assert "evil_mod" not in sys.modules
    assert not (evil_dir / "IMPORTED").exists() and not (evil_dir / "CALLED").exists()
    assert capsys.readouterr().out == ""  # builtins.print was never called


def test_a_users_module_loads_only_when_named_when_loading(tmp_path, monkeypatch):
    example = ROOT / "examples" / "custom_layer"
    monkeypatch.syspath_prepend(str(example))
    from my_layer import MyLayer  # noqa: F401  (the user's own layer)

    model = D2CoPlan(grid=40, step=8, sensing_range=3, gnn_features=(8, 4), layer=MyLayer)
    path = save_checkpoint(tmp_path / "mine.pt", model, {"world": WORLD.to_dict()})
    with pytest.raises(UnsafeTargetError, match="trusted_modules"):
        load_model(path)
    loaded, _ = load_model(path, trusted_modules=["my_layer"])
    assert type(loaded.gnn[0]).__name__ == "MyLayer"
    sys.modules.pop("my_layer", None)


def test_evaluate_and_the_regime_refuse_a_malicious_checkpoint(evil_dir):
    """Through the command line: python -m puts the working directory (holding evil_mod) first."""
    path = _evil_checkpoint(evil_dir, "layer", "evil_mod.Evil")
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "OMP_NUM_THREADS": "1"}
    commands = [
        ["d2coplan.evaluate", f"planner.checkpoint={path}", "evaluate.n_robots=[4]"],
        ["d2coplan.train", "mapper=dmp", "regime=frozen", f"planner.checkpoint={path}"],
    ]
    for cmd in commands:
        proc = subprocess.run(
            [sys.executable, "-m", *cmd, *TINY_WORLD, f"hydra.run.dir={evil_dir / 'run'}"],
            cwd=evil_dir,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode != 0 and "not loadable" in proc.stderr, proc.stderr[-2000:]
        assert not (evil_dir / "IMPORTED").exists() and not (evil_dir / "CALLED").exists()


def test_the_planner_cache_rebuilds_instead_of_loading_a_malicious_entry(evil_dir):
    from d2coplan.pipeline import cache as reuse

    path = _evil_checkpoint(evil_dir, "layer", "evil_mod.Evil")
    folder = evil_dir / "entry"
    folder.mkdir()
    os.replace(path, folder / reuse.PLANNER_FILE)
    assert reuse._checkpoint_loads(folder) is False
    assert not (evil_dir / "IMPORTED").exists()


def _flip_one_bit(path: Path, at: float = 0.6) -> None:
    data = bytearray(path.read_bytes())
    data[int(len(data) * at)] ^= 0x10
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", ["bit", "truncate", "text", "empty"])
def test_a_damaged_checkpoint_gives_one_clear_error_naming_the_file(tmp_path, damage):
    path = save_checkpoint(tmp_path / "planner.pt", _model(), {"world": WORLD.to_dict()})
    if damage == "bit":
        _flip_one_bit(path)
    elif damage == "truncate":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "text":
        path.write_text("this is not a checkpoint\n")
    else:
        path.write_bytes(b"")
    with pytest.raises(CheckpointError, match=str(path)):
        load_model(path)


def test_a_flipped_bit_in_last_pt_stops_resume(tmp_path):
    from d2coplan.data import generate
    from d2coplan.training import TrainConfig, cross_entropy_loss, fit

    ds = generate(WORLD, 12, 4, seed=1, progress=False)
    tr, va = ds.split("train"), ds.split("val")
    model = _model("full")
    opts = TrainConfig(epochs=2, lr=1e-2, progress=False, logger="none")

    def run(o):
        return fit(model, cross_entropy_loss(model), lambda g: ds.batches(tr, 4, True, g),
                   lambda: ds.batches(va, 4), o, tmp_path)  # fmt: skip

    run(opts)
    _flip_one_bit(tmp_path / "last.pt")
    with pytest.raises(CheckpointError, match="last.pt"):
        run(TrainConfig(epochs=3, lr=1e-2, progress=False, logger="none", resume=True))


def test_a_checkpoint_runs_only_on_the_world_it_was_trained_for(tmp_path):
    full = save_checkpoint(tmp_path / "full.pt", _model("full"), {"world": WORLD.to_dict()})
    crop = save_checkpoint(tmp_path / "crop.pt", _model("crop"), {"world": WORLD.to_dict()})
    for field, value in [("comm_range", 30.0), ("step", 6), ("sensing_range", 2)]:
        other = WorldConfig(**{**WORLD.to_dict(), field: value})
        with pytest.raises(ValueError, match=f"world.{field}"):
            LearnedPlanner.from_checkpoint(crop, other)
    symmetric = WorldConfig(**{**WORLD.to_dict(), "graph_shift": "symmetric"})
    with pytest.raises(ValueError, match="world.graph_shift"):
        LearnedPlanner.from_checkpoint(full, symmetric)
    bigger = WorldConfig(**{**WORLD.to_dict(), "grid": 60})
    with pytest.raises(ValueError, match="world.grid"):
        LearnedPlanner.from_checkpoint(full, bigger)
    # the crop encoder declares the grid free: the same weights run on a bigger world
    planner = LearnedPlanner.from_checkpoint(crop, bigger)
    from d2coplan.world import sample_scenes

    acts = planner(sample_scenes(bigger, 2, 5, torch.Generator().manual_seed(0)))
    assert acts.shape == (2, 5)


# ----------------------------------------------------------------------------- resume honesty
@pytest.fixture(scope="module")
def tiny():
    from d2coplan.data import generate

    ds = generate(WORLD, 16, 4, seed=2, progress=False)
    return ds, ds.split("train"), ds.split("val")


def _fit(tiny, out, context=None, **kw):
    from d2coplan.training import TrainConfig, cross_entropy_loss, fit

    ds, tr, va = tiny
    model = _model("full")
    opts = TrainConfig(**{"lr": 1e-2, "progress": False, "logger": "none", **kw})
    return fit(model, cross_entropy_loss(model), lambda g: ds.batches(tr, 4, True, g),
               lambda: ds.batches(va, 4), opts, out, seed=3, context=context)  # fmt: skip


def test_resume_with_a_new_learning_rate_is_refused_naming_it(tiny, tmp_path):
    _fit(tiny, tmp_path, epochs=2)
    with pytest.raises(ValueError, match=r"cannot resume.*train\.lr: saved 0\.01, now 0\.02"):
        _fit(tiny, tmp_path, epochs=3, lr=2e-2, resume=True)


def test_resume_with_another_world_or_dataset_is_refused(tiny, tmp_path):
    _fit(tiny, tmp_path, epochs=2, context={"world": {"grid": 40}, "data": {"n_scenes": 16}})
    with pytest.raises(ValueError, match=r"cannot resume.*world: saved \{'grid': 40\}"):
        _fit(tiny, tmp_path, epochs=3, resume=True, context={"world": {"grid": 60},
                                                           "data": {"n_scenes": 16}})  # fmt: skip


def test_extending_a_finished_run_stretches_the_schedule_for_real(tiny, tmp_path):
    _fit(tiny, tmp_path, epochs=2)
    longer = _fit(tiny, tmp_path, epochs=4, resume=True)
    lr3 = longer.history[2]["lr"]
    want = 1e-6 + (1e-2 - 1e-6) * (1 + math.cos(math.pi * 2 / 4)) / 2  # cosine of 4 epochs, at 2
    assert lr3 == pytest.approx(want, rel=1e-6)
    assert lr3 > 1e-3  # not the finished schedule's lr_min
    assert longer.history[3]["lr"] < lr3


def test_a_non_finite_loss_stops_training_keeping_the_last_good_epoch(tiny, tmp_path):
    from d2coplan.training import TrainConfig, cross_entropy_loss, fit

    ds, tr, va = tiny
    model = _model("full")
    good = cross_entropy_loss(model)
    calls = {"n": 0}
    n_batches = len(list(ds.batches(tr, 4)))

    def poisoned(batch):
        calls["n"] += 1
        loss, c, t = good(batch)
        return (loss * math.nan if calls["n"] > n_batches + 2 else loss), c, t

    opts = TrainConfig(epochs=3, lr=1e-2, progress=False, logger="none")
    with pytest.raises(FloatingPointError, match="non-finite training loss"):
        fit(model, poisoned, lambda g: ds.batches(tr, 4, True, g), lambda: ds.batches(va, 4),
            opts, tmp_path)  # fmt: skip
    saved = read_checkpoint(tmp_path / "last.pt", "train_state")["state"]
    assert saved["epoch"] == 1
    assert all(torch.isfinite(v).all() for v in saved["model"].values())


def test_the_train_command_refuses_a_missing_checkpoint_and_keeps_a_refused_runs_config(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "1"}
    base = [sys.executable, "-m", "d2coplan.train", *TINY_WORLD, *TINY_TRAIN,
            f"data.cache_dir={tmp_path / 'cache'}", "train.logger=none"]  # fmt: skip
    run = tmp_path / "run"
    proc = subprocess.run([*base, "planner.checkpoint=nope.pt", f"hydra.run.dir={run}"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode != 0 and "planner.checkpoint=nope.pt does not exist" in proc.stderr
    ok = subprocess.run([*base, f"hydra.run.dir={run}"], cwd=ROOT, env=env,
                        capture_output=True, text=True, timeout=300)  # fmt: skip
    assert ok.returncode == 0, ok.stderr[-2000:]
    original = (run / ".hydra" / "config.yaml").read_text()
    again = subprocess.run(
        [*base, "train.resume=true", "world.comm_range=15", f"hydra.run.dir={run}"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert again.returncode != 0 and "cannot resume" in again.stderr
    reason = again.stderr.split("cannot resume", 1)[1]
    assert re.search(r"world\.comm_range: saved 12(\.0)?, now 15(\.0)?", reason), reason[:500]
    assert (run / ".hydra" / "config.yaml").read_text() == original


def test_resume_diffs_the_whole_config_before_any_data_and_keeps_the_hydra_files(tmp_path):
    """issue 24: a changed train.loss, ce_weight or seed was accepted (val loss 0.43 -> 1.68)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "1"}
    run = tmp_path / "run"
    base = [sys.executable, "-m", "d2coplan.train", *TINY_WORLD, *TINY_TRAIN, "train.threads=1",
            "train.logger=none", "train.loss=cross_entropy", f"hydra.run.dir={run}"]  # fmt: skip

    def train(*extra: str) -> subprocess.CompletedProcess:
        return subprocess.run([*base, *extra], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=300)  # fmt: skip

    ok = train(f"data.cache_dir={tmp_path / 'cache'}")
    assert ok.returncode == 0, ok.stderr[-2000:]
    hydra_files = {f: (run / ".hydra" / f).read_bytes() for f in RUN_FILES}
    fresh_cache = tmp_path / "other_cache"  # a refused run must generate nothing here
    for change, named in [
        (["train.loss=regret"], ["train.loss: saved 'cross_entropy', now 'regret'"]),
        (["train.ce_weight=0.5", "seed=3"], ["train.ce_weight: saved 0.2, now 0.5",
                                             "seed: saved 0, now 3"]),
    ]:  # fmt: skip
        bad = train("train.resume=true", f"data.cache_dir={fresh_cache}", *change)
        assert bad.returncode != 0, change
        reason = bad.stderr.split("cannot resume", 1)[1]
        assert all(n in reason for n in named), reason[:1000]
        assert "may change only" in reason
        assert not fresh_cache.exists() or not any(fresh_cache.rglob("*.pt")), "data was made"
        assert {f: (run / ".hydra" / f).read_bytes() for f in RUN_FILES} == hydra_files
    longer = train("train.resume=true", "train.epochs=2", f"data.cache_dir={tmp_path / 'cache'}")
    assert longer.returncode == 0, longer.stderr[-2000:]
    assert json.loads((run / "metrics.json").read_text())["scale"]["epochs_this_run"] == 1


# ----------------------------------------------------------------------------- env actions
def test_env_step_refuses_float_nan_out_of_range_and_missing_actions():
    from d2coplan.envs import CoverageEnv

    env = CoverageEnv(world=WORLD, num_envs=2, n_robots=3)
    for bad, error, match in [
        (torch.full((2, 3), 4.9), TypeError, "integer actions"),
        (torch.full((2, 3), math.nan), TypeError, "integer actions"),
        (torch.full((2, 3), 5, dtype=torch.long), ValueError, r"action 5 is out of range"),
        (torch.full((2, 3), -1, dtype=torch.long), ValueError, r"action -1 is out of range"),
    ]:
        td = env.reset()
        td["agents", "action"] = bad
        with pytest.raises(error, match=match):
            env.step(td)
    td = env.reset()
    with pytest.raises(
        KeyError, match="needs .*agents.*action.*the tensordict has agents/adjacency"
    ):
        env.step(td)
    td = env.reset()
    td["agents", "action"] = torch.full((2, 3), 4, dtype=torch.long)
    assert env.step(td)["next", "agents", "reward"].shape == (2, 3, 1)


def test_a_planner_cache_entry_that_is_a_file_fails_before_training(tmp_path):
    from d2coplan.pipeline import cache as reuse

    calls = []
    (tmp_path / "planner-abc").write_text("not a folder")
    with pytest.raises(NotADirectoryError, match="planner-abc is a file"):
        reuse._entry("planner", "abc", {}, tmp_path, lambda t: calls.append(t) or {}, bool, "x")
    assert calls == []  # nothing was built
    root_file = tmp_path / "root"
    root_file.write_text("")
    with pytest.raises(NotADirectoryError, match="root is a file"):
        reuse._entry("planner", "abc", {}, root_file, lambda t: calls.append(t) or {}, bool, "x")
    assert calls == []
