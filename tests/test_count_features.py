"""Exact count features: footprint counts, sub-box sums and pair overlaps vs brute-force loops."""

from __future__ import annotations

import functools

import pytest
import torch

from d2coplan.data import scenes_to_batch
from d2coplan.nn import D2CoPlan
from d2coplan.nn.counts import (
    CountEncoder,
    FootprintCounts,
    PairOverlaps,
    egocentric_crops,
    footprint_offsets,
    sub_boxes,
)
from d2coplan.nn.greedy_conv import GreedyConv
from d2coplan.pipeline.planner import scored_every_epoch
from d2coplan.world import WorldConfig, footprints, local_map_masks, local_maps, sample_scenes

WORLD = WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)


@pytest.fixture(scope="module")
def batch():
    """Six scenes of 7 robots on the small world, with robots forced onto borders and corners."""
    scenes = sample_scenes(WORLD, 6, 7, torch.Generator().manual_seed(3))
    scenes.robots[0, 0] = torch.tensor([0, 0])
    scenes.robots[0, 1] = torch.tensor([39, 2])
    scenes.robots[1, 2] = torch.tensor([5, 39])
    scenes.robots[2, :3] = torch.tensor([[20, 20], [20, 20], [24, 27]])  # shared cell, close pair
    # full local maps in x (the brute-force references index the grid); the network reads windows
    return scenes, scenes_to_batch(WORLD, scenes, maps=local_maps(WORLD, scenes)[:, :, None])


def _box_sum(t: torch.Tensor, b: torch.Tensor) -> float:
    return (
        float(t[b[0] : b[1] + 1, b[2] : b[3] + 1].sum()) if b[0] <= b[1] and b[2] <= b[3] else 0.0
    )


def test_footprint_counts_equal_brute_force(batch, one_thread):
    scenes, b = batch
    counts = FootprintCounts(WORLD.step, WORLD.sensing_range, scale=1.0)(b.x, b.pos)
    fp = footprints(WORLD, scenes).reshape(-1, 5, 4)
    targets = scenes.targets.repeat_interleave(scenes.n_robots, 0)
    want = torch.tensor(
        [[_box_sum(targets[i], fp[i, a]) for a in range(5)] for i in range(len(fp))]
    )
    assert torch.equal(counts[:, :5], want)


def test_sub_boxes_partition_the_window():
    boxes = sub_boxes(WORLD.step, WORLD.sensing_range, arm_splits=3, center_splits=2)
    assert len(boxes) == 2 * (4 * 3 + 2)
    h = WORLD.step + WORLD.sensing_range
    cover = torch.zeros(2 * h + 1, 2 * h + 1, dtype=torch.long)
    for r0, r1, c0, c1 in boxes.tolist():
        cover[r0 + h : r1 + h + 1, c0 + h : c1 + h + 1] += 1
    robot = torch.zeros(1, 2, dtype=torch.long) + 20
    plus = local_map_masks(WORLD, robot[None])[0, 0]
    want = egocentric_crops(plus[None, None].float(), robot.float(), h)[0, 0]
    assert torch.equal(cover, want.long())  # every plus cell exactly once, nothing outside


def test_sub_box_sums_equal_brute_force(batch):
    scenes, b = batch
    layer = FootprintCounts(WORLD.step, WORLD.sensing_range, scale=1.0)
    got = layer(b.x, b.pos)[:, 5:]
    rel = layer.boxes[5:]
    targets = scenes.targets.repeat_interleave(scenes.n_robots, 0)
    pos = b.pos.long()
    for i in range(0, len(pos), 5):
        absb = rel + torch.stack([pos[i, 0], pos[i, 0], pos[i, 1], pos[i, 1]])
        absb = torch.stack(
            [
                absb[:, 0].clamp(min=0),
                absb[:, 1].clamp(max=39),
                absb[:, 2].clamp(min=0),
                absb[:, 3].clamp(max=39),
            ],
            dim=1,
        )
        want = torch.tensor([_box_sum(targets[i], bx) for bx in absb])
        assert torch.equal(got[i], want), i
    # the sub-boxes hold the whole local map
    assert torch.allclose(got.sum(1), b.x.flatten(1).sum(1))


