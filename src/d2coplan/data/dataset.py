"""Labelled datasets: scenes + Expert actions, generated in chunks and cached atomically."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch_geometric.data import Batch

from ..batch import scenes_to_batch
from ..memory import check_generation
from ..planners import Expert
from ..world import N_ACTIONS, Scenes, WorldConfig, sample_scenes
from .cache import check_sizes, digest_key, generate_chunks, load_or_build

SPLITS = {"train": 0.6, "val": 0.2, "test": 0.2}


def pack_targets(targets: torch.Tensor) -> torch.Tensor:
    """bool ``[S, G, G]`` to packed bits uint8 ``[S, ceil(G*G/8)]``."""
    flat = targets.reshape(targets.shape[0], -1).numpy()
    return torch.from_numpy(np.packbits(flat, axis=1))


def unpack_targets(packed: torch.Tensor, grid: int) -> torch.Tensor:
    """Packed bits uint8 ``[S, ceil(G*G/8)]`` back to bool ``[S, G, G]``."""
    bits = np.unpackbits(packed.numpy(), axis=1, count=grid * grid)
    return torch.from_numpy(bits.astype(bool)).view(-1, grid, grid)


class LabelledSplits:
    """What static and moving-target datasets share: robots int16 ``[S, N, 2]``, Expert labels int8
    ``[S, N]``, the 60/20/20 splits and batching; subclasses say how ``index`` becomes a batch."""

    robots: torch.Tensor
    labels: torch.Tensor

    def __len__(self) -> int:
        return self.robots.shape[0]

    @property
    def n_robots(self) -> int:
        """Robots per scene N."""
        return self.robots.shape[1]

    def actions(self, index: torch.Tensor | slice | None = None) -> torch.Tensor:
        """Expert actions of scenes ``index``: long ``[S, N]``."""
        index = slice(None) if index is None else index
        return self.labels[index].long()

    def split(self, name: str) -> torch.Tensor:
        """Scene indices of split ``train`` / ``val`` / ``test`` (60/20/20, contiguous, deterministic)."""
        if name not in SPLITS:
            raise ValueError(f"unknown split {name!r}; allowed: {list(SPLITS)}")
        s = len(self)
        n_train, n_val = int(round(0.6 * s)), int(round(0.2 * s))
        bounds = {
            "train": (0, n_train),
            "val": (n_train, n_train + n_val),
            "test": (n_train + n_val, s),
        }
        lo, hi = bounds[name]
        return torch.arange(lo, hi)

    def batch(self, index: torch.Tensor) -> Batch:
        """PyG batch of the scenes ``index``."""
        raise NotImplementedError

    def batches(
        self,
        index: torch.Tensor,
        batch_size: int = 64,
        shuffle: bool = False,
        generator: torch.Generator | None = None,
        device: torch.device | str = "cpu",
    ) -> Iterator[Batch]:
        """Yield PyG batches of ``batch_size`` scenes over ``index`` (seeded shuffle optional)."""
        if shuffle:
            index = index[torch.randperm(len(index), generator=generator)]
        for i in range(0, len(index), batch_size):
            b = self.batch(index[i : i + batch_size])
            yield b.to(device) if str(device) != "cpu" else b


@dataclass
class SceneDataset(LabelledSplits):
    """Compact labelled scenes: packed targets ``[S, P]``, robots int16 ``[S, N, 2]``, labels int8 ``[S, N]``."""

    config: WorldConfig
    targets: torch.Tensor
    robots: torch.Tensor
    labels: torch.Tensor
    seed: int = 0
    gains: torch.Tensor | None = None  # float16 [S, N, A]: the Expert's gains (regret loss)

    def scenes(self, index: torch.Tensor | slice | None = None) -> Scenes:
        """Materialise scenes ``index`` (all by default) as a :class:`Scenes` batch."""
        index = slice(None) if index is None else index
        robots = self.robots[index].long()
        targets = unpack_targets(self.targets[index], self.config.grid)
        return Scenes(targets=targets, robots=robots, batch_size=[robots.shape[0]])

    def batch(self, index: torch.Tensor) -> Batch:
        """x = local maps ``[n, 1, G, G]``, y = Expert actions, plus the graph (see scenes_to_batch);
        with :attr:`gains`, also ``gain [n, A]``: the Expert's gain of every action per robot."""
        b = scenes_to_batch(self.config, self.scenes(index), self.actions(index))
        if self.gains is not None:
            b.gain = self.gains[index].float().reshape(-1, self.gains.shape[-1])
        return b

    def concat(self, other: SceneDataset) -> SceneDataset:
        """This dataset's scenes followed by ``other``'s (same world and team size; gains kept
        only when both have them): ``[S + S', ...]``."""
        if other.config != self.config or other.n_robots != self.n_robots:
            raise ValueError(
                f"cannot concatenate datasets of n_robots={self.n_robots} and {other.n_robots} "
                "or of different worlds; allowed: the same world and team size"
            )
        both = self.gains is not None and other.gains is not None
        return dataclasses.replace(
            self,
            targets=torch.cat([self.targets, other.targets]),
            robots=torch.cat([self.robots, other.robots]),
            labels=torch.cat([self.labels, other.labels]),
            gains=torch.cat([self.gains, other.gains]) if both else None,
        )

    def with_gains(self, chunk: int = 2000) -> SceneDataset:
        """This dataset with the Expert's per-action gains (:meth:`Expert.with_gains`), which must
        reproduce its labels (an Expert-labelled dataset); ``chunk`` scenes per Expert call."""

        if self.gains is not None:
            return self
        expert, parts = Expert(self.config, engine="sequential"), []
        for i in range(0, len(self), chunk):
            idx = torch.arange(i, min(i + chunk, len(self)))
            acts, g = expert.with_gains(self.scenes(idx))
            if not torch.equal(acts, self.actions(idx)):
                raise ValueError(
                    "the dataset's labels are not the Expert's: gains (train.loss=regret) need "
                    "an Expert-labelled dataset"
                )
            parts.append(g.to(torch.float16))
        empty = torch.zeros(0, self.n_robots, N_ACTIONS, dtype=torch.float16)
        gains = torch.cat(parts) if parts else empty
        return dataclasses.replace(self, gains=gains)


