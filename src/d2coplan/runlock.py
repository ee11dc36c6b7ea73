"""One run directory, one writer: a lock file that holds the writer's PID and host.

``python -m d2coplan.train`` and ``python -m d2coplan.rl`` take :func:`run_lock` on their run
directory (under DDP rank 0 alone takes it), so a second run started into the same
``hydra.run.dir`` is refused with a message naming the run that holds it, instead of both
interleaving their logs and overwriting each other's checkpoints. The lock is created with
``O_EXCL`` (atomic on local file systems) and removed when the run ends, however it ends; a lock
left by a killed run is stale when its PID is no longer alive on the same host, and the next run
takes it over. A lock of another host cannot be checked: it is refused, and the message says which
file to remove once that run is gone.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

LOCK_FILE = ".d2coplan.lock"


class RunDirLocked(RuntimeError):
    """Another live run writes into this run directory."""


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this host (a process of another user counts as alive)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _read(path: Path) -> dict[str, Any] | None:
    """The lock's content, ``{}`` when unreadable or half-written, ``None`` when it is gone."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {}


HALF_WRITTEN_S = 60.0
"""A lock file still empty or unreadable after this long was left by a run killed while taking it."""


def holder_is_stale(info: dict[str, Any], path: Path) -> bool:
    """A lock of this host whose PID is dead, or one left half-written long ago."""
    if not info:
        try:
            return time.time() - path.stat().st_mtime > HALF_WRITTEN_S
        except OSError:
            return False
    return info.get("host") == socket.gethostname() and not _alive(int(info.get("pid", -1)))


@contextlib.contextmanager
def run_lock(folder: str | os.PathLike, enabled: bool = True) -> Iterator[Path | None]:
    """Hold ``folder/.d2coplan.lock`` for the ``with`` block; :class:`RunDirLocked` naming the
    holder's PID, host and command when a live run holds it. ``enabled=False`` (DDP ranks other
    than 0) holds nothing."""
    if not enabled:
        yield None
        return
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    mine = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "command": " ".join(sys.argv),
    }
    for _ in range(3):
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            held = _read(path)
            if held is None:  # released meanwhile: try again
                continue
            if holder_is_stale(held, path):
                if _read(path) == held:  # still the same dead holder: take it over
                    with contextlib.suppress(FileNotFoundError):
                        path.unlink()
                continue
            who = (
                f"pid {held.get('pid')} on host {held.get('host')} since {held.get('started')} "
                f"({held.get('command')})"
                if held
                else "a run that is writing its lock"
            )
            raise RunDirLocked(
                f"the run directory {folder} is in use by {who}: one run directory has one "
                f"writer. Wait for that run to end, or use another hydra.run.dir; if that run is "
                f"gone (another host, or its PID was reused), remove {path}"
            ) from None
        with os.fdopen(fd, "w") as f:
            json.dump(mine, f)
        break
    else:
        raise RunDirLocked(f"could not take the lock {path}: it keeps changing hands")
    try:
        yield path
    finally:
        if _read(path) == mine:
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
