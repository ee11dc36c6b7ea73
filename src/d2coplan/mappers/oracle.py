"""The Oracle mapper: planners see the ground-truth next-step maps (docs/conventions.md)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..world import Scenes, WorldConfig, local_maps
from ..world.motion import Episodes


@dataclass
class OracleMapperConfig:
    """``conf/mapper/oracle.yaml``."""

    _target_: str = "d2coplan.mappers.OracleMapper"  # built as OracleMapper(world)
    name: str = "oracle"  # mapper name (registry key)

    def build(self, world: WorldConfig, dmp: object = None) -> OracleMapper:
        """The mapper for ``world``."""
        return OracleMapper(world)


class OracleMapper:
    """Ground truth at the next step: maps = local maps of ``episodes.next_scenes``."""

    name = "oracle"

    def __init__(self, config: WorldConfig) -> None:
        self.config = config

    def maps(self, episodes: Episodes) -> torch.Tensor:
        """Next-step local maps, targets per cell (counts): float ``[B, N, 1, G, G]``."""
        return local_maps(self.config, episodes.next_scenes)[:, :, None]

    def belief(self, episodes: Episodes) -> Scenes:
        """The true next-step scenes (count targets)."""
        return episodes.next_scenes

    def __repr__(self) -> str:
        return "OracleMapper()"