def cache_key(config: WorldConfig, n_scenes: int, n_robots: int, seed: int, chunk: int) -> str:
    """Hex digest identifying a dataset: world config, sizes, seed, chunking and format version."""
    return digest_key(
        {
            "world": config.to_dict(),
            "n_scenes": n_scenes,
            "n_robots": n_robots,
            "seed": seed,
            "chunk": chunk,
        }
    )


def generate(
    config: WorldConfig,
    n_scenes: int,
    n_robots: int,
    seed: int = 0,
    chunk: int = 1000,
    progress: bool = True,
    labeler=None,
    workers: int | None = None,
    parts_dir: str | os.PathLike | None = None,
    purpose: str = "static_data",
    first_chunk: int = 0,
    gains: bool = False,
) -> SceneDataset:
    """Sample scenes and label them with the Expert, ``chunk`` scenes at a time (chunk ``c`` seeded
    by ``(seed, c)``, on ``workers`` threads; see :func:`~d2coplan.data.cache.generate_chunks`).

    ``parts_dir`` keeps finished chunks (keyed by :func:`cache_key`), so an interrupted call
    resumes from them; it is only for the Expert's labels. ``purpose`` and ``first_chunk`` pick
    the seed stream (:mod:`d2coplan.seeds`): e.g. ``fresh_data`` for new training scenes per epoch.
    ``gains=True`` also keeps the Expert's per-action gains (:attr:`SceneDataset.gains`).
    """

    if parts_dir is not None and labeler is not None:
        raise ValueError("parts_dir keeps Expert-labelled chunks; it cannot be used with a labeler")
    if gains and (labeler is not None or parts_dir is not None):
        raise ValueError("gains=True labels with the Expert in memory: no labeler, no parts_dir")
    check_generation(config, n_scenes, n_robots, chunk, workers)  # before allocating anything
    labeler = labeler or Expert(config)  # with gains=True always this Expert (checked above)

    def make(m: int, g: torch.Generator) -> tuple[torch.Tensor, ...]:
        scenes = sample_scenes(config, m, n_robots, g)
        if gains:
            labels, gain = labeler.with_gains(scenes)
        else:
            labels, gain = labeler(scenes), None
        out = (pack_targets(scenes.targets), scenes.robots.to(torch.int16), labels.to(torch.int8))
        return out if gain is None else (*out, gain.to(torch.float16))

    parts = generate_chunks(
        n_scenes,
        chunk,
        seed,
        make,
        "labelling scenes",
        progress,
        workers,
        parts_dir=None if parts_dir is None else Path(parts_dir),
        parts_key=cache_key(config, n_scenes, n_robots, seed, chunk) if parts_dir else "",
        purpose=purpose,
        first_chunk=first_chunk,
    )
    if parts:
        t, r, y = parts[:3]
        gain = parts[3] if gains else None
    else:
        t = torch.zeros(0, (config.grid**2 + 7) // 8, dtype=torch.uint8)
        r = torch.zeros(0, n_robots, 2, dtype=torch.int16)
        y = torch.zeros(0, n_robots, dtype=torch.int8)
        gain = torch.zeros(0, n_robots, N_ACTIONS, dtype=torch.float16) if gains else None
    return SceneDataset(config, t, r, y, seed, gain)


def load_or_generate(
    config: WorldConfig,
    n_scenes: int,
    n_robots: int,
    seed: int = 0,
    cache_dir: str | os.PathLike | None = None,
    chunk: int = 1000,
    progress: bool = True,
) -> tuple[SceneDataset, Path | None, bool]:
    """Dataset for ``(config, n_scenes, n_robots, seed)``, from ``cache_dir`` when a valid file exists.

    Returns ``(dataset, path, cache_hit)``; a missing, partial or corrupted file is regenerated and
    written atomically, resuming from the chunks an interrupted run kept. Bad sizes and an
    unwritable ``cache_dir`` are refused before any work; ``cache_dir=None`` keeps everything in
    memory.
    """
    check_sizes(n_scenes, n_robots, seed, chunk)
    check_generation(config, n_scenes, n_robots, chunk)  # before any folder or allocation
    key = cache_key(config, n_scenes, n_robots, seed, chunk)
    meta = {"world": config.to_dict(), "n_scenes": n_scenes, "n_robots": n_robots, "seed": seed}

    def build(parts_dir: Path | None) -> dict[str, torch.Tensor]:
        ds = generate(config, n_scenes, n_robots, seed, chunk, progress, parts_dir=parts_dir)
        return {"targets": ds.targets, "robots": ds.robots, "labels": ds.labels}

    name = f"scenes-n{n_robots}-s{n_scenes}-seed{seed}-{key}.pt"
    t, path, hit = load_or_build(cache_dir, name, key, meta, build)
    return SceneDataset(config, t["targets"], t["robots"], t["labels"], seed), path, hit
