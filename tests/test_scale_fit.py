"""The "cannot fit" error of the full-map encoder: fires before allocating, names the estimate and
the alternative; the crop encoder runs the same big world."""

from __future__ import annotations

import pytest
import torch

import d2coplan.nn.encoder as enc_mod
from d2coplan.nn import D2CoPlan
from d2coplan.nn.encoder import (
    CropMapEncoder,
    FullMapEncoder,
    TooLargeError,
    check_fits,
    full_map_bytes,
    memory_limit_bytes,
)


def _no_maps(*args, **kwargs):
    raise AssertionError("window_maps (the O(n G^2) allocation) ran before the fit check")


def test_full_encoder_at_1000_robots_on_1000_grid_refuses_before_allocating(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("D2COPLAN_MEMORY_LIMIT_GIB", "4")
    monkeypatch.setattr(enc_mod, "window_maps", _no_maps)
    enc = FullMapEncoder(grid=1000)
    windows = torch.zeros(1000, 1, 53, 53)  # 11 MB of windows; their full maps would be ~4 GB
    pos = torch.randint(0, 1000, (1000, 2)).float()
    with pytest.raises(TooLargeError, match=r"full-map encoder on 1000 maps of 1000 x 1000") as e:
        enc(windows, pos)
    msg = str(e.value)
    est = full_map_bytes(1000, 1, 1000, 26, (4, 8, 16))
    assert f"about {est / 2**30:.2f} GiB" in msg and est > 4 * 2**30
    assert "crop encoder" in msg and "limit of 4.00 GiB" in msg
    # the crop encoder takes the same windows
    crop = CropMapEncoder(grid=1000).eval()
    with torch.no_grad():
        assert crop(windows, pos).shape == (1000, crop.out_features)


def test_tiny_limit_fires_before_any_allocation(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("D2COPLAN_MEMORY_LIMIT_GIB", "1e-6")
    monkeypatch.setattr(enc_mod, "window_maps", _no_maps)
    net = D2CoPlan(grid=100, encoder="full", gnn_features=(8, 4))
    windows = torch.zeros(4, 1, 53, 53)
    with pytest.raises(TooLargeError, match=r"GiB.*crop encoder"):
        net.encoder(windows, torch.full((4, 2), 50.0))


def test_fits_under_the_default_limit_and_estimate_is_monotone(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("D2COPLAN_MEMORY_LIMIT_GIB", raising=False)
    assert memory_limit_bytes() > 0
    enc = FullMapEncoder(grid=100).eval()
    with torch.no_grad():  # paper scale: a few MB, far under any limit
        assert enc(torch.zeros(20, 1, 53, 53), torch.full((20, 2), 50.0)).shape == (20, 1600)
    small = full_map_bytes(20, 1, 100, 26, (4, 8, 16))
    assert small < 64 * 2**20
    assert full_map_bytes(40, 1, 100, 26, (4, 8, 16)) == 2 * small
    assert full_map_bytes(20, 1, 200, 26, (4, 8, 16)) > 3 * small
    dense = full_map_bytes(20, 1, 100, 26, (4, 8, 16), sparse_first_conv=False)
    assert dense > small
    check_fits(10, "x", "y", limit=10)
    with pytest.raises(TooLargeError, match=r"x needs about 0.00 GiB.*; y"):
        check_fits(11, "x", "y", limit=10)
