"""Atomic file writes (formerly ``d2coplan.io``): nothing half-written is ever left under the final name.

A write goes to a hidden temp file ``.<name>.<12 hex>.d2coplan-tmp`` beside the target, then is
renamed over it. The temp file is created with mode ``0o666`` less the user's umask, so outputs get
the same permissions as any file the user creates (``tempfile.mkstemp`` would make them 0600). Temp
files that an interrupted write left behind (a killed process cannot remove them) are removed by the
next write into the same folder once they are older than :data:`ORPHAN_AGE_S`. Only names with the
library's own ``.d2coplan-tmp`` suffix are ever removed: a user's ``.notes.md.draft_v2.tmp`` or an
editor's or another program's temp file is never touched.
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import re
import time
from pathlib import Path
from typing import Any

import torch

log = logging.getLogger(__name__)

#: a temp file this old is an orphan of an interrupted write (a live write lasts well under a second)
ORPHAN_AGE_S = 300.0
#: suffix of the temp files written here, a name no other program uses
TMP_SUFFIX = ".d2coplan-tmp"
#: names of the temp files written here, and only those: ``.<name>.<12 hex>.d2coplan-tmp``
_TMP_NAME = re.compile(r"^\..+\.[0-9a-f]{12}" + re.escape(TMP_SUFFIX) + "$")


def clean_orphans(folder: str | os.PathLike, max_age_s: float = ORPHAN_AGE_S) -> list[Path]:
    """Remove this library's temp files ``.<name>.<12 hex>.d2coplan-tmp`` older than ``max_age_s``
    from ``folder``; returns them. No other file is touched."""
    removed: list[Path] = []
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:  # not there (yet) or unreadable: nothing to clean
        return removed
    for entry in entries:
        if not _TMP_NAME.match(entry.name):
            continue
        try:
            if entry.is_file(follow_symlinks=False) and now - entry.stat().st_mtime > max_age_s:
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:  # another process removed or renamed it meanwhile
            continue
    if removed:
        log.info("removed %d orphan temp file(s) of interrupted writes in %s", len(removed), folder)
    return removed


def _open_temp(path: Path, binary: bool) -> tuple[io.IOBase, Path]:
    """A new temp file beside ``path`` (mode 0o666 less the umask) opened for writing, and its path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_orphans(path.parent)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        tmp = path.parent / f".{path.name}.{os.urandom(6).hex()}{TMP_SUFFIX}"
        try:
            fd = os.open(tmp, flags, 0o666)  # the kernel applies the umask, as for open(..., "w")
        except FileExistsError:
            continue
        return os.fdopen(fd, "wb" if binary else "w"), tmp
    raise FileExistsError(f"could not create a temp file beside {path}")


def atomic_write_bytes(data: bytes, path: str | os.PathLike, fsync: bool = True) -> None:
    """Write ``data`` to a temp file in the same folder, fsync (unless ``fsync=False``), then rename
    over ``path``."""
    path = Path(path)
    f, tmp = _open_temp(path, binary=True)
    try:
        with f:
            f.write(data)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_save(obj: object, path: str | os.PathLike, fsync: bool = True) -> None:
    """``torch.save`` ``obj`` to memory, then :func:`atomic_write_bytes` it to ``path``."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(buf.getvalue(), path, fsync=fsync)


def atomic_write_text(text: str, path: str | os.PathLike) -> None:
    """Write ``text`` to a temp file in the same folder, then rename over ``path``."""
    path = Path(path)
    f, tmp = _open_temp(path, binary=False)
    try:
        with f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def jsonable(x: Any) -> Any:
    """``x`` with tensors as lists, paths as strings and non-finite floats as ``None`` (JSON-safe)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, torch.Tensor):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def atomic_write_json(obj: Any, path: str | os.PathLike) -> None:
    """Write :func:`jsonable` ``obj`` as indented, key-sorted JSON atomically to ``path``."""
    atomic_write_text(json.dumps(jsonable(obj), indent=2, sort_keys=True, default=str) + "\n", path)
