"""The learned D2CoPlan planner: scenes in, one action per robot out (argmax of the network)."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch

from ..batch import scenes_to_batch
from ..nn.checkpoint import load_model
from ..nn.model import D2CoPlan
from ..paths import PLANNER_FILE, PRETRAINED, pretrained_planner
from ..world import N_ACTIONS, Scenes, WorldConfig, check_scenes

INPUT_FIELDS = ("grid", "step", "sensing_range", "comm_range", "graph_shift")
"""World fields that change a learned planner's inputs: a checkpoint runs only where they match."""


def check_world(saved: dict[str, Any], world: WorldConfig, source: str, grid_free: bool) -> None:
    """Raise naming every input-changing world field where ``world`` differs from ``saved``.

    ``grid`` may differ when the model declares itself grid-free (e.g. the crop encoder).
    """
    diff = []
    for key in INPUT_FIELDS:
        if key == "grid" and grid_free:
            continue
        if key in saved and saved[key] != getattr(world, key):
            diff.append(
                f"world.{key}: trained with {saved[key]!r}, this run has {getattr(world, key)!r}"
            )
    if diff:
        raise ValueError(
            f"{source} was trained for another world ({'; '.join(diff)}); use a checkpoint trained "
            "for this world, or run with the world it was trained for"
        )


class LearnedPlanner:
    """Wrap a trained ``D2CoPlan``: ``__call__(scenes) -> long [B, N]``, eval mode, no gradients."""

    def __init__(
        self, model: D2CoPlan, world_config: WorldConfig, device: str | torch.device = "cpu"
    ) -> None:
        grid = getattr(model, "grid", world_config.grid)
        if grid != world_config.grid and not getattr(model, "grid_free", False):
            raise ValueError(
                f"the model was built for grid={grid} but the WorldConfig has grid={world_config.grid}"
            )
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.world_config = world_config

    @torch.no_grad()
    def logits(self, scenes: Scenes) -> torch.Tensor:
        """Action logits of every robot: float ``[B, N, A]``."""

        b, n = scenes.robots.shape[:2]
        if b == 0 or n == 0:  # nothing to plan; the encoder cannot reshape an empty batch
            check_scenes(self.world_config, scenes)
            return torch.zeros(b, n, N_ACTIONS)
        self.model.eval()
        batch = scenes_to_batch(self.world_config, scenes.to("cpu")).to(self.device)
        return self.model(batch).view(b, n, -1).cpu()

    def __call__(self, scenes: Scenes) -> torch.Tensor:
        """One action per robot, the argmax of the logits: long ``[B, N]``."""
        return self.logits(scenes).argmax(-1)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(grid={self.world_config.grid}, device={self.device})"

    @classmethod
    def from_checkpoint(
        cls,
        path: str | os.PathLike,
        world_config: WorldConfig | None = None,
        device: str | torch.device = "cpu",
        trusted_modules: Iterable[str] = (),
    ) -> LearnedPlanner:
        """Load a ``planner.pt`` (or a run folder holding one) through :func:`read_planner`; the
        world defaults to the one it was trained for."""
        model, world = read_planner(path, world_config, trusted_modules)
        return cls(model, world, device)


def planner_file(path: str | os.PathLike) -> Path:
    """``path`` itself, ``path/planner.pt`` when ``path`` is a run folder, the shipped default
    planner for ``pretrained``."""
    if str(path) == PRETRAINED:
        return pretrained_planner()
    path = Path(path)
    return path / PLANNER_FILE if path.is_dir() else path


def read_planner(
    path: str | os.PathLike, world: WorldConfig | None = None, trusted_modules: Iterable[str] = ()
) -> tuple[D2CoPlan, WorldConfig]:
    """``(model, world)`` of a ``planner.pt`` or a run folder: the one checkpoint loader.

    ``trusted_modules`` names your own modules the checkpoint's spec may use (a custom layer). The
    world defaults to the one recorded at training; a given ``world`` must match it, and the
    model's own sizes (its spec's grid, step and sensing range), in every input-changing field
    (:data:`INPUT_FIELDS`), else ``ValueError`` naming each field.
    """
    path = planner_file(path)
    if not path.is_file():
        raise FileNotFoundError(f"planner checkpoint {path} does not exist (a .pt or a run folder)")
    model, extra = load_model(path, trusted_modules=trusted_modules)
    saved = extra.get("world", extra.get("world_config"))
    if world is None:
        if saved is None:
            raise ValueError(f"checkpoint {path} has no world; pass world_config explicitly")
        world = WorldConfig.from_dict(saved)
    elif saved is not None:
        check_world(saved, world, f"checkpoint {path}", model.grid_free)
    spec = model.spec or {}
    sizes = {"grid": model.grid, **{k: spec[k] for k in ("step", "sensing_range") if k in spec}}
    check_world(sizes, world, f"the network of checkpoint {path}", model.grid_free)
    return model, world


def load_planner(
    path: str | os.PathLike, world: WorldConfig, trusted_modules: Iterable[str] = ()
) -> D2CoPlan:
    """A trained D2CoPlan from ``planner.pt`` (or its run folder), refused unless trained for
    ``world``'s inputs (:func:`read_planner`)."""
    return read_planner(path, world, trusted_modules)[0]
