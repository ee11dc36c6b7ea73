"""Training regimes: which parameters learn from which loss, and the design card's command."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from d2coplan.data.moving import generate_moving
from d2coplan.mappers import DMPMapperConfig
from d2coplan.nn import D2CoPlan, read_checkpoint
from d2coplan.nn.dmp import DMP, DMPPlanner
from d2coplan.regimes import (
    REGIMES,
    MovingDataConfig,
    RegimeContext,
    chain_action_loss,
    map_loss,
    pretrain_planner,
    run_context,
    truth_action_loss,
)
from d2coplan.regimes.histories import generate_closed_loop
from d2coplan.training import TrainConfig
from d2coplan.world import WorldConfig

CFG = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0, moving=True)
N_ROBOTS = 4


@pytest.fixture(scope="module")
def data():
    return generate_moving(CFG, 10, N_ROBOTS, seed=0, chunk=10, progress=False)


@pytest.fixture(scope="module")
def closed_loop_data():
    """regime.data.source=closed_loop at a tiny scale: 10 states of Expert-driven episodes."""
    return generate_closed_loop(CFG, 10, N_ROBOTS, seed=0, chunk=10, steps=5, progress=False)


def _planner() -> D2CoPlan:
    return D2CoPlan(grid=40, gnn_features=(16, 8), step=8, sensing_range=3)


def _ctx(data, tmp_path: Path, name: str, **kw) -> RegimeContext:
    stage = TrainConfig(epochs=2, batch_size=3, lr=1e-2)
    cls = REGIMES[name].config
    stages = {
        f: stage for f in ("pretrain", "map_train", "action_train") if f in cls.__dataclass_fields__
    }
    opts = cls(data=MovingDataConfig(n_scenes=10, n_robots=N_ROBOTS), eval_batch_size=4, **stages)
    return RegimeContext(
        world=CFG,
        data=data,
        options=opts,
        dmp_options=DMPMapperConfig(),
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
    trained = REGIMES["frozen"].build(ctx)
    assert trained.planner is planner
    after = planner.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before), "frozen planner changed"
    assert all(p.grad is None and not p.requires_grad for p in planner.parameters())
    assert not planner.training
    changed = [not torch.equal(dmp_init[k], v) for k, v in trained.dmp.state_dict().items()]
    assert all(changed), "every DMP tensor learns in the frozen regime"


def test_frozen_pretrains_when_no_checkpoint(data, tmp_path: Path) -> None:
    ctx = _ctx(data, tmp_path, "frozen")
    trained = REGIMES["frozen"].build(ctx)
    assert {"pretrain", "action_train"} <= set(ctx.stages)
    assert not any(p.requires_grad for p in trained.planner.parameters())


def test_joint_trains_both_and_gradient_reaches_first_dmp_layer(data, tmp_path: Path) -> None:
    ctx = _ctx(data, tmp_path, "joint")
    torch.manual_seed(ctx.seed)
    planner_init = _state(_planner())
    dmp_init = _fresh_dmp(ctx)
    trained = REGIMES["joint"].build(ctx)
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
    """A NaN map predictor stops its own stage with an error and never touches the planner."""
    ref_ctx = _ctx(data, tmp_path / "ref", "separate")
    planner = pretrain_planner(ref_ctx)
    reference = _state(planner)

    def nan_forward(self, x, pos=None):
        return torch.full((x.shape[0], 2, *x.shape[2:]), math.nan) + 0 * self.net[0].bias.sum()

    monkeypatch.setattr(DMP, "forward", nan_forward)
    ctx = _ctx(data, tmp_path / "nan", "separate", pretrained_planner=planner)
    with pytest.raises(FloatingPointError, match="non-finite training loss"):
        REGIMES["separate"].build(ctx)
    after = planner.state_dict()
    assert all(torch.equal(reference[k], after[k]) for k in reference)
    assert all(torch.isfinite(v).all() for v in after.values())


@pytest.mark.parametrize("source", ["static", "closed_loop"])
@pytest.mark.parametrize("name", sorted(REGIMES))
def test_regime_changes_only_its_learnable_set(
    data, closed_loop_data, tmp_path: Path, name: str, source: str
) -> None:
    """Given a pre-trained planner, a regime that reuses it leaves it bit for bit; every DMP tensor
    learns; a regime that trains its own planner returns a different one (static episodes and
    closed-loop histories alike)."""
    data = closed_loop_data if source == "closed_loop" else data
    if source == "closed_loop":  # the robots moved during the histories the DMP trains on
        assert (data.past[:, :, 0] != data.past[:, :, -1]).any()
    torch.manual_seed(3)
    given = _planner()
    before = _state(given)
    ctx = _ctx(data, tmp_path, name, pretrained_planner=given)
    dmp_init = _fresh_dmp(ctx)
    trained = REGIMES[name].build(ctx)
    if REGIMES[name].uses_pretrained_planner:
        assert trained.planner is given
        assert all(torch.equal(before[k], v) for k, v in given.state_dict().items())
    else:
        assert trained.planner is not given
    assert all(not torch.equal(dmp_init[k], v) for k, v in trained.dmp.state_dict().items())


@pytest.mark.parametrize("name", sorted(REGIMES))
def test_regime_gradient_reaches_every_learnable_parameter(data, name: str, tmp_path: Path) -> None:
    """Each stage's loss puts a nonzero gradient on every parameter that stage trains."""
    ctx = _ctx(data, tmp_path, name)
    batch = next(data.batches(torch.arange(4), 4))
    planner, dmp = _planner(), ctx.make_dmp()
    stage_losses = {
        "pretrain": (truth_action_loss(planner), [planner]),
        "map_train": (map_loss(dmp, (1.0, 10.0)), [dmp]),
    }
    chain = DMPPlanner(dmp, planner)
    learn_planner = not REGIMES[name].uses_pretrained_planner
    stage_losses["action_train"] = (
        chain_action_loss(chain),
        [dmp, planner] if learn_planner else [dmp],
    )
    for stage in ctx.options.stages():
        loss_fn, modules = stage_losses[stage]
        chain.zero_grad(set_to_none=True)
        loss_fn(batch)[0].backward()
        for m in modules:
            for pname, p in m.named_parameters():
                assert p.grad is not None and p.grad.abs().sum() > 0, (stage, pname)


