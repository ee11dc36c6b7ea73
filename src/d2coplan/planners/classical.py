"""Classical planners: centralized greedy Expert, decentralized greedy DG, and Random."""

from __future__ import annotations

import torch

from ..world import N_ACTIONS, Scenes, WorldConfig, adjacency, check_scenes, footprints
from ..world.neighbors import neighbor_edges, padded_neighbors
from ..world.windows import crop_windows, window_half
from .greedy import greedy_assign, greedy_assign_rounds, initial_values

ENGINES = ("auto", "sequential", "rounds")


class Expert:
    """Centralized greedy over all robots on the global map: scenes -> long ``[B, N]``.

    ``engine``: ``sequential`` (:func:`greedy_assign`, one pick per step, N steps), ``rounds``
    (:func:`greedy_assign_rounds`: every pick that no interacting robot can pre-empt at once; the
    same actions in far fewer steps when robots are sparse), or ``auto``: rounds when a robot
    interacts with at most a quarter of the team on average (big sparse worlds), else sequential.
    """

    name = "expert"

    def __init__(self, config: WorldConfig, chunk: int = 4096, engine: str = "auto") -> None:
        if engine not in ENGINES:
            raise ValueError(f"engine={engine!r} is unknown; allowed: {ENGINES}")
        self.config = config
        self.chunk = chunk
        self.engine = engine

    def uses_rounds(self, n_robots: int) -> bool:
        """Whether ``auto`` picks the rounds engine for teams of ``n_robots`` on this grid."""
        if self.engine != "auto":
            return self.engine == "rounds"
        h = window_half(self.config)
        # robots interact when their (2h+1)-wide candidate boxes meet: centres within 4h + 1
        degree = n_robots * min(1.0, ((4 * h + 1) / self.config.grid) ** 2)
        return n_robots >= 64 and 4 * degree <= n_robots

    def __call__(self, scenes: Scenes) -> torch.Tensor:
        """One action per robot, long ``[B, N]``; ties to the lowest robot, then lowest action."""
        check_scenes(self.config, scenes)
        if scenes.batch_size[0] == 0:
            return torch.zeros(0, scenes.n_robots, dtype=torch.long)
        fp = footprints(self.config, scenes)
        solve = greedy_assign_rounds if self.uses_rounds(scenes.n_robots) else greedy_assign
        out = [
            solve(scenes.targets[i : i + self.chunk], fp[i : i + self.chunk])
            for i in range(0, max(1, scenes.batch_size[0]), self.chunk)
        ]
        empty = torch.zeros(0, scenes.n_robots, dtype=torch.long, device=scenes.robots.device)
        return torch.cat(out) if out else empty

    def with_gains(self, scenes: Scenes) -> tuple[torch.Tensor, torch.Tensor]:
        """Actions long ``[B, N]`` and each robot's marginal gain of every action when the greedy
        assigns it, float ``[B, N, A]`` (the sequential engine: the same actions as ``__call__``)."""
        check_scenes(self.config, scenes)
        b, n = scenes.batch_size[0], scenes.n_robots
        fp = footprints(self.config, scenes)
        gains = torch.zeros(b, n, N_ACTIONS, device=scenes.robots.device)
        acts = torch.zeros(b, n, dtype=torch.long, device=scenes.robots.device)
        for i in range(0, b, self.chunk):
            sl = slice(i, i + self.chunk)  # gains[sl] is a view: greedy_assign fills it in place
            acts[sl] = greedy_assign(scenes.targets[sl], fp[sl], gains=gains[sl])
        return acts, gains

    def __repr__(self) -> str:
        return "Expert()"


