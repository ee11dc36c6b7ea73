"""A mapper with no learning: each robot predicts that the targets stay where it saw them last.

It shows the mapper contract: ``maps(episodes) -> [B, N, 1, G, G]`` (each robot's predicted
next-step map, zero outside its window), ``belief(episodes) -> Scenes`` (what a classical planner
sees), and a config dataclass with ``build(world, dmp=None)``, registered under a name.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from d2coplan.mappers import register
from d2coplan.world import Scenes, WorldConfig
from d2coplan.world.motion import Episodes, observation_history


class LastSeenMapper:
    """Predicts each robot's last observation as its next-step map (a persistence baseline)."""

    name = "last_seen"

    def __init__(self, world: WorldConfig) -> None:
        self.world = world

    def maps(self, episodes: Episodes) -> torch.Tensor:
        """The last observed window of every robot: float ``[B, N, 1, G, G]``."""
        return observation_history(self.world, episodes)[:, :, -1:].float()

    def belief(self, episodes: Episodes) -> Scenes:
        """The union of the robots' last observations as believed targets."""
        seen = self.maps(episodes)[:, :, 0].gt(0).any(dim=1)
        return Scenes(targets=seen, robots=episodes.robots, batch_size=episodes.batch_size)


@dataclass
class LastSeenConfig:
    """``conf/mapper/last_seen.yaml``."""

    _target_: str = "last_seen.LastSeenMapper"  # the module is imported when the config names it
    name: str = "last_seen"  # registry key

    def build(self, world: WorldConfig, dmp: object = None) -> LastSeenMapper:
        """The mapper for ``world`` (it has no learned part)."""
        return LastSeenMapper(world)


register("last_seen", LastSeenConfig)
