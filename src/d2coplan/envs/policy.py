"""Planners as TorchRL policy modules: privileged (Expert, Oracle) and decentralized ones.

* :class:`PlannerPolicy` hands a planner a global target map from the ``("privileged", ...)``
  group: the Expert (``("privileged", "targets")``) and the Oracle (``"next_targets"``).
* :class:`DecentralizedPolicy`, :class:`RandomPolicy` and :class:`D2CoPlanPolicy` read only
  ``("agents", ...)`` keys: each robot's window (or flat observation, or local map), its position
  and, for D2CoPlan, its row of the graph shift operator. They run with the privileged group
  removed from the tensordict.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ..nn.lossy import message_rounds
from ..nn.model import accepts
from ..planners import Planner
from ..world import N_ACTIONS, Scenes, WorldConfig, check_actions, count_dtype, to_edge_index
from ..world.graph import sparse_shift_operator
from ..world.scenes import COUNT_DTYPES
from ..world.windows import windows_union
from .comm import SENT_KEY, delayed_graph, heard_of, round_masks
from .coverage import OBSERVATIONS, TARGETS_KEY, split_observation
from .late import late_dg
from .observations import check_layout

POSITION_KEY = ("agents", "position")
ACTION_KEY = ("agents", "action")
LOGITS_KEY = ("agents", "logits")
GRAPH_SHIFT_KEY = ("agents", "graph_shift")


def _as_targets(x: torch.Tensor, world: WorldConfig) -> torch.Tensor:
    """A view or map as planner targets: bool (static) or ``count_dtype`` counts (moving)."""
    if not world.moving:
        return x.bool()
    return x.round().to(count_dtype(world)) if x.is_floating_point() else x.to(count_dtype(world))


def _uncovered(cur: torch.Tensor, cov: torch.Tensor) -> torch.Tensor:
    """Targets of ``cur`` not in ``cov`` (``cov`` is a part of ``cur``): bool or counts."""
    if cur.dtype == torch.bool:
        return cur & ~cov
    return torch.where(cov >= cur, torch.zeros_like(cur), cur - cov)


def _flatten_lead(x: torch.Tensor, tail: int) -> tuple[torch.Size, torch.Tensor]:
    """``x [*lead, *tail_dims]`` -> ``(lead, x [prod(lead), *tail_dims])`` for ``tail`` trailing dims."""
    lead = x.shape[: x.dim() - tail]
    return lead, x.reshape(-1, *x.shape[x.dim() - tail :])


class PlannerPolicy(TensorDictModuleBase):
    """Wrap ``planner`` so that ``env.rollout(T, PlannerPolicy(planner, world))`` works.

    Reads the target map ``targets_key`` (``[..., G, G]``: bool, or target counts on a moving-target
    env, kept as counts; a float map is read as occupancy) and ``("agents", "position")``
    (``[..., N, 2]`` cells) from the tensordict, rebuilds :class:`Scenes` over the flattened leading
    dims, calls the planner and writes ``("agents", "action")`` long ``[..., N]``.

    ``targets_key`` is a privileged map: ``("privileged", "targets")`` at ``t`` for the Expert;
    ``("privileged", "next_targets")`` on a moving-target env turns Expert into the Oracle;
    ``("privileged", "uncovered_targets")`` with ``covered_once``. Decentralized planners should
    use :class:`DecentralizedPolicy`, which reads only what the robots observe.
    """

    def __init__(
        self,
        planner: Planner,
        world: WorldConfig,
        targets_key: str | tuple[str, ...] = TARGETS_KEY,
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
        targets = tensordict[self.targets_key]
        robots = tensordict[POSITION_KEY]
        lead, n, g = robots.shape[:-2], robots.shape[-2], targets.shape[-1]
        targets = targets.reshape(-1, g, g)
        if targets.dtype != torch.bool and targets.dtype not in COUNT_DTYPES:
            targets = targets.bool()
        scenes = Scenes(
            targets=targets,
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


class _AgentsView(TensorDictModuleBase):
    """What every robot observes, read from ``("agents", ...)`` keys of an env's ``obs`` option.

    ``view(td)`` gives each robot's local view, bool ``[..., N, C, W, W]`` windows (``obs`` window
    or flat) or ``[..., N, C, G, G]`` maps (``obs="map"``), target counts on a moving-target world
    (``count_dtype``): channel 0 the targets at ``t``
    (``history=False``) or the ``H`` history channels (``history=True``). With ``covered_once`` and
    ``skip_covered`` the current channel drops what the team already covered.
    """

    def __init__(
        self,
        world: WorldConfig,
        obs: str = "window",
        covered_once: bool = False,
        history: bool = False,
        skip_covered: bool = True,
    ) -> None:
        super().__init__()
        if obs not in OBSERVATIONS:
            raise ValueError(f"obs={obs!r} is unknown; allowed: {OBSERVATIONS}")
        if history and not world.moving:
            raise ValueError("history=True needs a moving-target world (world.moving=true)")
        self.world, self.obs, self.covered_once = world, obs, bool(covered_once)
        self.history = bool(history)
        self.mask_covered = bool(covered_once and skip_covered and not history)
        names = {
            "window": ("window", "window_history", "covered_window"),
            "map": ("local_map", "local_map_history", "covered_map"),
        }
        if obs == "flat":
            keys = [("agents", "observation")]
        else:
            now, past, cov = names[obs]
            keys = [("agents", past if self.history else now)]
            if self.mask_covered:
                keys.append(("agents", cov))
        self._view_keys = keys
        self.in_keys = [*keys, POSITION_KEY]

    def view(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Each robot's local view: bool (counts when moving) ``[..., N, C, W, W]`` or
        ``[..., N, C, G, G]`` (map)."""
        if self.obs == "flat":
            parts = split_observation(
                self.world, tensordict[("agents", "observation")], self.covered_once
            )
            cur = parts["window_history"] if self.history else parts["window"][..., None, :, :]
            cov = parts.get("covered_window")
        else:
            x = _as_targets(tensordict[self._view_keys[0]], self.world)
            cur = x if self.history else x[..., None, :, :]
            cov = (
                _as_targets(tensordict[self._view_keys[1]], self.world)
                if self.mask_covered
                else None
            )
        if self.mask_covered and cov is not None:
            cur = _uncovered(cur, cov[..., None, :, :])
        return cur

    def known_targets(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The targets the team's views hold together: bool (counts when moving) ``[M, G, G]`` over
        flattened leading dims (the union of every robot's window placed on the grid, a max over
        robots for counts, since windows agree on the cells they share; memory O(G^2 + N W^2),
        O(N G^2) only for ``obs="map"``)."""
        view = self.view(tensordict)[..., 0, :, :]  # [..., N, W, W] or [..., N, G, G]
        robots = tensordict[POSITION_KEY]
        _, view = _flatten_lead(view, 3)
        if self.obs == "map":
            return view.any(1) if view.dtype == torch.bool else view.amax(1)
        _, cells = _flatten_lead(robots, 2)
        return windows_union(self.world, view, cells.round().long())


class DecentralizedPolicy(_AgentsView):
    """Run a decentralized planner (DG, Random, ...) on what the robots observe; no privileged key.

    The planner gets :class:`Scenes` whose target map is the union of the robots' own windows
    (``("agents", "window")``, or the flat observation / local maps of the env's ``obs`` option).
    That is exact for every planner whose robot-i decision reads only targets inside the windows of
    robot i and its neighbours: DG (each footprint of a robot lies inside its own window, so the
    neighbourhood greedy sees the same counts as on the global map), Random, and D2CoPlan. The
    union is a simulation shortcut for the whole team at once; each robot's action depends only on
    its neighbourhood's windows. With ``covered_once`` (and ``skip_covered``) the windows drop the
    cells the team already covered, which for static targets equals planning on
    ``("privileged", "uncovered_targets")``.
    """

    def __init__(
        self,
        planner: Planner,
        world: WorldConfig,
        obs: str = "window",
        covered_once: bool = False,
        skip_covered: bool = True,
    ) -> None:
        super().__init__(world, obs, covered_once, False, skip_covered)
        if not callable(planner):
            raise TypeError(f"planner must be callable on Scenes, got {type(planner).__name__}")
        self.planner = planner
        self.out_keys = [ACTION_KEY]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write the planner's actions, long ``[..., N]``, into ``tensordict``."""
        robots = tensordict[POSITION_KEY]
        lead, n = robots.shape[:-2], robots.shape[-2]
        if tensordict.get(SENT_KEY, None) is not None:  # late messages (comm.delay)
            return late_dg(self, tensordict)
        known = self.known_targets(tensordict)
        scenes = Scenes(
            targets=known,
            robots=robots.reshape(-1, n, 2).round().long(),
            batch_size=[known.shape[0]],
        )
        heard = heard_of(tensordict)  # lost messages: DG hears round 0 only
        if heard is None:
            actions = self.planner(scenes)
        elif accepts(self.planner.__call__, "heard"):
            actions = self.planner(scenes, heard=heard[:, :, 0].to(known.device))
        else:
            raise ValueError(f"{self.planner!r} takes no 'heard' (lost messages); use DG or Random")
        actions = actions.to(robots.device)
        check_actions(scenes, actions)
        tensordict.set(ACTION_KEY, actions.reshape(*lead, n))
        return tensordict

    def __repr__(self) -> str:
        return f"DecentralizedPolicy({self.planner!r}, obs={self.obs!r})"


class RandomPolicy(TensorDictModuleBase):
    """Uniform actions from a seeded CPU generator (the stream of :class:`RandomPlanner`): reads
    only ``("agents", "position")`` for the team's shape, writes long ``[..., N]``."""

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        self.generator = torch.Generator().manual_seed(int(seed))
        self.in_keys = [POSITION_KEY]
        self.out_keys = [ACTION_KEY]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write uniform actions in ``[0, A-1]``, long ``[..., N]``, on the tensordict's device."""

        robots = tensordict[POSITION_KEY]
        lead, n = robots.shape[:-2], robots.shape[-2]
        acts = torch.randint(0, N_ACTIONS, (lead.numel(), n), generator=self.generator)
        tensordict.set(ACTION_KEY, acts.to(robots.device).reshape(*lead, n))
        return tensordict


class D2CoPlanPolicy(_AgentsView):
    """A trained D2CoPlan network as a TorchRL policy that reads only ``("agents", ...)`` keys.

    Each robot's window (``("agents", "window")``, ``"window_history"`` for a network with ``H``
    input channels, or the flat observation / local map of the env's ``obs`` option), its position
    ``("agents", "position")`` and its row of ``("agents", "graph_shift")`` (the messages it gets
    from its neighbours) make the PyG batch the network reads: ``local_window [n, C, W, W]`` (or
    ``x [n, C, G, G]`` for ``obs="map"``), ``pos [n, 2]``, ``edge_index``/``edge_weight``. Writes
    ``("agents", "action")`` long ``[..., N]`` (the argmax) and ``("agents", "logits")`` float
    ``[..., N, A]``; the same actions as :class:`~d2coplan.planners.learned.LearnedPlanner` on
    the same scenes. ``model`` is a ``D2CoPlan`` or a ``LearnedPlanner``; eval mode, no gradients.
    """

    def __init__(
        self,
        model: Any,
        world: WorldConfig,
        obs: str = "window",
        covered_once: bool = False,
        skip_covered: bool = True,
        device: str | torch.device | None = None,
        graph: str = "dense",
    ) -> None:

        check_layout(obs, graph)
        model = getattr(model, "model", model)  # a LearnedPlanner holds its network as .model
        grid = getattr(model, "grid", world.grid)
        if grid != world.grid and not getattr(model, "grid_free", False):
            raise ValueError(
                f"the model was built for grid={grid} but the WorldConfig has grid={world.grid}"
            )
        c = int(getattr(model, "in_channels", 1))
        if c not in (1, int(world.history)) or (c != 1 and not world.moving):
            raise ValueError(
                f"model.in_channels={c}: the env offers 1 channel (targets at t) or, with moving "
                f"targets, world.history={world.history} history channels"
            )
        super().__init__(world, obs, covered_once, c != 1, skip_covered)
        if device is not None:
            model = model.to(device)
        self.model, self.graph = model.eval(), graph
        self.in_keys = [*self.in_keys, GRAPH_SHIFT_KEY] if graph == "dense" else self.in_keys
        self.out_keys = [ACTION_KEY, LOGITS_KEY]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write actions long ``[..., N]`` and logits float ``[..., N, A]`` into ``tensordict``."""
        from torch_geometric.data import Batch

        self.model.eval()
        dev = next(self.model.parameters()).device
        robots = tensordict[POSITION_KEY]
        lead, n = robots.shape[:-2], robots.shape[-2]
        node, pos, edge_index, edge_weight = self._graph(tensordict, dev)
        m = node.shape[0] // n
        heard = heard_of(tensordict)  # lost messages: each round aggregates what arrived
        rounds = message_rounds(self.model)
        masks = None if heard is None else round_masks(heard, edge_index, rounds)
        if masks is not None and all(bool(k.all()) for k in masks):
            masks = None  # every message arrived: today's computation, bit for bit
        sent = tensordict.get(SENT_KEY, None)
        if sent is not None:  # late messages: robot j's sent entries are of step t - d
            then = self._graph(TensorDict({"agents": sent}, batch_size=sent.batch_size[:-1]), dev)
            now = (node, pos, edge_index, edge_weight)
            node, pos, edge_index, edge_weight, masks = delayed_graph(now, then, masks, rounds)
        fields = {
            ("x" if self.obs == "map" else "local_window"): node,
            "pos": pos,
            "edge_index": edge_index,
            "edge_weight": edge_weight,
        }
        if sent is None:  # one graph per scene (late messages: 2 N nodes, receivers first)
            fields["batch"] = torch.arange(m, device=dev).repeat_interleave(n)
            fields["ptr"] = torch.arange(0, (m + 1) * n, n, device=dev)
        batch = Batch(**fields)
        batch._num_graphs = m
        logits = self.model(batch, masks)[: m * n].view(*lead, n, -1).to(robots.device)
        tensordict.set(LOGITS_KEY, logits)
        tensordict.set(ACTION_KEY, logits.argmax(-1))
        return tensordict

    def _graph(self, tensordict: TensorDictBase, dev: torch.device) -> tuple[torch.Tensor, ...]:
        """Nodes ``[M N, C, W, W]``, cells ``[M N, 2]``, ``edge_index [2, E]``, ``edge_weight [E]``."""
        robots = tensordict[POSITION_KEY]
        n = robots.shape[-2]
        _, view = _flatten_lead(self.view(tensordict), 4)  # [M, N, C, W, W] (or G, G)
        m = view.shape[0]
        if self.graph == "dense":
            _, shift = _flatten_lead(tensordict[GRAPH_SHIFT_KEY], 2)  # [M, N, N]
            edge_index, edge_weight = to_edge_index(shift.to(dev))
        else:  # the same edges and weights from the positions, without N x N (cell list)
            cells = robots.reshape(m, n, 2).round().long().to(dev)
            edge_index, edge_weight = sparse_shift_operator(self.world, cells)
        node = view.reshape(m * n, *view.shape[2:]).to(dev).float()
        return node, robots.reshape(m * n, 2).to(dev).float(), edge_index, edge_weight

    def __repr__(self) -> str:
        return f"D2CoPlanPolicy(obs={self.obs!r}, history={self.history}, graph={self.graph!r})"
