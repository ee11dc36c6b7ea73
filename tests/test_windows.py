"""Egocentric windows: equal to the full local maps cropped around each robot, and back."""

from __future__ import annotations

import pytest
import torch

from d2coplan.world import WorldConfig, local_maps, sample_scenes
from d2coplan.world.windows import (
    crop_windows,
    local_windows,
    plus_mask,
    window_size,
    windows_to_maps,
    windows_union,
)

WORLDS = [WorldConfig(), WorldConfig(grid=40, step=8, sensing_range=3, comm_range=12.0)]


def _loop_window(targets: torch.Tensor, r: int, c: int, half: int) -> torch.Tensor:
    """Reference: cell by cell, zero off the grid."""
    g = targets.shape[-1]
    w = 2 * half + 1
    out = torch.zeros(w, w, dtype=targets.dtype)
    for u in range(w):
        for v in range(w):
            rr, cc = r - half + u, c - half + v
            if 0 <= rr < g and 0 <= cc < g:
                out[u, v] = targets[rr, cc]
    return out


@pytest.mark.parametrize("world", WORLDS)
def test_windows_equal_cropped_local_maps(world: WorldConfig) -> None:
    s = sample_scenes(world, 3, 7, torch.Generator().manual_seed(2))
    g = world.grid
    s.robots[0, :4] = torch.tensor([[0, 0], [g - 1, g - 1], [0, g - 1], [g // 2, 0]])
    win = local_windows(world, s.robots, s.targets)
    assert win.shape == (3, 7, window_size(world), window_size(world)) and win.dtype == torch.bool
    maps = local_maps(world, s)
    half = window_size(world) // 2
    for b in range(3):
        for i in range(7):
            r, c = s.robots[b, i].tolist()
            assert torch.equal(win[b, i].float(), _loop_window(maps[b, i], r, c, half))
    # and back: the full local maps, exactly
    assert torch.equal(windows_to_maps(world, win[:, :, None].float(), s.robots)[:, :, 0], maps)


def test_windows_keep_counts_and_channels() -> None:
    world = WORLDS[1]
    s = sample_scenes(world, 2, 5, torch.Generator().manual_seed(3))
    counts = s.targets.long() * torch.randint(1, 4, s.targets.shape, generator=torch.Generator())
    win = local_windows(world, s.robots, counts)
    assert win.dtype == torch.long
    assert torch.equal(win > 0, local_windows(world, s.robots, s.targets))
    stacked = torch.stack([counts, 2 * counts], dim=1)  # [B, C, G, G]
    both = crop_windows(stacked, s.robots, window_size(world) // 2)
    assert both.shape[:3] == (2, 5, 2)
    assert torch.equal(both[:, :, 1], 2 * both[:, :, 0])


def test_plus_mask_shape() -> None:
    m = plus_mask(WorldConfig())
    # arms 13 x 53 each, overlapping in the 13 x 13 stay box
    assert int(m.sum()) == 2 * 13 * 53 - 13 * 13
    assert bool(m[26, 0]) and bool(m[0, 26]) and not bool(m[0, 0])


@pytest.mark.parametrize("dtype", [torch.bool, torch.uint8, torch.float32])
def test_windows_union_is_the_max_of_the_full_maps(dtype: torch.dtype) -> None:
    """Against the O(N G^2) path: every window written back to a full map, then max over robots."""
    world = WORLDS[1]
    s = sample_scenes(world, 3, 9, torch.Generator().manual_seed(4))
    g = world.grid
    s.robots[0, :3] = torch.tensor([[0, 0], [g - 1, g - 1], [0, g - 1]])
    counts = s.targets.to(torch.uint8) * torch.randint(1, 5, s.targets.shape, dtype=torch.uint8)
    values = counts.bool() if dtype == torch.bool else counts.to(dtype)
    both = torch.stack([values, values.flip(-1)], dim=1)  # [B, 2, G, G]: channels too
    win = local_windows(world, s.robots, both)  # [B, N, 2, W, W]
    got = windows_union(world, win, s.robots)
    full = windows_to_maps(world, win, s.robots)  # [B, N, 2, G, G]
    want = full.any(1) if dtype == torch.bool else full.amax(1)
    assert got.dtype == dtype and got.shape == (3, 2, g, g) and torch.equal(got, want)
    assert torch.equal(windows_union(world, win[:, :, 0], s.robots), want[:, 0])
