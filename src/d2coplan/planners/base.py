"""The planner protocol and a registry of the built-in planners."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import torch

from ..world import Scenes, WorldConfig


@runtime_checkable
class Planner(Protocol):
    """Anything that maps scenes to one action per robot: ``__call__(scenes) -> long [B, N]``."""

    def __call__(self, scenes: Scenes) -> torch.Tensor: ...


def _registry() -> dict[str, Callable[..., Planner]]:
    from .classical import DecentralizedGreedy, Expert, RandomPlanner

    return {"expert": Expert, "dg": DecentralizedGreedy, "random": RandomPlanner}


def make_planner(name: str, config: WorldConfig, **kwargs) -> Planner:
    """Build a classical planner by name (``expert``, ``dg``, ``random``)."""
    reg = _registry()
    if name not in reg:
        raise ValueError(f"unknown planner {name!r}; allowed: {sorted(reg)}")
    return reg[name](config, **kwargs)
