"""CoverageEnv's observation layouts, keys, specs and reward helpers (see :mod:`.coverage`).

Observations (``obs=``) -- every option carries the same world, only its layout differs:

* ``"window"`` (default): each robot's local map as an egocentric ``W x W`` bool window (counts
  for moving targets)
  (:mod:`d2coplan.world.windows`, ``W = 2 (step + sensing_range) + 1``), built straight from the
  target map; never a ``[B, N, G, G]`` tensor. It is what a robot has, what the planner network
  reads (``local_window``) and 1/3.6 of the full map's cells at paper values, stored as bool
  (1 byte) instead of float (4 bytes): hence the default.
* ``"flat"``: the same window channels, flattened and cast to float, with the normalised position
  and the time left in the episode appended: one ``("agents", "observation")`` vector per robot
  for MLP learners (the time left lets a critic see the episode's end).
* ``"map"``: today's full ``G x G`` float local maps (kept so nothing that used them breaks).

Moving-target history windows are in the frame of the robot's *current* cell (channel ``h`` = the
targets it saw at step ``t - H + 1 + h`` inside its window of that step, cropped around ``p_t``):
the part of an old window that lies outside today's ``W x W`` square is not kept.

Keys per layout:

``obs="window"``: ``("agents", "window")`` bool ``[B, N, W, W]`` (targets at ``t`` in the plus
window), ``("agents", "window_history")`` bool ``[B, N, H, W, W]`` (moving),
``("agents", "covered_window")`` bool ``[B, N, W, W]`` (``covered_once``: the cells of the window
holding a target at ``t`` that the team already covered) and ``("agents", "covered_history")``
``[B, N, H, W, W]`` (moving with ``covered_once``: ``window_history`` restricted to the targets the
team has covered before ``t``, channel ``h`` at their cells of step ``t - H + 1 + h``, in the same
frame; its last channel is ``covered_window``). ``window_history - covered_history`` is the
history of the targets still to cover: what a DMP should read (:class:`~d2coplan.rl.D2CoPlanNet`).
It is past observation only: the team saw those targets in its windows and knows which of them it
covered, which assumes it tracks target identities across steps (the env's identities).
``obs="flat"``: ``("agents", "observation")`` float ``[B, N, D]``, the window channels
(history or window, then covered) flattened, then ``position / (G - 1)``, then the time left
``1 - time / max_steps`` (1 at reset, 0 at the episode's end); see :func:`split_observation`. ``obs="map"``: ``("agents", "local_map")`` float ``[B, N, G, G]``,
``("agents", "local_map_history")`` float ``[B, N, H, G, G]`` (moving) and
``("agents", "covered_map")`` float ``[B, N, G, G]`` (``covered_once``).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded

from ..world import N_ACTIONS, WorldConfig, count_dtype, local_map_masks, max_targets_per_cell
from ..world.windows import history_windows, local_windows, window_size

REWARDS = ("team", "marginal")
OBSERVATIONS = ("window", "flat", "map")
GRAPHS = ("dense", "none")
"""``CoverageEnv(graph=)``: ``dense`` observes ``("agents", "adjacency")`` and ``"graph_shift"``
``[B, N, N]``; ``none`` leaves them out (memory O(N W^2) for big teams), and policies build the
sparse graph from ``("agents", "position")`` (what neighbours tell each other)."""

#: The group of keys only centralized planners (Expert, Oracle) may read.
PRIVILEGED = "privileged"
TARGETS_KEY = (PRIVILEGED, "targets")
NEXT_TARGETS_KEY = (PRIVILEGED, "next_targets")
UNCOVERED_KEY = (PRIVILEGED, "uncovered_targets")


def _check_count(name: str, value: Any, low: int) -> int:
    """Return ``value`` when it is an int ``>= low``; else raise naming the value and the range."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {value!r} ({type(value).__name__})")
    if value < low:
        raise ValueError(f"{name}={value} is out of range; allowed: >= {low}")
    return value


