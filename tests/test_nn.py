"""d2coplan.nn: shapes, the graph filter against TAGConv and a dense reference, the exact sparse first
block, the crop encoder, layer plumbing, overfitting and checkpoints."""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from torch import nn
from torch_geometric.nn import GATConv, GCNConv, SAGEConv, TAGConv

from d2coplan.batch import scenes_to_batch
from d2coplan.nn import (
    ActionHead,
    CropMapEncoder,
    D2CoPlan,
    GraphFilter,
    MapEncoder,
    conv_pool_sizes,
    dropout,
    graph_filter_dense,
    load_model,
    load_state_dict_checked,
    read_checkpoint,
    save_checkpoint,
)
from d2coplan.nn.specs import to_spec
from d2coplan.world import WorldConfig, sample_scenes, shift_operator, to_edge_index

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "custom_layer"
# a small world: window = step + sensing_range = 11, crop 23 -> crop encoder features 16 (+2)
SMALL = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)
SMALL_KW = {"grid": 40, "step": 8, "sensing_range": 3, "gnn_features": (32, 16)}


pytestmark = pytest.mark.usefixtures("one_thread")


LAYERS = {
    "graph_filter": None,
    "tag": TAGConv,
    "gcn": GCNConv,
    "gat": functools.partial(GATConv, heads=1),
    "sage": SAGEConv,
}


def batch_of(config: WorldConfig, n_scenes: int, n_robots: int, seed: int = 0):
    scenes = sample_scenes(config, n_scenes, n_robots, torch.Generator().manual_seed(seed))
    return scenes, scenes_to_batch(config, scenes)