def test_run_context_writes_metrics(data, tmp_path: Path) -> None:
    ctx = _ctx(data, tmp_path, "separate")
    ctx.options.pretrain = ctx.options.map_train = TrainConfig(epochs=1, batch_size=6)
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


def test_regime_yamls_compose_typed_and_typos_fail(hydra_conf) -> None:
    from hydra import compose
    from hydra.errors import ConfigCompositionException
    from omegaconf import OmegaConf

    for name, entry in REGIMES.items():
        cfg = compose("config", overrides=[f"regime={name}", "data.cache_dir=null"])
        regime = OmegaConf.to_object(cfg.regime)
        assert isinstance(regime, entry.config) and regime.name == name
        assert set(regime.stages()) and all(
            isinstance(v, TrainConfig) for v in regime.stages().values()
        )
    with pytest.raises(ConfigCompositionException, match="epocs"):
        compose("config", overrides=["regime=frozen", "regime.action_train.epocs=3"])
    with pytest.raises(ConfigCompositionException, match="lr"):
        compose("config", overrides=["regime=frozen", "regime.action_train.lr=abc"])


def test_regime_registry_equals_its_yaml_folder() -> None:
    from d2coplan.configs import config_dir

    assert {p.stem for p in (config_dir() / "regime").glob("*.yaml")} == set(REGIMES)


def _design_card(tmp_path: Path, run_dir: Path, *extra: str) -> tuple[dict, str]:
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
        "data.n_scenes=30",  # the static planner that pretrain_source=static trains (tiny)
        "data.fresh_per_epoch=null",
        "data.rollout_fraction=0",
        "train.epochs=1",
        "train.batch_size=8",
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
        *extra,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((run_dir / "metrics.json").read_text()), proc.stdout


@pytest.mark.slow
def test_design_card_command_writes_metrics(tmp_path: Path) -> None:
    metrics, stdout = _design_card(tmp_path, tmp_path / "run")
    assert metrics["regime"] == "frozen"
    assert {"coverage_dmp_d2coplan", "ratio_dmp_dg", "map_iou"} <= set(metrics)
    assert (tmp_path / "cache").is_dir()
    # the printed table carries the regime's headline numbers, not only the validation loss
    assert "| DMP + D2CoPlan / Oracle + Expert |" in stdout
    assert "| map IoU (test) |" in stdout
    # by default the frozen planner is the static run's planner, trained once into the cache
    first = metrics["pretrained_planner"]
    assert first["source"] == "static" and first["reused"] is False
    assert "pretrain" not in metrics["stages"] and metrics["planner_pretrained_elsewhere"]
    (key_dir,) = (tmp_path / "cache" / "planners").iterdir()
    assert key_dir.name.startswith(first["key"]) or first["key"] in key_dir.name
    again, _ = _design_card(tmp_path, tmp_path / "run2")
    assert again["pretrained_planner"] == {**first, "reused": True}
    assert again["coverage_dmp_d2coplan"] == metrics["coverage_dmp_d2coplan"]  # same planner
    # pretrain_source=episodes: the regime pre-trains on its episodes (the previous behaviour)
    own, _ = _design_card(tmp_path, tmp_path / "run3", "regime.pretrain_source=episodes")
    assert own["pretrained_planner"] == {"source": "episodes"}
    assert "pretrain" in own["stages"] and not own["planner_pretrained_elsewhere"]


