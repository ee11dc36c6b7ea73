"""Mappers turn an episode's observations into the planner's map; a mapper composed with a planner
is again a planner, on episodes: ``__call__(episodes) -> long [B, N]``.

* :class:`OracleMapper` gives the ground-truth next-step map (SPEC "Oracle").
* :class:`DMPMapper` gives the DMP's occupied probability inside each robot's window.

How a map reaches a planner (:class:`MappedPlanner`):

* a learned planner (a D2CoPlan ``nn.Module``, or anything with a ``.model`` that is one) reads the
  per-robot maps ``[B, N, 1, G, G]`` directly, probabilities included;
* a classical planner (Expert, DG, ...) reads a :class:`~d2coplan.world.Scenes` of believed
  targets (:meth:`belief`): the Oracle's is the true next step; the DMP's is the union over robots
  of the cells whose predicted probability exceeds ``threshold`` inside the robot's own window.
  DG then runs on that union; since DG reads the neighbourhood's targets from one global map, a
  robot's greedy may also see a cell predicted only by a non-neighbour whose window overlaps a
  neighbour's footprint (a small leak, kept for DG's speed).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from .data.batch import graph_batch
from .world import Scenes, WorldConfig, local_map_masks, local_maps
from .world.motion import Episodes, observation_history


class OracleMapper:
    """Ground truth at the next step: maps = local maps of ``episodes.next_scenes``."""

    name = "oracle"

    def __init__(self, config: WorldConfig) -> None:
        self.config = config

    def maps(self, episodes: Episodes) -> torch.Tensor:
        """Next-step local maps (occupancy): float ``[B, N, 1, G, G]``."""
        return local_maps(self.config, episodes.next_scenes)[:, :, None]

    def belief(self, episodes: Episodes) -> Scenes:
        """The true next-step scenes."""
        return episodes.next_scenes

    def __repr__(self) -> str:
        return "OracleMapper()"


class DMPMapper:
    """The DMP's next-step occupancy probability inside each robot's window.

    Args:
        dmp: a :class:`~d2coplan.nn.dmp.DMP` (run in eval mode without gradients here).
        config: the world (windows and the history length).
        threshold: a cell is a believed target for classical planners when its probability exceeds it.
        chunk: robots run through the DMP at once (memory bound).
    """

    name = "dmp"

    def __init__(
        self, dmp: nn.Module, config: WorldConfig, threshold: float = 0.5, chunk: int = 512
    ) -> None:
        if not 0.0 <= float(threshold) < 1.0:
            raise ValueError(f"threshold={threshold} is out of range; allowed: [0, 1)")
        self.dmp, self.config, self.threshold, self.chunk = dmp, config, float(threshold), chunk

    @torch.no_grad()
    def maps(self, episodes: Episodes) -> torch.Tensor:
        """Occupied probability, zero outside each robot's window: float ``[B, N, 1, G, G]``."""
        b, n, g = episodes.batch_size[0], episodes.n_robots, self.config.grid
        hist = observation_history(self.config, episodes).reshape(b * n, -1, g, g)
        window = local_map_masks(self.config, episodes.robots).reshape(b * n, 1, g, g)
        pos = episodes.robots.reshape(b * n, 2)
        was_training = self.dmp.training
        self.dmp.eval()
        try:
            dev = next(self.dmp.parameters()).device
            out = [
                self.dmp.occupancy(
                    hist[i : i + self.chunk].to(dev),
                    window[i : i + self.chunk].to(dev),
                    pos=pos[i : i + self.chunk].to(dev),
                ).cpu()
                for i in range(0, b * n, self.chunk)
            ]
        finally:
            self.dmp.train(was_training)
        return torch.cat(out).view(b, n, 1, g, g)

    def belief(self, episodes: Episodes) -> Scenes:
        """Believed targets: union over robots of ``maps > threshold`` (maps are zero outside windows)."""
        believed = (self.maps(episodes)[:, :, 0] > self.threshold).any(dim=1)
        return Scenes(targets=believed, robots=episodes.robots, batch_size=episodes.batch_size)

    def __repr__(self) -> str:
        return f"DMPMapper(threshold={self.threshold})"


def _learned_model(planner: object) -> nn.Module | None:
    if isinstance(planner, nn.Module):
        return planner
    model = getattr(planner, "model", None)
    return model if isinstance(model, nn.Module) else None


class MappedPlanner:
    """``mapper`` then ``planner``: a planner on episodes, ``__call__(episodes) -> long [B, N]``.

    A learned planner gets the mapper's per-robot maps (probabilities for the DMP) on the robots'
    communication graph; a classical planner gets the mapper's believed :class:`Scenes`.
    """

    def __init__(
        self,
        mapper: OracleMapper | DMPMapper,
        planner: nn.Module | Callable[[Scenes], torch.Tensor],
        config: WorldConfig,
        batch_size: int = 32,
    ) -> None:
        self.mapper, self.planner, self.config, self.batch_size = (
            mapper,
            planner,
            config,
            batch_size,
        )
        self.model = _learned_model(planner)

    @torch.no_grad()
    def _learned(self, episodes: Episodes) -> torch.Tensor:
        maps = self.mapper.maps(episodes)
        model = self.model
        was_training = model.training
        model.eval()
        try:
            dev = next(model.parameters()).device
            batch = graph_batch(self.config, episodes.robots.to(dev), maps.to(dev))
            logits = model(batch)
        finally:
            model.train(was_training)
        return logits.argmax(-1).view(episodes.batch_size[0], episodes.n_robots).cpu()

    def __call__(self, episodes: Episodes) -> torch.Tensor:
        """One action per robot, long ``[B, N]``, ``batch_size`` episodes at a time."""
        out = []
        for i in range(0, max(1, episodes.batch_size[0]), self.batch_size):
            ep = episodes[i : i + self.batch_size]
            if self.model is not None:
                out.append(self._learned(ep))
            else:
                out.append(self.planner(self.mapper.belief(ep)).cpu())
        return torch.cat(out)

    def __repr__(self) -> str:
        return f"MappedPlanner({self.mapper!r}, {self.planner!r})"


def compose(
    mapper: OracleMapper | DMPMapper,
    planner: nn.Module | Callable[[Scenes], torch.Tensor],
    config: WorldConfig,
    batch_size: int = 32,
) -> MappedPlanner:
    """``mapper`` then ``planner`` (see :class:`MappedPlanner`)."""
    return MappedPlanner(mapper, planner, config, batch_size)
