"""The planner protocol, the planners' config schemas and the one name -> planner registry."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import torch

from ..nn.configs import HeadConfig
from ..registry import Entry, Registry
from ..world import Scenes, WorldConfig
from .classical import DecentralizedGreedy, Expert, RandomPlanner
from .learned import LearnedPlanner
from .reference import expert_ref


@runtime_checkable
class Planner(Protocol):
    """Anything that maps scenes to one action per robot: ``__call__(scenes) -> long [B, N]``."""

    def __call__(self, scenes: Scenes) -> torch.Tensor: ...


@dataclass
class GNNConfig:
    """The aggregator: graph layers of these widths over the communication graph."""

    features: list[int] = field(default_factory=lambda: [512, 128])  # widths of the graph layers
    k_hops: int = 1  # K: communication hops per layer (K + 1 filter taps)
    layer: Any = "???"  # the planner/gnn/layer group: a partial of any MessagePassing class
    edges: Any = None  # the planner/gnn/edges group: edge features for layers taking edge_attr

    def __post_init__(self) -> None:
        bad = [f for f in self.features if isinstance(f, bool) or not isinstance(f, int) or f < 1]
        if not self.features or bad:
            raise ValueError(
                f"planner.gnn.features={list(self.features)} is out of range; allowed: a non-empty "
                "list of widths >= 1"
            )
        if isinstance(self.k_hops, bool) or not isinstance(self.k_hops, int) or self.k_hops < 0:
            raise ValueError(f"planner.gnn.k_hops={self.k_hops} is out of range; allowed: >= 0")


GNNSchema = GNNConfig
"""Former name of :class:`GNNConfig`."""


@dataclass
class D2CoPlanConfig:
    """``planner=d2coplan``: encoder -> graph layers -> head."""

    name: str = "d2coplan"  # registry key (gnn is an alias)
    checkpoint: str | None = None  # a trained planner.pt (evaluate, regimes); None: train one
    encoder: Any = "???"  # the planner/encoder group: a partial of an encoder class
    gnn: GNNConfig = field(default_factory=GNNConfig)
    head: HeadConfig = field(default_factory=HeadConfig)
    dropout: float = 0.2  # dropout after the GNN
    trusted_modules: list[str] = field(
        default_factory=list
    )  # your own modules a checkpoint may use

    def __post_init__(self) -> None:
        if not 0.0 <= float(self.dropout) < 1.0:
            raise ValueError(f"planner.dropout={self.dropout} is out of range; allowed: [0, 1)")


D2CoPlanSchema = D2CoPlanConfig
"""Former name of :class:`D2CoPlanConfig`."""


@dataclass
class ClassicalPlannerConfig:
    """``planner=expert|dg|random``: planners without parameters."""

    name: str = "???"  # registry key
    checkpoint: str | None = None  # unused (kept so that every planner takes the same CLI)


ClassicalPlannerSchema = ClassicalPlannerConfig
"""Former name of :class:`ClassicalPlannerConfig`."""


def _learned(
    world: WorldConfig,
    checkpoint: str | None = None,
    device: str | torch.device = "cpu",
    trusted_modules: Iterable[str] = (),
    **_: Any,
) -> Planner:
    if checkpoint is None:
        raise ValueError("planner d2coplan needs a checkpoint (planner.checkpoint=PATH/planner.pt)")
    return LearnedPlanner.from_checkpoint(checkpoint, world, device, trusted_modules)


def _expert_loop(world: WorldConfig, **_: Any) -> Planner:
    return lambda scenes: expert_ref(world, scenes)


def _expert(world: WorldConfig, **_: Any) -> Planner:
    return Expert(world)


def _dg(world: WorldConfig, **_: Any) -> Planner:
    return DecentralizedGreedy(world)


def _random(world: WorldConfig, seed: int = 0, **_: Any) -> Planner:
    return RandomPlanner(world, seed=seed)


PLANNERS = Registry(
    "planner",
    {
        "expert": Entry(ClassicalPlannerConfig, _expert),
        "dg": Entry(ClassicalPlannerConfig, _dg),
        "random": Entry(ClassicalPlannerConfig, _random),
        "d2coplan": Entry(D2CoPlanConfig, _learned),
        "expert_loop": Entry(None, _expert_loop),  # the loop Expert, for timing (no YAML)
    },
    aliases={"gnn": "d2coplan"},
)
"""``planner=<name>`` -> its schema and ``build(world, checkpoint=, seed=, device=,
trusted_modules=)``."""

PLANNER_SCHEMAS: dict[str, type] = {k: e.config for k, e in PLANNERS.items() if e.config}
"""Former view of the schemas of ``conf/planner`` (now :data:`PLANNERS` entries' ``config``)."""

ALIASES = PLANNERS.aliases
"""Former names, still accepted."""


def canonical_name(name: str) -> str:
    """The registry name of ``name`` (aliases resolved, with a deprecation warning)."""
    return PLANNERS.canonical(name)


def make_planner(
    name: str,
    world: WorldConfig,
    *,
    checkpoint: str | None = None,
    seed: int = 0,
    device: str | torch.device = "cpu",
    trusted_modules: Iterable[str] = (),
) -> Planner:
    """The planner registered as ``name`` for ``world`` (``d2coplan`` loads ``checkpoint``)."""
    build = PLANNERS.lookup(name).build
    assert build is not None
    return build(
        world, checkpoint=checkpoint, seed=seed, device=device, trusted_modules=trusted_modules
    )
