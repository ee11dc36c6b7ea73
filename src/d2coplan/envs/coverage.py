"""A batched TorchRL environment for closed-loop multi-robot coverage.

Timing, per step ``t`` (``t = 0`` right after a reset), written down because the paper plans one
step only:

* State: robots at cells ``p_t``, targets at ``X_t`` (static scenes: ``X_t = X_0``).
* Observation at ``t``: robot i's local map = the targets ``X_t`` inside its plus window around
  ``p_t``; its position ``p_t``; the communication graph of ``p_t``. With moving targets also the
  last ``H`` observations (channel ``h`` = what it saw at step ``t - H + 1 + h``, i.e. ``X`` at that
  step inside the window of its cell at that step) and, privileged, ``next_targets = X_{t+1}``.
* Action ``a_t``; the step first moves the targets (``X_t -> X_{t+1}``), then scores the footprints
  swept from ``p_t`` by ``a_t`` on ``X_{t+1}`` (SPEC: every coverage score uses the next step's
  targets), then moves the robots to ``p_{t+1}`` (clipped). For static targets the reward is exactly
  ``coverage(world, Scenes(X_0, p_t), a_t)``.
* Moving targets follow :mod:`d2coplan.world.motion` and the world ran ``H - 1`` steps with the
  robots at ``p_0`` before the episode starts, so the first observation is a full history and equals
  :func:`~d2coplan.world.motion.sample_episodes`'s sample for the same generator state.
* ``covered_once``: a cell counts when it holds a target (an identity, for moving targets) never
  covered before in the episode; covering it marks every target in it as covered.
* Moving targets are counted (SPEC "Moving targets"): a cell holding k targets adds k to the
  reward (team and marginal), and every moving-target map (observed windows and maps, their history,
  the privileged maps) holds targets per cell as :func:`~d2coplan.world.count_dtype` (uint8 at paper
  values, bounded by :func:`~d2coplan.world.max_targets_per_cell`); ``covered_once`` counts each
  target identity once. Static scenes keep bool occupancy (one target per cell).

Observations (``obs=``) -- every option carries the same world, only its layout differs:

* ``"window"`` (default): each robot's local map as an egocentric ``W x W`` bool window (counts
  for moving targets)
  (:mod:`d2coplan.world.windows`, ``W = 2 (step + sensing_range) + 1``), built straight from the
  target map; never a ``[B, N, G, G]`` tensor. It is what a robot has, what the planner network
  reads (``local_window``) and 1/3.6 of the full map's cells at paper values, stored as bool
  (1 byte) instead of float (4 bytes): hence the default.
* ``"flat"``: the same window channels, flattened and cast to float, with the normalised position
  appended: one ``("agents", "observation")`` vector per robot for MLP learners.
* ``"map"``: today's full ``G x G`` float local maps (kept so nothing that used them breaks).

Moving-target history windows are in the frame of the robot's *current* cell (channel ``h`` = the
targets it saw at step ``t - H + 1 + h`` inside its window of that step, cropped around ``p_t``):
the part of an old window that lies outside today's ``W x W`` square is not kept.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..world import (
    N_ACTIONS,
    Scenes,
    WorldConfig,
    adjacency,
    chosen_footprints,
    count_dtype,
    graph_shift,
    local_map_masks,
    max_targets_per_cell,
    next_cells,
    sample_scenes,
    union_mask,
)
from ..world.windows import crop_windows, local_windows, plus_mask, window_half, window_size

REWARDS = ("team", "marginal")
OBSERVATIONS = ("window", "flat", "map")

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


def flat_size(world: WorldConfig, covered_once: bool) -> int:
    """Length ``D = C W^2 + 2`` of a robot's flat observation (window channels, then position)."""
    return flat_channels(world, covered_once) * window_size(world) ** 2 + 2


def split_observation(
    world: WorldConfig, observation: torch.Tensor, covered_once: bool
) -> dict[str, torch.Tensor]:
    """Undo the flat layout: ``[..., D]`` -> ``window``/``window_history``/``covered_window``
    ``[..., (H,) W, W]`` (bool; target counts of :func:`~d2coplan.world.count_dtype` for moving
    targets) and ``position`` float ``[..., 2]`` cells."""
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
    out["position"] = observation[..., -2:] * max(int(world.grid) - 1, 1)
    return out