def random_biases(model: nn.Module, seed: int = 0) -> None:
    """Nonzero biases, so that the sparse path's bias background is exercised."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith("bias"):
                p.copy_(torch.randn(p.shape, generator=g) * 0.5)


# ---------------------------------------------------------------- shapes and reprs
@pytest.mark.parametrize(
    ("grid", "features"), [(100, 1600), (40, 144), (64, 16 * 6 * 6), (22, 16), (53, 16 * 4 * 4)]
)
def test_encoder_flatten_size(grid: int, features: int) -> None:
    # hand-computed: 100 -> 98/2=49 -> 47/2=23 -> 21/2=10; 64 -> 31 -> 14 -> 6; 53 -> 25 -> 11 -> 4
    enc = MapEncoder(grid=grid).eval()
    assert enc.out_features == features
    assert enc(torch.rand(2, 1, grid, grid)).shape == (2, features)


def test_encoder_too_small_grid_raises() -> None:
    with pytest.raises(ValueError, match="grid=21 is too small.*grid >= 22"):
        MapEncoder(grid=21)
    assert conv_pool_sizes(22, 3, 3) == [10, 4, 1]


def test_module_shapes_and_reprs() -> None:
    gf = GraphFilter(6, 3, K=2)
    assert repr(gf) == "GraphFilter(6, 3, K=2)"
    assert gf.weight.shape == (3, 6, 3)
    head = ActionHead(8, 5, hidden=(16,))
    assert head(torch.rand(4, 8)).shape == (4, 5)
    assert [type(m) for m in head.net] == [nn.Linear, nn.ReLU, nn.Linear]
    assert isinstance(ActionHead(8).net[0], nn.Linear) and len(ActionHead(8).net) == 1
    enc = MapEncoder(grid=40, window=11)
    assert "out_features=144" in repr(enc) and "window=11" in repr(enc)
    crop = CropMapEncoder(grid=40, step=8, sensing_range=3)
    assert crop.crop == 23 and crop.out_features == 18 and "crop=23" in repr(crop)
    model = D2CoPlan(**SMALL_KW)
    assert "GraphFilter(144, 32, K=1)" in repr(model) and "GraphFilter(32, 16, K=1)" in repr(model)
    _, batch = batch_of(SMALL, 2, 4)
    assert model(batch).shape == (8, 5)


def test_paper_sizes() -> None:
    model = D2CoPlan()
    assert model.encoder.out_features == 1600
    assert [tuple(g.weight.shape) for g in model.gnn] == [(2, 1600, 512), (2, 512, 128)]
    assert model.head.net[0].weight.shape == (5, 128)
    assert D2CoPlan(encoder="crop").encoder.out_features == 16 * 4 * 4 + 2  # 53 -> 4x4


def test_unknown_encoder_raises() -> None:
    with pytest.raises(ValueError, match="encoder='cnn'"):
        D2CoPlan(encoder="cnn")


# ---------------------------------------------------------------- the graph filter
def random_shift(b: int, n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    s = torch.rand(b, n, n, generator=g) * (torch.rand(b, n, n, generator=g) < 0.4)
    return s * (1 - torch.eye(n))  # weighted, asymmetric, some isolated nodes


@pytest.mark.parametrize("K", [0, 1, 2, 3])
@pytest.mark.parametrize("csr", [True, False])
@pytest.mark.parametrize(("f_in", "f_out"), [(7, 4), (3, 6)])
def test_graph_filter_dense_sparse_tagconv(K: int, csr: bool, f_in: int, f_out: int) -> None:
    torch.manual_seed(K)
    b, n = 3, 6
    shift = random_shift(b, n, K)
    edge_index, edge_weight = to_edge_index(shift)
    x = torch.randn(b, n, f_in)
    gf = GraphFilter(f_in, f_out, K=K, csr=csr)
    nn.init.normal_(gf.bias)
    tag = TAGConv(f_in, f_out, K=K, normalize=False)
    with (
        torch.no_grad()
    ):  # TAGConv: lins[k] is Linear(F_in, F_out) with weight [F_out, F_in] = H_k^T
        for k in range(K + 1):
            tag.lins[k].weight.copy_(gf.weight[k].T)
        tag.bias.copy_(gf.bias)
    sparse = gf(x.reshape(b * n, f_in), edge_index, edge_weight)
    dense = graph_filter_dense(x, shift, gf.weight, gf.bias).reshape(b * n, f_out)
    ref = tag(x.reshape(b * n, f_in), edge_index, edge_weight)
    torch.testing.assert_close(sparse, dense, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(sparse, ref, rtol=1e-5, atol=1e-5)


def test_graph_filter_k0_is_per_node_linear() -> None:
    gf = GraphFilter(5, 3, K=0)
    nn.init.normal_(gf.bias)
    x = torch.randn(8, 5)
    edge_index, edge_weight = to_edge_index(random_shift(2, 4))
    torch.testing.assert_close(gf(x, edge_index, edge_weight), x @ gf.weight[0] + gf.bias)


def test_graph_filter_no_edges_keeps_own_features() -> None:
    gf = GraphFilter(5, 3, K=2)
    x = torch.randn(4, 5)
    empty = torch.empty(2, 0, dtype=torch.long)
    torch.testing.assert_close(gf(x, empty, torch.empty(0)), x @ gf.weight[0] + gf.bias)


def test_graph_filter_node_and_edge_permutation() -> None:
    torch.manual_seed(1)
    gf = GraphFilter(4, 3, K=2)
    edge_index, edge_weight = to_edge_index(random_shift(1, 7, 3))
    x = torch.randn(7, 4)
    out = gf(x, edge_index, edge_weight)
    perm = torch.randperm(7)
    inv = torch.argsort(perm)  # new node i is old node perm[i]
    e_perm = torch.randperm(edge_index.shape[1])
    out_p = gf(x[perm], inv[edge_index][:, e_perm], edge_weight[e_perm])
    torch.testing.assert_close(out_p, out[perm], rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------- the exact sparse first block
class PlainEncoder(nn.Module):
    """Reference: the straightforward NCHW Sequential with conv -> ReLU -> pool -> dropout."""

    def __init__(self, src: MapEncoder) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for conv in src.convs:
            c = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size)
            c.load_state_dict(conv.state_dict())
            layers += [c, nn.ReLU(), nn.MaxPool2d(2), nn.Dropout(src.dropout)]
        self.net = nn.Sequential(*layers, nn.Flatten())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


@pytest.mark.parametrize(("config", "n_scenes"), [(SMALL, 4), (WorldConfig(), 1)])
def test_sparse_first_block_equals_dense(config: WorldConfig, n_scenes: int) -> None:
    scenes, batch = batch_of(config, n_scenes, 8, seed=3)
    # robots on the border and corners exercise the clamped crops
    batch.pos[:4] = torch.tensor([[0.0, 0.0], [config.grid - 1, 0], [5, config.grid - 1], [1, 2]])
    from d2coplan.world import local_maps

    scenes.robots.view(-1, 2)[:4] = batch.pos[:4].long()
    x = local_maps(config, scenes).reshape(-1, 1, config.grid, config.grid)
    window = config.step + config.sensing_range
    torch.manual_seed(0)
    sparse = MapEncoder(grid=config.grid, window=window)
    random_biases(sparse)
    dense = MapEncoder(grid=config.grid)
    dense.load_state_dict(sparse.state_dict())
    assert sparse._n_pool is not None and sparse._n_pool < sparse.sizes[0]
    # train mode: same dropout masks (same shapes, same layout, same seed) and the same gradients
    outs, grads = [], []
    for enc, args in ((sparse, (x, batch.pos)), (dense, (x,))):
        enc.train()
        torch.manual_seed(7)
        out = enc(*args)
        (out * torch.linspace(-1, 1, out.shape[1])).sum().backward()
        outs.append(out)
        grads.append([p.grad.clone() for p in enc.parameters()])
    torch.testing.assert_close(outs[0], outs[1], rtol=1e-5, atol=1e-5)
    for g_s, g_d in zip(*grads, strict=True):
        torch.testing.assert_close(g_s, g_d, rtol=1e-4, atol=1e-4)
    # eval mode: equals the plain NCHW Sequential
    plain = PlainEncoder(sparse).eval()
    torch.testing.assert_close(sparse.eval()(x, batch.pos), plain(x), rtol=1e-5, atol=1e-5)


def test_sparse_first_block_rejects_maps_outside_window() -> None:
    enc = MapEncoder(grid=40, window=11)
    x = torch.zeros(2, 1, 40, 40)
    x[1, 0, 39, 39] = 1.0
    with pytest.raises(ValueError, match="window=11"):
        enc(x, torch.tensor([[0.0, 0.0], [0.0, 0.0]]))
    assert enc(x, torch.tensor([[0.0, 0.0], [39.0, 39.0]])).shape == (2, 144)
    assert enc(x).shape == (2, 144)  # no pos: the dense path


def test_model_sparse_equals_dense_flag() -> None:
    _, batch = batch_of(SMALL, 3, 5, seed=2)
    torch.manual_seed(0)
    fast = D2CoPlan(**SMALL_KW).eval()
    random_biases(fast)
    slow = D2CoPlan(**SMALL_KW, sparse_first_conv=False).eval()
    slow.load_state_dict(fast.state_dict())
    torch.testing.assert_close(fast(batch), slow(batch), rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------- dropout
def test_dropout_statistics_layout_and_eval() -> None:
    torch.manual_seed(0)
    x = torch.ones(64, 4, 30, 30).contiguous(memory_format=torch.channels_last)
    y = dropout(x, 0.2, training=True)
    assert y.is_contiguous(memory_format=torch.channels_last)
    kept = (y != 0).float().mean().item()
    assert abs(kept - 0.8) < 0.01
    assert torch.allclose(y[y != 0], torch.tensor(1.25))
    assert dropout(x, 0.2, training=False) is x
    # the masks of neighbouring channels are independent (no layout aliasing)
    m = (y != 0).float()
    assert abs((m[:, 0] * m[:, 1]).mean().item() - 0.64) < 0.015


# ---------------------------------------------------------------- the crop encoder
def test_crop_equals_region_of_full_map() -> None:
    enc = CropMapEncoder(grid=40, step=8, sensing_range=3)
    g = torch.Generator().manual_seed(0)
    x = torch.rand(6, 2, 40, 40, generator=g)
    pos = torch.tensor([[0, 0], [39, 39], [20, 5], [3, 37], [11, 11], [28.0, 19]])
    crops = enc.crops(x, pos)
    w = enc.half
    assert crops.shape == (6, 2, 23, 23)
    for i in range(6):
        r, c = int(pos[i, 0]), int(pos[i, 1])
        for dr in range(-w, w + 1):
            for dc in range(-w, w + 1):
                rr, cc = r + dr, c + dc
                want = x[i, :, rr, cc] if 0 <= rr < 40 and 0 <= cc < 40 else torch.zeros(2)
                assert torch.equal(crops[i, :, dr + w, dc + w], want), (i, dr, dc)


def test_crop_encoder_appends_position() -> None:
    enc = CropMapEncoder(grid=40, step=8, sensing_range=3).eval()
    pos = torch.tensor([[4.0, 36.0]])
    out = enc(torch.zeros(1, 1, 23, 23), pos)
    torch.testing.assert_close(out[0, -2:], pos[0] / 40)
    _, batch = batch_of(SMALL, 2, 4)
    assert D2CoPlan(**SMALL_KW, encoder="crop")(batch).shape == (8, 5)


# ---------------------------------------------------------------- layers, graph properties
@pytest.mark.parametrize("name", list(LAYERS))
def test_layers_get_edge_weight_and_k_only_when_they_take_them(name: str) -> None:
    # shapes, gradients, equivariance and isolation: tests/test_layer_conformance.py (every YAML)
    model = D2CoPlan(**SMALL_KW, layer=LAYERS[name])
    want_weight = name in ("graph_filter", "tag", "gcn")
    assert [w for w, _ in model._takes] == [want_weight, want_weight]
    if name == "tag":
        assert model.gnn[0].K == 1  # K=k_hops is passed to layers that take K


def test_layer_given_as_import_path_and_partial_kwargs() -> None:
    model = D2CoPlan(**SMALL_KW, layer="torch_geometric.nn.GATConv")
    assert isinstance(model.gnn[0], GATConv)
    spec = to_spec(functools.partial(GATConv, heads=2, concat=False))
    assert spec == {
        "_target_": "torch_geometric.nn.conv.gat_conv.GATConv",
        "heads": 2,
        "concat": False,
    }
    model = D2CoPlan(**SMALL_KW, layer=spec)
    assert model.gnn[0].heads == 2


def test_custom_layer_example_via_hydra(monkeypatch: pytest.MonkeyPatch) -> None:
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    monkeypatch.syspath_prepend(str(EXAMPLE))
    layer = instantiate(OmegaConf.load(EXAMPLE / "conf/planner/gnn/layer/my_layer.yaml"))
    assert isinstance(layer, functools.partial)
    model = D2CoPlan(**SMALL_KW, layer=layer)
    assert type(model.gnn[0]).__name__ == "MyLayer" and [w for w, _ in model._takes] == [True, True]
    assert model.spec["layer"] == {"_target_": "my_layer.MyLayer", "bias": True}
    _, batch = batch_of(SMALL, 2, 5)
    assert model(batch).shape == (10, 5)
    sys.modules.pop("my_layer", None)


# ---------------------------------------------------------------- learning
def test_overfits_eight_scenes() -> None:
    torch.manual_seed(0)
    _, batch = batch_of(SMALL, 8, 6, seed=11)
    labels = torch.randint(0, 5, (batch.num_nodes,), generator=torch.Generator().manual_seed(0))
    model = D2CoPlan(**{**SMALL_KW, "gnn_features": (64, 32)}, encoder_dropout=0.0, dropout=0.0)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(60):
        opt.zero_grad()
        loss = F.cross_entropy(model(batch), labels)
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        logits = model(batch)
    assert F.cross_entropy(logits, labels).item() < 0.05
    assert (logits.argmax(1) == labels).float().mean().item() >= 0.95


# ---------------------------------------------------------------- checkpoints
@pytest.mark.parametrize("layer", [None, functools.partial(GATConv, heads=2, concat=False)])
def test_checkpoint_roundtrip(tmp_path: Path, layer) -> None:
    torch.manual_seed(0)
    model = D2CoPlan(**SMALL_KW, layer=layer, head_hidden=(8,))
    random_biases(model)
    path = save_checkpoint(
        tmp_path / "sub" / "best.pt", model, {"epoch": 3, "world_config": SMALL.to_dict()}
    )
    assert sorted(os.listdir(tmp_path / "sub")) == ["best.pt"]  # no temp file left behind
    payload = read_checkpoint(path, "planner")
    assert set(payload) == {"kind", "spec", "state", "extra"}
    loaded, extra = load_model(path)
    assert extra["epoch"] == 3 and not loaded.training
    _, batch = batch_of(SMALL, 2, 5)
    assert torch.equal(loaded(batch), model.eval()(batch))
    assert loaded.spec == model.spec


def test_checkpoint_into_wrong_shape_names_the_key(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "g40.pt", D2CoPlan(**SMALL_KW), {})
    state = read_checkpoint(path)["state"]
    other = D2CoPlan(**{**SMALL_KW, "grid": 64})
    with pytest.raises(ValueError, match=r"key 'gnn\.0\.weight' has shape \[2, 144, 32\]"):
        load_state_dict_checked(other, state)
    del state["head.net.0.bias"]
    with pytest.raises(ValueError, match="missing keys.*head.net.0.bias"):
        load_state_dict_checked(D2CoPlan(**SMALL_KW), state)


def test_load_rejects_foreign_file(tmp_path: Path) -> None:
    torch.save({"state_dict": {}}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not a d2coplan checkpoint"):
        load_model(tmp_path / "x.pt")


def test_shift_operator_batch_matches_dense_filter() -> None:
    """The batch's edge list is the world's shift operator: the model's filter equals the dense one."""
    scenes, batch = batch_of(SMALL, 2, 7, seed=4)
    shift = shift_operator(SMALL, scenes.robots)
    gf = GraphFilter(3, 2, K=2)
    x = torch.randn(2, 7, 3)
    torch.testing.assert_close(
        gf(x.reshape(14, 3), batch.edge_index, batch.edge_weight),
        graph_filter_dense(x, shift, gf.weight, gf.bias).reshape(14, 2),
        rtol=1e-5,
        atol=1e-6,
    )


def test_layer_with_wrong_output_width_errors_clearly() -> None:
    from torch_geometric.nn import GATConv

    _, batch = batch_of(SMALL, 2, 4, seed=0)
    model = D2CoPlan(**SMALL_KW, layer=functools.partial(GATConv, heads=2))
    with pytest.raises(
        ValueError, match=r"returned \d+ features, expected out_channels=.*concat=False"
    ):
        model(batch)
    ok = D2CoPlan(**SMALL_KW, layer=functools.partial(GATConv, heads=2, concat=False))
    assert ok(batch).shape == (8, 5)
