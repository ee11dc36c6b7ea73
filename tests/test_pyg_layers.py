"""Any ``torch_geometric.nn`` conv from the default config in one line, unknown ``+keys`` refused,
and ``planner/gnn/edges=none`` (issue 19 item 5)."""

from __future__ import annotations

import dataclasses
import functools
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch_geometric.nn as pyg

from conftest import TINY_TRAIN, TINY_WORLD
from d2coplan.data import scenes_to_batch
from d2coplan.hydra_config import compose_config
from d2coplan.nn import D2CoPlan, GreedyConv, PairOverlaps, load_model, save_checkpoint
from d2coplan.pipeline import build_model, train_planner, world_of
from d2coplan.world import sample_scenes

ROOT = Path(__file__).resolve().parents[1]
# the default config (count encoder, greedy layer, pair_overlaps edges) at the tiny scale
TINY = [*TINY_WORLD, *(o for o in TINY_TRAIN if not o.startswith("planner/encoder")),
        "train.eval_trials=6", "train.logger=none"]  # fmt: skip
EDGE_CONVS = ["GATv2Conv", "GINEConv", "TransformerConv", "GENConv", "ResGatedGraphConv"]
CONVS = ["GraphConv", *EDGE_CONVS, "SAGEConv"]

pytestmark = pytest.mark.usefixtures("one_thread")


def _cfg(*overrides: str):
    return compose_config([*TINY, *overrides])


def _batch(world, seed: int = 2):
    scenes = sample_scenes(world, 2, 5, torch.Generator().manual_seed(seed))
    return scenes_to_batch(world, scenes)


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("cache"))


@pytest.mark.parametrize("conv", CONVS)
def test_one_line_pyg_conv_from_the_default_config_trains(conv, cache, tmp_path) -> None:
    cfg = _cfg(f"planner.gnn.layer._target_=torch_geometric.nn.{conv}", f"data.cache_dir={cache}")
    world = world_of(cfg.world)
    metrics = train_planner(world, cfg.planner, cfg.data, cfg.train, tmp_path, cfg.seed)
    assert torch.isfinite(torch.tensor(metrics["best_val_loss"]))
    model, _ = load_model(metrics["checkpoint"])
    assert all(type(g) is getattr(pyg, conv) for g in model.gnn)
    batch = _batch(world)
    out = model(batch)
    assert out.shape == (10, 5)
    # the edge features reach exactly the convs whose forward takes edge_attr
    zeroed = batch.clone()
    zeroed.edge_attr = torch.zeros(batch.edge_index.shape[1], 28)
    assert (conv in EDGE_CONVS) == (not torch.allclose(model(zeroed), out)), conv
    if conv == "GINEConv":  # the documented default nn: Linear(in, hidden) -> ReLU -> Linear
        mlp = model.gnn[0].nn
        assert [type(m) for m in mlp] == [torch.nn.Linear, torch.nn.ReLU, torch.nn.Linear]
        assert mlp[0].out_features == 128 and mlp[2].out_features == 16


def test_pyg_conv_gets_the_edge_width_and_gradients_everywhere() -> None:
    cfg = _cfg(
        "planner.gnn.layer._target_=torch_geometric.nn.GATv2Conv", "planner.gnn.features=[12,6]"
    )
    world = world_of(cfg.world)
    model = build_model(cfg.planner, world).train()
    assert model.spec["layer"] == {
        "_target_": "torch_geometric.nn.conv.gatv2_conv.GATv2Conv", "edge_dim": 28, "aggr": "sum"}  # fmt: skip
    model(_batch(world)).sum().backward()
    for name, p in model.gnn.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_the_default_planner_is_built_with_the_same_arguments() -> None:
    """The adapter passes the default layer option through unchanged: the same spec and, from the
    same seed, the same parameters in the same order, bit for bit, as the raw option's partial."""
    cfg = _cfg("planner.gnn.features=[12,6]")
    world = world_of(cfg.world)
    raw = dataclasses.asdict(cfg.planner.gnn.layer)
    assert raw == {"_target_": "d2coplan.nn.GreedyConv", "_partial_": True, "edge_dim": 28,
                   "hidden": 128, "aggr": "sum"}  # fmt: skip
    torch.manual_seed(0)
    adapted = build_model(cfg.planner, world)
    torch.manual_seed(0)
    before = D2CoPlan(
        grid=world.grid, step=world.step, sensing_range=world.sensing_range,
        comm_range=world.comm_range, gnn_features=[12, 6], k_hops=1, dropout=0.2,
        encoder=dataclasses.asdict(cfg.planner.encoder), head=dataclasses.asdict(cfg.planner.head),
        layer=functools.partial(GreedyConv, edge_dim=28, hidden=128, aggr="sum"),
        edges=dataclasses.asdict(cfg.planner.gnn.edges), trusted_modules=["d2coplan.nn"],
    )  # fmt: skip
    assert adapted.spec == before.spec
    assert adapted.spec["layer"] == {"_target_": "d2coplan.nn.greedy_conv.GreedyConv",
                                     "edge_dim": 28, "hidden": 128, "aggr": "sum"}  # fmt: skip
    a, b = adapted.state_dict(), before.state_dict()
    assert list(a) == list(b)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert str(adapted) == str(before)


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["+train.epoch=3"], "train.epoch"),
        (["planner/gnn/layer=gat", "+planner.gnn.layer.edge_dim=28"], "planner.gnn.layer.edge_dim"),
        (["+planner.gnn.layer.hiden=64"], "planner.gnn.layer.hiden"),
        (["+world.gird=3"], "world.gird"),
        (["+planner.gnn.edges.scael=1.0"], "planner.gnn.edges.scael"),
        (["+evaluate.trails=3"], "evaluate.trails"),
        (["+seeed=1"], "seeed"),
    ],
)
def test_an_unknown_plus_key_fails_naming_it(overrides, key) -> None:
    with pytest.raises(ValueError, match=rf"unknown config key {key}\b"):
        _cfg(*overrides)


