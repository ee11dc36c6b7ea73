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
    box_mask,
    chosen_footprints,
    graph_shift,
    local_map_masks,
    next_cells,
    sample_scenes,
    union_mask,
)

REWARDS = ("team", "marginal")


def _check_count(name: str, value: Any, low: int) -> int:
    """Return ``value`` when it is an int ``>= low``; else raise naming the value and the range."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {value!r} ({type(value).__name__})")
    if value < low:
        raise ValueError(f"{name}={value} is out of range; allowed: >= {low}")
    return value


class CoverageEnv(EnvBase):
    """``num_envs`` coverage scenes with ``n_robots`` robots each, stepped in lockstep.

    Keys (``B = num_envs``, ``N = n_robots``, ``G = world.grid``, ``H = world.history``):

    * ``("agents", "local_map")`` float ``[B, N, G, G]`` (0/1): targets in robot i's window.
    * ``("agents", "local_map_history")`` float ``[B, N, H, G, G]``: only when ``world.moving``.
    * ``("agents", "position")`` long ``[B, N, 2]``: ``(row, col)`` cell.
    * ``("agents", "adjacency")`` bool ``[B, N, N]`` and ``("agents", "graph_shift")`` float
      ``[B, N, N]`` (per ``world.graph_shift``): row i is robot i's neighbourhood.
    * ``("agents", "action")`` long ``[B, N]`` in ``[0, 4]`` (``Categorical(5)``).
    * ``("agents", "reward")`` float ``[B, N, 1]``: team coverage (shared) or each robot's marginal
      gain in robot-index order (``reward="marginal"``; they sum to the team coverage).
    * ``"targets"`` bool ``[B, G, G]``: the global target map at ``t`` -- privileged (Expert only).
    * ``"next_targets"`` bool ``[B, G, G]``: privileged targets at ``t + 1`` (Oracle); moving only.
    * ``"uncovered_targets"`` bool ``[B, G, G]``: privileged, only with ``covered_once``: the cells
      this step would score (targets at ``t + 1`` never covered before), for planners to plan on.
    * ``"time"`` long ``[B, 1]``: steps since the env's last reset.
    * ``"done"``/``"truncated"`` bool ``[B, 1]`` once ``time >= max_steps``; ``"terminated"`` is
      always False (coverage has no terminal state).

    All randomness comes from one ``torch.Generator`` that :meth:`set_seed` reseeds.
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
        if not isinstance(covered_once, bool):
            raise TypeError(f"covered_once must be a bool, got {covered_once!r}")
        if seed is not None:
            _check_count("seed", seed, 0)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs, self.n_robots, self.world = num_envs, n_robots, world
        self.max_steps, self.reward_kind, self.covered_once = max_steps, reward, covered_once
        self._generator = torch.Generator()
        self._state: dict[str, torch.Tensor] | None = None
        self._make_specs()
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, n, g, h = self.num_envs, self.n_robots, self.world.grid, self.world.history
        dev = self.device
        agents = {
            "local_map": Bounded(0.0, 1.0, shape=(b, n, g, g), dtype=torch.float32, device=dev),
            "position": Bounded(0, g - 1, shape=(b, n, 2), dtype=torch.long, device=dev),
            "adjacency": Binary(n, shape=(b, n, n), dtype=torch.bool, device=dev),
            "graph_shift": Bounded(0.0, 1.0, shape=(b, n, n), dtype=torch.float32, device=dev),
        }
        root = {
            "targets": Binary(g, shape=(b, g, g), dtype=torch.bool, device=dev),
            "time": Unbounded(shape=(b, 1), dtype=torch.long, device=dev),
        }
        if self.world.moving:
            agents["local_map_history"] = Bounded(
                0.0, 1.0, shape=(b, n, h, g, g), dtype=torch.float32, device=dev
            )
            root["next_targets"] = Binary(g, shape=(b, g, g), dtype=torch.bool, device=dev)
        if self.covered_once:
            root["uncovered_targets"] = Binary(g, shape=(b, g, g), dtype=torch.bool, device=dev)
        self.observation_spec = Composite(
            agents=Composite(agents, shape=(b, n), device=dev), **root, shape=(b,), device=dev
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
        """Fresh episodes for ``n_envs`` envs (on CPU, from the env generator)."""
        w, gen = self.world, self._generator
        scenes = sample_scenes(w, n_envs, self.n_robots, gen)
        state = {"targets": scenes.targets, "robots": scenes.robots}
        if w.moving:
            from ..world.motion import sample_velocities, target_positions

            pos, valid = target_positions(scenes.targets)
            vel = sample_velocities(w, n_envs, pos.shape[1], gen)
            m = w.n_target_draws  # upper bound on the number of distinct target cells
            pad = m - pos.shape[1]
            state["pos0"] = torch.nn.functional.pad(pos, (0, 0, 0, pad))
            state["vel"] = torch.nn.functional.pad(vel, (0, 0, 0, pad))
            state["valid"] = torch.nn.functional.pad(valid, (0, pad))
            state["tau"] = torch.full((n_envs,), w.history - 1, dtype=torch.long)
            state["covered"] = torch.zeros(n_envs, m, dtype=torch.bool)
            hist = [
                self._occupancy_at(state, torch.full_like(state["tau"], k))
                for k in range(w.history)
            ]
            state["targets"] = hist[-1]
            window = local_map_masks(w, scenes.robots)  # the robots stand still during warm-up
            state["history"] = torch.stack([window & occ[:, None] for occ in hist], dim=2)
        else:
            state["covered"] = torch.zeros_like(scenes.targets)
        state["time"] = torch.zeros(n_envs, dtype=torch.long)
        return {k: v.to(self.device) for k, v in state.items()}

    def _positions_at(self, state: dict[str, torch.Tensor], tau: torch.Tensor) -> torch.Tensor:
        """Target cells at motion time ``tau`` (long ``[B]``): long ``[B, M, 2]``."""
        from ..world.motion import reflect

        return reflect(state["pos0"] + state["vel"] * tau[:, None, None], self.world.grid)

    def _occupancy_at(self, state: dict[str, torch.Tensor], tau: torch.Tensor) -> torch.Tensor:
        """Target occupancy at motion time ``tau``: bool ``[B, G, G]``."""
        from ..world.motion import target_occupancy

        return target_occupancy(self.world.grid, self._positions_at(state, tau), state["valid"])

    def _next_targets(self) -> torch.Tensor:
        """Targets at ``t + 1``: bool ``[B, G, G]``."""
        s = self._state
        return self._occupancy_at(s, s["tau"] + 1) if self.world.moving else s["targets"]

    def _scoring_targets(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Targets at ``t + 1``, the cells this step's footprints score (``covered_once``: only
        never-covered targets) and, moving only, the target cells at ``t + 1`` ``[B, M, 2]``."""
        s, w = self._state, self.world
        if not w.moving:
            scoring = s["targets"] & ~s["covered"] if self.covered_once else s["targets"]
            return s["targets"], scoring, None
        from ..world.motion import target_occupancy

        pos_next = self._positions_at(s, s["tau"] + 1)
        targets = target_occupancy(w.grid, pos_next, s["valid"])
        if not self.covered_once:
            return targets, targets, pos_next
        return targets, target_occupancy(w.grid, pos_next, s["valid"] & ~s["covered"]), pos_next

    def _observe(self) -> TensorDict:
        """The observation of the current state (see the class docstring)."""
        s, w = self._state, self.world
        robots = s["robots"]
        window = local_map_masks(w, robots)
        adj = adjacency(w, robots)
        agents = {
            "local_map": (window & s["targets"][:, None]).float(),
            "position": robots.clone(),
            "adjacency": adj,
            "graph_shift": graph_shift(adj, w.graph_shift),
        }
        root = {"targets": s["targets"].clone(), "time": s["time"][:, None].clone()}
        if w.moving:
            agents["local_map_history"] = s["history"].float()
            root["next_targets"] = self._next_targets()
        if self.covered_once:
            root["uncovered_targets"] = self._scoring_targets()[1]
        b, n = self.num_envs, self.n_robots
        td = TensorDict(root, batch_size=[b], device=self.device)
        td["agents"] = TensorDict(agents, batch_size=[b, n], device=self.device)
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
        return self._done(self._observe())

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Move targets, score the footprints of ``("agents", "action")`` on them, move robots."""
        if self._state is None:
            raise RuntimeError("CoverageEnv.step() called before reset()")
        s, w = self._state, self.world
        actions = tensordict.get(("agents", "action")).to(self.device).long()
        want = (self.num_envs, self.n_robots)
        if actions.numel() != want[0] * want[1]:
            raise ValueError(
                f"('agents', 'action') must have shape {list(want)}, got {list(actions.shape)}"
            )
        actions = actions.reshape(want)  # e.g. a trailing singleton
        targets, scoring, pos_next = self._scoring_targets()
        scenes = Scenes(targets=targets, robots=s["robots"], batch_size=[self.num_envs])
        boxes = chosen_footprints(w, scenes, actions)  # [B, N, 4], from p_t
        if self.reward_kind == "team":
            seen = union_mask(boxes, w.grid)
            team = (seen & scoring).flatten(1).sum(1)
            reward = team[:, None].expand(-1, self.n_robots).float()
        else:
            seen = torch.zeros_like(targets)
            gains = []
            for i in range(self.n_robots):  # robot-index order: robot i gains what 0..i-1 left
                m = box_mask(boxes[:, i], w.grid)
                gains.append((m & scoring & ~seen).flatten(1).sum(1))
                seen |= m
            reward = torch.stack(gains, dim=1).float()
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
            window = local_map_masks(w, s["robots"])
            latest = window & targets[:, None]
            s["history"] = torch.cat([s["history"][:, :, 1:], latest[:, :, None]], dim=2)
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
            f"max_steps={self.max_steps}, reward={self.reward_kind!r}, "
            f"covered_once={self.covered_once}, world={self.world})"
        )
