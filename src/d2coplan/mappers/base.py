"""Mappers turn an episode's observations into the planner's map; a mapper composed with a planner
is again a planner, on episodes: ``__call__(episodes) -> long [B, N]``.

How a map reaches a planner (:class:`MappedPlanner`):

* a learned planner (a D2CoPlan ``nn.Module``, or anything with a ``.model`` that is one) reads the
  per-robot maps ``[B, N, 1, G, G]`` directly, probabilities included;
* a classical planner (Expert, DG, ...) reads a :class:`~d2coplan.world.Scenes` of believed
  targets (``mapper.belief``).

A mapper is any object with ``maps(episodes) -> float [B, N, 1, G, G]`` and
``belief(episodes) -> Scenes`` (:class:`Mapper`); one that also has ``windows(episodes) -> float
[B, N, 1, W, W]`` (the same maps on each robot's egocentric window, as the DMP's) feeds learned
planners those instead, so memory grows with robots x window, not robots x grid.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import torch
from torch import nn

from ..batch import graph_batch
from ..world import Scenes, WorldConfig
from ..world.motion import Episodes


@runtime_checkable
class Mapper(Protocol):
    """What a planner needs from a mapper."""

    name: str

    def maps(self, episodes: Episodes) -> torch.Tensor:
        """Per-robot maps for the next step: float ``[B, N, 1, G, G]``."""
        ...

    def belief(self, episodes: Episodes) -> Scenes:
        """Believed next-step targets, for classical planners."""
        ...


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
        mapper: Mapper,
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
        model = self.model
        was_training = model.training
        model.eval()
        try:
            dev = next(model.parameters()).device
            robots = episodes.robots.to(dev)
            if hasattr(self.mapper, "windows"):  # egocentric windows: memory O(N W^2)
                windows = self.mapper.windows(episodes).to(dev)
                batch = graph_batch(self.config, robots, local_window=windows)
            else:
                batch = graph_batch(self.config, robots, self.mapper.maps(episodes).to(dev))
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
    mapper: Mapper,
    planner: nn.Module | Callable[[Scenes], torch.Tensor],
    config: WorldConfig,
    batch_size: int = 32,
) -> MappedPlanner:
    """``mapper`` then ``planner`` (see :class:`MappedPlanner`)."""
    return MappedPlanner(mapper, planner, config, batch_size)
