"""Cost-to-go labels (AggreVaTe style, ``data.cost_to_go_horizon``): an action's value is what the
team covers now with it plus what the Expert team covers over the next ``H`` steps after it.

For a state (targets ``X``, robots ``p``) with the Expert's team actions ``a*``, one robot ``i``
per state is drawn, and for each of its actions ``a`` the team plays ``a*`` with robot ``i``'s
action replaced by ``a``, moves, and then the Expert replans every step for ``H`` steps:

``Q_i(a) = cov(X, p, a*[i <- a]) + sum_{h=1..H} cov(X_h, p_h, Expert(X_h, p_h))``.

Static timing as :class:`~d2coplan.envs.CoverageEnv`: ``X_h = X`` without ``covered_once``; with it
``X_h`` loses the cells covered at the steps before. Robot ``i``'s row of the gains becomes ``Q_i``
(the regret loss reads only differences between actions) and its label ``argmax Q_i`` (lowest
action on ties); the other robots keep the Expert's. All ``5 S`` continuations run batched.
"""

from __future__ import annotations

import torch

from ..planners import Expert
from ..world import N_ACTIONS, Scenes, WorldConfig, static_step


@torch.no_grad()
def action_values(
    world: WorldConfig,
    states: Scenes,
    team: torch.Tensor,
    robot: torch.Tensor,
    horizon: int,
    covered_once: bool = False,
) -> torch.Tensor:
    """``Q[s, a]``: team coverage over ``1 + horizon`` steps when robot ``robot[s]`` plays ``a``
    and the rest ``team[s]`` (long ``[S, N]``), then the Expert team: float ``[S, A]``."""
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 0:
        raise ValueError(f"horizon={horizon!r} is out of range; allowed: an int >= 0")
    s, n = team.shape
    acts = team[:, None].repeat(1, N_ACTIONS, 1)  # [S, A, N]
    rows = torch.arange(s)[:, None].expand(s, N_ACTIONS)
    acts[rows, torch.arange(N_ACTIONS)[None].expand(s, -1), robot[:, None].expand(s, N_ACTIONS)] = (
        torch.arange(N_ACTIONS)[None].expand(s, -1)
    )
    flat = Scenes(
        targets=states.targets.repeat_interleave(N_ACTIONS, 0),
        robots=states.robots.repeat_interleave(N_ACTIONS, 0),
        batch_size=[s * N_ACTIONS],
    )
    total, now = static_step(world, flat, acts.reshape(s * N_ACTIONS, n), covered_once)
    expert = Expert(world, engine="sequential")
    for _ in range(horizon):
        got, now = static_step(world, now, expert(now), covered_once)
        total = total + got
    return total.view(s, N_ACTIONS).double()


def with_cost_to_go(
    world: WorldConfig,
    states: Scenes,
    labels: torch.Tensor,
    gains: torch.Tensor,
    horizon: int,
    generator: torch.Generator,
    covered_once: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Labels long ``[S, N]`` and gains float ``[S, N, A]`` with one drawn robot per state
    relabelled by its cost-to-go ``Q`` (:func:`action_values`): copies, inputs unchanged."""
    s, n = labels.shape
    robot = torch.randint(0, n, (s,), generator=generator) if s else torch.zeros(0).long()
    q = action_values(world, states, labels.long(), robot, horizon, covered_once)
    labels, gains = labels.clone(), gains.clone()
    idx = torch.arange(s)
    gains[idx, robot] = (q - q.min(1, keepdim=True).values).to(gains.dtype)
    labels[idx, robot] = q.argmax(1).to(labels.dtype)  # argmax: the lowest action on ties
    return labels, gains
