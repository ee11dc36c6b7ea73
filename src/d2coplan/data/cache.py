"""The dataset cache shared by static and moving-target datasets: keys, checksums, chunked generation.

A cache file holds ``{"key", "meta", "tensors": {name: tensor}, "sha256"}``; it is written atomically
and is only loaded when its key matches and the SHA-256 of its tensors is intact.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from ..io import atomic_save

log = logging.getLogger(__name__)

#: bump when the stored layout changes: old files then miss the cache instead of loading wrongly
FORMAT_VERSION = 2


def check_sizes(n_scenes: int, n_robots: int) -> None:
    """Raise ``ValueError`` naming the value unless both counts are >= 1."""
    for name, v in (("n_scenes", n_scenes), ("n_robots", n_robots)):
        if v < 1:
            raise ValueError(f"{name}={v} is out of range; allowed: >= 1")


def digest_key(fields: dict[str, Any]) -> str:
    """Short hex digest of JSON-able ``fields`` plus the format version."""
    blob = json.dumps({**fields, "version": FORMAT_VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def payload_digest(tensors: dict[str, torch.Tensor]) -> str:
    """SHA-256 over the bytes of ``tensors`` in name order."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        h.update(name.encode())
        h.update(tensors[name].contiguous().numpy().tobytes())
    return h.hexdigest()


def load_cached(path: Path, key: str) -> dict[str, torch.Tensor] | None:
    """Tensors of a valid cache file, or ``None`` (and a warning) when stale, partial or corrupted."""
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if blob.get("key") != key:
            log.warning("cache file %s has another key; regenerating", path)
            return None
        tensors = blob["tensors"]
        if payload_digest(tensors) != blob.get("sha256"):
            log.warning("cache file %s is corrupted (checksum mismatch); regenerating", path)
            return None
        return tensors
    except Exception as err:  # truncated or garbled file
        log.warning("cache file %s could not be read (%s); regenerating", path, err)
        return None


def save_cached(
    path: Path, key: str, meta: dict[str, Any], tensors: dict[str, torch.Tensor]
) -> None:
    """Write ``tensors`` with their key, metadata and checksum atomically to ``path``."""
    atomic_save(
        {"key": key, "meta": meta, "tensors": tensors, "sha256": payload_digest(tensors)}, path
    )


def generate_chunks(
    n_items: int,
    chunk: int,
    seed: int,
    make: Callable[[int, torch.Generator], Sequence[torch.Tensor]],
    desc: str,
    progress: bool = True,
    workers: int | None = None,
    salt: int = 0,
) -> list[torch.Tensor]:
    """Run ``make(m, generator)`` on chunks of ``chunk`` items and concatenate its tensors.

    Chunk ``c`` has its own generator seeded by ``(seed, salt, c)``, so the result does not depend on
    what ran before nor on ``workers`` (threads that run chunks side by side; torch releases the GIL,
    which keeps both cores busy through single-threaded kernels too).
    """
    if chunk < 1:
        raise ValueError(f"chunk={chunk} is out of range; allowed: >= 1")
    workers = workers or min(2, os.cpu_count() or 1)
    sizes = [min(chunk, n_items - s) for s in range(0, n_items, chunk)]
    seeds = [int(seed) * 1_000_003 + salt + c for c in range(len(sizes))]
    parts = []
    bar = tqdm(total=n_items, desc=desc, unit="scene", disable=not progress)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [
            pool.submit(make, m, torch.Generator().manual_seed(s))
            for m, s in zip(sizes, seeds, strict=True)
        ]
        for m, fut in zip(sizes, futures, strict=True):
            parts.append(fut.result())
            bar.update(m)
    bar.close()
    return [torch.cat(p) for p in zip(*parts, strict=True)] if parts else []


def load_or_build(
    cache_dir: str | os.PathLike | None,
    name: str,
    key: str,
    meta: dict[str, Any],
    build: Callable[[], dict[str, torch.Tensor]],
) -> tuple[dict[str, torch.Tensor], Path | None, bool]:
    """``(tensors, path, cache_hit)``: a valid file ``cache_dir/name`` or ``build()``'s tensors,
    then saved there; ``cache_dir=None`` keeps everything in memory."""
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / name
        if path.exists():
            tensors = load_cached(path, key)
            if tensors is not None:
                log.info("loaded cached dataset %s", path)
                return tensors, path, True
    tensors = build()
    if path is not None:
        save_cached(path, key, meta, tensors)
    return tensors, path, False
