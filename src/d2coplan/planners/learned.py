"""The learned D2CoPlan planner: scenes in, one action per robot out (argmax of the network)."""

from __future__ import annotations

import os

import torch

from ..nn.checkpoint import load_model
from ..nn.model import D2CoPlan
from ..world import N_ACTIONS, Scenes, WorldConfig, check_scenes


class LearnedPlanner:
    """Wrap a trained ``D2CoPlan``: ``__call__(scenes) -> long [B, N]``, eval mode, no gradients."""

    def __init__(
        self, model: D2CoPlan, world_config: WorldConfig, device: str | torch.device = "cpu"
    ) -> None:
        grid = getattr(model, "grid", world_config.grid)
        if grid != world_config.grid:
            raise ValueError(
                f"the model was built for grid={grid} but the WorldConfig has grid={world_config.grid}"
            )
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.world_config = world_config

    @torch.no_grad()
    def logits(self, scenes: Scenes) -> torch.Tensor:
        """Action logits of every robot: float ``[B, N, A]``."""
        from ..data.batch import scenes_to_batch  # lazy: data imports the world only

        b, n = scenes.robots.shape[:2]
        if b == 0:  # nothing to plan; the encoder cannot reshape an empty batch
            check_scenes(self.world_config, scenes)
            return torch.zeros(0, n, N_ACTIONS)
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
    ) -> LearnedPlanner:
        """Load a checkpoint of ``d2coplan.nn.save_checkpoint``; the world defaults to the one in
        ``extra["world_config"]`` (a ``WorldConfig.to_dict()``)."""
        model, extra = load_model(path)
        if world_config is None:
            if "world_config" not in extra:
                raise ValueError(
                    f"checkpoint {path} has no extra['world_config']; pass world_config explicitly"
                )
            world_config = WorldConfig.from_dict(extra["world_config"])
        return cls(model, world_config, device)
