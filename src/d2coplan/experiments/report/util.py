"""Small helpers of the report: the machine it ran on, cache-free payloads, yes/no cells, the
:class:`Section` a part fills and :func:`with_checkpoint`."""

from __future__ import annotations

import dataclasses
import os
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

if TYPE_CHECKING:
    from ...config.types import Config


def machine_info() -> dict[str, Any]:
    """CPU model and cores, memory, torch / Python versions, GPU, load average."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info: dict[str, Any] = {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }
    try:
        info["load_avg_1m"] = round(os.getloadavg()[0], 2)
    except OSError:
        info["load_avg_1m"] = None
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
        info["memory_gib"] = round(pages * size / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        info["memory_gib"] = None
    return info


def strip_cache_dirs(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: strip_cache_dirs(v) for k, v in x.items() if k != "cache_dir"}
    if isinstance(x, list):
        return [strip_cache_dirs(v) for v in x]
    return x


def yes_no(v: Any) -> str:
    return "-" if v is None else ("yes" if v else "no")


@dataclass
class Section:
    """One part of the report: markdown body, figures, numbers, or the error that stopped it."""

    name: str
    title: str
    body: str = ""
    figures: list[str] = field(default_factory=list)  # paths relative to the report
    numbers: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    seconds: float = 0.0
    reuse: list[dict[str, Any]] = field(default_factory=list)


def with_checkpoint(config: Config, checkpoint: Any, **groups: Any) -> Config:
    """``config`` with ``planner.checkpoint`` set and the given groups (``evaluate=...``) replaced."""
    planner = dataclasses.replace(config.planner, checkpoint=str(checkpoint))
    return dataclasses.replace(config, planner=planner, **groups)
