"""The DMP's map in closed loop, and DG on the DMP's belief (the chain's own baseline).

:func:`chain_map` is what the DMP -> D2CoPlan chain (:class:`~d2coplan.rl.actor.D2CoPlanNet`)
feeds its planner: the DMP's next-step occupancy probability on each robot's plus window, from the
history of the targets still to cover, kept where such a target can be one step later.
:class:`BeliefPolicy` runs a decentralized planner (DG) on the cells where that map exceeds a
threshold, one believed target per cell (as :meth:`~d2coplan.mappers.DMPMapper.belief` does on
one step), so that ``experiment=closed_loop`` can compare the chain with DG on the same belief.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from ..nn.dmp import reach_mask
from ..world import Scenes, WorldConfig, check_actions
from ..world.windows import plus_mask, windows_union

HISTORY_KEY = ("agents", "window_history")
COVERED_HISTORY_KEY = ("agents", "covered_history")
POSITION_KEY = ("agents", "position")
ACTION_KEY = ("agents", "action")


def chain_map(
    dmp: nn.Module,
    hist: torch.Tensor,
    cells: torch.Tensor,
    world: WorldConfig,
    covered_history: torch.Tensor | None = None,
    reach: bool = True,
    plus: torch.Tensor | None = None,
) -> torch.Tensor:
    """The chain's map ``[n, 1, W, W]`` from history windows ``hist [n, H, W, W]`` (target counts)
    at cells ``cells`` long ``[n, 2]``: the DMP's occupied probability on the plus window from
    ``hist - covered_history`` (``[n, H, W, W]``, ``covered_once``), zero (``reach``) farther than
    ``world.max_speed`` from every target of that uncovered history's last channel (the window at
    ``t``): no target the robot has seen can be there at ``t + 1``."""
    hist = hist.float()
    if covered_history is not None:
        hist = (hist - covered_history.reshape(hist.shape).float()).clamp_min(0)
    plus = plus_mask(world, hist.device) if plus is None else plus
    p = dmp.occupancy_window(hist, cells, int(world.grid), plus)
    return p * reach_mask(hist[:, -1], int(world.max_speed)) if reach else p


class BeliefPolicy(TensorDictModuleBase):
    """A decentralized planner on the DMP's belief: reads ``("agents", "window_history")`` (and
    ``"covered_history"`` with ``covered_once``) and ``"position"``, writes ``("agents", "action")``
    long ``[..., N]``.

    Each robot believes a target in every cell of its window where :func:`chain_map` exceeds
    ``threshold``; the planner gets the union of the beliefs (bool ``[M, G, G]``, as
    :class:`~d2coplan.envs.DecentralizedPolicy` does with the true windows).
    """

    def __init__(
        self,
        planner: Any,
        dmp: nn.Module,
        world: WorldConfig,
        covered_once: bool = False,
        threshold: float = 0.5,
        reach: bool = True,
    ) -> None:
        super().__init__()
        if not world.moving:
            raise ValueError("a DMP reads target histories: it needs a world with moving=true")
        if not 0.0 <= float(threshold) < 1.0:
            raise ValueError(f"threshold={threshold} is out of range; allowed: [0, 1)")
        self.planner, self.dmp, self.world = planner, dmp.eval(), world
        self.covered_once, self.threshold, self.reach = bool(covered_once), float(threshold), reach
        self.in_keys = [HISTORY_KEY, POSITION_KEY] + ([COVERED_HISTORY_KEY] if covered_once else [])
        self.out_keys = [ACTION_KEY]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write the planner's actions on the believed targets, long ``[..., N]``."""
        hist, robots = tensordict[HISTORY_KEY], tensordict[POSITION_KEY]
        lead, n, w = robots.shape[:-2], robots.shape[-2], hist.shape[-1]
        m = robots[..., 0, 0].numel()
        cells = robots.reshape(m, n, 2).round().long()
        cov = tensordict[COVERED_HISTORY_KEY] if self.covered_once else None
        flat = hist.reshape(m * n, -1, w, w)
        p = chain_map(self.dmp, flat, cells.reshape(m * n, 2), self.world, cov, self.reach)
        believed = (p > self.threshold).view(m, n, w, w)
        known = windows_union(self.world, believed, cells)
        scenes = Scenes(targets=known, robots=cells, batch_size=[m])
        actions = self.planner(scenes).to(robots.device)
        check_actions(scenes, actions)
        tensordict.set(ACTION_KEY, actions.reshape(*lead, n))
        return tensordict

    def __repr__(self) -> str:
        return f"BeliefPolicy({self.planner!r}, threshold={self.threshold}, reach={self.reach})"
