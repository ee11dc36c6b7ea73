"""The typed schema of ``python -m d2coplan.export`` (``conf/export.yaml``); imports no torch."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

#: Default padded neighbour count ``D`` (the paper world at N = 50 has at most ~15 neighbours).
MAX_NEIGHBOURS = 32
# The largest ``max_neighbours`` accepted (MAX_NEIGHBOURS_LIMIT = 4096): a robot's inbox holds
# ``D`` messages per round and its programs ``D x hidden`` floats per stage, so 4096 (a team 80x the
# paper's largest) keeps every stage under ~50 MB with the shipped widths.
from .robot import FORMATS, MAX_NEIGHBOURS_LIMIT, MESSAGE_DTYPES  # noqa: E402


@dataclass
class ExportPlannerSchema:
    """``planner.*`` of the export: the trained planner to cut into per-robot programs."""

    checkpoint: str = "???"  # planner.pt of python -m d2coplan.train (or a run dir holding it)
    trusted_modules: list[str] = field(default_factory=list)  # your modules the checkpoint may use


@dataclass
class ExportConfig:
    """``conf/export.yaml``: where and how the per-robot programs are written."""

    planner: ExportPlannerSchema = field(default_factory=ExportPlannerSchema)
    out: str | None = None  # folder of the programs; null: robot_programs/ beside the checkpoint
    max_neighbours: int = MAX_NEIGHBOURS  # D: neighbour rows each program takes (padded, masked)
    formats: list[str] = field(default_factory=lambda: list(FORMATS))  # subset of torch, onnx
    message_dtype: str = "float32"  # how messages travel: float32 | float16 | int8 (+ a scale)

    def __post_init__(self) -> None:
        d = self.max_neighbours
        if isinstance(d, bool) or not 1 <= int(d) <= MAX_NEIGHBOURS_LIMIT:
            raise ValueError(
                f"max_neighbours={d} is out of range; allowed: 1..{MAX_NEIGHBOURS_LIMIT} (the "
                "neighbours a robot's programs hold in memory)"
            )
        bad = [f for f in self.formats if f not in FORMATS]
        if bad or not self.formats:
            raise ValueError(
                f"formats={list(self.formats)} is invalid; allowed: a non-empty subset of "
                f"{list(FORMATS)}"
            )
        if self.message_dtype not in MESSAGE_DTYPES:
            raise ValueError(
                f"message_dtype={self.message_dtype!r} is unknown; allowed: {list(MESSAGE_DTYPES)}"
            )
        if self.out is not None and Path(self.out).exists() and not Path(self.out).is_dir():
            raise ValueError(f"out={self.out} is a file; allowed: a folder (new or existing)")
