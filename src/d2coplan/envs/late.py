"""DG under late messages (``comm.delay = d``): each robot's greedy over what it heard, d steps old.

Robot ``i`` at step ``t`` runs the greedy of DG over itself (its cell and window of now) and the
neighbours of step ``t`` whose round-0 message arrived (``("agents", "heard")``), each with the
cell and window it sent, of step ``t - d`` (``("agents", "sent")``). Its map is the union of its
own window and those windows (a target any of them showed; with ``covered_once`` each window drops
what the team had covered when it was observed). Ties and order follow DG: the lowest robot index,
then the lowest action; robot ``i`` keeps its own pick. One sub-problem per robot on the full
grid, all ``N`` robots as slots (those not heard inactive): O(N^2 G^2) memory per scene chunk.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from ..planners import greedy_assign
from ..world import WorldConfig, adjacency, footprints
from ..world.windows import windows_union
from .comm import SENT_KEY, heard_of

ACTION_KEY = ("agents", "action")
POSITION_KEY = ("agents", "position")


def _placed(world: WorldConfig, view: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
    """Each robot's window on the grid: ``view`` bool ``[M, N, W, W]``, cells long ``[M, N, 2]`` ->
    bool ``[M, N, G, G]``."""
    m, n = cells.shape[:2]
    one = windows_union(world, view.reshape(m * n, 1, *view.shape[2:]), cells.reshape(m * n, 1, 2))
    return one.view(m, n, world.grid, world.grid)


def late_greedy(
    world: WorldConfig,
    views: tuple[torch.Tensor, torch.Tensor],
    cells: tuple[torch.Tensor, torch.Tensor],
    hood: torch.Tensor,
    chunk: int = 8,
) -> torch.Tensor:
    """Actions long ``[M, N]``: ``views`` (now, then) bool ``[M, N, W, W]``, ``cells`` (now, then)
    long ``[M, N, 2]``, ``hood`` bool ``[M, N, N]`` (``hood[m, i, j]``: robot i heard j this step)."""
    (v_now, v_then), (c_now, c_then) = views, cells
    m, n = c_now.shape[:2]
    g, dev = world.grid, c_now.device
    eye = torch.eye(n, dtype=torch.bool, device=dev)
    hood = hood.to(dev) & ~eye
    out = torch.zeros(m, n, dtype=torch.long, device=dev)
    for s in range(0, m, chunk):
        e = min(s + chunk, m)
        own = _placed(world, v_now[s:e], c_now[s:e])  # [k, N, G, G]
        old = _placed(world, v_then[s:e], c_then[s:e]).flatten(2).float()
        heard = torch.bmm(hood[s:e].float(), old).view(e - s, n, g, g) > 0  # [k, N(ego), G, G]
        maps = (own | heard).reshape(-1, g, g)
        slots = torch.where(eye[None, :, :, None], c_now[s:e, None], c_then[s:e, None])
        slots = slots.reshape(-1, n, 2)  # sub-problem (scene, i): i now, the others then
        ego = torch.arange(n, device=dev).repeat(e - s)
        active = (hood[s:e] | eye).reshape(-1, n)
        acts = greedy_assign(maps, footprints(world, slots), active=active, ego=ego)
        out[s:e] = acts.gather(1, ego[:, None]).view(e - s, n)
    return out


def late_dg(policy: Any, tensordict: TensorDictBase) -> TensorDictBase:
    """``DecentralizedPolicy.forward`` under late messages: writes ``("agents", "action")``."""
    if policy.obs != "window" or policy.world.moving:
        raise ValueError(
            f"late messages (comm.delay) for DG need obs='window' and static targets; got "
            f"obs={policy.obs!r}, moving={policy.world.moving}"
        )
    robots = tensordict[POSITION_KEY]
    lead, n = robots.shape[:-2], robots.shape[-2]
    sent = tensordict[SENT_KEY]
    then = TensorDict({"agents": sent}, batch_size=sent.batch_size[:-1])
    views = (policy.view(tensordict)[..., 0, :, :], policy.view(then)[..., 0, :, :])
    views = tuple(v.reshape(-1, n, *v.shape[-2:]).bool() for v in views)
    cells = tuple(
        x.reshape(-1, n, 2).round().long() for x in (robots, sent["position"])
    )  # fmt: skip
    adj = tensordict.get(("agents", "adjacency"), None)  # graph="none": from the cells
    adj = adjacency(policy.world, cells[0]) if adj is None else adj.reshape(-1, n, n).bool()
    heard = heard_of(tensordict)
    hood = adj if heard is None else adj & heard[:, :, 0].to(adj.device)
    actions = late_greedy(policy.world, views, cells, hood)
    tensordict.set(ACTION_KEY, actions.to(robots.device).reshape(*lead, n))
    return tensordict
