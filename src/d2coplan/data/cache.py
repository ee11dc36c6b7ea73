"""The dataset cache shared by static and moving-target datasets: keys, checksums, chunked generation.

A cache file holds ``{"key", "meta", "tensors": {name: tensor}, "sha256"}``; it is written atomically
and is only loaded when its key matches and the SHA-256 of its tensors is intact.

While a dataset ``<name>`` is generated, every finished chunk is kept in ``<name>.parts/`` beside
it (same format, keyed by the dataset key and the chunk index), so a run stopped by Ctrl-C, an
error or a kill resumes from the chunks it finished; the folder is removed once the dataset file is
written. Chunks are seeded independently, so a resumed dataset has the same bytes as one made in a
single run.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any

import torch

from ..files import atomic_save
from ..progress import progress as progress_bar
from ..seeds import SEED_STRIDE as SEED_STRIDE  # chunk c of a stream: seed * SEED_STRIDE + c
from ..seeds import stream_seed

log = logging.getLogger(__name__)

#: bump when the stored layout changes: old files then miss the cache instead of loading wrongly
FORMAT_VERSION = 2


#: the seeds allowed: ``|seed| <= SEED_LIMIT`` keeps every chunk seed inside torch's range
SEED_LIMIT = 2**40
#: seconds the main thread waits for a chunk before it looks for a pending Ctrl-C again
POLL_S = 0.25


class CacheDirError(OSError):
    """The cache folder cannot hold the dataset (it is a file, or it is not writable)."""


def check_int_arg(name: str, value: Any, low: int, high: int | None = None) -> None:
    """Raise naming ``name``, ``value`` and the range unless ``value`` is an int in ``[low, high]``."""
    allowed = f">= {low}" if high is None else f"[{low}, {high}]"
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(
            f"{name}={value!r} must be an integer; allowed: {allowed} (got {type(value).__name__})"
        )
    if value < low or (high is not None and value > high):
        raise ValueError(f"{name}={value} is out of range; allowed: {allowed}")


def check_sizes(n_scenes: int, n_robots: int, seed: int = 0, chunk: int = 1) -> None:
    """Raise naming the argument, its value and the allowed range unless all are ints in range:
    ``n_scenes, n_robots, chunk >= 1`` and ``|seed| <= SEED_LIMIT``."""
    check_int_arg("n_scenes", n_scenes, 1)
    check_int_arg("n_robots", n_robots, 1)
    check_int_arg("seed", seed, -SEED_LIMIT, SEED_LIMIT)
    check_int_arg("chunk", chunk, 1)


def check_cache_dir(cache_dir: str | os.PathLike) -> Path:
    """``cache_dir`` as a folder that exists and takes new files, or :class:`CacheDirError` saying why.

    Run before any generation, so that a long run does not fail only when it saves.
    """
    folder = Path(cache_dir)
    hint = "set cache_dir= (or D2COPLAN_CACHE) to a writable folder"
    if folder.exists() and not folder.is_dir():
        raise CacheDirError(f"cache_dir={folder} is a file, not a folder; {hint}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise CacheDirError(
            f"cache_dir={folder} is not writable ({err.strerror or err}); {hint}"
        ) from err
    return folder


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
    path: Path,
    key: str,
    meta: dict[str, Any],
    tensors: dict[str, torch.Tensor],
    fsync: bool = True,
) -> None:
    """Write ``tensors`` with their key, metadata and checksum atomically to ``path``."""
    atomic_save(
        {"key": key, "meta": meta, "tensors": tensors, "sha256": payload_digest(tensors)},
        path,
        fsync=fsync,
    )


def parts_dir_of(path: Path) -> Path:
    """Folder ``<name>.parts`` beside the cache file ``path`` that keeps its finished chunks."""
    return path.with_name(path.name + ".parts")


def _part_key(key: str, c: int, m: int) -> str:
    return f"{key}/chunk{c}/size{m}"


def _part_path(parts_dir: Path, c: int) -> Path:
    return parts_dir / f"chunk-{c:06d}.pt"


def _save_part(parts_dir: Path, key: str, c: int, part: Sequence[torch.Tensor]) -> None:
    """Keep chunk ``c`` (its ``make`` tensors) in ``parts_dir``; checksummed, not fsynced."""
    tensors = {str(i): t for i, t in enumerate(part)}
    m = part[0].shape[0]
    save_cached(_part_path(parts_dir, c), _part_key(key, c, m), {"chunk": c}, tensors, fsync=False)


def _load_parts(parts_dir: Path, key: str, sizes: list[int]) -> dict[int, list[torch.Tensor]]:
    """The valid chunks kept in ``parts_dir`` by an earlier, interrupted run: ``{c: tensors}``."""
    found: dict[int, list[torch.Tensor]] = {}
    if not parts_dir.is_dir():
        return found
    for c, m in enumerate(sizes):
        p = _part_path(parts_dir, c)
        if p.is_file():
            tensors = load_cached(p, _part_key(key, c, m))
            if tensors is not None:
                found[c] = [tensors[str(i)] for i in range(len(tensors))]
    return found


def generate_chunks(
    n_items: int,
    chunk: int,
    seed: int,
    make: Callable[[int, torch.Generator], Sequence[torch.Tensor]],
    desc: str,
    progress: bool = True,
    workers: int | None = None,
    purpose: str = "static_data",
    parts_dir: Path | None = None,
    parts_key: str = "",
    first_chunk: int = 0,
) -> list[torch.Tensor]:
    """Run ``make(m, generator)`` on chunks of ``chunk`` items and concatenate its tensors.

    Chunk ``c`` has its own generator, :func:`d2coplan.seeds.stream_seed` ``(purpose, seed, c)``
    (a stream of its own per purpose; ``first_chunk`` shifts ``c``), so the result does not depend on
    what ran before nor on ``workers`` (threads that run chunks side by side; torch releases the GIL,
    which keeps both cores busy through single-threaded kernels too).

    With ``parts_dir``, chunks found there (keyed by ``parts_key``) are reused and every chunk is
    saved there as it finishes. On Ctrl-C or an error, the queued chunks are dropped, the running
    ones (at most ``workers``) finish and are kept too, and the exception propagates.
    """
    check_int_arg("n_items", n_items, 0)
    check_int_arg("chunk", chunk, 1)
    workers = workers or min(2, os.cpu_count() or 1)
    sizes = [min(chunk, n_items - s) for s in range(0, n_items, chunk)]
    seeds = [stream_seed(purpose, seed, first_chunk + c) for c in range(len(sizes))]
    done: dict[int, Sequence[torch.Tensor]] = {}
    if parts_dir is not None:
        done.update(_load_parts(parts_dir, parts_key, sizes))
        if done:
            log.info(
                "resuming: %d of %d chunks kept by an interrupted run in %s",
                len(done),
                len(sizes),
                parts_dir,
            )

    def keep(c: int, part: Sequence[torch.Tensor]) -> None:
        if parts_dir is not None:
            _save_part(parts_dir, parts_key, c, part)
        done[c] = part  # after the save: an interrupted save is retried on the way out

    bar = progress_bar(
        total=n_items,
        desc=desc,
        unit="scene",
        disable=not progress,
        initial=sum(sizes[c] for c in done),
    )
    pool = ThreadPoolExecutor(max_workers=workers)
    futures: dict[Future, int] = {
        pool.submit(make, sizes[c], torch.Generator().manual_seed(seeds[c])): c
        for c in range(len(sizes))
        if c not in done
    }
    pending = set(futures)
    try:
        while pending:
            # a timeout, so that a Ctrl-C delivered to a worker thread is seen here within POLL_S
            finished, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            for fut in sorted(finished, key=futures.__getitem__):
                keep(futures[fut], fut.result())
                bar.update(sizes[futures[fut]])
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)  # only the running chunks finish
        if parts_dir is not None:
            try:  # every chunk that finished and is not kept yet, the running ones included
                for fut, c in futures.items():
                    ok = fut.done() and not fut.cancelled() and fut.exception() is None
                    if ok and c not in done:
                        keep(c, fut.result())
            except OSError as err:  # e.g. the disk is full: the original error matters more
                log.warning("could not keep the running chunks in %s: %s", parts_dir, err)
            log.warning(
                "%s stopped: %d of %d chunks kept in %s; the next run resumes from them",
                desc,
                len(done),
                len(sizes),
                parts_dir,
            )
        raise
    finally:
        pool.shutdown(wait=True)
        bar.close()
    parts = [done[c] for c in range(len(sizes))]
    return [torch.cat(p) for p in zip(*parts, strict=True)] if parts else []


def load_or_build(
    cache_dir: str | os.PathLike | None,
    name: str,
    key: str,
    meta: dict[str, Any],
    build: Callable[[Path | None], dict[str, torch.Tensor]],
) -> tuple[dict[str, torch.Tensor], Path | None, bool]:
    """``(tensors, path, cache_hit)``: a valid file ``cache_dir/name`` or ``build(parts_dir)``'s
    tensors, then saved there; ``cache_dir=None`` keeps everything in memory.

    The folder is checked (a folder, writable) before ``build`` runs; ``build`` gets the folder
    where it keeps finished chunks (``None`` without a cache), removed once the file is saved.
    """
    if cache_dir is None:
        return build(None), None, False
    path = check_cache_dir(cache_dir) / name
    parts = parts_dir_of(path)
    if path.exists() and not path.is_file():
        raise CacheDirError(f"cache entry {path} is not a file; remove it or use another cache_dir")
    if path.exists():
        tensors = load_cached(path, key)
        if tensors is not None:
            log.info("loaded cached dataset %s", path)
            shutil.rmtree(parts, ignore_errors=True)  # left by a writer that ran beside this one
            return tensors, path, True
    tensors = build(parts)
    save_cached(path, key, meta, tensors)
    shutil.rmtree(parts, ignore_errors=True)
    return tensors, path, False
