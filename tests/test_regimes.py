"""Training regimes: which parameters learn from which loss, and the design card's command."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from d2coplan.configs import config_dir
from d2coplan.data.moving import generate_moving
from d2coplan.nn import D2CoPlan
from d2coplan.nn.dmp import DMP, DMPPlanner
from d2coplan.regimes import (
    DMPOptions,
    MovingDataOptions,
    RegimeContext,
    RegimeOptions,
    StageOptions,
    chain_action_loss,
    frozen,
    joint,
    pretrain_planner,
    regime_options,
    run_context,
    separate,
)
from d2coplan.world import WorldConfig

CFG = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0, moving=True)
N_ROBOTS = 4


@pytest.fixture(scope="module")
def data():
    return generate_moving(CFG, 10, N_ROBOTS, seed=0, chunk=10, progress=False)


def _planner() -> D2CoPlan:
    return D2CoPlan(grid=40, gnn_features=(16, 8), step=8, sensing_range=3)


def _ctx(data, tmp_path: Path, name: str, **kw) -> RegimeContext:
    stage = StageOptions(epochs=2, batch_size=3, lr=1e-2)
    opts = RegimeOptions(
        name=name,
        data=MovingDataOptions(n_scenes=10, n_robots=N_ROBOTS),
        pretrain=stage,
        map_train=stage,
        action_train=stage,
        eval_batch_size=4,
    )
    return RegimeContext(
        world=CFG,
        data=data,
        options=opts,
        dmp_options=DMPOptions(),
        make_planner=_planner,
        output_dir=tmp_path,
        logger="none",
        **kw,
    )


def _state(m: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in m.state_dict().items()}


def _fresh_dmp(ctx: RegimeContext) -> dict[str, torch.Tensor]:
    torch.manual_seed(ctx.seed + 1)  # how the regimes seed the DMP's initialisation
    return _state(ctx.make_dmp())


def test_frozen_planner_bit_for_bit_and_no_gradient(data, tmp_path: Path) -> None:
    ctx = _ctx(data, tmp_path, "frozen")
    planner = pretrain_planner(ctx)
    before = _state(planner)
    ctx.pretrained_planner = planner
    dmp_init = _fresh_dmp(ctx)
    trained = frozen(ctx)
    assert trained.planner is planner
    after = planner.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before), "frozen planner changed"
    assert all(p.grad is None and not p.requires_grad for p in planner.parameters())
    assert not planner.training
    changed = [not torch.equal(dmp_init[k], v) for k, v in trained.dmp.state_dict().items()]
    assert all(changed), "every DMP tensor learns in the frozen regime"


def test_frozen_pretrains_when_no_checkpoint(data, tmp_path: Path) -> None:
    ctx = _ctx(data, tmp_path, "frozen")
    trained = frozen(ctx)
    assert {"pretrain", "action_train"} <= set(ctx.stages)
    assert not any(p.requires_grad for p in trained.planner.parameters())


def test_joint_trains_both_and_gradient_reaches_first_dmp_layer(data, tmp_path: Path) -> None:
    ctx = _ctx(data, tmp_path, "joint")
    torch.manual_seed(ctx.seed)
    planner_init = _state(_planner())
    dmp_init = _fresh_dmp(ctx)
    trained = joint(ctx)
    assert set(ctx.stages) == {"action_train"}
    p_after, d_after = trained.planner.state_dict(), trained.dmp.state_dict()
    assert any(not torch.equal(planner_init[k], p_after[k]) for k in planner_init)
    assert all(not torch.equal(dmp_init[k], d_after[k]) for k in dmp_init)
    # the action loss alone puts a non-zero gradient on the DMP's first conv
    chain = DMPPlanner(ctx.make_dmp(), _planner())
    batch = next(data.batches(torch.arange(3), 3))
    loss, _, _ = chain_action_loss(chain)(batch)
    loss.backward()
    first = chain.dmp.net[0].weight.grad
    assert first is not None and first.abs().sum() > 0


def test_separate_planner_ignores_a_nan_dmp(data, tmp_path: Path, monkeypatch) -> None:
    ref_ctx = _ctx(data, tmp_path / "ref", "separate")
    reference = _state(pretrain_planner(ref_ctx))

    def nan_forward(self, x, pos=None):
        return torch.full((x.shape[0], 2, *x.shape[2:]), math.nan) + 0 * self.net[0].bias.sum()

    monkeypatch.setattr(DMP, "forward", nan_forward)
    ctx = _ctx(data, tmp_path / "nan", "separate")
    trained = separate(ctx)
    assert math.isnan(ctx.stages["map_train"]["best_val_loss"])  # the DMP really was NaN
    after = trained.planner.state_dict()
    assert all(torch.equal(reference[k], after[k]) for k in reference)
    assert all(torch.isfinite(v).all() for v in after.values())


def test_run_context_writes_metrics(data, tmp_path: Path) -> None:
    ctx = _ctx(data, tmp_path, "separate")
    ctx.options.pretrain = ctx.options.map_train = StageOptions(epochs=1, batch_size=6)
    metrics, _, per = run_context(ctx)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    for key in (
        "coverage_oracle_expert",
        "coverage_dmp_dg",
        "coverage_dmp_d2coplan",
        "ratio_dmp_dg",
        "ratio_dmp_d2coplan",
        "map_weighted_ce",
        "map_iou",
    ):
        assert key in on_disk and on_disk[key] == pytest.approx(metrics[key])
    assert len(per["oracle_expert"]) == len(data.split("test"))
    # Oracle + Expert is the Expert on the truth, i.e. the stored labels' coverage
    from d2coplan.world import coverage

    idx = data.split("test")
    want = coverage(CFG, data.episodes(idx).next_scenes, data.actions(idx)).double().mean()
    assert metrics["coverage_oracle_expert"] == pytest.approx(float(want))
    assert (tmp_path / "dmp.pt").is_file() and (tmp_path / "planner.pt").is_file()


def test_regime_yamls_parse_and_typos_fail() -> None:
    for name in ("separate", "joint", "frozen"):
        node = OmegaConf.load(config_dir() / "regime" / f"{name}.yaml")
        node.data.cache_dir = None
        assert regime_options(node).name == name
    bad = OmegaConf.load(config_dir() / "regime" / "frozen.yaml")
    bad.data.cache_dir = None
    bad.action_train.epocs = 3
    with pytest.raises(ValueError, match="regime.action_train.epocs"):
        regime_options(bad)


@pytest.mark.slow
def test_design_card_command_writes_metrics(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "d2coplan.train",
        "planner=gnn",
        "mapper=dmp",
        "regime=frozen",
        "world.grid=40",
        "world.step=8",
        "world.sensing_range=3",
        "world.comm_range=10.0",
        "planner.gnn.features=[16,8]",
        "regime.data.n_scenes=10",
        f"regime.data.n_robots={N_ROBOTS}",
        "regime.pretrain.epochs=1",
        "regime.pretrain.batch_size=6",
        "regime.action_train.epochs=1",
        "regime.action_train.batch_size=6",
        f"data.cache_dir={tmp_path / 'cache'}",
        "train.logger=none",
        "train.progress=false",
        f"hydra.run.dir={run_dir}",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["regime"] == "frozen"
    assert {"coverage_dmp_d2coplan", "ratio_dmp_dg", "map_iou"} <= set(metrics)
    assert (tmp_path / "cache").is_dir()
    # the printed table carries the regime's headline numbers, not only the validation loss
    assert "| DMP + D2CoPlan / Oracle + Expert |" in proc.stdout
    assert "| map IoU (test) |" in proc.stdout


def test_experiment_config_composes() -> None:
    from hydra import compose, initialize_config_dir

    from d2coplan.configs import register_configs
    from d2coplan.experiments.dmp import _options, regime_cfg

    register_configs()
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        cfg = compose("config", overrides=["experiment=dmp", "data.cache_dir=/tmp/x"])
    assert cfg.evaluate.kind == "dmp" and cfg.mapper.name == "dmp"
    opts = _options(cfg.evaluate)
    assert opts.regimes == ["separate", "joint", "frozen"]
    for name in opts.regimes:
        r = regime_options(regime_cfg(cfg, name, opts).regime)
        assert r.name == name and r.data.cache_dir == "/tmp/x"
