"""Classical planners: centralized greedy Expert, decentralized greedy DG, and Random."""

from __future__ import annotations

import torch

from ..world import N_ACTIONS, Scenes, WorldConfig, adjacency, check_scenes, footprints
from .greedy import greedy_assign, initial_values


class Expert:
    """Centralized greedy over all robots on the global map: scenes -> long ``[B, N]``."""

    name = "expert"

    def __init__(self, config: WorldConfig, chunk: int = 4096) -> None:
        self.config = config
        self.chunk = chunk

    def __call__(self, scenes: Scenes) -> torch.Tensor:
        """One action per robot, long ``[B, N]``; ties to the lowest robot, then lowest action."""
        check_scenes(self.config, scenes)
        if scenes.batch_size[0] == 0:
            return torch.zeros(0, scenes.n_robots, dtype=torch.long)
        fp = footprints(self.config, scenes)
        out = [
            greedy_assign(scenes.targets[i : i + self.chunk], fp[i : i + self.chunk])
            for i in range(0, max(1, scenes.batch_size[0]), self.chunk)
        ]
        empty = torch.zeros(0, scenes.n_robots, dtype=torch.long, device=scenes.robots.device)
        return torch.cat(out) if out else empty

    def __repr__(self) -> str:
        return "Expert()"


class DecentralizedGreedy:
    """DG: robot i runs the greedy over itself and its 1-hop neighbours and keeps its own action.

    Every footprint of a robot lies inside its own local map, so greedy over the neighbourhood sees
    exactly the targets in the union of the neighbours' local maps; the global map is used for speed.
    """

    name = "dg"

    def __init__(self, config: WorldConfig, chunk: int = 2048) -> None:
        self.config = config
        self.chunk = chunk  # greedy sub-problems (scene, robot) solved at once

    def __call__(self, scenes: Scenes) -> torch.Tensor:
        """One action per robot, long ``[B, N]`` (each robot's own pick in its neighbourhood greedy)."""
        check_scenes(self.config, scenes)
        b, n = scenes.batch_size[0], scenes.n_robots
        if b == 0:
            return torch.zeros(0, n, dtype=torch.long)
        fp = footprints(self.config, scenes)  # [B, N, A, 4]
        adj = adjacency(self.config, scenes.robots)
        hood = adj | torch.eye(n, dtype=torch.bool, device=adj.device)  # [B, N(ego), N]
        scene_of = torch.arange(b).repeat_interleave(n)  # sub-problem -> scene
        ego = torch.arange(n).repeat(b)
        hood = hood.reshape(b * n, n)
        out = torch.empty(b * n, dtype=torch.long)
        values = initial_values(scenes.targets, fp)  # one table per scene, shared by its robots
        for s in range(0, b * n, self.chunk):
            e = min(s + self.chunk, b * n)
            sc = scene_of[s:e]
            acts = greedy_assign(
                scenes.targets[sc],
                fp[sc],
                active=hood[s:e],
                ego=ego[s:e],
                values=values[sc],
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

    def __call__(self, scenes: Scenes) -> torch.Tensor:
        """Uniform actions in ``[0, A-1]``, long ``[B, N]``."""
        shape = (scenes.batch_size[0], scenes.n_robots)
        return torch.randint(0, N_ACTIONS, shape, generator=self.generator)

    def __repr__(self) -> str:
        return "RandomPlanner()"
