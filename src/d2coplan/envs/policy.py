"""Any planner (scenes in, one action per robot out) as a TorchRL policy module."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ..planners import Planner
from ..world import Scenes, WorldConfig, check_actions

POSITION_KEY = ("agents", "position")
ACTION_KEY = ("agents", "action")


class PlannerPolicy(TensorDictModuleBase):
    """Wrap ``planner`` so that ``env.rollout(T, PlannerPolicy(planner, world))`` works.

    Reads the target map ``targets_key`` (bool ``[..., G, G]``) and ``("agents", "position")``
    (long ``[..., N, 2]``) from the tensordict, rebuilds :class:`Scenes` over the flattened leading
    dims, calls the planner and writes ``("agents", "action")`` long ``[..., N]``.

    ``targets_key="targets"`` is the privileged map at ``t`` (what every planner of the paper gets:
    Expert and DG by construction, D2CoPlan through its own local maps); on a moving-target env,
    ``"next_targets"`` turns Expert into the Oracle.
    """

    def __init__(
        self,
        planner: Planner,
        world: WorldConfig,
        targets_key: str | tuple[str, ...] = "targets",
    ) -> None:
        super().__init__()
        if not callable(planner):
            raise TypeError(f"planner must be callable on Scenes, got {type(planner).__name__}")
        self.planner = planner
        self.world = world
        self.in_keys = [targets_key, POSITION_KEY]
        self.out_keys = [ACTION_KEY]
        self.targets_key = targets_key

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write the planner's actions, long ``[..., N]``, into ``tensordict``."""
        targets = tensordict.get(self.targets_key)
        robots = tensordict.get(POSITION_KEY)
        lead, n, g = robots.shape[:-2], robots.shape[-2], targets.shape[-1]
        scenes = Scenes(
            targets=targets.reshape(-1, g, g).bool(),
            robots=robots.reshape(-1, n, 2).long(),
            batch_size=[robots[..., 0, 0].numel()],
        )
        actions = self.planner(scenes)
        actions = actions.to(robots.device)
        check_actions(scenes, actions)
        tensordict.set(ACTION_KEY, actions.reshape(*lead, n))
        return tensordict

    def __repr__(self) -> str:
        return f"PlannerPolicy({self.planner!r}, targets_key={self.targets_key!r})"
