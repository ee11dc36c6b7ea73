"""Exact box counts a robot computes from its own local map: a fixed (non-learned) feature layer.

A robot's local map is zero outside its plus-shaped window, which lies in the egocentric square of
half-width ``w = step + sensing_range`` around it. Every action footprint is a box of that square
(``(cur, next)`` box padded by ``sensing_range``; its clipping to the grid changes no count because
the square reads zero outside the grid), so the number of targets in each of the five footprints is
a sum over a fixed box of the egocentric window. :class:`FootprintCounts` computes those five
counts and sums over a partition of the plus into sub-boxes aligned with the footprint edges (so
that a neighbour's overlap with a footprint can be estimated); :class:`CountEncoder` concatenates
them (and optionally the crop CNN's features) with ``pos / grid``. :class:`PairOverlaps` computes,
for an edge ``j -> i``, the exact number of targets of i's map inside ``footprint_i(a) and
footprint_j(b)`` for all 25 action pairs; robot i knows both boxes from its own cell and the
neighbour's cell, so these are local quantities as well.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from .encoder import CropMapEncoder, node_windows

#: Unit (row, col) direction of each action (0 stay, 1 up, 2 down, 3 left, 4 right), as in world.
_DIRS = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))


def egocentric_crops(x: torch.Tensor, pos: torch.Tensor, half: int) -> torch.Tensor:
    """Windows ``[n, C, 2h+1, 2h+1]`` of maps ``x [n, C, G, G]`` centred on cells ``pos [n, 2]``.

    Cells outside the grid read as zero: the crop encoder's own crop
    (:func:`~d2coplan.nn.encoder.node_windows`), so the two encoders read the same window.
    """
    return node_windows(x, pos, half)


def as_windows(
    x: torch.Tensor, pos: torch.Tensor, half: int, grid: int | None = None
) -> torch.Tensor:
    """Egocentric windows ``[n, C, 2h+1, 2h+1]`` from full maps ``[n, C, G, G]`` or windows as given.

    Inputs whose side is ``2h+1`` (and not ``grid``) are taken to be windows centred on the robots.
    """
    side = 2 * half + 1
    if x.shape[-1] == side and x.shape[-2] == side and grid != side:
        return x
    return egocentric_crops(x, pos, half)


def footprint_offsets(step: int, sensing_range: int) -> torch.Tensor:
    """Footprint boxes relative to the robot, inclusive ``(r0, r1, c0, c1)``: long ``[5, 4]``."""
    d = torch.tensor(_DIRS, dtype=torch.long) * int(step)
    lo = torch.minimum(d, torch.zeros_like(d)) - int(sensing_range)
    hi = torch.maximum(d, torch.zeros_like(d)) + int(sensing_range)
    return torch.stack([lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1]], dim=1)


def _segments(lo: int, hi: int, parts: int) -> list[tuple[int, int]]:
    """Split the inclusive range ``[lo, hi]`` into ``parts`` contiguous near-equal segments."""
    n = hi - lo + 1
    parts = max(1, min(int(parts), n))
    cuts = [lo + (n * k) // parts for k in range(parts + 1)]
    return [(cuts[k], cuts[k + 1] - 1) for k in range(parts)]


def sub_boxes(
    step: int, sensing_range: int, arm_splits: int = 4, center_splits: int = 3
) -> torch.Tensor:
    """A partition of the plus-shaped window into boxes aligned with footprint edges: ``[M, 4]``.

    Each axis is cut into ``arm_splits`` segments per arm (``[-w, -r_s-1]`` and ``[r_s+1, w]``) and
    ``center_splits`` segments of ``[-r_s, r_s]``; the boxes are the products of segments that lie
    in the plus (``M = c (4 a + c)``), inclusive ``(r0, r1, c0, c1)`` relative to the robot.
    """
    r, w = int(sensing_range), int(step) + int(sensing_range)
    center = _segments(-r, r, center_splits)
    arms = (_segments(-w, -r - 1, arm_splits) if step > 0 else []) + (
        _segments(r + 1, w, arm_splits) if step > 0 else []
    )
    boxes = [(a[0], a[1], b[0], b[1]) for a in (*arms, *center) for b in center]
    boxes += [(a[0], a[1], b[0], b[1]) for a in center for b in arms]
    return torch.tensor(boxes, dtype=torch.long).view(-1, 4)


class FootprintCounts(nn.Module):
    """Fixed count layer: ``x [n, C, G, G], pos [n, 2] -> [n, C * (5 + M)]`` (no parameters).

    Per channel: the five footprint counts (stay, up, down, left, right), then the sums over the
    ``M`` sub-boxes of :func:`sub_boxes`, all multiplied by ``scale``. ``forward_window`` takes the
    egocentric windows directly.
    """

    def __init__(
        self,
        step: int = 20,
        sensing_range: int = 6,
        arm_splits: int = 4,
        center_splits: int = 3,
        scale: float = 1.0 / 32.0,
        in_channels: int = 1,
    ) -> None:
        super().__init__()
        self.half = int(step) + int(sensing_range)
        self.scale = float(scale)
        boxes = torch.cat(
            [
                footprint_offsets(step, sensing_range),
                sub_boxes(step, sensing_range, arm_splits, center_splits),
            ]
        )
        side = 2 * self.half + 1
        ar = torch.arange(side) - self.half
        rows = (ar[None, :] >= boxes[:, 0:1]) & (ar[None, :] <= boxes[:, 1:2])
        cols = (ar[None, :] >= boxes[:, 2:3]) & (ar[None, :] <= boxes[:, 3:4])
        ind = (rows[:, :, None] & cols[:, None, :]).reshape(len(boxes), side * side).float()
        self.register_buffer("boxes", boxes, persistent=False)
        self.register_buffer("indicator_t", ind.T.contiguous(), persistent=False)
        self.n_boxes = len(boxes)
        self.out_features = in_channels * self.n_boxes

    def extra_repr(self) -> str:
        return f"half={self.half}, boxes={self.n_boxes}, scale={self.scale}"

    def forward_window(self, windows: torch.Tensor) -> torch.Tensor:
        """Counts from egocentric windows ``[n, C, 2w+1, 2w+1]``: ``[n, C * (5 + M)]``."""
        n, c = windows.shape[:2]
        flat = windows.reshape(n * c, -1).to(self.indicator_t.dtype)
        return (flat @ self.indicator_t).view(n, c * self.n_boxes) * self.scale

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """Counts of maps ``x [n, C, G, G]`` (or windows) around cells ``pos [n, 2]``: ``[n, C * (5 + M)]``."""
        return self.forward_window(as_windows(x, pos, self.half))


class CountEncoder(nn.Module):
    """Map encoder ``x [n, C, G, G], pos [n, 2] -> [n, F]``: exact counts (+ crop CNN) + ``pos/grid``.

    ``cnn_channels=()`` drops the CNN (counts and position only); otherwise the crop encoder's CNN
    runs on the same egocentric window and its features come first. The position is normalised by
    the grid, so the same weights run on any grid (``grid_free``).
    """

    grid_free = True

    def __init__(
        self,
        in_channels: int = 1,
        grid: int = 100,
        step: int = 20,
        sensing_range: int = 6,
        arm_splits: int = 4,
        center_splits: int = 3,
        scale: float = 1.0 / 32.0,
        cnn_channels: Sequence[int] = (),
        kernel_size: int = 3,
        dropout: float = 0.2,
    ) -> None:
        super().__init__()
        self.grid = int(grid)
        self.counts = FootprintCounts(
            step, sensing_range, arm_splits, center_splits, scale, in_channels
        )
        self.half = self.counts.half
        self.cnn: nn.Module | None = None
        n_cnn = 0
        if len(cnn_channels) > 0:
            crop = CropMapEncoder(
                in_channels, cnn_channels, kernel_size, dropout, grid, step, sensing_range
            )
            self.cnn = crop.cnn
            n_cnn = crop.cnn.out_features
        self.out_features = n_cnn + self.counts.out_features + 2

    def extra_repr(self) -> str:
        return f"grid={self.grid}, out_features={self.out_features}"

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """Encode maps ``x [n, C, G, G]`` or windows ``[n, C, 2w+1, 2w+1]`` around ``pos [n, 2]``: ``[n, F]``."""
        side = 2 * self.half + 1
        if tuple(x.shape[-2:]) not in ((self.grid, self.grid), (side, side)):
            raise ValueError(
                f"maps must be [n, C, {self.grid}, {self.grid}] or windows [n, C, {side}, {side}], "
                f"got {list(x.shape)}"
            )
        win = as_windows(x, pos, self.half, self.grid)
        parts = [self.counts.forward_window(win), pos.to(win.dtype) / self.grid]
        if self.cnn is not None:
            parts.insert(0, self.cnn(win))
        return torch.cat(parts, dim=1)


def integral_image(windows: torch.Tensor) -> torch.Tensor:
    """Summed-area tables ``[n, H+1, W+1]`` (zero first row/col) of single-channel ``[n, 1, H, W]``."""
    s = windows[:, 0].cumsum(1).cumsum(2)
    return F.pad(s, (1, 0, 1, 0))


class PairOverlaps(nn.Module):
    """Edge features ``[E, 3 + 25]`` for edges ``j -> i``: offset, distance, exact pair overlaps.

    ``forward(x [n, 1, G, G] or windows, pos [n, 2], edge_index [2, E]) -> [E, 3 + 25]``: ``(p_j - p_i) /
    comm_range``, ``|p_j - p_i| / comm_range``, then ``scale`` times the number of targets of robot
    i's map inside ``footprint_i(a)`` and ``footprint_j(b)`` for ``a, b`` in 0..4 (``a``-major),
    from a summed-area table of i's egocentric window. ``overlaps=False`` keeps the first 3 only.
    """

    def __init__(
        self,
        step: int = 20,
        sensing_range: int = 6,
        comm_range: float = 20.0,
        scale: float = 1.0 / 32.0,
        overlaps: bool = True,
    ) -> None:
        super().__init__()
        self.half = int(step) + int(sensing_range)
        self.comm_range, self.scale, self.overlaps = float(comm_range), float(scale), overlaps
        self.register_buffer("fp", footprint_offsets(step, sensing_range), persistent=False)
        self.out_features = 3 + (25 if overlaps else 0)

    def forward(self, x: torch.Tensor, pos: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor:
        """Edge features ``[E, 3 (+ 25)]`` of ``edge_index [2, E]`` (row 0 source j, row 1 target i)."""
        src, dst = edge_index[0], edge_index[1]
        off = pos[src] - pos[dst]
        feats = [off / self.comm_range, off.norm(dim=1, keepdim=True) / self.comm_range]
        if self.overlaps:
            feats.append(self.overlap_counts(x, pos, edge_index) * self.scale)
        return torch.cat(feats, dim=1)

    def overlap_counts(
        self, x: torch.Tensor, pos: torch.Tensor, edge_index: torch.Tensor
    ) -> torch.Tensor:
        """Targets of i's map in ``footprint_i(a) & footprint_j(b)``: ``[E, 25]`` (``a``-major)."""
        src, dst = edge_index[0], edge_index[1]
        e, h = src.numel(), self.half
        if e == 0:
            return x.new_zeros(0, 25)
        sat = integral_image(as_windows(x[:, :1], pos, h))  # [n, S+1, S+1]
        side = 2 * h + 1
        off = (pos[src].round() - pos[dst].round()).long()  # j relative to i, [E, 2]
        fi = self.fp[:, None, :].expand(5, 5, 4)  # a-major: box of i's action a
        fj = self.fp[None, :, :].expand(5, 5, 4)  # box of j's action b (relative to j)
        shift = torch.stack([off[:, 0], off[:, 0], off[:, 1], off[:, 1]], dim=1)  # [E, 4]
        bj = fj[None] + shift[:, None, None, :]  # [E, 5, 5, 4] relative to i
        r0 = torch.maximum(fi[None, ..., 0], bj[..., 0]) + h
        r1 = torch.minimum(fi[None, ..., 1], bj[..., 1]) + h
        c0 = torch.maximum(fi[None, ..., 2], bj[..., 2]) + h
        c1 = torch.minimum(fi[None, ..., 3], bj[..., 3]) + h
        r0, c0 = r0.clamp(0, side), c0.clamp(0, side)
        r1, c1 = (r1 + 1).clamp(0, side), (c1 + 1).clamp(0, side)  # exclusive ends
        empty = (r1 <= r0) | (c1 <= c0)
        w = side + 1
        flat, base = sat.reshape(-1), (dst * (w * w))[:, None]

        def at(r: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
            return flat[base + (r * w + c).reshape(e, 25)]

        total = at(r1, c1) - at(r0, c1) - at(r1, c0) + at(r0, c0)
        return torch.where(empty.reshape(e, 25), torch.zeros_like(total), total)