def test_pair_overlaps_equal_brute_force(batch):
    scenes, b = batch
    feats = PairOverlaps(WORLD.step, WORLD.sensing_range, WORLD.comm_range, scale=1.0)(
        b.x, b.pos, b.edge_index
    )
    fp = footprints(WORLD, scenes).reshape(-1, 5, 4)
    targets = scenes.targets.repeat_interleave(scenes.n_robots, 0)
    assert feats.shape == (b.edge_index.shape[1], 28)
    assert b.edge_index.shape[1] > 10
    for k, (j, i) in enumerate(b.edge_index.T.tolist()):
        off = b.pos[j] - b.pos[i]
        assert torch.allclose(feats[k, :2], off / WORLD.comm_range)
        for a in range(5):
            for c in range(5):
                inter = torch.stack(
                    [
                        torch.maximum(fp[i, a, 0], fp[j, c, 0]),
                        torch.minimum(fp[i, a, 1], fp[j, c, 1]),
                        torch.maximum(fp[i, a, 2], fp[j, c, 2]),
                        torch.minimum(fp[i, a, 3], fp[j, c, 3]),
                    ]
                )
                assert float(feats[k, 3 + 5 * a + c]) == _box_sum(targets[i], inter), (k, a, c)


def test_pair_overlaps_without_edges():
    x = torch.zeros(3, 1, 40, 40)
    pos = torch.tensor([[0.0, 0.0], [10.0, 10.0], [39.0, 39.0]])
    out = PairOverlaps(WORLD.step, WORLD.sensing_range, WORLD.comm_range)(
        x, pos, torch.zeros(2, 0, dtype=torch.long)
    )
    assert out.shape == (0, 28)


def test_window_inputs_give_the_same_features(batch):
    _, b = batch
    h = WORLD.step + WORLD.sensing_range
    win = egocentric_crops(b.x, b.pos, h)
    enc = CountEncoder(grid=WORLD.grid, step=WORLD.step, sensing_range=WORLD.sensing_range)
    assert torch.equal(enc(win, b.pos), enc(b.x, b.pos))
    edges = PairOverlaps(WORLD.step, WORLD.sensing_range, WORLD.comm_range)
    assert torch.equal(edges(win, b.pos, b.edge_index), edges(b.x, b.pos, b.edge_index))
    with pytest.raises(ValueError, match="windows"):
        enc(b.x[..., :30, :30], b.pos)


def test_footprint_offsets_match_world():
    robots = torch.tensor([[[20, 20]]])
    fp = footprints(WORLD, robots)[0, 0]
    assert torch.equal(footprint_offsets(WORLD.step, WORLD.sensing_range) + 20, fp)


@pytest.mark.parametrize("cnn", [(), (4, 8)])
def test_count_encoder_in_d2coplan_trains(batch, cnn, one_thread):
    _, b = batch
    model = D2CoPlan(
        grid=WORLD.grid,
        step=WORLD.step,
        sensing_range=WORLD.sensing_range,
        gnn_features=(16, 8),
        encoder=functools.partial(CountEncoder, cnn_channels=list(cnn)),
    )
    logits = model(b)
    assert logits.shape == (b.pos.shape[0], 5)
    assert model.spec["encoder"]["cnn_channels"] == list(cnn)
    logits.sum().backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None for g in grads)
    # rebuilt from its spec, the model takes the same state dict and gives the same logits
    clone = D2CoPlan.from_spec(model.spec)
    clone.load_state_dict(model.state_dict())
    model.eval(), clone.eval()
    assert torch.allclose(model(b), clone(b))


def _counts_model(cnn=()):
    torch.manual_seed(0)
    return D2CoPlan(
        grid=WORLD.grid,
        step=WORLD.step,
        sensing_range=WORLD.sensing_range,
        comm_range=WORLD.comm_range,
        gnn_features=(16, 8),
        layer=GreedyConv,
        edges=PairOverlaps,
        encoder=functools.partial(CountEncoder, cnn_channels=list(cnn)),
    )


def test_fixed_inputs_give_the_same_logits_bit_for_bit(batch, one_thread):
    _, b = batch
    model = _counts_model().eval()
    assert model.inputs_fixed()
    fixed = model.fixed_inputs(b)
    assert getattr(fixed, "x", None) is None and getattr(b, "x", None) is not None
    assert fixed.encoded.shape == (b.pos.shape[0], model.encoder.out_features)
    assert torch.equal(model(fixed), model(b))
    # the encoder ran as in eval mode even when the model trains (dropout would not apply)
    model.train()
    assert torch.equal(model.fixed_inputs(b).encoded, fixed.encoded)
    # a learning encoder (the counts with a CNN) has no fixed inputs
    learning = _counts_model(cnn=(4, 8))
    assert not learning.inputs_fixed()
    with pytest.raises(ValueError, match="without state"):
        learning.fixed_inputs(b)


def test_validation_batches_are_built_once_and_score_the_same(batch, one_thread):
    _, b = batch
    calls = []

    def make():
        calls.append(1)
        return iter([b, b])

    model = _counts_model().eval()
    kept = scored_every_epoch(model, make)
    first, second = kept(), kept()
    assert first is second and len(first) == 2 and len(calls) == 1
    assert all(torch.equal(model(f), model(b)) for f in first)
    assert scored_every_epoch(_counts_model(cnn=(4, 8)), make) is make
