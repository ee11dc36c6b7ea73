"""``train.comm_drop`` (issue 23): the static planner trains under the lossy radio's drops."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from d2coplan.data import generate
from d2coplan.hydra_config import compose_config
from d2coplan.nn import D2CoPlan, message_rounds
from d2coplan.pipeline import build_model, train_planner, world_of
from d2coplan.regimes.base import fit_stage
from d2coplan.training import TrainConfig, fit, planner_loss
from d2coplan.training.losses import edge_drops, logits_cross_entropy
from d2coplan.world import WorldConfig

pytestmark = pytest.mark.usefixtures("one_thread")

WORLD = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=14.0)
#: the default recipe (GreedyConv, one round) and a K = 2 graph filter (three rounds)
OPTIONS = {
    "greedy": ["planner.gnn.features=[16,12]"],
    "graph_filter": ["planner/gnn/layer=graph_filter", "planner.gnn.features=[16,12]",
                     "planner.gnn.k_hops=2"],
}  # fmt: skip


def model_of(name: str, seed: int = 3) -> D2CoPlan:
    torch.manual_seed(seed)
    return build_model(compose_config(OPTIONS[name]).planner, WORLD)


@pytest.fixture(scope="module")
def data():
    ds = generate(WORLD, 20, 8, seed=4, progress=False)
    return ds, ds.split("train"), ds.split("val")


@pytest.mark.parametrize(
    ("value", "err", "match"),
    [
        (1.0, ValueError, r"train\.comm_drop=1\.0 is out of range; allowed: \[0, 1\)"),
        (-0.1, ValueError, r"train\.comm_drop=-0\.1 is out of range; allowed: finite and >= 0"),
        (float("nan"), ValueError, r"train\.comm_drop=nan is out of range"),
        (True, TypeError, r"train\.comm_drop=True must be a number"),
    ],
)
def test_bad_comm_drop_is_refused_naming_the_value(value, err, match) -> None:
    with pytest.raises(err, match=match):
        TrainConfig(comm_drop=value)


def test_comm_drop_composes_and_regime_stages_refuse_it() -> None:
    assert compose_config(["train.comm_drop=0.3"]).train.comm_drop == 0.3
    assert compose_config([]).train.comm_drop == 0.0
    with pytest.raises(ValueError, match=r"regime\.pretrain\.comm_drop=0\.3.*allowed: 0"):
        fit_stage(None, "pretrain", None, None, TrainConfig(comm_drop=0.3))


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_edge_drops_are_seeded_per_round_and_drop_about_p(name: str) -> None:
    model = model_of(name)
    ei = torch.randint(0, 50, (2, 4000), generator=torch.Generator().manual_seed(1))
    torch.manual_seed(11)
    masks = edge_drops(model, ei, 0.3)
    assert len(masks) == message_rounds(model) and all(m.shape == (4000,) for m in masks)
    assert all(m.dtype == torch.bool for m in masks)
    lost = torch.stack(masks).logical_not().float().mean()
    assert 0.27 < float(lost) < 0.33, float(lost)
    if len(masks) > 1:  # rounds draw independently
        assert not torch.equal(masks[0], masks[1])
    torch.manual_seed(11)
    assert all(torch.equal(a, b) for a, b in zip(masks, edge_drops(model, ei, 0.3), strict=True))
    assert all(m.all() for m in edge_drops(model, ei, 0.0))
    with pytest.raises(ValueError, match=r"drop=1\.0 is out of range; allowed: \[0, 1\)"):
        edge_drops(model, ei, 1.0)


@pytest.mark.parametrize("name", sorted(OPTIONS))
@pytest.mark.parametrize("loss", ["cross_entropy", "regret"])
def test_the_drawn_masks_reach_the_model(data, name: str, loss: str) -> None:
    ds, tr, _ = data
    if loss == "regret":
        ds = ds.with_gains()
    model = model_of(name).eval()  # no dropout: the only randomness is the radio
    batch = ds.batch(tr[:6])
    assert batch.edge_index.shape[1] > 0
    with torch.no_grad():
        clean = planner_loss(model, TrainConfig(loss=loss))(batch)[0]
        lossy_fn = planner_loss(model, TrainConfig(loss=loss, comm_drop=0.5))
        torch.manual_seed(5)
        lossy = lossy_fn(batch)[0]
        torch.manual_seed(5)  # the same draw, by hand: the loss used exactly these masks
        masks = edge_drops(model, batch.edge_index, 0.5)
        by_hand = planner_loss(model, TrainConfig(loss=loss))  # with the masks passed below
        logits = model(batch, edge_masks=masks)
        assert not torch.equal(lossy, clean)
        if loss == "cross_entropy":
            assert torch.equal(lossy, logits_cross_entropy(logits, batch.y)[0])
        # validation's loss keeps every message
        lossless = planner_loss(model, TrainConfig(loss=loss, comm_drop=0.5), lossless=True)
        assert torch.equal(lossless(batch)[0], clean)
        # every message lost (this seed draws no u above 1 - 1e-9): each robot alone
        torch.manual_seed(6)
        assert not any(m.any() for m in edge_drops(model, batch.edge_index, 1 - 1e-9))
        torch.manual_seed(6)
        gone = planner_loss(model, TrainConfig(loss=loss, comm_drop=1 - 1e-9))(batch)[0]
        alone = batch.clone()
        alone.edge_index = batch.edge_index[:, :0]
        for key in ("edge_weight", "edge_attr"):
            if getattr(alone, key, None) is not None:
                setattr(alone, key, getattr(batch, key)[:0])
        assert torch.allclose(gone, by_hand(alone)[0], atol=1e-6)
        assert not torch.allclose(gone, clean, atol=1e-6)


def _fit(data, tmp: Path, train: TrainConfig | None, name: str = "greedy") -> dict:
    """A tiny fit: with ``train`` through :func:`planner_loss`, with None through today's loss."""
    ds, tr, va = data
    model = model_of(name)
    opts = TrainConfig(epochs=2, batch_size=4, lr=1e-2, progress=False, logger="none")
    if train is None:  # the loss before comm_drop existed: the planner's logits, nothing else
        loss_fn = lambda b: logits_cross_entropy(model(b), b.y)  # noqa: E731
    else:
        loss_fn = planner_loss(model, train)
    fit(
        model,
        loss_fn,
        lambda g: ds.batches(tr, 4, shuffle=True, generator=g),
        lambda: ds.batches(va, 4),
        opts,
        tmp,
        seed=5,
        val_loss_fn=None if train is None else planner_loss(model, train, lossless=True),
    )
    return model.state_dict()