class DecentralizedGreedy:
    """DG: robot i runs the greedy over itself and its 1-hop neighbours and keeps its own action.

    Every footprint of a neighbour lies within Chebyshev ``H = floor(comm_range) + step +
    sensing_range`` of robot i, so robot i's greedy runs on its egocentric ``(2H+1)^2`` window of
    the target map (:func:`~d2coplan.world.windows.crop_windows`) over its neighbourhood only
    (``M`` = largest neighbourhood, from the cell-list edge list): O(N (H^2 + M^2 A)) per scene
    instead of O(N (G^2 + N^2 A)), with the same actions as the loop reference. ``dense=True``
    keeps the original path (dense adjacency, every sub-problem over all N robots on the whole
    grid) as the baseline the windowed one is tested and benchmarked against.
    """

    name = "dg"

    def __init__(
        self, config: WorldConfig, chunk: int = 2048, neighbors: str = "auto", dense: bool = False
    ) -> None:
        self.config = config
        self.chunk = chunk  # greedy sub-problems (scene, robot) solved at once
        self.neighbors = neighbors  # neighbor_edges method: auto | dense | cells
        self.dense = dense

    def __call__(self, scenes: Scenes, heard: torch.Tensor | None = None) -> torch.Tensor:
        """One action per robot, long ``[B, N]`` (each robot's own pick in its neighbourhood greedy).

        ``heard`` bool ``[B, N, N]`` (lost messages, :mod:`d2coplan.world.comm`): robot ``i`` runs
        its greedy over itself and the neighbours ``j`` with ``heard[b, i, j]`` only.
        """
        check_scenes(self.config, scenes)
        want = [scenes.batch_size[0], scenes.n_robots, scenes.n_robots]
        if heard is not None and list(heard.shape) != want:
            raise ValueError(f"heard has shape {list(heard.shape)}; expected [B, N, N] = {want}")
        if self.dense:
            return self._dense(scenes, heard)
        b, n = scenes.batch_size[0], scenes.n_robots
        g, bn = self.config.grid, b * n
        dev = scenes.robots.device
        out = torch.zeros(bn, dtype=torch.long, device=dev)
        if bn == 0:
            return out.view(b, n)
        fp = footprints(self.config, scenes).reshape(bn, N_ACTIONS, 4)
        values = initial_values(scenes.targets, fp.view(b, n, N_ACTIONS, 4)).view(bn, N_ACTIONS)
        # each sub-problem's members: itself and its neighbours, ascending (ties keep robot order)
        table = padded_neighbors(neighbor_edges(self.config, scenes.robots, self.neighbors), bn)
        ids = torch.arange(bn, device=dev)
        valid = table >= 0
        members = torch.where(valid, table, ids[:, None])  # padding: a copy of the ego, inactive
        if heard is not None:  # keep the ego and the neighbours it heard from
            got = heard.reshape(bn, n).to(dev).gather(1, members % n)
            valid = valid & (got | (members == ids[:, None]))
        ego = (table == ids[:, None]).long().argmax(1)  # the ego's slot in its own row
        half = int(self.config.comm_range) + window_half(self.config)
        robots = scenes.robots.reshape(bn, 2)
        windowed = 2 * half + 1 < g  # else the window would cover the grid: use the grid itself
        for s in range(0, bn, self.chunk):
            e = min(s + self.chunk, bn)
            mem = members[s:e]
            if windowed:
                origin = robots[s:e] - half  # window cell [0, 0] on the grid
                maps = self._windows(scenes, s, e, half)
            else:
                origin = torch.zeros(e - s, 2, dtype=torch.long, device=dev)
                maps = scenes.targets[ids[s:e] // n]
            shift = origin[:, [0, 0, 1, 1]].view(e - s, 1, 1, 4)
            acts = greedy_assign(
                maps,
                fp[mem] - shift,
                active=valid[s:e],
                ego=ego[s:e],
                values=values[mem],
            )
            out[s:e] = acts.gather(1, ego[s:e, None]).squeeze(1)
        return out.view(b, n)

    @staticmethod
    def _windows(scenes: Scenes, s: int, e: int, half: int) -> torch.Tensor:
        """Egocentric target windows of flat sub-problems ``[s, e)``: bool ``[e - s, 2h+1, 2h+1]``.

        Crops only the scenes the chunk touches (only the chunk's robots when it lies in one scene),
        so memory stays ``chunk x window`` however large the team.
        """
        n = scenes.n_robots
        sb, eb = s // n, (e - 1) // n
        w = 2 * half + 1
        if sb == eb:
            r = scenes.robots[sb : sb + 1, s - sb * n : e - sb * n]
            return crop_windows(scenes.targets[sb : sb + 1], r, half).view(e - s, w, w)
        crops = crop_windows(scenes.targets[sb : eb + 1], scenes.robots[sb : eb + 1], half)
        return crops.view(-1, w, w)[s - sb * n : e - sb * n]

    def _dense(self, scenes: Scenes, heard: torch.Tensor | None = None) -> torch.Tensor:
        """The original path: ``[N, N]`` adjacency, N sub-problems of N robots on the full grid."""
        b, n = scenes.batch_size[0], scenes.n_robots
        if b == 0:
            return torch.zeros(0, n, dtype=torch.long)
        fp = footprints(self.config, scenes)  # [B, N, A, 4]
        adj = adjacency(self.config, scenes.robots)
        dev = adj.device
        if heard is not None:
            adj = adj & heard.to(dev)
        hood = adj | torch.eye(n, dtype=torch.bool, device=dev)  # [B, N(ego), N]
        scene_of = torch.arange(b, device=dev).repeat_interleave(n)  # sub-problem -> scene
        ego = torch.arange(n, device=dev).repeat(b)
        hood = hood.reshape(b * n, n)
        out = torch.empty(b * n, dtype=torch.long, device=dev)
        values = initial_values(scenes.targets, fp)  # one table per scene, shared by its robots
        for s in range(0, b * n, self.chunk):
            e = min(s + self.chunk, b * n)
            sc = scene_of[s:e]
            acts = greedy_assign(
                scenes.targets[sc], fp[sc], active=hood[s:e], ego=ego[s:e], values=values[sc]
            )
            out[s:e] = acts.gather(1, ego[s:e, None]).squeeze(1)
        return out.view(b, n)

    def __repr__(self) -> str:
        return "DecentralizedGreedy()"


class RandomPlanner:
    """Uniform random action per robot from a seeded generator: scenes -> long ``[B, N]``."""

    name = "random"

    def __init__(self, config: WorldConfig | None = None, seed: int = 0) -> None:
        self.config = config
        self.generator = torch.Generator().manual_seed(seed)

    def __call__(self, scenes: Scenes, heard: torch.Tensor | None = None) -> torch.Tensor:
        """Uniform actions in ``[0, A-1]``, long ``[B, N]`` (``heard``: lost messages, unused)."""
        shape = (scenes.batch_size[0], scenes.n_robots)
        return torch.randint(0, N_ACTIONS, shape, generator=self.generator)

    def __repr__(self) -> str:
        return "RandomPlanner()"
