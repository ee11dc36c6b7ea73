"""OffsetConv: permutation equivariance, isolated robots, sensitivity to offsets, gradients."""

from __future__ import annotations

import functools

import pytest
import torch

from d2coplan.data import scenes_to_batch
from d2coplan.nn import D2CoPlan
from d2coplan.nn.counts import CountEncoder, PairOverlaps
from d2coplan.nn.greedy_conv import GreedyConv
from d2coplan.nn.offset_conv import OffsetConv
from d2coplan.world import WorldConfig, sample_scenes

WORLD = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)


def _graph(pos: torch.Tensor, r: float = 12.0) -> torch.Tensor:
    d = torch.cdist(pos, pos)
    i, j = ((d <= r) & ~torch.eye(len(pos), dtype=torch.bool)).nonzero(as_tuple=True)
    return torch.stack([j, i])


def _attr(pos: torch.Tensor, ei: torch.Tensor, r: float = 12.0, width: int = 2) -> torch.Tensor:
    off = pos[ei[0]] - pos[ei[1]]
    if width == 2:
        return off / r
    # offset, distance, then A*A pseudo-overlaps that depend on the geometry of the edge
    dist = off.norm(dim=1, keepdim=True)
    ov = torch.relu(1.0 - dist / r) * torch.linspace(0.1, 2.5, 25)
    return torch.cat([off / r, dist / r, ov], dim=1)


#: (layer class, edge width) of the offset-aware layers under test
LAYERS = [(OffsetConv, 2), (GreedyConv, 28)]


@pytest.mark.parametrize("cls,width", LAYERS)
@pytest.mark.parametrize("aggr", ["sum", ["sum", "max"]])
def test_permutation_equivariant(cls, width, aggr):
    torch.manual_seed(0)
    pos = torch.rand(9, 2) * 30
    x = torch.randn(9, 6)
    ei = _graph(pos)
    layer = cls(6, 5, edge_dim=width, hidden=7, aggr=aggr)
    out = layer(x, ei, edge_attr=_attr(pos, ei, width=width))
    perm = torch.randperm(9)
    inv = torch.argsort(perm)
    ei_p = inv[ei]
    out_p = layer(x[perm], ei_p, edge_attr=_attr(pos[perm], ei_p, width=width))
    assert torch.allclose(out_p, out[perm], atol=1e-6)


@pytest.mark.parametrize("cls,width", LAYERS)
def test_isolated_robot_is_independent_and_offsets_matter(cls, width):
    torch.manual_seed(1)
    layer = cls(4, 3, edge_dim=width)
    pos = torch.tensor([[0.0, 0.0], [5.0, 0.0], [35.0, 35.0]])  # robot 2 is isolated
    x = torch.randn(3, 4)
    ei = _graph(pos)
    out = layer(x, ei, edge_attr=_attr(pos, ei, width=width))
    x2 = x.clone()
    x2[:2] = torch.randn(2, 4)
    pos2 = pos.clone()
    pos2[1] = torch.tensor([0.0, 6.0])  # the neighbour moves, still a neighbour
    ei2 = _graph(pos2)
    out2 = layer(x2, ei2, edge_attr=_attr(pos2, ei2, width=width))
    assert torch.allclose(out[2], out2[2])  # the isolated robot never hears the others
    assert torch.allclose(out[2], layer.lin_self(x[2]))
    out3 = layer(x, ei2, edge_attr=_attr(pos2, ei2, width=width))  # same features, moved
    assert not torch.allclose(out3[0], out[0])


@pytest.mark.parametrize("cls,width", LAYERS)
def test_gradients_reach_every_weight(cls, width):
    torch.manual_seed(2)
    pos = torch.rand(8, 2) * 20
    x = torch.randn(8, 4, requires_grad=True)
    ei = _graph(pos)
    attr = _attr(pos, ei, width=width).requires_grad_(True)
    layer = cls(4, 3, edge_dim=width)
    layer(x, ei, edge_attr=attr).square().sum().backward()
    assert x.grad is not None and attr.grad is not None and attr.grad.abs().sum() > 0
    for name, p in layer.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_wrong_or_missing_edge_attr():
    layer = OffsetConv(4, 3, edge_dim=3)
    ei = torch.tensor([[0], [1]])
    with pytest.raises(ValueError, match="edge_attr"):
        layer(torch.randn(2, 4), ei)
    with pytest.raises(ValueError, match="edge_dim=3"):
        layer(torch.randn(2, 4), ei, edge_attr=torch.randn(1, 2))
    with pytest.raises(ValueError, match="overlaps"):
        GreedyConv(4, 3, edge_dim=3)
    with pytest.raises(ValueError, match="edge_attr"):
        GreedyConv(4, 3)(torch.randn(2, 4), ei, edge_attr=torch.randn(1, 3))


def test_greedy_conv_expected_loss_uses_overlaps():
    """Robot 0 hears one neighbour whose overlaps hit only action 2: the loss term sees it."""
    torch.manual_seed(3)
    layer = GreedyConv(4, 3, edge_dim=28, hidden=6)
    ei = torch.tensor([[1], [0]])
    x = torch.randn(2, 4)
    attr = torch.zeros(1, 28)
    base = layer(x, ei, edge_attr=attr)
    attr2 = attr.clone()
    attr2[0, 3 + 5 * 2 : 3 + 5 * 3] = 1.0  # O(a=2, b) = 1 for every b
    out = layer(x, ei, edge_attr=attr2)
    with torch.no_grad():
        h = torch.relu(layer.lin_dst(x[0]) + layer.lin_src(x[1]) + layer.lin_edge(attr2[0]))
        g = torch.sigmoid(layer.lin_gate(h))
        extra = layer.lin_msg(h) - layer.lin_msg(
            torch.relu(layer.lin_dst(x[0]) + layer.lin_src(x[1]) + layer.lin_edge(attr[0]))
        )
        lost = torch.zeros(5)
        lost[2] = g.item()
        want = base[0] + layer.lin_out(extra) + layer.lin_lost(lost)
    assert torch.allclose(out[0], want, atol=1e-5)
    assert torch.allclose(out[1], base[1])  # robot 1 receives nothing


@pytest.mark.parametrize(
    "overlaps,cls", [(False, OffsetConv), (True, OffsetConv), (True, GreedyConv)]
)
def test_d2coplan_with_offset_layer(overlaps, cls, one_thread):
    scenes = sample_scenes(WORLD, 4, 6, torch.Generator().manual_seed(0))
    b = scenes_to_batch(WORLD, scenes)
    width = PairOverlaps(WORLD.step, WORLD.sensing_range, overlaps=overlaps).out_features
    model = D2CoPlan(
        grid=WORLD.grid,
        step=WORLD.step,
        sensing_range=WORLD.sensing_range,
        comm_range=WORLD.comm_range,
        gnn_features=(16, 8),
        encoder=CountEncoder,
        edges=functools.partial(PairOverlaps, overlaps=overlaps),
        layer=functools.partial(cls, edge_dim=width, hidden=12),
    ).eval()
    logits = model(b)
    assert logits.shape == (24, 5)
    clone = D2CoPlan.from_spec(model.spec)
    clone.load_state_dict(model.state_dict())
    assert torch.allclose(clone.eval()(b), logits)
    # default edge module: offsets and distance
    plain = D2CoPlan(
        grid=WORLD.grid,
        step=WORLD.step,
        sensing_range=WORLD.sensing_range,
        gnn_features=(16, 8),
        encoder="crop",
        layer=functools.partial(OffsetConv, edge_dim=3),
    )
    assert plain(b).shape == (24, 5)
