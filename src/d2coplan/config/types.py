"""The typed run config: :class:`Config` (``conf/config.yaml``) and the dataset's :class:`DataConfig`.

Library code takes these dataclasses, never a ``DictConfig``; groups whose options differ in shape
are ``Any`` here and typed by their option's own schema.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from omegaconf import MISSING

from ..training import TrainConfig
from ..world import WorldConfig


@dataclass
class DataConfig:
    """The Expert-labelled static dataset (``conf/data``)."""

    n_scenes: int = MISSING
    n_robots: int = 20
    seed: int = 0
    cache_dir: str | None = None
    chunk: int = 2000
    fresh_per_epoch: int | None = None  # train on this many new labelled scenes each epoch

    def __post_init__(self) -> None:
        if self.fresh_per_epoch is not None and self.fresh_per_epoch < 1:
            raise ValueError(
                f"data.fresh_per_epoch={self.fresh_per_epoch} is out of range; allowed: >= 1 or null"
            )
        for name, low in (("n_scenes", 5), ("n_robots", 1), ("chunk", 1)):
            v = getattr(self, name)
            if v < low:
                hint = " (60/20/20 splits need 5)" if name == "n_scenes" else ""
                raise ValueError(f"data.{name}={v} is out of range; allowed: >= {low}{hint}")


@dataclass
class Config:
    """The top-level config (``conf/config.yaml``); groups whose options differ in shape are ``Any``
    here and typed by their option's own schema."""

    world: WorldConfig = MISSING
    planner: Any = MISSING
    mapper: Any = MISSING
    regime: Any = MISSING
    data: DataConfig = MISSING
    train: TrainConfig = MISSING
    evaluate: Any = MISSING
    report: Any = None  # scale of experiment=report (conf/report): cpu | paper | tiny
    seed: int = 0
    device: str = "cpu"


DataSchema = DataConfig
"""Former name of :class:`DataConfig`."""
