"""Labelled datasets: scenes + Expert actions, generated in chunks and cached atomically."""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ..io import atomic_save
from ..world import Scenes, WorldConfig, sample_scenes
from .batch import scenes_to_batch

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
SPLITS = {"train": 0.6, "val": 0.2, "test": 0.2}


def pack_targets(targets: torch.Tensor) -> torch.Tensor:
    """bool ``[S, G, G]`` to packed bits uint8 ``[S, ceil(G*G/8)]``."""
    flat = targets.reshape(targets.shape[0], -1).numpy()
    return torch.from_numpy(np.packbits(flat, axis=1))


def unpack_targets(packed: torch.Tensor, grid: int) -> torch.Tensor:
    """Packed bits uint8 ``[S, ceil(G*G/8)]`` back to bool ``[S, G, G]``."""
    bits = np.unpackbits(packed.numpy(), axis=1, count=grid * grid)
    return torch.from_numpy(bits.astype(bool)).view(-1, grid, grid)


@dataclass
class SceneDataset:
    """Compact labelled scenes: packed targets ``[S, P]``, robots int16 ``[S, N, 2]``, labels int8 ``[S, N]``."""

    config: WorldConfig
    targets: torch.Tensor
    robots: torch.Tensor
    labels: torch.Tensor
    seed: int = 0

    def __len__(self) -> int:
        return self.robots.shape[0]

    @property
    def n_robots(self) -> int:
        """Robots per scene N."""
        return self.robots.shape[1]

    def scenes(self, index: torch.Tensor | slice | None = None) -> Scenes:
        """Materialise scenes ``index`` (all by default) as a :class:`Scenes` batch."""
        index = slice(None) if index is None else index
        robots = self.robots[index].long()
        targets = unpack_targets(self.targets[index], self.config.grid)
        return Scenes(targets=targets, robots=robots, batch_size=[robots.shape[0]])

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

    def batches(
        self,
        index: torch.Tensor,
        batch_size: int = 64,
        shuffle: bool = False,
        generator: torch.Generator | None = None,
        device: torch.device | str = "cpu",
    ) -> Iterator:
        """Yield PyG batches (x = local maps, y = Expert actions) over scenes ``index``."""
        if shuffle:
            index = index[torch.randperm(len(index), generator=generator)]
        for i in range(0, len(index), batch_size):
            idx = index[i : i + batch_size]
            b = scenes_to_batch(self.config, self.scenes(idx), self.actions(idx))
            yield b.to(device) if str(device) != "cpu" else b


def cache_key(config: WorldConfig, n_scenes: int, n_robots: int, seed: int, chunk: int) -> str:
    """Hex digest identifying a dataset: world config, sizes, seed, chunking and format version."""
    blob = json.dumps(
        {
            "world": config.to_dict(),
            "n_scenes": n_scenes,
            "n_robots": n_robots,
            "seed": seed,
            "chunk": chunk,
            "version": FORMAT_VERSION,
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _label_chunk(
    config: WorldConfig, m: int, n_robots: int, chunk_seed: int, labeler
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sample and label one chunk: packed targets, int16 robots, int8 labels."""
    scenes = sample_scenes(config, m, n_robots, torch.Generator().manual_seed(chunk_seed))
    labels = labeler(scenes)
    return pack_targets(scenes.targets), scenes.robots.to(torch.int16), labels.to(torch.int8)


def generate(
    config: WorldConfig,
    n_scenes: int,
    n_robots: int,
    seed: int = 0,
    chunk: int = 1000,
    progress: bool = True,
    labeler=None,
    workers: int | None = None,
) -> SceneDataset:
    """Sample scenes and label them with the Expert, ``chunk`` scenes at a time.

    Chunk ``c`` has its own generator seeded by ``(seed, c)``, so the dataset does not depend on
    what ran before nor on ``workers`` (threads that label chunks side by side; torch releases the
    GIL, which keeps both cores busy through the single-threaded kernels too).
    """
    from ..planners import Expert

    if chunk < 1:
        raise ValueError(f"chunk={chunk} is out of range; allowed: >= 1")
    labeler = labeler or Expert(config)
    workers = workers or min(2, os.cpu_count() or 1)
    starts = list(range(0, n_scenes, chunk))
    jobs = [(min(chunk, n_scenes - s), int(seed) * 1_000_003 + c) for c, s in enumerate(starts)]
    parts = []
    bar = tqdm(total=n_scenes, desc="labelling scenes", unit="scene", disable=not progress)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(_label_chunk, config, m, n_robots, cs, labeler) for m, cs in jobs]
        for (m, _), fut in zip(jobs, futures, strict=True):
            parts.append(fut.result())
            bar.update(m)
    bar.close()
    if parts:
        t, r, y = (torch.cat(p) for p in zip(*parts, strict=True))
    else:
        t = torch.zeros(0, (config.grid**2 + 7) // 8, dtype=torch.uint8)
        r = torch.zeros(0, n_robots, 2, dtype=torch.int16)
        y = torch.zeros(0, n_robots, dtype=torch.int8)
    return SceneDataset(config, t, r, y, seed)


def _payload_digest(t: torch.Tensor, r: torch.Tensor, y: torch.Tensor) -> str:
    h = hashlib.sha256()
    for x in (t, r, y):
        h.update(x.contiguous().numpy().tobytes())
    return h.hexdigest()


def _try_load(path: Path, key: str, config: WorldConfig, seed: int) -> SceneDataset | None:
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if blob.get("key") != key:
            log.warning("cache file %s has another key; regenerating", path)
            return None
        t, r, y = blob["targets"], blob["robots"], blob["labels"]
        if _payload_digest(t, r, y) != blob.get("sha256"):
            log.warning("cache file %s is corrupted (checksum mismatch); regenerating", path)
            return None
        return SceneDataset(config, t, r, y, seed)
    except Exception as err:  # truncated or garbled file
        log.warning("cache file %s could not be read (%s); regenerating", path, err)
        return None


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
    written atomically. ``cache_dir=None`` keeps everything in memory.
    """
    for name, v, low in (("n_scenes", n_scenes, 1), ("n_robots", n_robots, 1)):
        if v < low:
            raise ValueError(f"{name}={v} is out of range; allowed: >= {low}")
    key = cache_key(config, n_scenes, n_robots, seed, chunk)
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"scenes-n{n_robots}-s{n_scenes}-seed{seed}-{key}.pt"
        if path.exists():
            ds = _try_load(path, key, config, seed)
            if ds is not None:
                log.info("loaded cached dataset %s", path)
                return ds, path, True
    ds = generate(config, n_scenes, n_robots, seed, chunk, progress)
    if path is not None:
        atomic_save(
            {
                "key": key,
                "meta": {
                    "world": config.to_dict(),
                    "n_scenes": n_scenes,
                    "n_robots": n_robots,
                    "seed": seed,
                },
                "targets": ds.targets,
                "robots": ds.robots,
                "labels": ds.labels,
                "sha256": _payload_digest(ds.targets, ds.robots, ds.labels),
            },
            path,
        )
    return ds, path, False