def test_a_key_the_target_class_cannot_take_fails_naming_it() -> None:
    cfg = _cfg("planner/gnn/layer=gat", "planner.gnn.layer._target_=torch_geometric.nn.GraphConv")
    with pytest.raises(ValueError, match=r"planner\.gnn\.layer\.heads: GraphConv takes no"):
        build_model(cfg.planner, world_of(cfg.world))
    cfg = _cfg("planner/gnn/layer=offset", "planner.gnn.layer.edge_dim=3")
    with pytest.raises(ValueError, match=r"edge_dim=3, but planner.gnn.edges gives 28"):
        build_model(cfg.planner, world_of(cfg.world))


def test_a_schema_less_user_layer_refuses_an_unknown_key(monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "custom_layer"))
    cfg = _cfg("planner.gnn.layer._target_=my_layer.MyLayer")
    model = build_model(cfg.planner, world_of(cfg.world))
    assert type(model.gnn[0]).__name__ == "MyLayer"
    assert model.spec["layer"] == {"_target_": "my_layer.MyLayer", "aggr": "sum"}
    cfg.planner.gnn.layer = {"_target_": "my_layer.MyLayer", "bias": True, "bais": False}
    with pytest.raises(ValueError, match=r"planner\.gnn\.layer\.bais: MyLayer takes no"):
        build_model(cfg.planner, world_of(cfg.world))


def test_edges_none_trains_without_edge_features(cache, tmp_path) -> None:
    cfg = _cfg("planner/gnn/edges=none", "planner.gnn.layer._target_=torch_geometric.nn.GATv2Conv",
               f"data.cache_dir={cache}")  # fmt: skip
    world = world_of(cfg.world)
    metrics = train_planner(world, cfg.planner, cfg.data, cfg.train, tmp_path, cfg.seed)
    model, _ = load_model(metrics["checkpoint"])
    assert model.edges is None and model.spec["edges"] is False
    assert model.gnn[0].lin_edge is None  # no edge_dim: GATv2Conv without edge features
    batch = _batch(world)
    out = model(batch)
    batch.edge_attr = torch.ones(batch.edge_index.shape[1], 28)  # never read with edges=none
    torch.testing.assert_close(model(batch), out, rtol=0, atol=0)
    again = load_model(save_checkpoint(tmp_path / "m.pt", model, {}))[0]
    torch.testing.assert_close(again(batch), out, rtol=0, atol=0)
    # null edges (experiment=paper's choice) still mean D2CoPlan's default offset and distance
    assert isinstance(D2CoPlan(layer=pyg.GATv2Conv, grid=40, step=8, sensing_range=3).edges,
                      PairOverlaps)  # fmt: skip


def test_edges_none_with_a_layer_that_needs_edges_fails_clearly() -> None:
    cfg = _cfg("planner/gnn/edges=none")  # the default greedy layer reads the pair overlaps
    with pytest.raises(ValueError, match=r"GreedyConv needs edge features.*edges=none"):
        build_model(cfg.planner, world_of(cfg.world))


def test_edges_null_gives_a_hint_not_a_traceback() -> None:
    with pytest.raises(ValueError, match=r"use planner/gnn/edges=none"):
        compose_config(["planner/gnn/edges=null"])
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    cmd = [sys.executable, "-m", "d2coplan.train", "planner/gnn/edges=null"]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "use planner/gnn/edges=none" in proc.stderr and "Traceback" not in proc.stderr
