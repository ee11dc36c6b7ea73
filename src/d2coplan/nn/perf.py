"""CPU switches that are not part of any module: keep freed memory in the heap, flush subnormal
floats to zero, and use torch's deterministic kernels (same seed, same bits under any load)."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

import torch

_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4


def keep_freed_memory(enable: bool = True) -> bool:
    """Stop glibc from returning large blocks to the OS (``mallopt``); True where it applied.

    PyTorch's CPU allocator has no cache, so every large activation of a training step is a fresh
    ``mmap`` whose pages fault in on first touch; on a 2-core CPU that cost about a third of the
    D2CoPlan step. Serving large blocks from the heap and never trimming it reuses those pages. The
    process then keeps its peak memory. A process-wide setting: call it from an entry point.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mmap_max, trim = (0, 2**31 - 1) if enable else (65536, 128 * 1024)
        return bool(libc.mallopt(_M_MMAP_MAX, mmap_max)) and bool(
            libc.mallopt(_M_TRIM_THRESHOLD, trim)
        )
    except (OSError, AttributeError):
        return False


def flush_denormals(enable: bool = True) -> bool:
    """Treat subnormal floats (``|x| < 1.2e-38``) as zero on the CPU; True where it applied.

    Weight decay drives the weights of rarely used units towards zero; once they are subnormal,
    every multiply with them takes a slow microcode path. In the default recipe about 3.6 % of the
    weights are subnormal after 54 epochs, and a training step is then 2.6x slower without this
    (``benchmarks/denormals.py``). Values that small change no result. A process-wide setting:
    call it from an entry point.
    """
    return bool(torch.set_flush_denormal(bool(enable)))


def deterministic_kernels(enable: bool = True) -> bool:
    """Use torch's deterministic kernels, so that the same seed and thread count give the same
    bits whatever the machine's load; True where it applied.

    The backward of advanced indexing (``x[index]``: GreedyConv's ``lin_dst(x)[dst]``,
    ``p[src]``...) is ``index_put_(accumulate=True)``. On the CPU, with two or more threads and at
    least 32 768 elements, torch runs it as parallel atomic float additions: where two edges share
    a node, the order of the additions, and so the rounding of the sum, depends on how the threads
    happen to be scheduled, i.e. on the machine's load (0.9564 vs 0.9565 for one seed). In
    deterministic mode that kernel is serial (no slowdown measurable on 2 cores). ``warn_only``:
    an op that has no deterministic kernel (some CUDA ones) warns instead of failing. A
    process-wide setting: call it from an entry point.
    """
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # deterministic cuBLAS (CUDA)
    torch.use_deterministic_algorithms(bool(enable), warn_only=True)
    # not needed for the same bits (nothing reads uninitialised memory), and it costs a fill per
    # torch.empty
    torch.utils.deterministic.fill_uninitialized_memory = False
    return torch.are_deterministic_algorithms_enabled() == bool(enable)