class CoverageEnv(EnvBase):
    """``num_envs`` coverage scenes with ``n_robots`` robots each, stepped in lockstep.

    Keys (``B = num_envs``, ``N = n_robots``, ``G = world.grid``, ``H = world.history``,
    ``W = 2 (step + sensing_range) + 1``). Every option:

    * ``("agents", "position")`` float ``[B, N, 2]``: ``(row, col)`` cell (integral values).
    * ``("agents", "adjacency")`` bool ``[B, N, N]`` and ``("agents", "graph_shift")`` float
      ``[B, N, N]`` (per ``world.graph_shift``): row i is robot i's neighbourhood.
    * ``("agents", "action")`` long ``[B, N]`` in ``[0, 4]`` (``Categorical(5)``).
    * ``("agents", "reward")`` float ``[B, N, 1]``: team coverage (shared) or each robot's marginal
      gain in robot-index order (``reward="marginal"``; they sum to the team coverage).
    * ``("privileged", "targets")`` bool ``[B, G, G]``: the global target map at ``t`` (Expert).
    * ``("privileged", "next_targets")`` bool ``[B, G, G]``: targets at ``t + 1`` (Oracle); moving.
    * ``("privileged", "uncovered_targets")`` bool ``[B, G, G]``: only with ``covered_once``: the
      cells this step would score (targets at ``t + 1`` never covered before).
    * Moving targets: every map above and below holds target counts instead of bool
      (``count_dtype(world)``, uint8 at paper values, ``Bounded(0, max_targets_per_cell(world))``;
      float maps are bounded by the same count).
    * ``"time"`` long ``[B, 1]``: steps since the env's last reset.
    * ``"done"``/``"truncated"`` bool ``[B, 1]`` once ``time >= max_steps``; ``"terminated"`` is
      always False (coverage has no terminal state).

    ``obs="window"``: ``("agents", "window")`` bool ``[B, N, W, W]`` (targets at ``t`` in the plus
    window), ``("agents", "window_history")`` bool ``[B, N, H, W, W]`` (moving) and
    ``("agents", "covered_window")`` bool ``[B, N, W, W]`` (``covered_once``: the cells of the window
    holding a target at ``t`` that the team already covered).
    ``obs="flat"``: ``("agents", "observation")`` float ``[B, N, D]``, the window channels
    (history or window, then covered) flattened, then ``position / (G - 1)``; see
    :func:`split_observation`. ``obs="map"``: ``("agents", "local_map")`` float ``[B, N, G, G]``,
    ``("agents", "local_map_history")`` float ``[B, N, H, G, G]`` (moving) and
    ``("agents", "covered_map")`` float ``[B, N, G, G]`` (``covered_once``).

    ``n_agents`` and ``group_map`` (``{"agents": ["agent_0", ...]}``) follow TorchRL's multi-agent
    convention. All randomness comes from one ``torch.Generator`` on the env's device that
    :meth:`set_seed` reseeds; scenes are sampled and stepped on that device.
    """

    batch_locked = True

    def __init__(
        self,
        num_envs: int = 4,
        n_robots: int = 20,
        world: WorldConfig | Mapping[str, Any] = WorldConfig(),
        max_steps: int = 20,
        reward: str = "team",
        covered_once: bool = False,
        seed: int | None = None,
        device: str | torch.device = "cpu",
        obs: str = "window",
    ) -> None:
        _check_count("num_envs", num_envs, 1)
        _check_count("n_robots", n_robots, 1)
        _check_count("max_steps", max_steps, 1)
        if isinstance(world, Mapping):
            world = WorldConfig.from_dict(world)
        if not isinstance(world, WorldConfig):
            raise TypeError(f"world must be a WorldConfig or a mapping, got {type(world).__name__}")
        if reward not in REWARDS:
            raise ValueError(f"reward={reward!r} is unknown; allowed: {REWARDS}")
        if obs not in OBSERVATIONS:
            raise ValueError(f"obs={obs!r} is unknown; allowed: {OBSERVATIONS}")
        if not isinstance(covered_once, bool):
            raise TypeError(f"covered_once must be a bool, got {covered_once!r}")
        if seed is not None:
            _check_count("seed", seed, 0)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs, self.n_robots, self.world = num_envs, n_robots, world
        self.max_steps, self.reward_kind, self.covered_once = max_steps, reward, covered_once
        self.obs = obs
        self.n_agents = n_robots
        self.group_map = {"agents": [f"agent_{i}" for i in range(n_robots)]}
        self.half, self.window = window_half(world), window_size(world)
        #: dtype of moving-target maps (targets per cell); static maps are bool
        self.count_dtype = count_dtype(world) if world.moving else torch.bool
        w = self.window
        # the plus mask in the middle of a 3W x 3W canvas: cropping it around W + h + d gives the
        # plus of a cell displaced by -d, in the current frame (history windows)
        canvas = torch.zeros(3 * w, 3 * w, dtype=torch.bool, device=self.device)
        canvas[w : 2 * w, w : 2 * w] = plus_mask(world, self.device)
        self._plus_canvas = canvas
        self._generator = torch.Generator(device=self.device)
        self._state: dict[str, torch.Tensor] | None = None
        self._make_specs()
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, n, g, h = self.num_envs, self.n_robots, self.world.grid, self.world.history
        w, dev = self.window, self.device
        agents = {
            "position": Bounded(0.0, g - 1.0, shape=(b, n, 2), dtype=torch.float32, device=dev),
            "adjacency": Binary(n, shape=(b, n, n), dtype=torch.bool, device=dev),
            "graph_shift": Bounded(0.0, 1.0, shape=(b, n, n), dtype=torch.float32, device=dev),
        }
        moving, cov = self.world.moving, self.covered_once
        top = float(max_targets_per_cell(self.world))  # 1 for static scenes

        def targets_spec(shape: tuple[int, ...]):
            """bool occupancy (static) or bounded target counts (moving) of ``shape``."""
            if not moving:
                return Binary(shape[-1], shape=shape, dtype=torch.bool, device=dev)
            return Bounded(0, int(top), shape=shape, dtype=self.count_dtype, device=dev)

        if self.obs == "window":
            agents["window"] = targets_spec((b, n, w, w))
            if moving:
                agents["window_history"] = targets_spec((b, n, h, w, w))
            if cov:
                agents["covered_window"] = targets_spec((b, n, w, w))
        elif self.obs == "flat":
            d = flat_size(self.world, cov)
            agents["observation"] = Bounded(
                0.0, top, shape=(b, n, d), dtype=torch.float32, device=dev
            )
        else:
            fmap = {"dtype": torch.float32, "device": dev}
            agents["local_map"] = Bounded(0.0, top, shape=(b, n, g, g), **fmap)
            if moving:
                agents["local_map_history"] = Bounded(0.0, top, shape=(b, n, h, g, g), **fmap)
            if cov:
                agents["covered_map"] = Bounded(0.0, top, shape=(b, n, g, g), **fmap)
        priv = {"targets": targets_spec((b, g, g))}
        if moving:
            priv["next_targets"] = targets_spec((b, g, g))
        if cov:
            priv["uncovered_targets"] = targets_spec((b, g, g))
        self.observation_spec = Composite(
            agents=Composite(agents, shape=(b, n), device=dev),
            privileged=Composite(priv, shape=(b,), device=dev),
            time=Unbounded(shape=(b, 1), dtype=torch.long, device=dev),
            shape=(b,),
            device=dev,
        )
        self.action_spec = Composite(
            agents=Composite(
                action=Categorical(N_ACTIONS, shape=(b, n), dtype=torch.long, device=dev),
                shape=(b, n),
                device=dev,
            ),
            shape=(b,),
            device=dev,
        )
        self.reward_spec = Composite(
            agents=Composite(
                reward=Unbounded(shape=(b, n, 1), dtype=torch.float32, device=dev),
                shape=(b, n),
                device=dev,
            ),
            shape=(b,),
            device=dev,
        )
        flag = {"dtype": torch.bool, "shape": (b, 1), "device": dev}
        self.done_spec = Composite(
            done=Categorical(2, **flag),
            terminated=Categorical(2, **flag),
            truncated=Categorical(2, **flag),
            shape=(b,),
            device=dev,
        )

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        """Reseed the env's generator (a fresh random seed when ``seed`` is None)."""
        if seed is None:
            self._generator.seed()
        else:
            self._generator.manual_seed(int(seed))

    # ------------------------------------------------------------------ world state
    def _sample(self, n_envs: int) -> dict[str, torch.Tensor]:
        """Fresh episodes for ``n_envs`` envs, drawn on the env's device from its generator."""
        w, gen = self.world, self._generator
        with torch.device(self.device):  # the world's samplers create their tensors here
            scenes = sample_scenes(w, n_envs, self.n_robots, gen)
            state = {"targets": scenes.targets, "robots": scenes.robots}
            if w.moving:
                from ..world.motion import sample_velocities, target_positions

                pos, valid = target_positions(scenes.targets)
                vel = sample_velocities(w, n_envs, pos.shape[1], gen)
        if w.moving:
            m = w.n_target_draws  # upper bound on the number of distinct target cells
            pad = m - pos.shape[1]
            dev = self.device
            state["pos0"] = torch.nn.functional.pad(pos, (0, 0, 0, pad))
            state["vel"] = torch.nn.functional.pad(vel, (0, 0, 0, pad))
            state["valid"] = torch.nn.functional.pad(valid, (0, pad))
            state["tau"] = torch.full((n_envs,), w.history - 1, dtype=torch.long, device=dev)
            state["covered"] = torch.zeros(n_envs, m, dtype=torch.bool, device=dev)
            hist = [
                self._counts_at(state, torch.full_like(state["tau"], k)) for k in range(w.history)
            ]
            state["targets"] = hist[-1]
            state["occ_hist"] = torch.stack(hist, dim=1)  # [B, H, G, G] target counts
            # the robots stand still during warm-up
            state["pos_hist"] = scenes.robots[:, :, None].repeat(1, 1, w.history, 1)
        else:
            state["covered"] = torch.zeros_like(scenes.targets)
        state["time"] = torch.zeros(n_envs, dtype=torch.long, device=self.device)
        return {k: v.to(self.device) for k, v in state.items()}

    def _positions_at(self, state: dict[str, torch.Tensor], tau: torch.Tensor) -> torch.Tensor:
        """Target cells at motion time ``tau`` (long ``[B]``): long ``[B, M, 2]``."""
        from ..world.motion import reflect

        return reflect(state["pos0"] + state["vel"] * tau[:, None, None], self.world.grid)

    def _counts(self, positions: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Targets per cell of the ``valid`` targets at ``positions``: ``[B, G, G]`` count_dtype."""
        from ..world.motion import target_counts

        return target_counts(self.world.grid, positions, valid).to(self.count_dtype)

    def _counts_at(self, state: dict[str, torch.Tensor], tau: torch.Tensor) -> torch.Tensor:
        """Target counts at motion time ``tau``: ``[B, G, G]`` of ``count_dtype``."""
        return self._counts(self._positions_at(state, tau), state["valid"])

    def _next_targets(self) -> torch.Tensor:
        """Targets at ``t + 1``: bool ``[B, G, G]`` (static) or counts (moving)."""
        s = self._state
        return self._counts_at(s, s["tau"] + 1) if self.world.moving else s["targets"]

    def _scoring_targets(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Targets at ``t + 1``, the cells this step's footprints score (``covered_once``: only
        never-covered targets) and, moving only, the target cells at ``t + 1`` ``[B, M, 2]``."""
        s, w = self._state, self.world
        if not w.moving:
            scoring = s["targets"] & ~s["covered"] if self.covered_once else s["targets"]
            return s["targets"], scoring, None
        pos_next = self._positions_at(s, s["tau"] + 1)
        targets = self._counts(pos_next, s["valid"])
        if not self.covered_once:
            return targets, targets, pos_next
        return targets, self._counts(pos_next, s["valid"] & ~s["covered"]), pos_next

    def _covered_now(self) -> torch.Tensor:
        """Targets at ``t`` that the team already covered: bool ``[B, G, G]`` (static) or counts
        of covered targets per cell (moving)."""
        s, w = self._state, self.world
        if not w.moving:
            return s["covered"] & s["targets"]
        return self._counts(self._positions_at(s, s["tau"]), s["valid"] & s["covered"])

    def _window_history(self) -> torch.Tensor:
        """Each robot's last ``H`` observations in the frame of its current cell: target counts
        ``[B, N, H, W, W]`` (channel ``k``: targets of step ``t - H + 1 + k`` inside that step's
        window)."""
        s = self._state
        b, n, h = self.num_envs, self.n_robots, self.world.history
        w, half = self.window, self.half
        crops = crop_windows(s["occ_hist"], s["robots"], half)  # [B, N, H, W, W]
        d = (s["robots"][:, :, None] - s["pos_hist"]).clamp(-w, w)  # p_t - p_k, [B, N, H, 2]
        masks = crop_windows(self._plus_canvas[None], (d + w + half).reshape(1, -1, 2), half)
        return crops * masks.view(b, n, h, w, w)

    def _observe(self) -> TensorDict:
        """The observation of the current state (see the class docstring)."""
        s, w = self._state, self.world
        robots = s["robots"]
        adj = adjacency(w, robots)
        agents: dict[str, torch.Tensor] = {
            "position": robots.float(),
            "adjacency": adj,
            "graph_shift": graph_shift(adj, w.graph_shift),
        }
        covered = self._covered_now() if self.covered_once else None
        if self.obs == "map":
            mask = local_map_masks(w, robots)
            agents["local_map"] = (mask * s["targets"][:, None]).float()
            if w.moving:
                b, n, h = self.num_envs, self.n_robots, w.history
                past = local_map_masks(w, s["pos_hist"].reshape(b, n * h, 2))
                past = past.view(b, n, h, w.grid, w.grid) * s["occ_hist"][:, None]
                agents["local_map_history"] = past.float()
            if covered is not None:
                agents["covered_map"] = (mask * covered[:, None]).float()
        else:
            chans = []
            if w.moving:
                hist = self._window_history()
                window = hist[:, :, -1]  # the current frame's own window at t
                chans.append(hist)
            else:
                window = local_windows(w, robots, s["targets"])
                chans.append(window[:, :, None])
            cov_win = local_windows(w, robots, covered) if covered is not None else None
            if self.obs == "window":
                agents["window"] = window
                if w.moving:
                    agents["window_history"] = hist
                if cov_win is not None:
                    agents["covered_window"] = cov_win
            else:
                if cov_win is not None:
                    chans.append(cov_win[:, :, None])
                flat = torch.cat(chans, dim=2).flatten(2).float()
                pos = agents["position"] / max(w.grid - 1, 1)
                agents["observation"] = torch.cat([flat, pos], dim=-1)
        priv = {"targets": s["targets"].clone()}
        if w.moving:
            priv["next_targets"] = self._next_targets()
        if self.covered_once:
            priv["uncovered_targets"] = self._scoring_targets()[1]
        b, n = self.num_envs, self.n_robots
        return TensorDict(
            {
                "agents": TensorDict(agents, batch_size=[b, n]),
                PRIVILEGED: TensorDict(priv, batch_size=[b]),
                "time": s["time"][:, None].clone(),
            },
            batch_size=[b],
            device=self.device,
        )

    def _done(self, td: TensorDict) -> TensorDict:
        truncated = (self._state["time"] >= self.max_steps)[:, None]
        td["truncated"] = truncated
        td["done"] = truncated.clone()
        td["terminated"] = torch.zeros_like(truncated)
        return td

    # ------------------------------------------------------------------ EnvBase API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        """New scenes for the envs flagged by ``"_reset"`` (all of them when absent)."""
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is not None:
            mask = mask.reshape(self.num_envs).to(self.device)
        if self._state is None or mask is None or bool(mask.all()):
            self._state = self._sample(self.num_envs)
        elif bool(mask.any()):
            idx = mask.nonzero().squeeze(-1)
            fresh = self._sample(idx.numel())
            for k, v in fresh.items():
                self._state[k][idx] = v
        return self._done(self._observe())

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Move targets, score the footprints of ``("agents", "action")`` on them, move robots."""
        if self._state is None:
            raise RuntimeError("CoverageEnv.step() called before reset()")
        s, w = self._state, self.world
        actions = tensordict.get(("agents", "action"), None)
        if actions is None:
            raise KeyError(
                "CoverageEnv.step() needs ('agents', 'action'): long [num_envs, n_robots] in "
                f"[0, {N_ACTIONS - 1}]; the tensordict has "
                + ", ".join(
                    sorted(
                        "/".join(k) if isinstance(k, tuple) else k
                        for k in tensordict.keys(True, True)
                    )
                )  # fmt: skip
            )
        if actions.is_floating_point() or actions.is_complex() or actions.dtype == torch.bool:
            raise TypeError(
                f"('agents', 'action') must hold integer actions in [0, {N_ACTIONS - 1}], got "
                f"dtype {actions.dtype} (a float action such as 4.9 is not rounded silently)"
            )
        actions = actions.to(self.device).long()
        want = (self.num_envs, self.n_robots)
        if actions.numel() != want[0] * want[1]:
            raise ValueError(
                f"('agents', 'action') must have shape {list(want)}, got {list(actions.shape)}"
            )
        actions = actions.reshape(want)  # e.g. a trailing singleton
        if actions.numel() and (int(actions.min()) < 0 or int(actions.max()) >= N_ACTIONS):
            bad = actions[(actions < 0) | (actions >= N_ACTIONS)][0].item()
            raise ValueError(f"action {bad} is out of range; allowed: [0, {N_ACTIONS - 1}]")
        targets, scoring, pos_next = self._scoring_targets()
        scenes = Scenes(targets=targets, robots=s["robots"], batch_size=[self.num_envs])
        boxes = chosen_footprints(w, scenes, actions)  # [B, N, 4], from p_t
        seen = union_mask(boxes, w.grid)
        if self.reward_kind == "team":
            team = (seen * scoring).flatten(1).sum(1, dtype=torch.long)
            reward = team[:, None].expand(-1, self.n_robots).float()
        else:  # robot-index order: robot i gains what robots 0..i-1 left
            reward = marginal_gains(boxes, scoring).float()
        if self.covered_once:
            if w.moving:
                hit = seen.flatten(1).gather(1, pos_next[..., 0] * w.grid + pos_next[..., 1])
                s["covered"] |= hit & s["valid"]
            else:
                s["covered"] |= seen & targets
        # advance time: targets are X_{t+1}, robots move to p_{t+1}
        cells = next_cells(w, s["robots"])  # [B, N, A, 2]
        s["robots"] = cells.gather(2, actions[..., None, None].expand(-1, -1, 1, 2)).squeeze(2)
        s["targets"] = targets
        s["time"] = s["time"] + 1
        if w.moving:
            s["tau"] = s["tau"] + 1
            s["occ_hist"] = torch.cat([s["occ_hist"][:, 1:], targets[:, None]], dim=1)
            s["pos_hist"] = torch.cat([s["pos_hist"][:, :, 1:], s["robots"][:, :, None]], dim=2)
        td = self._observe()
        td["agents", "reward"] = reward[..., None]
        return self._done(td)

    # ------------------------------------------------------------------ helpers
    def scenes(self) -> Scenes:
        """The current world state as :class:`Scenes` (targets ``X_t``, robots ``p_t``)."""
        if self._state is None:
            raise RuntimeError("CoverageEnv.scenes() called before reset()")
        s = self._state
        return Scenes(
            targets=s["targets"].clone(), robots=s["robots"].clone(), batch_size=[self.num_envs]
        )

    def __repr__(self) -> str:
        return (
            f"CoverageEnv(num_envs={self.num_envs}, n_robots={self.n_robots}, "
            f"max_steps={self.max_steps}, reward={self.reward_kind!r}, obs={self.obs!r}, "
            f"covered_once={self.covered_once}, world={self.world})"
        )
