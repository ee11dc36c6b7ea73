"""Training: the Trainer (best weights, bit-exact resume) and the real ``python -m d2coplan.train``."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose

from conftest import TINY_TRAIN, TINY_WORLD
from d2coplan.configs import register_configs
from d2coplan.data import generate
from d2coplan.nn import read_checkpoint
from d2coplan.training import TrainOptions, cross_entropy_loss, fit
from d2coplan.world import WorldConfig

register_configs()
WORLD = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)
# a few seconds per run: a 40 x 40 world, 30 scenes of 6 robots, 1 epoch, the crop encoder
TINY = [*TINY_WORLD, *TINY_TRAIN]


def _tiny_model():
    from d2coplan.nn import D2CoPlan

    torch.manual_seed(0)
    return D2CoPlan(
        grid=WORLD.grid,
        encoder="full",
        encoder_channels=(2, 2),
        gnn_features=(16, 8),
        step=WORLD.step,
        sensing_range=WORLD.sensing_range,
        dropout=0.3,
        encoder_dropout=0.3,
    )


@pytest.fixture(scope="module")
def tiny_data():
    ds = generate(WORLD, 24, 5, seed=3, progress=False)
    return ds, ds.split("train"), ds.split("val")


def _fit(ds, tr, va, out, epochs=3, resume=False, callbacks=()):
    model = _tiny_model()
    opts = TrainOptions(epochs=epochs, lr=1e-2, resume=resume, progress=False)
    result = fit(
        model,
        cross_entropy_loss(model),
        lambda g: ds.batches(tr, 4, shuffle=True, generator=g),
        lambda: ds.batches(va, 4),
        opts,
        out,
        callbacks=callbacks,
        seed=5,
    )
    return model, result


def _last_weights(out: Path) -> dict:
    return read_checkpoint(out / "last.pt", "train_state")["state"]["model"]


def test_resume_gives_the_same_weights_as_an_uninterrupted_run(tiny_data, tmp_path):
    ds, tr, va = tiny_data
    _, full = _fit(ds, tr, va, tmp_path / "a")

    class Stop(Exception):
        pass

    def stop_after_2(epoch, record):
        if epoch == 2:
            raise Stop

    with pytest.raises(Stop):
        _fit(ds, tr, va, tmp_path / "b", callbacks=[stop_after_2])
    assert read_checkpoint(tmp_path / "b" / "last.pt")["state"]["epoch"] == 2
    _, resumed = _fit(ds, tr, va, tmp_path / "b", resume=True)
    assert resumed.resumed_from == 2 and len(resumed.history) == 3

    wa, wb = _last_weights(tmp_path / "a"), _last_weights(tmp_path / "b")
    assert wa.keys() == wb.keys()
    for k in wa:
        assert torch.equal(wa[k], wb[k]), f"{k} differs after resume"
    assert [h["val_loss"] for h in full.history] == [h["val_loss"] for h in resumed.history]
    assert full.best_val_loss == resumed.best_val_loss
    # and the run without resume really differs from one with another seed (the test can fail)
    model_c = _tiny_model()
    torch.manual_seed(0)
    opts = TrainOptions(epochs=3, lr=1e-2, progress=False)
    fit(
        model_c,
        cross_entropy_loss(model_c),
        lambda g: ds.batches(tr, 4, shuffle=True, generator=g),
        lambda: ds.batches(va, 4),
        opts,
        tmp_path / "c",
        seed=6,
    )
    wc = _last_weights(tmp_path / "c")
    assert any(not torch.equal(wa[k], wc[k]) for k in wa)


def test_fit_keeps_the_best_validation_weights(tiny_data, tmp_path):
    ds, tr, va = tiny_data
    model, result = _fit(ds, tr, va, tmp_path, epochs=3)
    losses = [h["val_loss"] for h in result.history]
    assert result.best_val_loss == min(losses)
    assert result.best_epoch == 1 + losses.index(min(losses))
    best = read_checkpoint(result.best_path, "best")["state"]
    assert best["epoch"] == result.best_epoch
    for k, v in model.state_dict().items():
        assert torch.equal(v, best["model"][k])
    # lr follows the cosine schedule down towards lr_min
    lrs = [h["lr"] for h in result.history]
    assert lrs[0] == pytest.approx(1e-2) and lrs == sorted(lrs, reverse=True)
    assert (tmp_path / "logs" / "scalars" / "val_loss.csv").is_file()


def test_missing_logger_package_errors_clearly(tmp_path):
    import importlib.util

    from d2coplan.training import make_logger

    if importlib.util.find_spec("wandb") is not None:
        pytest.skip("wandb is installed")
    with pytest.raises(ImportError, match="pip install wandb"):
        make_logger("wandb", tmp_path)


def _cmd(module: str, *overrides: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    return subprocess.run(
        [sys.executable, "-m", module, *overrides],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


REQUIRED = {
    "best_val_loss",
    "test_accuracy",
    "coverage_ratio_vs_expert",
    "dg_coverage_ratio_vs_expert",
    "random_coverage_ratio_vs_expert",
    "wall_time_s",
    "scale",
}


def test_train_command_writes_metrics(tmp_path):
    run = tmp_path / "run"
    proc = _cmd(
        "d2coplan.train",
        *TINY,
        f"data.cache_dir={tmp_path / 'cache'}",
        f"hydra.run.dir={run}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((run / "metrics.json").read_text())
    assert set(metrics) >= REQUIRED
    assert math.isfinite(metrics["best_val_loss"]) and 0 < metrics["best_val_loss"] < 5
    assert 0 <= metrics["test_accuracy"] <= 1
    for k in ("coverage_ratio_vs_expert", "dg_coverage_ratio_vs_expert"):
        assert 0.3 < metrics[k] < 1.2, (k, metrics[k])
    assert 0.3 < metrics["random_coverage_ratio_vs_expert"] < metrics["dg_coverage_ratio_vs_expert"]
    assert metrics["scale"]["n_scenes"] == 30 and metrics["scale"]["n_robots"] == 6
    assert "coverage / Expert" in proc.stdout  # the result table
    from d2coplan.nn import load_model

    model, extra = load_model(metrics["checkpoint"])
    assert extra["world"]["grid"] == 40 and model.grid == 40
    assert (run / "best.pt").is_file() and (run / "last.pt").is_file()
    # the cache lives where data.cache_dir says, not in Hydra's run dir
    assert list((tmp_path / "cache").glob("*.pt"))


def test_optuna_multirun_writes_one_dir_per_job_and_optimises_the_return(tmp_path):
    import yaml

    sweep = tmp_path / "sweep"
    proc = _cmd(
        "d2coplan.train",
        "--multirun",
        "hydra/sweeper=optuna_val",
        "hydra.sweeper.n_trials=2",
        "hydra.sweeper.sampler.seed=0",
        *TINY,
        f"data.cache_dir={tmp_path / 'cache'}",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    dirs = sorted(p for p in sweep.iterdir() if p.is_dir() and (p / "metrics.json").is_file())
    assert [d.name for d in dirs] == ["0", "1"]
    losses = []
    for d in dirs:
        metrics = json.loads((d / "metrics.json").read_text())
        assert set(metrics) >= REQUIRED
        losses.append(metrics["best_val_loss"])
    best = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert best["best_value"] == pytest.approx(min(losses))


def test_bad_planner_name_errors_listing_the_planners(hydra_conf, tmp_path):
    from d2coplan.hydra_config import check_planner, load

    run = load(compose("config", overrides=["planner.name=gnnn", *TINY]))
    with pytest.raises(ValueError, match=r"unknown planner 'gnnn'; allowed: \['d2coplan', 'dg'"):
        check_planner(run, learned=True)
    run = load(compose("config", overrides=["planner=expert", *TINY[:2]]))
    with pytest.raises(ValueError, match="needs planner=d2coplan"):
        check_planner(run, learned=True)


def test_train_prints_and_stores_a_closed_loop_line(tmp_path, one_thread):
    """The line in metrics.json equals the closed-loop experiment on the same seeded episodes,
    and everything else the run writes is what a run without the line writes."""
    from omegaconf import OmegaConf

    from d2coplan.experiments.closed_loop import TRAIN_SEED, run

    common = [*TINY, f"data.cache_dir={tmp_path / 'cache'}"]
    off = _cmd("d2coplan.train", *common, "train.closed_loop_episodes=0",
               f"hydra.run.dir={tmp_path / 'off'}", cwd=tmp_path)  # fmt: skip
    on = _cmd("d2coplan.train", *common, "train.closed_loop_episodes=5",
              "train.closed_loop_steps=4", f"hydra.run.dir={tmp_path / 'on'}", cwd=tmp_path)  # fmt: skip
    assert off.returncode == 0 and on.returncode == 0, (off.stderr[-2000:], on.stderr[-2000:])
    m_off = json.loads((tmp_path / "off" / "metrics.json").read_text())
    m = json.loads((tmp_path / "on" / "metrics.json").read_text())
    line = m["closed_loop"]
    assert "closed_loop" not in m_off and "closed loop" not in off.stdout
    assert set(line) >= {"episodes", "steps", "n_robots", "d2coplan", "dg", "expert",
                         "d2coplan_minus_dg"}  # fmt: skip
    assert (line["episodes"], line["steps"], line["n_robots"]) == (5, 4, 6)
    assert set(line["d2coplan_minus_dg"]) >= {"mean", "low", "high"}
    assert "closed loop (5 episodes, static, T = 4, 6 robots)" in on.stdout
    # the one-step numbers (and all else but times and paths) bit for bit
    volatile = {"wall_time_s", "data_time_s", "train_time_s", "cpu_time_s", "checkpoint",
                "dataset_cache_hit"}  # fmt: skip
    same = {k: v for k, v in m.items() if k not in volatile | {"closed_loop"}}
    assert same == {k: v for k, v in m_off.items() if k not in volatile}
    # an independent recomputation: the closed-loop experiment on the run's planner.pt
    cfg = OmegaConf.create(
        {
            "world": WORLD.to_dict(),
            "planner": {"checkpoint": m["checkpoint"]},
            "evaluate": {
                "planners": ["dg", "expert", "imitation"],
                "episodes": 5,
                "n_robots": [6],
                "steps": [4],
                "moving": [False],
                "covered_once": [False],
                "settings": [],
                "seed": TRAIN_SEED,
            },
        }
    )
    res = run(cfg, tmp_path / "bench")["results"][0]
    assert line["d2coplan"] == res["ratio"]["imitation"] and line["dg"] == res["ratio"]["dg"]
    assert line["expert"] == pytest.approx(100.0)
    diff = res["diff"]["dg"]
    assert line["d2coplan_minus_dg"] == {k: diff[k] for k in ("mean", "low", "high", "n")}
    assert line["coverage"]["d2coplan"] == res["mean"]["imitation"]


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"closed_loop_episodes": 1}, r"train\.closed_loop_episodes=1 is out of range; allowed: 0"),
        (
            {"closed_loop_episodes": -2},
            r"train\.closed_loop_episodes=-2 is out of range; allowed: >= 0",
        ),
        ({"closed_loop_steps": 0}, r"train\.closed_loop_steps=0 is out of range; allowed: >= 1"),
    ],
)
def test_closed_loop_line_options_are_checked(kw, match):
    from d2coplan.training import TrainConfig

    with pytest.raises(ValueError, match=match):
        TrainConfig(**kw)


def test_the_default_recipe_at_a_tiny_scale_beats_random_in_closed_loop(tmp_path, one_thread):
    """The default recipe (fresh Expert-labelled scenes, the regret loss, the default planner and
    data settings) on a tiny world: its team covers more than Random on the same seeded
    episodes, interval above 0 (the run's closed-loop line)."""
    out = tmp_path / "run"
    res = _cmd("d2coplan.train", *TINY_WORLD, "data.n_scenes=40", "data.n_robots=6",
               "data.fresh_per_epoch=120", "data.chunk=60", "train.epochs=3",
               "train.progress=false", "train.closed_loop_episodes=12", "train.closed_loop_steps=5",
               f"data.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={out}", cwd=tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    line = json.loads((out / "metrics.json").read_text())["closed_loop"]
    assert line["d2coplan_minus_random"]["low"] > 0, line
    assert line["d2coplan"] > line["random"]
