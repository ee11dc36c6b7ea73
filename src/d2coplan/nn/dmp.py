"""Differentiable Map Predictor (DMP): the last H local maps in, the next-step occupancy out.

Paper: a 4-layer CNN with 8, 16, 4, 2 channels and same padding, two logits per cell (free,
occupied); the occupied-class softmax probability, masked to the robot's window, is the planner's
input map. Standalone loss: cross-entropy weighted 1:10 free:occupied.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

FREE, OCCUPIED = 0, 1


def _box_index(pos: torch.Tensor, size: int, width: int) -> torch.Tensor:
    """Flat indices ``[n, size*size]`` of the ``size x size`` boxes whose top-left corners are
    ``pos [n, 2]`` in a row-major image of row length ``width``."""
    ar = torch.arange(size, device=pos.device)
    idx = (pos[:, 0, None, None] + ar[None, :, None]) * width + (pos[:, 1, None, None] + ar)
    return idx.reshape(pos.shape[0], size * size)


def in_grid(pos: torch.Tensor, size: int, grid: int) -> torch.Tensor:
    """Which cells of the ``size x size`` boxes centred on cells ``pos [n, 2]`` lie on a
    ``grid x grid`` world: bool ``[n, 1, size, size]``."""
    ar = torch.arange(size, device=pos.device) - size // 2
    rows = (pos[:, 0, None] + ar >= 0) & (pos[:, 0, None] + ar < grid)
    cols = (pos[:, 1, None] + ar >= 0) & (pos[:, 1, None] + ar < grid)
    return rows[:, None, :, None] & cols[:, None, None, :]


class DMP(nn.Module):
    """Conv kxk (same padding) -> ReLU -> ... -> Conv: ``[n, H, G, G] -> logits [n, 2, G, G]``.

    ``channels`` lists every layer's output channels; the last must be 2 (free, occupied). There is
    no ReLU after the last layer (it outputs logits).

    With ``window`` (the half-width ``step + sensing_range`` of the box holding a robot's plus
    window) set and robot cells ``pos`` given, the network runs only on a crop of that box plus a
    halo of ``(layers - 1) * (kernel_size // 2)`` cells, with activations outside the grid zeroed
    after every layer as the dense zero padding does. Inside the box the logits then equal the dense
    ones exactly (inputs must be zero outside the box, as histories are); outside it they are 0.
    """

    def __init__(
        self,
        in_channels: int = 3,
        channels: Sequence[int] = (8, 16, 4, 2),
        kernel_size: int = 3,
        window: int | None = None,
    ) -> None:
        super().__init__()
        channels = tuple(int(c) for c in channels)
        if not channels or channels[-1] != 2:
            raise ValueError(f"channels={channels} must end with 2 (free, occupied logits)")
        if kernel_size < 1 or kernel_size % 2 == 0:
            raise ValueError(f"kernel_size={kernel_size} must be odd and >= 1 (same padding)")
        if in_channels < 1:
            raise ValueError(f"in_channels={in_channels} is out of range; allowed: >= 1")
        if window is not None and window < 0:
            raise ValueError(f"window={window} is out of range; allowed: >= 0 or None")
        self.in_channels, self.channels, self.kernel_size = in_channels, channels, kernel_size
        self.window = window
        self.halo = (len(channels) - 1) * (kernel_size // 2)
        layers: list[nn.Module] = []
        c_in = in_channels
        for i, c in enumerate(channels):
            layers.append(nn.Conv2d(c_in, c, kernel_size, padding=kernel_size // 2))
            if i < len(channels) - 1:
                layers.append(nn.ReLU())
            c_in = c
        self.net = nn.Sequential(*layers)
        self.reset_parameters()

    SPEC_KEYS = ("in_channels", "channels", "kernel_size", "window")

    @property
    def spec(self) -> dict:
        """Plain data that rebuilds this DMP (:meth:`from_spec`), for checkpoints."""
        return {
            "in_channels": self.in_channels,
            "channels": list(self.channels),
            "kernel_size": self.kernel_size,
            "window": self.window,
        }

    @classmethod
    def from_spec(cls, spec: object, source: str = "spec") -> DMP:
        """A fresh DMP from :attr:`spec` data; raises naming ``source`` unless it has exactly the
        spec's keys."""
        if not isinstance(spec, dict) or set(spec) != set(cls.SPEC_KEYS):
            raise ValueError(
                f"{source} has no valid DMP spec (expected keys {sorted(cls.SPEC_KEYS)})"
            )
        return cls(**spec)

    def reset_parameters(self) -> None:
        """Xavier-normal weights, zero biases (as the planner's initialisation)."""
        for m in self.net:
            if isinstance(m, nn.Conv2d):
                nn.init.xavier_normal_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor, pos: torch.Tensor | None = None) -> torch.Tensor:
        """Per-cell free/occupied logits ``[n, 2, G, G]`` from stacked history ``[n, H, G, G]``
        (on a crop around ``pos [n, 2]`` when given and ``window`` is set, see the class docstring)."""
        if x.dim() != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f"DMP expects [n, {self.in_channels}, G, G] history, got {tuple(x.shape)}"
            )
        if pos is None or self.window is None:
            # channels-last is about twice as fast for these thin convs on CPU (same numbers)
            return self.net(x.contiguous(memory_format=torch.channels_last))
        return self._forward_crop(x, pos.long())

    def _box_logits(self, a: torch.Tensor, pos: torch.Tensor, grid: int) -> torch.Tensor:
        """Logits ``[n, 2, 2w+1, 2w+1]`` on the box of half-width ``w`` around cells ``pos [n, 2]``
        from inputs ``a [n, H, s, s]`` on the box of half-width ``r = w + halo`` (``s = 2r + 1``),
        zeroing activations beyond the grid's border after every conv (as the dense zero padding)."""
        s, h = a.shape[-1], self.halo
        a = a.contiguous(memory_format=torch.channels_last)
        ingrid = in_grid(pos, s, grid).to(a.dtype)
        for m in self.net:
            a = m(a)
            if isinstance(m, nn.Conv2d):
                a = a * ingrid  # the dense conv sees zeros beyond the grid border
        return a[:, :, h : s - h, h : s - h]  # exact on the box of half-width w

    def _forward_crop(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        n, _, g, _ = x.shape
        w, h = self.window, self.halo
        r = w + h
        s = 2 * r + 1
        # crop in the grid zero-padded by r: the crop of robot p starts at padded cell p
        xp = F.pad(x, (r, r, r, r))
        idx = _box_index(pos, s, g + 2 * r)
        crop = xp.flatten(2).gather(2, idx[:, None].expand(-1, x.shape[1], -1))
        if crop.abs().sum() != x.abs().sum():
            raise ValueError(f"DMP crop: inputs must be zero outside the box of half-width {w}")
        inner = self._box_logits(crop.view(n, x.shape[1], s, s), pos, g).reshape(n, 2, -1)
        out = inner.new_zeros(n, 2, (g + 2 * w) ** 2)
        out = out.scatter(
            2, _box_index(pos, 2 * w + 1, g + 2 * w)[:, None].expand(-1, 2, -1), inner
        )
        return out.view(n, 2, g + 2 * w, g + 2 * w)[:, :, w : w + g, w : w + g]

    def forward_window(self, x: torch.Tensor, pos: torch.Tensor, grid: int) -> torch.Tensor:
        """Logits ``[n, 2, W, W]`` on each robot's egocentric window from its history windows
        ``x [n, H, W, W]`` centred on cells ``pos [n, 2]`` of a ``grid x grid`` world.

        Equals the dense forward cropped to the window whenever the dense inputs are zero outside
        the window's square (what a robot observes): the network runs on the window plus a zero
        halo, with activations beyond the grid's border zeroed. Memory O(n W^2), never
        ``[n, H, G, G]``; the window's side sets ``w`` (any odd ``W``).
        """
        if x.dim() != 4 or x.shape[1] != self.in_channels or x.shape[-1] != x.shape[-2]:
            raise ValueError(
                f"DMP.forward_window expects [n, {self.in_channels}, W, W] history windows, got "
                f"{tuple(x.shape)}"
            )
        if x.shape[-1] % 2 == 0:
            raise ValueError(f"window side {x.shape[-1]} must be odd (2 w + 1)")
        h = self.halo
        return self._box_logits(F.pad(x, (h, h, h, h)), pos.long(), int(grid))

    def occupancy(
        self,
        x: torch.Tensor,
        window: torch.Tensor | None = None,
        pos: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The planner's input map: occupied probability ``[n, 1, G, G]``, zero outside ``window``."""
        return occupancy_probability(self(x, pos), window)

    def occupancy_window(
        self, x: torch.Tensor, pos: torch.Tensor, grid: int, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Occupied probability on egocentric windows ``[n, 1, W, W]`` from history windows
        ``x [n, H, W, W]`` (:meth:`forward_window`), zero outside bool ``mask`` (``[W, W]``, e.g.
        the plus window, or ``[n, 1, W, W]``) when given, and zero on cells beyond the grid."""
        p = torch.softmax(self.forward_window(x, pos, grid), dim=1)[:, OCCUPIED : OCCUPIED + 1]
        p = p * in_grid(pos.long(), x.shape[-1], int(grid)).to(p.dtype)
        return p if mask is None else p * mask.to(p.dtype)

    def __repr__(self) -> str:
        return (
            f"DMP(in_channels={self.in_channels}, channels={list(self.channels)}, "
            f"kernel_size={self.kernel_size}, window={self.window})"
        )


def reach_mask(window: torch.Tensor, speed: int) -> torch.Tensor:
    """Cells within ``speed`` (Chebyshev) of a cell holding a target in ``window`` (``[n, W, W]``
    counts or bool): bool ``[n, 1, W, W]``, the cells a seen target can occupy one step later
    (docs/conventions.md: each velocity component is at most ``speed``; reflection keeps it)."""
    if isinstance(speed, bool) or not isinstance(speed, int) or speed < 0:
        raise ValueError(f"speed={speed!r} is out of range; allowed: an int >= 0")
    if window.dim() != 3:
        raise ValueError(f"reach_mask expects windows [n, W, W], got {tuple(window.shape)}")
    seen = (window > 0).float()[:, None]
    return F.max_pool2d(seen, 2 * speed + 1, stride=1, padding=speed) > 0


def occupancy_probability(logits: torch.Tensor, window: torch.Tensor | None = None) -> torch.Tensor:
    """Softmax probability of the occupied class, ``[n, 1, G, G]``; zero outside bool ``window``
    (``[n, 1, G, G]`` or ``[n, G, G]``) when given."""
    p = torch.softmax(logits, dim=1)[:, OCCUPIED : OCCUPIED + 1]
    if window is not None:
        p = p * window.reshape(p.shape).to(p.dtype)
    return p


def weighted_map_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    weights: Sequence[float] = (1.0, 10.0),
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Class-weighted cross-entropy of logits ``[n, 2, G, G]`` against occupancy ``[n, 1, G, G]``.

    ``sum_c w[y_c] * -log softmax(logits_c)[y_c] / sum_c w[y_c]`` over cells ``c`` (inside bool
    ``mask`` when given, e.g. the robots' windows), with ``w = weights`` = (free, occupied); the
    normalisation is PyTorch's weighted mean. Targets hold occupancy: any value > 0 is occupied.
    """
    y = (target.reshape(logits.shape[0], *logits.shape[2:]) > 0).long()
    w = torch.as_tensor(weights, dtype=logits.dtype, device=logits.device)
    per_cell = F.cross_entropy(logits, y, reduction="none")  # [n, G, G]
    cw = w[y]
    if mask is not None:
        cw = cw * mask.reshape(y.shape).to(cw.dtype)
    return (cw * per_cell).sum() / cw.sum().clamp_min(torch.finfo(cw.dtype).tiny)


@torch.no_grad()
def map_iou(
    prob: torch.Tensor,
    target: torch.Tensor,
    threshold: float = 0.5,
    mask: torch.Tensor | None = None,
) -> tuple[int, int]:
    """Intersection and union counts of ``prob > threshold`` with occupancy ``target > 0`` (inside
    ``mask`` when given), summed over the batch: IoU = intersection / union (1.0 when both empty).

    Counts rather than a ratio so that an IoU over many batches is the ratio of the sums.
    """
    pred = prob.reshape(target.shape) > threshold
    true = target > 0
    if mask is not None:
        m = mask.reshape(target.shape).bool()
        pred, true = pred & m, true & m
    return int((pred & true).sum()), int((pred | true).sum())


class DMPPlanner(nn.Module):
    """The differentiable chain DMP -> planner: ``forward(batch) -> action logits [n, A]``.

    Reads ``batch.x`` (history ``[n, H, G, G]``), ``batch.window`` (bool ``[n, 1, G, G]``) and
    ``batch.pos``; the planner sees the same batch with ``x`` replaced by the DMP's masked
    occupancy probability ``[n, 1, G, G]``, so the action loss back-propagates into the DMP.
    """

    def __init__(self, dmp: DMP, planner: nn.Module) -> None:
        super().__init__()
        self.dmp, self.planner = dmp, planner

    def maps(self, batch) -> torch.Tensor:
        """The planner's input maps: ``[n, 1, G, G]``."""
        pos = batch.pos.long() if getattr(batch, "pos", None) is not None else None
        return self.dmp.occupancy(batch.x, batch.window, pos)

    def forward(self, batch) -> torch.Tensor:
        """Action logits ``[n, A]``."""
        planned = copy.copy(batch)  # shallow: shares every tensor but x
        planned.x = self.maps(batch)
        return self.planner(planned)
