"""Seed streams never overlap across purposes; paired bootstrap intervals behave as intervals."""

from __future__ import annotations

import pytest
import torch

from d2coplan.data import generate
from d2coplan.evaluation import format_interval, paired_bootstrap
from d2coplan.seeds import BLOCK, PURPOSES, SEED_STRIDE, stream_generator, stream_seed
from d2coplan.world import WorldConfig, sample_scenes

WORLD = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)


def test_static_data_keeps_its_historical_seeds() -> None:
    for seed in (0, 1, 7, -3):
        for c in (0, 1, 20, 999):
            assert stream_seed("static_data", seed, c) == seed * SEED_STRIDE + c


@pytest.mark.parametrize("seed", [0, 1, 12345, 2**40])
def test_streams_of_different_purposes_never_share_a_generator_seed(seed: int) -> None:
    seen: dict[int, str] = {}
    for purpose in PURPOSES:
        for index in (*range(0, 3000, 7), BLOCK - 1):
            low = stream_seed(purpose, seed, index) % 2**32  # all torch's CPU generator keeps
            assert seen.setdefault(low, purpose) == purpose, (purpose, index, seen[low])
    with pytest.raises(ValueError, match="purpose='training'"):
        stream_seed("training", 0, 0)


def test_equal_data_and_evaluation_seeds_give_disjoint_scenes() -> None:
    """evaluate.seed == data.seed, trials == data.chunk, N == the training team size: the
    scaling scenes of team size N used to be exactly training chunk N's scenes; now they are not."""
    seed, chunk, n_robots = 3, 4, 5
    ds = generate(WORLD, 6 * chunk, n_robots, seed=seed, chunk=chunk, progress=False)
    train = ds.scenes()
    for n in range(6):  # chunk n of the dataset vs the evaluation scenes for team size n
        old = sample_scenes(
            WORLD, chunk, n_robots, torch.Generator().manual_seed(seed * SEED_STRIDE + n)
        )
        assert torch.equal(old.targets, train.targets[n * chunk : (n + 1) * chunk])  # the old clash
        for purpose in ("scaling", "generalization"):
            new = sample_scenes(WORLD, chunk, n_robots, stream_generator(purpose, seed, n))
            same = (new.targets[:, None] == train.targets[None]).flatten(2).all(2)
            assert not same.any(), (purpose, n)


def test_an_identical_pair_gives_an_interval_of_exactly_zero() -> None:
    a = torch.rand(200, generator=torch.Generator().manual_seed(0))
    ci = paired_bootstrap(a, a.clone())
    assert ci == {"mean": 0.0, "low": 0.0, "high": 0.0, "n": 200}


def test_a_planner_better_on_every_scene_has_an_interval_above_zero() -> None:
    g = torch.Generator().manual_seed(1)
    b = torch.rand(100, generator=g)
    a = b + 0.01 + 0.05 * torch.rand(100, generator=g)
    ci = paired_bootstrap(a, b)
    assert 0 < ci["low"] <= ci["mean"] <= ci["high"]
    assert ci["mean"] == pytest.approx(float((a - b).double().mean()))
    worse = paired_bootstrap(b, a)
    assert worse["high"] < 0


def test_noise_gives_an_interval_around_the_mean_that_shrinks_with_more_scenes() -> None:
    g = torch.Generator().manual_seed(2)
    widths = []
    for n in (50, 800):
        d = torch.randn(n, generator=g)
        ci = paired_bootstrap(d, torch.zeros(n), seed=0)
        assert ci["low"] < ci["mean"] < ci["high"]
        widths.append(ci["high"] - ci["low"])
    assert widths[1] < widths[0] / 2  # ~ 1 / sqrt(n)
    assert format_interval({"mean": 0.0123, "low": 0.01, "high": 0.015}) == (
        "+0.0123 [+0.0100, +0.0150]"
    )


def test_bad_pairs_are_refused() -> None:
    with pytest.raises(ValueError, match="two \\[S\\] tensors"):
        paired_bootstrap([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="level=1.5"):
        paired_bootstrap([1.0], [1.0], level=1.5)
