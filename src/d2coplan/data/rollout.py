"""States a team visits in closed loop, for DAgger-style training data (``data.rollout_fraction``).

One-step scenes place the robots uniformly; in an episode the team's own actions decide where it
stands next (clustered pairs, a front that swept a region). :func:`rollout_states` rolls a planner
out in static episodes and returns every state it visits, so the Expert can label exactly the
states the learned team will meet (Ross et al.'s DAgger, the planner as the rollout policy).

The states follow :class:`~d2coplan.envs.CoverageEnv`'s static timing: state ``t`` is the episode's
targets ``X_0`` with the robots at ``p_t``, and the robots then move to the cells of their actions
(clipped to the grid). With ``covered_once`` the targets of state ``t`` are those never covered at
steps ``< t`` (what that step can still score), as the env's ``("privileged",
"uncovered_targets")``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from ..planners import Expert, LearnedPlanner, make_planner
from ..world import Scenes, WorldConfig, sample_scenes, static_step
from .cost_to_go import with_cost_to_go
from .dataset import SceneDataset, pack_targets

ROLLOUT_POLICIES = ("planner", "expert", "dg")
"""Who acts in the rollouts of ``data.rollout_policy``: the current planner (DAgger), or a fixed
baseline whose trajectories the Expert labels."""


def rollout_policy(
    who: str, world: WorldConfig, model: torch.nn.Module | None, device: torch.device | str = "cpu"
) -> Callable[[Scenes], torch.Tensor]:
    """The planner that drives the rollouts of ``data.rollout_policy``: ``planner`` wraps
    ``model`` (the network being trained, as it is now, in eval mode), else a registered baseline."""
    if who not in ROLLOUT_POLICIES:
        raise ValueError(f"rollout_policy={who!r} is unknown; allowed: {list(ROLLOUT_POLICIES)}")
    if who == "planner":
        if model is None:
            raise ValueError(
                "data.rollout_policy=planner needs the model being trained (model=...)"
            )
        return LearnedPlanner(model, world, device)
    return make_planner(who, world)


@torch.no_grad()
def rollout_states(
    world: WorldConfig,
    policy: Callable[[Scenes], torch.Tensor],
    n_states: int,
    n_robots: int,
    steps: int,
    generator: torch.Generator,
    covered_once: bool = False,
) -> Scenes:
    """``n_states`` states of ``ceil(n_states / steps)`` seeded static episodes of ``steps`` steps
    driven by ``policy`` (scenes ``[E, ...]`` -> long actions ``[E, N]``), episode-major: targets
    bool ``[n_states, G, G]``, robots long ``[n_states, N, 2]``."""

    if isinstance(n_states, bool) or not isinstance(n_states, int) or n_states < 0:
        raise ValueError(f"n_states={n_states!r} is out of range; allowed: an int >= 0")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps={steps!r} is out of range; allowed: an int >= 1")
    episodes = math.ceil(n_states / steps)
    scenes = sample_scenes(world, episodes, n_robots, generator)
    targets, robots = scenes.targets.clone(), scenes.robots.clone()
    seen_t, seen_r = [], []
    for _ in range(steps if episodes else 0):  # the time axis; robots and episodes are batched
        now = Scenes(targets=targets, robots=robots, batch_size=[episodes])
        seen_t.append(targets)
        seen_r.append(robots)
        actions = policy(now).to(robots.device).long()
        _, now = static_step(world, now, actions, covered_once)
        targets, robots = now.targets, now.robots
    if not seen_t:
        g = world.grid
        empty_t = torch.zeros(0, g, g, dtype=torch.bool)
        return Scenes(targets=empty_t, robots=torch.zeros(0, n_robots, 2, dtype=torch.long),
                      batch_size=[0])  # fmt: skip
    t = torch.stack(seen_t, 1).flatten(0, 1)[:n_states]  # [E * T, G, G], episode-major
    r = torch.stack(seen_r, 1).flatten(0, 1)[:n_states]
    return Scenes(targets=t, robots=r, batch_size=[t.shape[0]])


def labelled_states(
    world: WorldConfig,
    states: Scenes,
    gains: bool,
    seed: int = 0,
    horizon: int = 0,
    generator: torch.Generator | None = None,
    covered_once: bool = False,
) -> SceneDataset:
    """``states`` labelled by the Expert (with its per-action gains when ``gains``): a
    :class:`SceneDataset` of ``len(states)`` scenes; ``horizon`` > 0 relabels one robot per state
    (drawn from ``generator``) by its cost-to-go (:func:`~d2coplan.data.cost_to_go.with_cost_to_go`)."""
    expert = Expert(world, engine="sequential")
    labels, gain = expert.with_gains(states)
    if horizon > 0:
        gen = generator if generator is not None else torch.Generator().manual_seed(seed)
        labels, gain = with_cost_to_go(world, states, labels, gain, horizon, gen, covered_once)
    return SceneDataset(
        world,
        pack_targets(states.targets),
        states.robots.to(torch.int16),
        labels.to(torch.int8),
        seed,
        gain.to(torch.float16) if gains else None,
    )