def marginal_gains(boxes: torch.Tensor, scoring: torch.Tensor) -> torch.Tensor:
    """Each robot's gain in robot-index order: long ``[B, N]`` from boxes ``[B, N, 4]``, scoring
    ``[B, G, G]`` (bool occupancy or target counts: a cell holding k targets adds k).

    Robot i gains the scoring targets inside its box that no robot ``j < i`` covers, i.e. every
    scoring cell is credited to the lowest-index robot whose box holds it; the gains sum to the
    team coverage. Works on the list of scoring cells (``[K, N]`` bools from per-robot row and
    column intervals), never on ``[B, N, G, G]``.
    """
    b, n = boxes.shape[:2]
    g = scoring.shape[-1]
    ar = torch.arange(g, device=boxes.device)
    rows = ((ar >= boxes[..., 0:1]) & (ar <= boxes[..., 1:2])).transpose(1, 2).contiguous()
    cols = ((ar >= boxes[..., 2:3]) & (ar <= boxes[..., 3:4])).transpose(1, 2).contiguous()
    flat = scoring.reshape(b, g * g)
    scene, cell = flat.nonzero(as_tuple=True)  # [K]
    inside = rows[scene, cell // g] & cols[scene, cell % g]  # [K, N]: robot n's box holds it
    hit, first = inside.to(torch.uint8).max(1)  # the first maximal index: the lowest robot
    hit = hit.bool()
    owner = (scene * n + first)[hit]
    weight = flat[scene[hit], cell[hit]].long()  # targets in each credited cell
    gains = torch.zeros(b * n, dtype=torch.long, device=boxes.device)
    return gains.index_add_(0, owner, weight).view(b, n)


def flat_channels(world: WorldConfig, covered_once: bool) -> int:
    """Window channels in ``("agents", "observation")``: ``H`` (moving) or 1, plus 1 with
    ``covered_once``."""
    return (int(world.history) if world.moving else 1) + int(covered_once)


FLAT_TAIL = 3
"""Entries after the window channels in a flat observation: ``position / (G - 1)`` (2), time left."""


def flat_size(world: WorldConfig, covered_once: bool) -> int:
    """Length ``D = C W^2 + 3`` of a robot's flat observation (window channels, position, time
    left)."""
    return flat_channels(world, covered_once) * window_size(world) ** 2 + FLAT_TAIL


def split_observation(
    world: WorldConfig, observation: torch.Tensor, covered_once: bool
) -> dict[str, torch.Tensor]:
    """Undo the flat layout: ``[..., D]`` -> ``window``/``window_history``/``covered_window``
    ``[..., (H,) W, W]`` (bool; target counts of :func:`~d2coplan.world.count_dtype` for moving
    targets), ``position`` float ``[..., 2]`` cells and ``time_left`` float ``[..., 1]``
    (``1 - time / max_steps``)."""
    w, h = window_size(world), int(world.history)
    c = flat_channels(world, covered_once)
    lead = observation.shape[:-1]
    chans = observation[..., : c * w * w].reshape(*lead, c, w, w)
    chans = chans.round().to(count_dtype(world)) if world.moving else chans > 0.5
    out: dict[str, torch.Tensor] = {}
    if world.moving:
        out["window_history"] = chans[..., :h, :, :]
        out["window"] = chans[..., h - 1, :, :]
    else:
        out["window"] = chans[..., 0, :, :]
    if covered_once:
        out["covered_window"] = chans[..., -1, :, :]
    out["position"] = observation[..., -3:-1] * max(int(world.grid) - 1, 1)
    out["time_left"] = observation[..., -1:]
    return out


def check_layout(obs: str, graph: str) -> None:
    """Raise naming the value and the allowed ones unless ``obs`` and ``graph`` are known."""
    if obs not in OBSERVATIONS:
        raise ValueError(f"obs={obs!r} is unknown; allowed: {OBSERVATIONS}")
    if graph not in GRAPHS:
        raise ValueError(f"graph={graph!r} is unknown; allowed: {GRAPHS}")


def make_specs(env: Any) -> None:
    """Set ``env``'s observation, action, reward and done specs (batched: ``[B, N, ...]``)."""
    b, n, g, h = env.num_envs, env.n_robots, env.world.grid, env.world.history
    w, dev = env.window, env.device
    agents = {
        "position": Bounded(0.0, g - 1.0, shape=(b, n, 2), dtype=torch.float32, device=dev),
    }
    if getattr(env, "graph", "dense") == "dense":
        agents["adjacency"] = Binary(n, shape=(b, n, n), dtype=torch.bool, device=dev)
        agents["graph_shift"] = Bounded(0.0, 1.0, shape=(b, n, n), dtype=torch.float32, device=dev)
    if getattr(env, "channel", None) is not None:
        r = env.channel.config.rounds
        agents["heard"] = Binary(n, shape=(b, n, r, n), dtype=torch.bool, device=dev)
    moving, cov = env.world.moving, env.covered_once
    top = float(max_targets_per_cell(env.world))  # 1 for static scenes

    def targets_spec(shape: tuple[int, ...]):
        """bool occupancy (static) or bounded target counts (moving) of ``shape``."""
        if not moving:
            return Binary(shape[-1], shape=shape, dtype=torch.bool, device=dev)
        return Bounded(0, int(top), shape=shape, dtype=env.count_dtype, device=dev)

    if env.obs == "window":
        agents["window"] = targets_spec((b, n, w, w))
        if moving:
            agents["window_history"] = targets_spec((b, n, h, w, w))
        if cov:
            agents["covered_window"] = targets_spec((b, n, w, w))
        if cov and moving:
            agents["covered_history"] = targets_spec((b, n, h, w, w))
    elif env.obs == "flat":
        d = flat_size(env.world, cov)
        agents["observation"] = Bounded(0.0, top, shape=(b, n, d), dtype=torch.float32, device=dev)
    else:
        fmap = {"dtype": torch.float32, "device": dev}
        agents["local_map"] = Bounded(0.0, top, shape=(b, n, g, g), **fmap)
        if moving:
            agents["local_map_history"] = Bounded(0.0, top, shape=(b, n, h, g, g), **fmap)
        if cov:
            agents["covered_map"] = Bounded(0.0, top, shape=(b, n, g, g), **fmap)
    if getattr(env, "delay_line", None) is not None:  # the entries of t - d (comm.delay)
        sent = {k: v.clone() for k, v in agents.items() if k != "heard"}
        agents["sent"] = Composite(sent, shape=(b, n), device=dev)
    priv = {"targets": targets_spec((b, g, g))}
    if moving:
        priv["next_targets"] = targets_spec((b, g, g))
    if cov:
        priv["uncovered_targets"] = targets_spec((b, g, g))
    env.observation_spec = Composite(
        agents=Composite(agents, shape=(b, n), device=dev),
        privileged=Composite(priv, shape=(b,), device=dev),
        time=Unbounded(shape=(b, 1), dtype=torch.long, device=dev),
        shape=(b,),
        device=dev,
    )
    env.action_spec = Composite(
        agents=Composite(
            action=Categorical(N_ACTIONS, shape=(b, n), dtype=torch.long, device=dev),
            shape=(b, n),
            device=dev,
        ),
        shape=(b,),
        device=dev,
    )
    env.reward_spec = Composite(
        agents=Composite(
            reward=Unbounded(shape=(b, n, 1), dtype=torch.float32, device=dev),
            shape=(b, n),
            device=dev,
        ),
        shape=(b,),
        device=dev,
    )
    flag = {"dtype": torch.bool, "shape": (b, 1), "device": dev}
    env.done_spec = Composite(
        done=Categorical(2, **flag),
        terminated=Categorical(2, **flag),
        truncated=Categorical(2, **flag),
        shape=(b,),
        device=dev,
    )


def window_history(env: Any, occ_hist: torch.Tensor | None = None) -> torch.Tensor:
    """Each robot's last ``H`` observations in the frame of its current cell: target counts
    ``[B, N, H, W, W]`` (channel ``k``: targets of step ``t - H + 1 + k`` inside that step's
    window) of the env's maps ``[B, H, G, G]``, or of ``occ_hist`` (same shape) when given
    (:func:`~d2coplan.world.windows.history_windows`, which the regimes' closed-loop data use)."""
    s = env._state
    occ = s["occ_hist"] if occ_hist is None else occ_hist
    return history_windows(env.world, occ, s["robots"], s["pos_hist"])


def covered_maps(env: Any) -> torch.Tensor:
    """The global maps of the targets covered before ``t`` (moving, ``covered_once``): counts
    ``[B, H, G, G]``, channel ``k`` each such target at its cell of step ``t - H + 1 + k``."""
    s, h = env._state, env.world.history
    done = s["valid"] & s["covered"]
    steps = [s["tau"] - (h - 1 - k) for k in range(h)]
    return torch.stack([env._counts(env._positions_at(s, t), done) for t in steps], 1)


def covered_history(env: Any) -> torch.Tensor:
    """:func:`window_history` of the targets covered before ``t`` only (moving, ``covered_once``):
    counts ``[B, N, H, W, W]``, each such target at its cell of step ``t - H + 1 + k``."""
    return window_history(env, covered_maps(env))


def agent_maps(
    env: Any, robots: torch.Tensor, covered: torch.Tensor | None
) -> dict[str, torch.Tensor]:
    """The map part of the agents' observation in ``env.obs``'s layout (window, flat or map)."""
    s, w = env._state, env.world
    out: dict[str, torch.Tensor] = {}
    if env.obs == "map":
        mask = local_map_masks(w, robots)
        out["local_map"] = (mask * s["targets"][:, None]).float()
        if w.moving:
            b, n, h = env.num_envs, env.n_robots, w.history
            past = local_map_masks(w, s["pos_hist"].reshape(b, n * h, 2))
            past = past.view(b, n, h, w.grid, w.grid) * s["occ_hist"][:, None]
            out["local_map_history"] = past.float()
        if covered is not None:
            out["covered_map"] = (mask * covered[:, None]).float()
    else:
        chans = []
        if w.moving:
            hist = window_history(env)
            window = hist[:, :, -1]  # the current frame's own window at t
            chans.append(hist)
        else:
            window = local_windows(w, robots, s["targets"])
            chans.append(window[:, :, None])
        cov_win = local_windows(w, robots, covered) if covered is not None else None
        if env.obs == "window":
            out["window"] = window
            if w.moving:
                out["window_history"] = hist
            if cov_win is not None:
                out["covered_window"] = cov_win
                if w.moving:
                    out["covered_history"] = covered_history(env)
        else:
            if cov_win is not None:
                chans.append(cov_win[:, :, None])
            flat = torch.cat(chans, dim=2).flatten(2).float()
            pos = robots.float() / max(w.grid - 1, 1)
            left = (1.0 - s["time"].float() / env.max_steps).clamp(0.0, 1.0)  # [B]
            left = left[:, None, None].expand(-1, pos.shape[1], 1)
            out["observation"] = torch.cat([flat, pos, left], dim=-1)
    return out


def step_actions(
    tensordict: TensorDictBase, num_envs: int, n_robots: int, device: torch.device
) -> torch.Tensor:
    """``("agents", "action")`` of a step checked: long ``[num_envs, n_robots]`` in ``[0, A-1]``."""
    actions = tensordict.get(("agents", "action"), None)
    if actions is None:
        keys = sorted(
            "/".join(k) if isinstance(k, tuple) else k for k in tensordict.keys(True, True)
        )
        raise KeyError(
            "CoverageEnv.step() needs ('agents', 'action'): long [num_envs, n_robots] in "
            f"[0, {N_ACTIONS - 1}]; the tensordict has " + ", ".join(keys)
        )
    if actions.is_floating_point() or actions.is_complex() or actions.dtype == torch.bool:
        raise TypeError(
            f"('agents', 'action') must hold integer actions in [0, {N_ACTIONS - 1}], got "
            f"dtype {actions.dtype} (a float action such as 4.9 is not rounded silently)"
        )
    actions = actions.to(device).long()
    want = (num_envs, n_robots)
    if actions.numel() != want[0] * want[1]:
        raise ValueError(
            f"('agents', 'action') must have shape {list(want)}, got {list(actions.shape)}"
        )
    actions = actions.reshape(want)  # e.g. a trailing singleton
    if actions.numel() and (int(actions.min()) < 0 or int(actions.max()) >= N_ACTIONS):
        bad = actions[(actions < 0) | (actions >= N_ACTIONS)][0].item()
        raise ValueError(f"action {bad} is out of range; allowed: [0, {N_ACTIONS - 1}]")
    return actions
