"""The process-wide CPU speed switches of ``d2coplan.nn.perf``."""

from __future__ import annotations

import platform

import pytest
import torch

from d2coplan.nn import flush_denormals

SUBNORMAL = 1e-39  # below torch.finfo(torch.float32).tiny


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="SSE3 flush only")
def test_flush_denormals_zeroes_subnormal_results_and_can_be_switched_off() -> None:
    x = torch.tensor([SUBNORMAL, 1.0], dtype=torch.float32)
    try:
        assert flush_denormals(True)
        assert (x * 1.0)[0].item() == 0.0 and (x * 1.0)[1].item() == 1.0
        assert flush_denormals(False)
        assert (x * 1.0)[0].item() == pytest.approx(SUBNORMAL, rel=1e-3)
    finally:
        flush_denormals(False)
