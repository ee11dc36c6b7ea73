"""Map encoders: the paper's CNN over the full local map, and an egocentric-crop variant.

A local coverage map is zero outside the robot's plus-shaped window, which lies inside the box of
half-width ``window = step + sensing_range`` around the robot. ``MapEncoder`` uses that to run its
first block (conv -> pool) only on an aligned crop around the robot and to fill the rest of the
pooled map with the conv bias, which is what the dense first block computes there; the result is the
dense computation (same dropout masks, same gradients), only cheaper.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from .dropout import dropout as fast_dropout


def node_windows(x: torch.Tensor, pos: torch.Tensor, half: int) -> torch.Tensor:
    """Egocentric windows ``[n, C, 2h+1, 2h+1]`` centred on cells ``pos [n, 2]`` of maps ``x [n, C, G, G]``.

    Cells off the grid read as zero (the same crop as :func:`d2coplan.world.windows.crop_windows`).
    """
    padded = F.pad(x, (half, half, half, half))
    cell = pos.round().long()
    return crop_boxes(padded, cell[:, 0], cell[:, 1], 2 * half + 1)


def window_maps(windows: torch.Tensor, pos: torch.Tensor, grid: int) -> torch.Tensor:
    """Full maps ``[n, C, G, G]`` holding windows ``[n, C, W, W]`` centred on cells ``pos [n, 2]``."""
    n, c, w = windows.shape[0], windows.shape[1], windows.shape[-1]
    half = w // 2
    gp = grid + 2 * half
    cell = pos.round().long()
    ar = torch.arange(w, device=windows.device)
    idx = (cell[:, 0, None, None] + ar[:, None]) * gp + (cell[:, 1, None, None] + ar[None, :])
    canvas = windows.new_zeros(n, c, gp * gp)
    canvas = canvas.scatter(
        2, idx.reshape(n, 1, w * w).expand(n, c, w * w), windows.reshape(n, c, -1)
    )
    return canvas.view(n, c, gp, gp)[:, :, half : half + grid, half : half + grid]


GIB = float(1 << 30)


class TooLargeError(MemoryError):
    """A configuration whose estimated memory exceeds the limit, raised before allocating it."""


def memory_limit_bytes() -> int:
    """Bytes one forward pass may plan for: ``$D2COPLAN_MEMORY_LIMIT_GIB``, else half the RAM."""
    env = os.environ.get("D2COPLAN_MEMORY_LIMIT_GIB")
    if env:
        return int(float(env) * GIB)
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2
    except (ValueError, OSError, AttributeError):  # not POSIX: assume 16 GiB of RAM
        return 8 << 30


def full_map_bytes(
    n: int,
    in_channels: int,
    grid: int,
    half: int,
    channels: Sequence[int],
    kernel_size: int = 3,
    sparse_first_conv: bool = True,
    element_size: int = 4,
) -> int:
    """Estimated peak bytes of :class:`FullMapEncoder`'s forward pass on ``n`` windows (O(n G^2)).

    The full maps written from the windows (padded by ``half``) stay alive for the whole pass; on
    top of them the largest block: block 0 holds a contiguous copy of the maps and, densely, its
    conv output, pooled map and ReLU (with ``sparse_first_conv``: the copy, then the pooled bias
    canvas and its ReLU); block i > 0 its input, conv output, pooled map and ReLU. Within about
    15 % of the measured peak RSS growth (it errs low); training keeps about as much again for the backward.
    """
    chans = [int(c) for c in channels]
    k = int(kernel_size)
    maps = n * in_channels * (grid + 2 * half) ** 2
    copy = n * in_channels * grid * grid
    q = grid - k + 1
    p = q // 2
    if sparse_first_conv:
        blocks = [max(copy, 2 * n * chans[0] * p * p)]
    else:
        blocks = [copy + n * chans[0] * q * q + 2 * n * chans[0] * p * p]
    for c_in, c_out in zip(chans[:-1], chans[1:], strict=True):
        q = p - k + 1
        blocks.append(n * c_in * p * p + n * c_out * q * q + 2 * n * c_out * (q // 2) ** 2)
        p = q // 2
    return int((maps + max(blocks)) * element_size)


def check_fits(nbytes: int, what: str, alternative: str, limit: int | None = None) -> None:
    """Raise :class:`TooLargeError` naming the estimate in GiB and ``alternative`` when
    ``nbytes`` exceeds ``limit`` (default :func:`memory_limit_bytes`); call it before allocating."""
    limit = memory_limit_bytes() if limit is None else int(limit)
    if nbytes > limit:
        raise TooLargeError(
            f"{what} needs about {nbytes / GIB:.2f} GiB, over the limit of {limit / GIB:.2f} GiB "
            f"(set D2COPLAN_MEMORY_LIMIT_GIB to change it); {alternative}"
        )


def conv_pool_sizes(grid: int, n_blocks: int, kernel_size: int) -> list[int]:
    """Spatial side after each ``Conv kxk (no padding) -> MaxPool2`` block, starting from ``grid``."""
    sizes, s = [], grid
    for _ in range(n_blocks):
        s = (s - kernel_size + 1) // 2
        sizes.append(s)
    return sizes


def crop_boxes(x: torch.Tensor, top: torch.Tensor, left: torch.Tensor, size: int) -> torch.Tensor:
    """Square crops ``[n, C, size, size]`` of ``x [n, C, H, W]`` whose corners are ``top``/``left [n]``.

    The boxes must lie inside ``x`` (pad first where they may not).
    """
    n, c, h, w = x.shape
    ar = torch.arange(size, device=x.device)
    idx = (top[:, None, None] + ar[None, :, None]) * w + (left[:, None, None] + ar[None, None, :])
    flat = x.reshape(n, c, h * w)
    out = flat.gather(2, idx.reshape(n, 1, size * size).expand(n, c, size * size))
    return out.view(n, c, size, size)


class MapEncoder(nn.Module):
    """3 x (Conv kxk, no padding -> ReLU -> MaxPool2 -> Dropout) -> flatten: ``[n, C, G, G] -> [n, F]``.

    Runs in channels-last memory format and pools before the ReLU (max and ReLU commute), both exact.
    With ``window`` set and ``pos`` given, the first block only sees an aligned crop around each robot;
    inputs must then be zero outside the box of half-width ``window`` around ``pos`` (checked).
    """

    def __init__(
        self,
        in_channels: int = 1,
        channels: Sequence[int] = (4, 8, 16),
        kernel_size: int = 3,
        dropout: float = 0.2,
        grid: int = 100,
        window: int | None = None,
    ) -> None:
        super().__init__()
        channels = tuple(int(c) for c in channels)
        if len(channels) == 0:
            raise ValueError("channels must list at least one conv layer")
        sizes = conv_pool_sizes(grid, len(channels), kernel_size)
        if min(sizes) < 1:
            need = 1
            for _ in channels:
                need = 2 * need + kernel_size - 1
            raise ValueError(
                f"grid={grid} is too small for {len(channels)} x (Conv{kernel_size}x{kernel_size} "
                f"-> MaxPool2); allowed: grid >= {need}"
            )
        self.in_channels, self.channels, self.kernel_size = in_channels, channels, kernel_size
        self.dropout, self.grid, self.window = float(dropout), grid, window
        self.sizes = sizes
        self.out_features = channels[-1] * sizes[-1] * sizes[-1]
        chans = (in_channels, *channels)
        self.convs = nn.ModuleList(
            nn.Conv2d(chans[i], chans[i + 1], kernel_size) for i in range(len(channels))
        )
        self.to(memory_format=torch.channels_last)
        # pooled windows of the first block that a window of half-width w can reach (see _first_block)
        self._n_pool = None if window is None else (2 * window + kernel_size) // 2 + 1
        if self._n_pool is not None and self._n_pool >= sizes[0]:
            self._n_pool = None  # the crop would be the whole map: nothing to save

    def extra_repr(self) -> str:
        return (
            f"grid={self.grid}, out_features={self.out_features}, dropout={self.dropout}, "
            f"window={self.window}"
        )

    def _block(self, h: torch.Tensor, i: int) -> torch.Tensor:
        h = F.relu(F.max_pool2d(self.convs[i](h), 2))
        return fast_dropout(h, self.dropout, self.training)

    def _first_block_sparse(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """Conv -> pool of the first block on an aligned crop; elsewhere the pooled map is the bias."""
        assert self.window is not None and self._n_pool is not None
        conv, k, m, p1 = self.convs[0], self.kernel_size, self._n_pool, self.sizes[0]
        n, c = x.shape[:2]
        cell = pos.round().long()
        # conv outputs touching rows [r - w, r + w] start at r - w - k + 1; pool window q covers 2q, 2q+1
        q0 = torch.div(cell - self.window - k + 1, 2, rounding_mode="floor").clamp(0, p1 - m)
        size = 2 * m + k - 1
        crops = crop_boxes(x, 2 * q0[:, 0], 2 * q0[:, 1], size)
        # the crop must hold all of each map's mass (one fused L1 pass; exact for 0/1 or count maps)
        total = torch.linalg.vector_norm(x.reshape(n, -1), 1, dim=1)
        inside = torch.linalg.vector_norm(crops.reshape(n, -1), 1, dim=1)
        if bool(((total - inside) > 1e-6 * total).any()):
            raise ValueError(
                f"maps hold nonzero cells farther than window={self.window} (step + sensing_range) "
                "from pos; build the encoder with window=None to encode arbitrary maps"
            )
        pooled = F.max_pool2d(conv(crops.contiguous(memory_format=torch.channels_last)), 2)
        co = pooled.shape[1]
        # write the crop into a canvas of biases, in [n, P*P, C] (channels-last) order
        ar = torch.arange(m, device=x.device)
        idx = (q0[:, 0, None, None] + ar[None, :, None]) * p1 + q0[:, 1, None, None] + ar
        idx = idx.reshape(n, m * m, 1).expand(n, m * m, co)
        src = pooled.permute(0, 2, 3, 1).reshape(n, m * m, co)
        bias = conv.bias if conv.bias is not None else x.new_zeros(co)
        canvas = bias.view(1, 1, co).expand(n, p1 * p1, co).scatter(1, idx, src)
        h = F.relu(canvas.view(n, p1, p1, co).permute(0, 3, 1, 2))
        return fast_dropout(h, self.dropout, self.training)

    def forward(self, x: torch.Tensor, pos: torch.Tensor | None = None) -> torch.Tensor:
        """Encode maps ``x [n, C, G, G]`` (robot cells ``pos [n, 2]`` for the sparse path): ``[n, F]``."""
        if x.shape[-1] != self.grid or x.shape[-2] != self.grid:
            raise ValueError(f"maps must be [n, C, {self.grid}, {self.grid}], got {list(x.shape)}")
        if self._n_pool is not None and pos is not None:
            h = self._first_block_sparse(x, pos)
        else:
            h = self._block(x.contiguous(memory_format=torch.channels_last), 0)
        for i in range(1, len(self.convs)):
            h = self._block(h, i)
        return h.flatten(1)


class CropMapEncoder(nn.Module):
    """The same CNN on an egocentric ``(2w+1)^2`` window, ``w = step + sensing_range``, plus ``pos/grid``.

    ``windows [n, C, 2w+1, 2w+1], pos [n, 2] -> [n, F]`` (see :mod:`d2coplan.world.windows`); cells
    outside the grid read as zero. The position is normalised by the grid, so the same weights run
    on any grid (``grid_free``).
    """

    grid_free = True

    def __init__(
        self,
        in_channels: int = 1,
        channels: Sequence[int] = (4, 8, 16),
        kernel_size: int = 3,
        dropout: float = 0.2,
        grid: int = 100,
        step: int = 20,
        sensing_range: int = 6,
    ) -> None:
        super().__init__()
        self.half = int(step) + int(sensing_range)
        self.grid = grid
        self.crop = 2 * self.half + 1
        self.cnn = MapEncoder(in_channels, channels, kernel_size, dropout, grid=self.crop)
        self.out_features = self.cnn.out_features + 2

    def extra_repr(self) -> str:
        return f"grid={self.grid}, crop={self.crop}, out_features={self.out_features}"

    def crops(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """Egocentric crops centred on ``pos``: ``[n, C, 2w+1, 2w+1]`` from ``x [n, C, G, G]``."""
        return node_windows(x, pos, self.half)

    def forward(self, windows: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """Encode windows ``[n, C, 2w+1, 2w+1]`` around robot cells ``pos [n, 2]``: ``[n, F + 2]``."""
        if windows.shape[-1] != self.crop or windows.shape[-2] != self.crop:
            raise ValueError(
                f"windows must be [n, C, {self.crop}, {self.crop}], got {list(windows.shape)}"
            )
        h = self.cnn(windows)
        return torch.cat([h, pos.to(h.dtype) / self.grid], dim=1)


class FullMapEncoder(MapEncoder):
    """The paper's encoder over the whole ``G x G`` local map, fed with windows: ``[n, C, W, W] -> [n, F]``.

    The windows are written back into full maps (memory O(n G^2): this is the paper's network, not
    a big-world one); with ``sparse_first_conv`` the first block runs on the window only (exact).
    """

    grid_free = False

    def __init__(
        self,
        in_channels: int = 1,
        channels: Sequence[int] = (4, 8, 16),
        kernel_size: int = 3,
        dropout: float = 0.2,
        grid: int = 100,
        step: int = 20,
        sensing_range: int = 6,
        sparse_first_conv: bool = True,
    ) -> None:
        window = int(step) + int(sensing_range)
        super().__init__(
            in_channels, channels, kernel_size, dropout, grid, window if sparse_first_conv else None
        )
        self.half = window

    def forward(self, windows: torch.Tensor, pos: torch.Tensor | None = None) -> torch.Tensor:
        """Encode windows ``[n, C, W, W]`` at cells ``pos [n, 2]`` as full maps: ``[n, F]``."""
        if pos is None:
            raise ValueError("FullMapEncoder needs pos [n, 2] (robot cells) to place its windows")
        n, c = windows.shape[0], windows.shape[1]
        need = full_map_bytes(
            n,
            c,
            self.grid,
            half=windows.shape[-1] // 2,
            channels=self.channels,
            kernel_size=self.kernel_size,
            sparse_first_conv=self._n_pool is not None,
            element_size=windows.element_size(),
        )
        check_fits(
            need,
            f"the full-map encoder on {n} maps of {self.grid} x {self.grid} (O(n G^2))",
            "use the crop encoder (planner.encoder.kind=crop, CropMapEncoder), which encodes the "
            f"{windows.shape[-1]} x {windows.shape[-1]} windows directly (about "
            f"{windows.numel() * windows.element_size() / GIB:.3f} GiB of inputs)",
        )
        return super().forward(window_maps(windows, pos, self.grid), pos)
