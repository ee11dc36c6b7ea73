"""Dropout with a cheaper mask: keep probability ``1 - p`` to 2^-32, drawn from 64-bit random words.

``torch.bernoulli_`` draws one random number per element and dominated the CPU training step; here
one 64-bit draw gives the masks of two elements (int32 halves compared with ``p * 2^32``). Same
distribution as ``F.dropout`` up to that quantisation, different random stream.
"""

from __future__ import annotations

import torch
from torch import nn

_TWO32 = 1 << 32


def keep_mask(x: torch.Tensor, p: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """Bernoulli(1 - p) bool mask shaped and laid out like ``x`` (channels-last stays channels-last)."""
    order = sorted(range(x.dim()), key=lambda d: -x.stride(d)) if x.dim() else []
    shape = [x.shape[d] for d in order]
    numel = x.numel()
    words = torch.randint(
        -(1 << 63),
        (1 << 63) - 1,
        ((numel + 1) // 2,),
        dtype=torch.int64,
        generator=generator,
        device=x.device,
    )
    # int32 halves are uniform on [-2^31, 2^31); keep when u >= p * 2^32 - 2^31
    threshold = round(p * _TWO32) - (1 << 31)
    mask = words.view(torch.int32)[:numel] >= threshold if threshold > -(1 << 31) else None
    if mask is None:
        mask = torch.ones(numel, dtype=torch.bool, device=x.device)
    inverse = [order.index(d) for d in range(x.dim())]
    return mask.view(shape).permute(inverse)


def dropout(
    x: torch.Tensor, p: float, training: bool = True, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Zero each element of ``x`` with probability ``p`` and scale the rest by ``1 / (1 - p)``."""
    if not training or p == 0.0:
        return x
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"dropout probability must be in [0, 1], got {p}")
    if p == 1.0:
        return x * 0.0
    return x * (keep_mask(x, p, generator).to(x.dtype) * (1.0 / (1.0 - p)))


class Dropout(nn.Module):
    """``nn.Dropout`` drop-in using :func:`dropout`: ``[...] -> [...]``."""

    def __init__(self, p: float = 0.2) -> None:
        super().__init__()
        self.p = float(p)

    def extra_repr(self) -> str:
        return f"p={self.p}"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Dropout in training mode, identity in eval mode: ``[...] -> [...]``."""
        return dropout(x, self.p, self.training)
