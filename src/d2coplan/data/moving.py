"""Moving-target datasets: episode samples + Expert labels on the next-step truth, cached compactly.

Stored per episode: the target counts of every step ``t = 0 .. H`` (``[S, H+1, G, G]`` of
:func:`~d2coplan.world.count_dtype`, uint8 at paper values: a cell holds k targets), robots int16
``[S, N, 2]`` and Expert labels int8 ``[S, N]`` computed on the counts at ``t = H``
(docs/conventions.md: targets are counted). The DMP's training target stays occupancy
(``counts > 0``). Robot histories ``[N, H, G, G]`` are rebuilt per batch, never stored. Caching
mirrors :mod:`d2coplan.data.dataset`: a key over config, sizes, seed, chunking and format; a
checksum over the payload; atomic writes; a missing, stale or corrupted file is regenerated.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import torch
from torch_geometric.data import Batch

from ..batch import graph_batch
from ..planners import Expert
from ..world import WorldConfig, count_dtype, local_map_masks
from ..world.motion import Episodes, sample_episodes
from ..world.windows import history_windows, windows_to_maps
from .cache import check_sizes, digest_key, generate_chunks, load_or_build
from .dataset import LabelledSplits


def moving_config(config: WorldConfig) -> WorldConfig:
    """``config`` with ``moving=True`` (the datasets here are always of moving targets)."""
    return config if config.moving else dataclasses.replace(config, moving=True)


@dataclass
class MovingDataset(LabelledSplits):
    """Compact labelled episodes (see module docstring); ``labels`` are Expert actions at ``t = H``."""

    config: WorldConfig
    counts: torch.Tensor  # count_dtype (uint8) [S, H+1, G, G]: targets per cell
    robots: torch.Tensor  # int16 [S, N, 2]
    labels: torch.Tensor  # int8 [S, N]
    seed: int = 0

    def episodes(self, index: torch.Tensor | slice | None = None) -> Episodes:
        """Materialise episodes ``index`` (all by default) as an :class:`Episodes` batch."""
        index = slice(None) if index is None else index
        robots = self.robots[index].long()
        counts = self.counts[index]
        return Episodes(counts=counts, robots=robots, batch_size=[counts.shape[0]])

    def batch(self, index: torch.Tensor) -> Batch:
        """PyG batch of episodes ``index``; see :func:`episodes_to_batch` for the fields."""
        return episodes_to_batch(self.config, self.episodes(index), self.actions(index))


@dataclass
class ClosedLoopDataset(MovingDataset):
    """States of closed-loop episodes (robots moving during the history): as
    :class:`MovingDataset`, with ``robots`` the cells at ``t`` and ``past`` int16 ``[S, N, H, 2]``
    the cells of steps ``t - H + 1`` to ``t`` (``counts[:, :H]`` the global maps of those steps,
    ``counts[:, H]`` the targets at ``t + 1``); built by :mod:`d2coplan.regimes.histories`."""

    past: torch.Tensor = dataclasses.field(default_factory=lambda: torch.zeros(0, 0, 0, 2))

    def batch(self, index: torch.Tensor) -> Batch:
        """PyG batch of states ``index`` (histories as the env's ``window_history``)."""
        ep, past = self.episodes(index), self.past[index].long()
        return episodes_to_batch(self.config, ep, self.actions(index), past)


def episodes_to_batch(
    config: WorldConfig,
    episodes: Episodes,
    labels: torch.Tensor | None = None,
    past: torch.Tensor | None = None,
) -> Batch:
    """PyG batch of B episodes, n = B * N nodes.

    Fields: ``x`` float ``[n, H, G, G]`` (observation history, target counts: the window of each
    robot's current cell on every step, or, with past cells ``past`` long ``[B, N, H, 2]``, the
    env's ``window_history`` of a moving robot placed on the grid), ``target_map`` float
    ``[n, 1, G, G]`` (next-step local map as occupancy 0/1: the DMP's training target),
    ``truth_map`` float ``[n, 1, G, G]`` (next-step local map as counts: the planner's ground-truth
    input), ``window`` bool ``[n, 1, G, G]`` (each robot's plus window), ``y [n]`` (Expert labels,
    when given) and the graph fields of :func:`graph_batch`.
    """
    window = local_map_masks(config, episodes.robots)[:, :, None]  # [B, N, 1, G, G]
    if past is None:  # robots static during the history (sample_episodes)
        history = (window * episodes.counts[:, None, :-1]).float()
    else:  # moving robots: the env's window_history, placed on the grid
        wins = history_windows(config, episodes.counts[:, :-1], episodes.robots, past)
        history = windows_to_maps(config, wins, episodes.robots).float()
    batch = graph_batch(config, episodes.robots, history, labels)
    n = batch.x.shape[0]
    g = config.grid
    batch.window = window.reshape(n, 1, g, g)
    truth = (window * episodes.counts[:, None, -1:]).reshape(n, 1, g, g).float()
    batch.truth_map = truth
    batch.target_map = (truth > 0).float()
    return batch


def moving_cache_key(
    config: WorldConfig, n_scenes: int, n_robots: int, seed: int, chunk: int
) -> str:
    """Hex digest identifying a moving-target dataset (config, sizes, seed, chunking, format)."""
    return digest_key(
        {
            "kind": "moving",
            "targets": "counts",  # was occupancy: files of that format are regenerated
            "world": moving_config(config).to_dict(),
            "n_scenes": n_scenes,
            "n_robots": n_robots,
            "seed": seed,
            "chunk": chunk,
        }
    )


def generate_moving(
    config: WorldConfig,
    n_scenes: int,
    n_robots: int,
    seed: int = 0,
    chunk: int = 500,
    progress: bool = True,
    parts_dir: str | os.PathLike | None = None,
) -> MovingDataset:
    """Sample episodes and label them with the Expert on the next-step truth, ``chunk`` at a time
    (chunk c seeded by ``(seed, c)``, so a dataset does not depend on what ran before);
    ``parts_dir`` keeps finished chunks so that an interrupted call resumes from them."""

    config = moving_config(config)
    expert = Expert(config)

    dtype = count_dtype(config)  # holds every count of this world (no overflow possible)

    def make(m: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        ep = sample_episodes(config, m, n_robots, g)
        labels = expert(ep.next_scenes)  # Expert gains count targets
        return ep.counts.to(dtype), ep.robots.to(torch.int16), labels.to(torch.int8)

    t, r, y = generate_chunks(
        n_scenes,
        chunk,
        seed,
        make,
        "labelling episodes",
        progress,
        purpose="moving_data",
        parts_dir=None if parts_dir is None else Path(parts_dir),
        parts_key=moving_cache_key(config, n_scenes, n_robots, seed, chunk) if parts_dir else "",
    )
    return MovingDataset(config, t, r, y, seed)


def load_or_generate_moving(
    config: WorldConfig,
    n_scenes: int,
    n_robots: int,
    seed: int = 0,
    cache_dir: str | os.PathLike | None = None,
    chunk: int = 500,
    progress: bool = True,
) -> tuple[MovingDataset, Path | None, bool]:
    """Moving-target dataset, from ``cache_dir`` when a valid file exists: ``(dataset, path, hit)``.

    A missing, stale or corrupted file is regenerated and written atomically, resuming from the
    chunks an interrupted run kept; ``cache_dir=None`` keeps everything in memory.
    """
    check_sizes(n_scenes, n_robots, seed, chunk)
    key = moving_cache_key(config, n_scenes, n_robots, seed, chunk)
    world = moving_config(config)
    meta = {"world": world.to_dict(), "n_scenes": n_scenes, "n_robots": n_robots, "seed": seed}

    def build(parts_dir: Path | None) -> dict[str, torch.Tensor]:
        ds = generate_moving(config, n_scenes, n_robots, seed, chunk, progress, parts_dir)
        return {"counts": ds.counts, "robots": ds.robots, "labels": ds.labels}

    name = f"moving-n{n_robots}-s{n_scenes}-seed{seed}-{key}.pt"
    t, path, hit = load_or_build(cache_dir, name, key, meta, build)
    return MovingDataset(world, t["counts"], t["robots"], t["labels"], seed), path, hit
