"""A batched TorchRL environment for closed-loop multi-robot coverage.

Timing, per step ``t`` (``t = 0`` right after a reset), written down because the paper plans one
step only:

* State: robots at cells ``p_t``, targets at ``X_t`` (static scenes: ``X_t = X_0``).
* Observation at ``t``: robot i's local map = the targets ``X_t`` inside its plus window around
  ``p_t``; its position ``p_t``; the communication graph of ``p_t``. With moving targets also the
  last ``H`` observations (channel ``h`` = what it saw at step ``t - H + 1 + h``, i.e. ``X`` at that
  step inside the window of its cell at that step) and, privileged, ``next_targets = X_{t+1}``.
* Action ``a_t``; the step first moves the targets (``X_t -> X_{t+1}``), then scores the footprints
  swept from ``p_t`` by ``a_t`` on ``X_{t+1}`` (docs/conventions.md: every coverage score uses the
  next step's targets), then moves the robots to ``p_{t+1}`` (clipped). For static targets the
  reward is exactly ``coverage(world, Scenes(X_0, p_t), a_t)``.
* Moving targets follow :mod:`d2coplan.world.motion` and the world ran ``H - 1`` steps with the
  robots at ``p_0`` before the episode starts, so the first observation is a full history and equals
  :func:`~d2coplan.world.motion.sample_episodes`'s sample for the same generator state.
* ``covered_once``: a cell counts when it holds a target (an identity, for moving targets) never
  covered before in the episode; covering it marks every target in it as covered. The robots
  observe what the team covered in their windows: ``covered_window`` at ``t`` and, moving,
  ``covered_history`` (those targets in each past window). That is past observation (the team saw
  and covered them; it tracks their identities), never where a covered target will be at ``t + 1``.
* Moving targets are counted (docs/conventions.md): a cell holding k targets adds k to the
  reward (team and marginal), and every moving-target map (observed windows and maps, their history,
  the privileged maps) holds targets per cell as :func:`~d2coplan.world.count_dtype` (uint8 at paper
  values, bounded by :func:`~d2coplan.world.max_targets_per_cell`); ``covered_once`` counts each
  target identity once. Static scenes keep bool occupancy (one target per cell).

Observation layouts: :mod:`d2coplan.envs.observations`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from ..world import (
    Channel,
    CommConfig,
    Scenes,
    WorldConfig,
    adjacency,
    chosen_footprints,
    count_dtype,
    graph_shift,
    moved_robots,
    sample_scenes,
    union_mask,
)
from ..world.motion import reflect, sample_velocities, target_counts, target_positions
from ..world.windows import window_half, window_size
from .comm import SENT_KEY, DelayLine
from .observations import (  # noqa: F401  (re-exported: the env's public names)
    GRAPHS,
    NEXT_TARGETS_KEY,
    OBSERVATIONS,
    PRIVILEGED,
    REWARDS,
    TARGETS_KEY,
    UNCOVERED_KEY,
    _check_count,
    agent_maps,
    check_layout,
    flat_channels,
    flat_size,
    make_specs,
    marginal_gains,
    split_observation,
    step_actions,
)


class CoverageEnv(EnvBase):
    """``num_envs`` coverage scenes with ``n_robots`` robots each, stepped in lockstep.

    Keys (``B = num_envs``, ``N = n_robots``, ``G = world.grid``, ``H = world.history``,
    ``W = 2 (step + sensing_range) + 1``). Every option:

    * ``("agents", "position")`` float ``[B, N, 2]``: ``(row, col)`` cell (integral values).
    * ``("agents", "adjacency")`` bool ``[B, N, N]`` and ``("agents", "graph_shift")`` float
      ``[B, N, N]`` (per ``world.graph_shift``): row i is robot i's neighbourhood (``graph="none"``:
      left out, big teams; policies build the sparse graph from the positions).
    * ``("agents", "heard")`` bool ``[B, N, R, N]``, only with ``comm`` (lost messages,
      :mod:`d2coplan.world.comm`): robot i received robot j's message of round r.
    * ``("agents", "sent")``, only with ``comm.delay = d > 0``: the ``("agents", ...)`` entries of
      step ``t - d`` (step 0 before ``d`` steps exist), what the robots' messages come from.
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

    The keys of each observation layout (``obs=``): :mod:`d2coplan.envs.observations`.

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
        graph: str = "dense",
        comm: CommConfig | None = None,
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
        check_layout(obs, graph)
        if not isinstance(covered_once, bool):
            raise TypeError(f"covered_once must be a bool, got {covered_once!r}")
        if seed is not None:
            _check_count("seed", seed, 0)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs, self.n_robots, self.world = num_envs, n_robots, world
        self.max_steps, self.reward_kind, self.covered_once = max_steps, reward, covered_once
        self.obs, self.graph = obs, graph
        self.channel = None if comm is None else Channel(comm, device)  # lost messages
        delay = 0 if comm is None else comm.delay  # late messages: the last d observations
        self.delay_line = DelayLine(delay) if delay else None
        self.n_agents = n_robots
        self.group_map = {"agents": [f"agent_{i}" for i in range(n_robots)]}
        self.half, self.window = window_half(world), window_size(world)
        #: dtype of moving-target maps (targets per cell); static maps are bool
        self.count_dtype = count_dtype(world) if world.moving else torch.bool
        self._generator = torch.Generator(device=self.device)
        self._state: dict[str, torch.Tensor] | None = None
        self._make_specs()
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        make_specs(self)

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        """Reseed the env's generator (a fresh random seed when ``seed`` is None)."""
        if seed is None:
            self._generator.seed()
        else:
            self._generator.manual_seed(int(seed))
        if self.channel is not None:  # the radio restarts its own stream (comm.seed)
            self.channel.generator.manual_seed(self.channel.config.seed)

    # ------------------------------------------------------------------ world state
    def _sample(self, n_envs: int) -> dict[str, torch.Tensor]:
        """Fresh episodes for ``n_envs`` envs, drawn on the env's device from its generator."""
        w, gen = self.world, self._generator
        with torch.device(self.device):  # the world's samplers create their tensors here
            scenes = sample_scenes(w, n_envs, self.n_robots, gen)
            state = {"targets": scenes.targets, "robots": scenes.robots}
            if w.moving:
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
        return reflect(state["pos0"] + state["vel"] * tau[:, None, None], self.world.grid)

    def _counts(self, positions: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Targets per cell of the ``valid`` targets at ``positions``: ``[B, G, G]`` count_dtype."""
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

    def _observe(self, fresh: torch.Tensor | None = None) -> TensorDict:
        """The observation of the current state (see the class docstring); ``fresh`` bool ``[B]``:
        the envs that just reset (None: all), for the delay line."""
        s, w = self._state, self.world
        robots = s["robots"]
        agents: dict[str, torch.Tensor] = {"position": robots.float()}
        adj = adjacency(w, robots) if self.graph == "dense" or self.channel else None
        if self.graph == "dense":  # "none": policies build the graph from the positions
            agents.update(adjacency=adj, graph_shift=graph_shift(adj, w.graph_shift))
        if self.channel is not None:
            agents["heard"] = self.channel(adj)
        covered = self._covered_now() if self.covered_once else None
        agents.update(agent_maps(self, robots, covered))
        priv = {"targets": s["targets"].clone()}
        if w.moving:
            priv["next_targets"] = self._next_targets()
        if self.covered_once:
            priv["uncovered_targets"] = self._scoring_targets()[1]
        b, n = self.num_envs, self.n_robots
        td = TensorDict(
            {
                "agents": TensorDict(agents, batch_size=[b, n]),
                PRIVILEGED: TensorDict(priv, batch_size=[b]),
                "time": s["time"][:, None].clone(),
            },
            batch_size=[b],
            device=self.device,
        )
        if self.delay_line is not None:  # what each robot's messages are computed from
            td[SENT_KEY] = self.delay_line(td["agents"], fresh)
        return td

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
        return self._done(self._observe(mask))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Move targets, score the footprints of ``("agents", "action")`` on them, move robots."""
        if self._state is None:
            raise RuntimeError("CoverageEnv.step() called before reset()")
        s, w = self._state, self.world
        actions = step_actions(tensordict, self.num_envs, self.n_robots, self.device)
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
        s["robots"] = moved_robots(w, s["robots"], actions)
        s["targets"] = targets
        s["time"] = s["time"] + 1
        if w.moving:
            s["tau"] = s["tau"] + 1
            s["occ_hist"] = torch.cat([s["occ_hist"][:, 1:], targets[:, None]], dim=1)
            s["pos_hist"] = torch.cat([s["pos_hist"][:, :, 1:], s["robots"][:, :, None]], dim=2)
        td = self._observe(torch.zeros(self.num_envs, dtype=torch.bool, device=self.device))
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

    def history_state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Moving targets: the global maps of steps ``t - H + 1`` to ``t`` (counts ``[B, H, G, G]``) and
        the robots' cells then (long ``[B, N, H, 2]``), of which ``window_history`` is made."""
        if self._state is None or not self.world.moving:
            raise RuntimeError("CoverageEnv.history_state() needs reset() on a moving world")
        return self._state["occ_hist"].clone(), self._state["pos_hist"].clone()

    def __repr__(self) -> str:
        return (
            f"CoverageEnv(num_envs={self.num_envs}, n_robots={self.n_robots}, "
            f"max_steps={self.max_steps}, reward={self.reward_kind!r}, obs={self.obs!r}, "
            f"covered_once={self.covered_once}, world={self.world})"
        )