def test_bad_pretrain_source_is_refused_naming_the_value() -> None:
    from d2coplan.regimes.frozen import FrozenConfig

    with pytest.raises(ValueError, match=r"regime.pretrain_source='cache' is unknown; allowed"):
        FrozenConfig(pretrain_source="cache")


def test_experiment_config_composes(hydra_conf) -> None:
    from hydra import compose

    from d2coplan.experiments.dmp import regime_config
    from d2coplan.hydra_config import load

    cfg = compose("config", overrides=["experiment=dmp", "data.cache_dir=/tmp/x"])
    assert cfg.evaluate.kind == "dmp" and cfg.mapper.name == "dmp"
    config = load(cfg)
    opts = config.evaluate
    assert opts.regimes == ["separate", "joint", "frozen"]
    for name in opts.regimes:
        r = regime_config(config, name, opts)
        assert isinstance(r, REGIMES[name].config)
        assert r.name == name and r.data.cache_dir == "/tmp/x"


def test_the_regimes_static_planner_trains_without_dagger_states() -> None:
    """``regime.static_data`` sets data fields for the static planner only (no DAgger states by
    default in separate and frozen), and unknown fields are refused naming them."""
    from d2coplan.hydra_config import compose_config
    from d2coplan.pipeline.regime import static_data

    for name in ("frozen", "separate"):
        cfg = compose_config(["planner=gnn", "mapper=dmp", f"regime={name}"])
        assert cfg.data.rollout_fraction == 0.5  # the run's own data: the DAgger default
        data = static_data(cfg.data, cfg.regime.static_data)
        assert data.rollout_fraction == 0.0
        assert dataclasses.replace(data, rollout_fraction=0.5) == cfg.data  # nothing else changes
    with pytest.raises(ValueError, match=r"regime.static_data has unknown fields \['epochs'\]"):
        static_data(cfg.data, {"epochs": 3})


def test_frozen_restarts_keep_the_lowest_validation_loss(data, tmp_path: Path) -> None:
    """restarts=3 trains three DMP initialisations (seeds seed + 1 + r) and keeps the one whose
    best validation loss is lowest: its weights are that restart's best.pt, its record the stage's;
    restart 0 is the restarts=1 run bit for bit."""
    one = _ctx(data, tmp_path / "one", "frozen")
    planner = pretrain_planner(one)
    one.pretrained_planner = planner
    single = REGIMES["frozen"].build(one)
    ctx = _ctx(data, tmp_path / "three", "frozen")
    ctx.options = dataclasses.replace(ctx.options, restarts=3)
    ctx.pretrained_planner = planner
    kept = REGIMES["frozen"].build(ctx)
    losses = [ctx.stages[f"action_train_restart{r}"]["best_val_loss"] for r in range(3)]
    r = min(range(3), key=lambda i: losses[i])
    assert ctx.stages["action_train"]["restart"] == r
    assert ctx.stages["action_train"]["best_val_loss"] == min(losses)
    assert len(set(losses)) > 1  # the initialisations differ
    assert losses[0] == one.stages["action_train"]["best_val_loss"]
    best = read_checkpoint(tmp_path / "three" / f"action_train_restart{r}" / "best.pt", "best")
    model = best["state"]["model"]
    state = kept.dmp.state_dict()
    assert all(torch.equal(v, model[f"dmp.{k}"]) for k, v in state.items())
    first = read_checkpoint(tmp_path / "three" / "action_train_restart0" / "best.pt", "best")
    alone = single.dmp.state_dict()
    assert all(torch.equal(alone[k], first["state"]["model"][f"dmp.{k}"]) for k in alone)
    with pytest.raises(ValueError, match=r"regime.restarts=0 is out of range"):
        dataclasses.replace(ctx.options, restarts=0)


