"""The typed run config: :class:`Config` (``conf/config.yaml``) and the dataset's :class:`DataConfig`.

Library code takes these dataclasses, never a ``DictConfig``; groups whose options differ in shape
are ``Any`` here and typed by their option's own schema.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from omegaconf import MISSING

from ..data import ROLLOUT_POLICIES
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
    rollout_fraction: float = 0.0  # share of each epoch's fresh scenes that are rollout states
    rollout_steps: int = 20  # episode length T of those rollouts (every visited state is kept)
    rollout_policy: str = "planner"  # who acts in them: planner (DAgger) | expert | dg
    rollout_covered_once: bool = False  # rollout states hold only the targets not yet covered
    cost_to_go_horizon: int = 0  # > 0: one robot per rollout state labelled by H-step cost-to-go
    team_sizes: list[int] | None = None  # fresh scenes of these team sizes (equal robot shares)

    def __post_init__(self) -> None:
        f = self.rollout_fraction
        if isinstance(f, bool) or not isinstance(f, int | float) or not 0.0 <= float(f) <= 1.0:
            raise ValueError(f"data.rollout_fraction={f!r} is out of range; allowed: [0, 1]")
        if f > 0 and self.fresh_per_epoch is None:
            raise ValueError(
                f"data.rollout_fraction={f} needs fresh scenes each epoch; allowed: "
                "data.fresh_per_epoch >= 1 (or rollout_fraction=0)"
            )
        if self.rollout_steps < 1:
            raise ValueError(
                f"data.rollout_steps={self.rollout_steps} is out of range; allowed: >= 1"
            )
        if self.cost_to_go_horizon < 0 or (self.cost_to_go_horizon and not f):
            raise ValueError(
                f"data.cost_to_go_horizon={self.cost_to_go_horizon} is out of range; allowed: 0, "
                "or >= 1 with data.rollout_fraction > 0 (it relabels rollout states)"
            )
        if self.team_sizes is not None:
            if self.fresh_per_epoch is None or not list(self.team_sizes):
                raise ValueError(
                    f"data.team_sizes={self.team_sizes} needs data.fresh_per_epoch >= 1 and at "
                    "least one size; allowed: null, or a list of sizes >= 1 with fresh scenes"
                )
            bad = [k for k in self.team_sizes if k < 1]
            if bad:
                raise ValueError(f"data.team_sizes has {bad[0]}; allowed: sizes >= 1")
        if self.rollout_policy not in ROLLOUT_POLICIES:
            raise ValueError(
                f"data.rollout_policy={self.rollout_policy!r} is unknown; allowed: "
                f"{list(ROLLOUT_POLICIES)}"
            )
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
