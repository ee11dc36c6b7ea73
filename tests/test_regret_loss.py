"""The Expert's per-action gains and the regret loss built on them (``train.loss=regret``)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from d2coplan.data import generate
from d2coplan.pipeline import fresh_batches
from d2coplan.planners import Expert
from d2coplan.planners.reference import coverage_ref, expert_gains_ref
from d2coplan.training import TrainConfig, expected_regret, planner_loss, regret_loss
from d2coplan.world import WorldConfig, coverage, sample_scenes

WORLD = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)


def _scenes(n_scenes: int = 12, n_robots: int = 6, seed: int = 0, config: WorldConfig = WORLD):
    return sample_scenes(config, n_scenes, n_robots, torch.Generator().manual_seed(seed))


def test_batched_gains_equal_the_loop_experts_gains_at_every_turn() -> None:
    for seed, n in ((0, 6), (1, 12), (2, 3)):
        scenes = _scenes(10, n, seed)
        acts, gains = Expert(WORLD, engine="sequential").with_gains(scenes)
        assert torch.equal(acts, Expert(WORLD)(scenes))
        assert torch.equal(gains, expert_gains_ref(WORLD, scenes)), seed


def test_gains_of_the_chosen_actions_add_up_to_the_experts_coverage() -> None:
    # telescoping: each pick adds exactly its marginal gain to the covered targets
    moving = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0, density=0.4)
    scenes = _scenes(16, 8, 3, moving)
    acts, gains = Expert(moving, engine="sequential").with_gains(scenes)
    chosen = gains.gather(2, acts[..., None]).squeeze(-1).sum(1)
    cov = coverage(moving, scenes, acts)
    assert torch.equal(chosen.long(), cov.long())
    t, r = scenes.targets[0].numpy(), scenes.robots[0].numpy()
    assert int(chosen[0]) == coverage_ref(moving, t, r, acts[0].tolist())
    # the label is always a best action of its turn: zero regret for the Expert
    assert torch.equal(gains.gather(2, acts[..., None]).squeeze(-1), gains.max(2).values)


def test_generated_and_cached_datasets_carry_the_same_gains() -> None:
    fresh = generate(WORLD, 20, 5, seed=0, chunk=7, progress=False, gains=True)
    plain = generate(WORLD, 20, 5, seed=0, chunk=7, progress=False)
    assert plain.gains is None and torch.equal(fresh.labels, plain.labels)
    assert torch.equal(plain.with_gains().gains, fresh.gains)
    b = fresh.batch(torch.tensor([3, 0]))
    assert b.gain.shape == (10, 5) and torch.equal(b.gain[:5], fresh.gains[3].float())
    relabelled = plain.__class__(plain.config, plain.targets, plain.robots, plain.labels.flip(0))
    with pytest.raises(ValueError, match="not the Expert's"):
        relabelled.with_gains()


def test_fresh_batches_carry_gains_only_when_asked() -> None:
    data = SimpleNamespace(fresh_per_epoch=8, chunk=4, n_robots=4, seed=0)
    g = torch.Generator().manual_seed(0)
    with_g = list(fresh_batches(WORLD, data, 4, gains=True)(g))
    g = torch.Generator().manual_seed(0)
    without = list(fresh_batches(WORLD, data, 4)(g))
    assert all(getattr(b, "gain", None) is None for b in without)
    for a, b in zip(with_g, without, strict=True):
        assert torch.equal(a.y, b.y)
        assert torch.equal(a.gain.gather(1, a.y[:, None]).squeeze(1), a.gain.max(1).values)


def test_expected_regret_is_zero_on_ties_and_grows_with_the_mass_on_worse_actions() -> None:
    gain = torch.tensor([[4.0, 4.0, 0.0, 1.0, 2.0]])
    on_ties = torch.tensor([[9.0, 9.0, -9.0, -9.0, -9.0]])
    assert float(expected_regret(on_ties, gain)) == pytest.approx(0.0, abs=1e-6)
    worse = torch.tensor([[0.0, 0.0, 0.0, 0.0, 5.0]])
    worst = torch.tensor([[0.0, 0.0, 5.0, 0.0, 0.0]])
    assert 0 < float(expected_regret(worse, gain)) < float(expected_regret(worst, gain))
    uniform = torch.zeros(1, 5)
    assert float(expected_regret(uniform, gain)) == pytest.approx((0 + 0 + 4 + 3 + 2) / 5 / 32)


def test_regret_loss_mixes_in_the_cross_entropy_and_refuses_batches_without_gains() -> None:
    logits = torch.randn(6, 5)
    batch = SimpleNamespace(y=torch.tensor([0, 1, 2, 3, 4, 0]), gain=torch.rand(6, 5) * 10)
    model = lambda b: logits  # noqa: E731
    ce = torch.nn.functional.cross_entropy(logits, batch.y)
    assert torch.allclose(regret_loss(model, 1.0)(batch)[0], ce)
    assert torch.allclose(regret_loss(model, 0.0)(batch)[0], expected_regret(logits, batch.gain))
    train = TrainConfig(loss="regret", ce_weight=0.25)
    mixed = 0.75 * expected_regret(logits, batch.gain) + 0.25 * ce
    assert torch.allclose(planner_loss(model, train)(batch)[0], mixed)
    with pytest.raises(ValueError, match="batch.gain"):
        regret_loss(model)(SimpleNamespace(y=batch.y))


def test_bad_loss_settings_are_refused_naming_the_value() -> None:
    with pytest.raises(ValueError, match=r"train.loss='hinge' is unknown; allowed"):
        TrainConfig(loss="hinge")
    with pytest.raises(ValueError, match=r"train.ce_weight=1.5 is out of range; allowed: \[0, 1\]"):
        TrainConfig(loss="regret", ce_weight=1.5)


def test_regime_stages_refuse_the_static_planners_regret_loss_before_any_work() -> None:
    from d2coplan.regimes.base import fit_stage

    # no context, model or data is touched: the stage's loss is checked first
    with pytest.raises(ValueError, match=r"regime.pretrain.loss='regret'.*allowed: cross_entropy"):
        fit_stage(None, "pretrain", None, None, TrainConfig(loss="regret"))
