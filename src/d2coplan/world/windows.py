"""Egocentric windows: each robot's local map as a ``W x W`` crop centred on its cell.

A robot's local coverage map is zero outside its plus-shaped window, which lies inside the square
of half-width ``h = step + sensing_range`` around the robot. Storing that square instead of the
whole ``G x G`` map makes memory grow with robots x window, not robots x grid. This one
representation serves the crop encoder's batches, the env's egocentric observations and big worlds;
:func:`windows_to_maps` turns it back into full maps for the paper's full-map encoder (O(N G^2)).

Window cell ``[u, v]`` of robot ``i`` at ``(r, c)`` is grid cell ``(r - h + u, c - h + v)``; cells
off the grid read as zero.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from .config import WorldConfig


def window_half(config: WorldConfig) -> int:
    """Half-width ``h = step + sensing_range`` of the square holding a robot's plus window."""
    return int(config.step) + int(config.sensing_range)


def window_size(config: WorldConfig) -> int:
    """Side ``W = 2h + 1`` of an egocentric window (53 at paper values)."""
    return 2 * window_half(config) + 1


def plus_mask(config: WorldConfig, device: torch.device | str | None = None) -> torch.Tensor:
    """The union of the five footprints relative to the robot, before clipping: bool ``[W, W]``.

    Clipping a footprint to the grid only removes off-grid cells, which a window reads as zero, so
    this one mask serves every robot.
    """
    h, s = window_half(config), int(config.sensing_range)
    d = torch.arange(-h, h + 1, device=device).abs()
    vert = (d[:, None] <= h) & (d[None, :] <= s)
    horiz = (d[:, None] <= s) & (d[None, :] <= h)
    return vert | horiz


def crop_windows(values: torch.Tensor, robots: torch.Tensor, half: int) -> torch.Tensor:
    """Square crops of half-width ``half`` centred on ``robots``: ``[B, N, *C, W, W]``.

    ``values [B, *C, G, G]`` (any dtype), robots long ``[B, N, 2]``; off-grid cells are zero. The
    padded map is viewed as all its ``W x W`` windows (``unfold``, no copy) and only the robots'
    ones are gathered.
    """
    b, n = robots.shape[:2]
    g = values.shape[-1]
    lead = values.shape[1:-2]
    w = 2 * half + 1
    flat = values.reshape(b, -1, g, g)
    if flat.dtype == torch.bool:
        padded = F.pad(flat.view(torch.uint8), (half, half, half, half)).view(torch.bool)
    else:
        padded = F.pad(flat, (half, half, half, half))
    views = padded.unfold(2, w, 1).unfold(3, w, 1)  # [B, C, G, G, W, W]: window at each cell
    scene = torch.arange(b, device=robots.device)[:, None].expand(b, n)
    out = views[scene, :, robots[..., 0], robots[..., 1]]  # [B, N, C, W, W]
    return out.reshape(b, n, *lead, w, w)


def local_windows(config: WorldConfig, robots: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """Each robot's local map as an egocentric window: ``[B, N, *C, W, W]``, dtype of ``values``.

    ``values [B, *C, G, G]`` is the target map (bool occupancy or integer counts), robots long
    ``[B, N, 2]``. Equals :func:`~d2coplan.world.local_maps` cropped around each robot, without
    ever building ``[B, N, G, G]``.
    """
    out = crop_windows(values, robots, window_half(config))
    mask = plus_mask(config, robots.device)
    return out * mask if out.dtype != torch.bool else out & mask


def windows_to_maps(
    config: WorldConfig, windows: torch.Tensor, robots: torch.Tensor
) -> torch.Tensor:
    """Full local maps from windows: ``[..., C, W, W]`` and robots ``[..., 2]`` -> ``[..., C, G, G]``.

    Memory O(n G^2): only for the paper's full-map encoder.
    """
    h, g = window_half(config), int(config.grid)
    lead, w = windows.shape[:-3], windows.shape[-1]
    c = windows.shape[-3]
    win = windows.reshape(-1, c, w, w)
    pos = robots.reshape(-1, 2)
    n = win.shape[0]
    gp = g + 2 * h
    canvas = win.new_zeros(n, c, gp * gp)
    ar = torch.arange(w, device=win.device)
    idx = (pos[:, 0, None, None] + ar[:, None]) * gp + (pos[:, 1, None, None] + ar[None, :])
    canvas.scatter_(2, idx.reshape(n, 1, w * w).expand(n, c, w * w), win.reshape(n, c, w * w))
    full = canvas.view(n, c, gp, gp)[:, :, h : h + g, h : h + g]
    return full.reshape(*lead, c, g, g)


def windows_union(config: WorldConfig, windows: torch.Tensor, robots: torch.Tensor) -> torch.Tensor:
    """What a team's windows hold together, on the grid: ``[B, N, *C, W, W]`` and robots long
    ``[B, N, 2]`` -> ``[B, *C, G, G]``, the max over robots (``any`` for bool windows).

    Windows agree on the cells they share when they are crops of one map, so the max rebuilds that
    map inside the union of the windows. Memory O(B G^2 + B N W^2), never ``[B, N, G, G]``.
    """
    h, g = window_half(config), int(config.grid)
    b, n = robots.shape[:2]
    w = windows.shape[-1]
    lead = windows.shape[2:-2]
    is_bool = windows.dtype == torch.bool
    win = windows.view(torch.uint8) if is_bool else windows
    c = math.prod(lead)  # channels, flattened
    win = win.reshape(b, n, c, w * w).transpose(1, 2).reshape(b, c, n * w * w)
    gp = g + 2 * h
    ar = torch.arange(w, device=robots.device)
    idx = (robots[..., 0, None, None] + ar[:, None]) * gp + (robots[..., 1, None, None] + ar)
    idx = idx.reshape(b, 1, n * w * w).expand(b, c, n * w * w)
    canvas = win.new_zeros(b, c, gp * gp).scatter_reduce_(2, idx, win, "amax")
    full = canvas.view(b, c, gp, gp)[:, :, h : h + g, h : h + g].reshape(b, *lead, g, g)
    return full.bool() if is_bool else full


def history_windows(
    config: WorldConfig, maps: torch.Tensor, robots: torch.Tensor, past: torch.Tensor
) -> torch.Tensor:
    """Each robot's last ``H`` observations in the frame of its current cell: ``[B, N, H, W, W]``
    (dtype of ``maps``) from maps ``[B, H, G, G]`` of steps ``t - H + 1`` to ``t``, current cells long
    ``[B, N, 2]`` and past cells long ``[B, N, H, 2]`` (channel ``k``: the targets of step
    ``t - H + 1 + k`` inside the plus window of that step's cell, cropped around today's cell;
    what the env observes as ``("agents", "window_history")``)."""
    b, n, h = past.shape[:3]
    half = window_half(config)
    w = 2 * half + 1
    crops = crop_windows(maps, robots, half)  # [B, N, H, W, W]
    # the plus mask in the middle of a 3W x 3W canvas: cropping it around W + h + d gives the
    # plus of a cell displaced by -d, in the current frame
    canvas = torch.zeros(3 * w, 3 * w, dtype=torch.bool, device=robots.device)
    canvas[w : 2 * w, w : 2 * w] = plus_mask(config, robots.device)
    d = (robots[:, :, None] - past).clamp(-w, w)  # p_t - p_k, [B, N, H, 2]
    masks = crop_windows(canvas[None], (d + w + half).reshape(1, -1, 2), half)
    return crops * masks.view(b, n, h, w, w)