def test_frozen_restart_pick_by_episodes_keeps_the_chain_covering_most(data, tmp_path) -> None:
    """restart_pick=episodes scores each restart's chain with the context's score_chain on the
    regime's world, team size and pick_* episodes, and keeps the highest score: that restart's
    best.pt, whose chain covers exactly its recorded score when scored again. (At this scale the
    three chains cover alike, so a bonus per restart, 0 / 1000 / 500, makes restart 1 the best.)"""
    from d2coplan.experiments.dmp import chain_coverage

    calls = []

    def score(world, planner, dmp, *args):
        calls.append((world, args))
        return chain_coverage(world, planner, dmp, *args) + (0.0, 1000.0, 500.0)[len(calls) - 1]

    one = _ctx(data, tmp_path / "one", "frozen")
    planner = pretrain_planner(one)
    ctx = _ctx(data, tmp_path / "three", "frozen", score_chain=score)
    ctx.options = dataclasses.replace(
        ctx.options, restarts=3, restart_pick="episodes", pick_episodes=3, pick_steps=4, pick_seed=5
    )
    ctx.pretrained_planner = planner
    kept = REGIMES["frozen"].build(ctx)
    stage = ctx.stages["action_train"]
    scores = stage["pick_coverage"]
    assert len(scores) == 3 and stage["restart_pick"] == "episodes"
    assert calls == [(ctx.world, (N_ROBOTS, 4, 3, 5))] * 3
    r = 1
    assert stage["restart"] == r and scores[1] > max(scores[0], scores[2])
    best = read_checkpoint(tmp_path / "three" / f"action_train_restart{r}" / "best.pt", "best")
    model = best["state"]["model"]
    assert all(torch.equal(v, model[f"dmp.{k}"]) for k, v in kept.dmp.state_dict().items())
    assert chain_coverage(ctx.world, planner, kept.dmp, N_ROBOTS, 4, 3, 5) == scores[r] - 1000
    assert scores[0] > 0


def test_frozen_restart_pick_by_episodes_refuses_a_context_without_a_scorer(data, tmp_path) -> None:
    """Without score_chain the regime refuses before training anything; a bad pick is named."""
    ctx = _ctx(data, tmp_path / "none", "frozen")
    ctx.options = dataclasses.replace(ctx.options, restarts=2, restart_pick="episodes")
    ctx.pretrained_planner = _planner()
    with pytest.raises(ValueError, match="restart_pick=episodes with regime.restarts=2 needs"):
        REGIMES["frozen"].build(ctx)
    assert not (tmp_path / "none").exists()  # nothing trained
    with pytest.raises(ValueError, match=r"restart_pick='best' is unknown; allowed: \['val_loss'"):
        dataclasses.replace(ctx.options, restart_pick="best")
    with pytest.raises(ValueError, match=r"regime.pick_episodes=0 is out of range"):
        dataclasses.replace(ctx.options, pick_episodes=0)


def test_dg_threshold_is_the_best_on_validation_episodes(data, tmp_path: Path) -> None:
    """With regime.dg_thresholds, DMP + DG's threshold is the listed value under which DG on the
    DMP's belief covers the most validation targets (brute force over the list), and the test
    score uses it; a value outside [0, 1) is refused, named."""
    from d2coplan.mappers import DMPMapper, MappedPlanner
    from d2coplan.planners import make_planner
    from d2coplan.regimes.scoring import dg_threshold, score
    from d2coplan.world import coverage

    ctx = _ctx(data, tmp_path, "frozen")
    trained = REGIMES["frozen"].build(ctx)
    grid = [0.05, 0.2, 0.35, 0.5, 0.65]
    ctx.options = dataclasses.replace(ctx.options, dg_thresholds=grid)
    index = ctx.split("val", None)
    ep = ctx.data.episodes(index)

    def val_cov(t: float) -> float:
        m = MappedPlanner(DMPMapper(trained.dmp, CFG, t), make_planner("dg", CFG), CFG, 4)
        return float(coverage(CFG, ep.next_scenes, m(ep)).double().sum())

    covs = [val_cov(t) for t in grid]
    chosen = dg_threshold(ctx, trained.dmp)
    assert chosen == grid[max(range(len(grid)), key=lambda i: (covs[i], -i))]
    metrics, _ = score(ctx, trained)
    assert metrics["dg_threshold"] == chosen
    with pytest.raises(ValueError, match=r"regime.dg_thresholds holds 1.0, out of range"):
        dataclasses.replace(ctx.options, dg_thresholds=[0.3, 1.0])