def test_comm_drop_zero_trains_bit_for_bit_as_today_and_a_drop_changes_the_weights(
    data, tmp_path: Path
) -> None:
    today = _fit(data, tmp_path / "today", None)
    zero = _fit(data, tmp_path / "zero", TrainConfig(comm_drop=0.0))
    drop = _fit(data, tmp_path / "drop", TrainConfig(comm_drop=0.3))
    again = _fit(data, tmp_path / "again", TrainConfig(comm_drop=0.3))
    assert today.keys() == zero.keys() == drop.keys()
    for k in today:
        assert torch.equal(today[k], zero[k]), k
        assert torch.equal(drop[k], again[k]), k  # seeded: the same drops again
    assert any(not torch.equal(today[k], drop[k]) for k in today)


def test_train_planner_drops_messages_only_in_training(tmp_path: Path, monkeypatch) -> None:
    """Training forwards get masks; validation, test scoring (eval mode) get none."""
    seen: list[tuple[bool, bool]] = []
    forward = D2CoPlan.forward

    def spy(self, batch, edge_masks=None):
        seen.append((self.training, edge_masks is not None))
        return forward(self, batch, edge_masks)

    monkeypatch.setattr(D2CoPlan, "forward", spy)
    cfg = compose_config(
        [
            "world.grid=40", "world.step=8", "world.sensing_range=3", "world.comm_range=12",
            "data.n_scenes=20", "data.n_robots=6", "data.fresh_per_epoch=null",
            "data.rollout_fraction=0", "planner.gnn.features=[16,8]", "train.epochs=1",
            "train.batch_size=4", "train.progress=false", "train.logger=none",
            "train.closed_loop_episodes=0", "train.comm_drop=0.3",
            f"data.cache_dir={tmp_path / 'cache'}",
        ]
    )  # fmt: skip
    metrics = train_planner(
        world_of(cfg.world), cfg.planner, cfg.data, cfg.train, tmp_path / "run", cfg.seed
    )
    assert metrics["comm_drop"] == 0.3
    assert any(t for t, _ in seen) and any(not t for t, _ in seen)
    assert all(t == m for t, m in seen), "training must draw masks, evaluation none"
