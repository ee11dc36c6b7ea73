"""The differentiable map predictor: shapes, crop == dense, the weighted loss, IoU, mappers."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from d2coplan.mappers import DMPMapper, MappedPlanner, OracleMapper
from d2coplan.nn.dmp import DMP, map_iou, occupancy_probability, reach_mask, weighted_map_loss
from d2coplan.nn.encoder import node_windows
from d2coplan.planners import DecentralizedGreedy, Expert
from d2coplan.world import Scenes, WorldConfig, coverage, local_map_masks, local_maps
from d2coplan.world.motion import sample_episodes

CFG = WorldConfig(grid=40, sensing_range=3, step=8, comm_range=10.0, moving=True)
WINDOW = CFG.step + CFG.sensing_range


def test_dmp_keeps_map_size_and_layers() -> None:
    m = DMP(in_channels=3)
    convs = [c for c in m.net if isinstance(c, nn.Conv2d)]
    assert [c.out_channels for c in convs] == [8, 16, 4, 2]
    assert sum(isinstance(c, nn.ReLU) for c in m.net) == 3  # between layers, not after the logits
    for g in (17, 40):
        assert m(torch.rand(5, 3, g, g)).shape == (5, 2, g, g)
    with pytest.raises(ValueError, match="end with 2"):
        DMP(channels=(8, 4))
    with pytest.raises(ValueError, match=r"\[n, 3, G, G\]"):
        m(torch.rand(2, 1, 10, 10))


def test_crop_equals_dense_inside_the_window_also_at_borders() -> None:
    torch.manual_seed(0)
    ep = sample_episodes(CFG, 3, 6, torch.Generator().manual_seed(0))
    ep.robots[0, :4] = torch.tensor([[0, 0], [39, 39], [0, 20], [25, 39]])
    n = 3 * 6
    x = ep.history(CFG).reshape(n, 3, 40, 40)
    win = local_map_masks(CFG, ep.robots).reshape(n, 1, 40, 40)
    m = DMP(in_channels=3, window=WINDOW)
    for p in m.parameters():  # non-zero biases, so that cropping errors would show
        nn.init.normal_(p)
    dense = m(x)
    crop = m(x, ep.robots.reshape(n, 2))
    assert torch.allclose(
        occupancy_probability(dense, win), occupancy_probability(crop, win), atol=1e-6
    )
    with pytest.raises(ValueError, match="zero outside"):
        m(torch.ones(n, 3, 40, 40), ep.robots.reshape(n, 2))


def test_window_forward_equals_dense_inside_the_window_also_at_borders() -> None:
    """The DMP on history windows (plus a zero halo) gives the dense logits on each window."""
    torch.manual_seed(1)
    ep = sample_episodes(CFG, 3, 6, torch.Generator().manual_seed(2))
    ep.robots[0, :4] = torch.tensor([[0, 0], [39, 39], [0, 20], [25, 39]])
    n, pos = 3 * 6, ep.robots.reshape(18, 2)
    x = ep.history(CFG).reshape(n, 3, 40, 40)
    m = DMP(in_channels=3, kernel_size=5)  # no crop window: the dense path is the reference
    for p in m.parameters():
        nn.init.normal_(p)
    dense = node_windows(m(x), pos, WINDOW)
    win = m.forward_window(node_windows(x, pos, WINDOW), pos, CFG.grid)
    assert win.shape == (n, 2, 2 * WINDOW + 1, 2 * WINDOW + 1)
    torch.testing.assert_close(win, dense, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="history windows"):
        m.forward_window(torch.zeros(n, 2, 23, 23), pos, CFG.grid)


def test_mapper_windows_are_its_maps_cropped_and_belief_their_union() -> None:
    ep = sample_episodes(CFG, 4, 9, torch.Generator().manual_seed(3))
    ep.robots[1, :3] = torch.tensor([[0, 0], [39, 0], [39, 39]])
    for crop in (True, False):
        torch.manual_seed(0)
        mapper = DMPMapper(DMP(window=WINDOW if crop else None), CFG, chunk=7)
        for p in mapper.dmp.parameters():
            nn.init.normal_(p, std=0.3)
        maps, win = mapper.maps(ep), mapper.windows(ep)
        want = node_windows(maps.reshape(36, 1, 40, 40), ep.robots.reshape(36, 2), WINDOW)
        torch.testing.assert_close(win.reshape(want.shape), want, atol=1e-6, rtol=1e-6)
        dense_belief = (maps[:, :, 0] > mapper.threshold).any(1)
        assert dense_belief.sum() > 0 and torch.equal(mapper.belief(ep).targets, dense_belief)
        # several thresholds from one DMP pass: each the dense union at its own threshold
        ts = [0.1, 0.5, 0.9]
        for t, scenes in zip(ts, mapper.beliefs(ep, ts), strict=True):
            assert torch.equal(scenes.targets, (maps[:, :, 0] > t).any(1))
            assert torch.equal(scenes.robots, ep.robots)


def test_weighted_cross_entropy_by_hand() -> None:
    # a 1 x 2 x 2 map: cells (free, occupied, occupied, free)
    logits = torch.tensor([[[[2.0, 0.0], [1.0, -1.0]], [[0.0, 1.0], [3.0, 0.5]]]])
    target = torch.tensor([[[[0.0, 1.0], [1.0, 0.0]]]])
    z = logits[0].reshape(2, 4)
    y = [0, 1, 1, 0]
    w = [1.0, 10.0]
    nll = [math.log(math.exp(z[0, c]) + math.exp(z[1, c])) - float(z[y[c], c]) for c in range(4)]
    want = sum(w[y[c]] * nll[c] for c in range(4)) / sum(w[y[c]] for c in range(4))
    got = weighted_map_loss(logits, target, weights=(1, 10))
    assert got.item() == pytest.approx(want, rel=1e-6)
    # unweighted, and restricted to a mask (only the first two cells)
    assert weighted_map_loss(logits, target, (1, 1)).item() == pytest.approx(sum(nll) / 4, rel=1e-6)
    mask = torch.tensor([[[[True, True], [False, False]]]])
    want_m = (nll[0] + 10 * nll[1]) / 11
    assert weighted_map_loss(logits, target, (1, 10), mask).item() == pytest.approx(
        want_m, rel=1e-6
    )


def test_iou_counts() -> None:
    prob = torch.tensor([[[[0.9, 0.6], [0.2, 0.7]]]])
    target = torch.tensor([[[[1.0, 0.0], [1.0, 1.0]]]])
    assert map_iou(prob, target) == (2, 4)
    assert map_iou(prob, target, threshold=0.65) == (2, 3)
    assert map_iou(prob, target, mask=torch.tensor([[[[True, False], [False, True]]]])) == (2, 2)


class _PerfectDMP(nn.Module):
    """Cheats: returns the next-step truth as logits (for testing the mapper plumbing)."""

    def __init__(self, truth: torch.Tensor) -> None:
        super().__init__()
        self.truth = truth
        self.w = nn.Parameter(torch.zeros(()))

    def occupancy(self, x, window, pos=None):
        return self.truth[: x.shape[0]] * window

    def occupancy_window(self, x, pos, grid, mask=None):
        win = node_windows(self.truth[: x.shape[0]], pos, x.shape[-1] // 2)
        return win if mask is None else win * mask


def test_oracle_and_dmp_mappers_compose_with_planners() -> None:
    ep = sample_episodes(CFG, 4, 5, torch.Generator().manual_seed(1))
    truth = local_maps(CFG, ep.next_scenes).reshape(20, 1, 40, 40)
    expert = MappedPlanner(OracleMapper(CFG), Expert(CFG), CFG)
    acts = expert(ep)
    assert acts.shape == (4, 5) and torch.equal(acts, Expert(CFG)(ep.next_scenes))
    # a DMP that predicts the true occupancy makes DMP + DG exactly DG on the union of windows'
    # occupancy: the DMP predicts occupancy, so a believed cell counts as one target
    assert truth.max() > 1  # the Oracle's maps count targets
    perfect = DMPMapper(_PerfectDMP((truth > 0).float()), CFG, threshold=0.5, chunk=1000)
    belief = perfect.belief(ep)
    assert belief.targets.dtype == torch.bool
    assert torch.equal(belief.targets, local_maps(CFG, ep.next_scenes).bool().any(1))
    dg = MappedPlanner(perfect, DecentralizedGreedy(CFG), CFG)(ep)
    occ = Scenes(targets=ep.next_scenes.targets > 0, robots=ep.robots, batch_size=[4])
    assert torch.equal(dg, DecentralizedGreedy(CFG)(occ))
    assert torch.equal(
        coverage(CFG, ep.next_scenes, dg),
        coverage(CFG, ep.next_scenes, DecentralizedGreedy(CFG)(occ)),
    )
    # a learned planner receives the DMP's probabilities on each robot's window
    seen = {}

    class Probe(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.w = nn.Parameter(torch.zeros(()))

        def forward(self, batch):
            seen["x"] = batch.local_window
            return torch.zeros(batch.local_window.shape[0], 5)

    MappedPlanner(perfect, Probe(), CFG, batch_size=4)(ep)
    want = node_windows((truth > 0).float(), ep.robots.reshape(20, 2), WINDOW)
    assert torch.equal(seen["x"], want)  # what the perfect DMP predicts
    # the real DMP's maps are probabilities, zero outside each robot's window
    real = DMPMapper(DMP(window=WINDOW), CFG).maps(ep)
    win = local_map_masks(CFG, ep.robots)[:, :, None]
    assert real.shape == (4, 5, 1, 40, 40) and (real[~win] == 0).all() and (real[win] > 0).all()


@pytest.mark.parametrize("speed", [0, 1, 2])
def test_reach_mask_is_the_cells_within_speed_of_a_target(speed: int) -> None:
    """Against a loop: a cell is kept iff some target cell of its window is within ``speed`` in
    both axes (the window's edge is not a wall to wrap around); bad speeds raise."""
    gen = torch.Generator().manual_seed(speed)
    win = (torch.rand(4, 9, 9, generator=gen) < 0.06).to(torch.uint8) * 2
    got = reach_mask(win, speed)
    want = torch.zeros(4, 1, 9, 9, dtype=torch.bool)
    for n, r, c in (win > 0).nonzero().tolist():
        for u in range(9):
            for v in range(9):
                want[n, 0, u, v] |= abs(u - r) <= speed and abs(v - c) <= speed
    assert torch.equal(got, want) and want.any() and not want.all()
    assert not reach_mask(torch.zeros(2, 9, 9), speed).any()
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="speed"):
            reach_mask(win, bad)
