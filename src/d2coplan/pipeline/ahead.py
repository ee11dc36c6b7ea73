"""The next epoch's fresh scenes, labelled in a worker process while this epoch trains.

An epoch's fresh scenes need no model: they are a pure function of the world, their count, team
size, seed stream and first chunk (:func:`~d2coplan.data.generate`). :class:`Ahead` sends those
arguments to one worker process (:mod:`d2coplan.data.worker`: a fresh interpreter, one torch
thread, a lower CPU priority, so that it uses what the trainer's two threads leave idle) and hands
the scenes back when the epoch asks for them.
A job is used only for the exact arguments it was started for, so an epoch is the same bit for bit
with or without it. A thread was tried first and was slower: the labelling's Python loops hold
the GIL that the training loop needs (docs/benchmarks.md).
"""

from __future__ import annotations

import contextlib
import logging
import subprocess
import sys
import weakref
from collections.abc import Callable, Hashable
from typing import Any

from ..data import worker

log = logging.getLogger(__name__)

MIN_SCENES = 256
"""Fewer model-free fresh scenes per epoch than this are labelled in line: they take less time
than the worker's start (importing torch, about 2 s)."""

NICE = 10
"""How much lower the worker's CPU priority is than the trainer's (``os.nice``)."""

THREADS = 1
"""The worker's torch threads."""


def _stop(proc: subprocess.Popen) -> None:
    """Stop the worker now (a job still running is dropped)."""
    with contextlib.suppress(OSError, ValueError):  # already gone
        worker.send(proc.stdin, None)
        proc.stdin.close()
    try:
        proc.wait(timeout=0.5)
    except subprocess.TimeoutExpired:
        proc.terminate()
        proc.wait(timeout=5.0)
    with contextlib.suppress(OSError, ValueError):
        proc.stdout.close()


class Ahead:
    """Labels ``generate(**kwargs)`` jobs in one worker process; :meth:`take` returns a job's
    dataset when one was started for that key, else runs the in-line ``make()``."""

    def __init__(self, threads: int | None = None, nice: int | None = None) -> None:
        self.threads = int(THREADS if threads is None else threads)
        self.nice = int(NICE if nice is None else nice)
        self.proc: subprocess.Popen | None = None
        self.pending: list[Hashable] = []  # keys sent, in order, whose result is not read yet
        self.ready: dict[Hashable, Any] = {}
        self.used = 0  # jobs whose result an epoch took (tests)
        self.failed = False
        self._finalizer: Any = None

    def _worker(self) -> subprocess.Popen:
        # a fresh interpreter (not multiprocessing's spawn, which re-runs the caller's __main__
        # script in the worker), in its own session: a Ctrl-C stops the trainer, which stops it
        if self.proc is None:
            cmd = [sys.executable, "-m", worker.__name__, str(self.threads), str(self.nice)]
            self.proc = subprocess.Popen(
                cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, start_new_session=True
            )
            self._finalizer = weakref.finalize(self, _stop, self.proc)
        return self.proc

    def start(self, jobs: dict[Hashable, dict[str, Any]]) -> None:
        """Send ``jobs`` (key -> :func:`~d2coplan.data.generate` kwargs); results not taken are dropped."""
        if self.failed:
            return
        try:
            while self.pending:  # a job of an epoch that never came (not the usual flow)
                self._receive()
            self.ready.clear()
            proc = self._worker()
            for key, kwargs in jobs.items():
                worker.send(proc.stdin, (key, kwargs))
                self.pending.append(key)
        except (OSError, EOFError) as err:
            self._give_up(err)

    def take(self, key: Hashable, make: Callable[[], Any]) -> Any:
        """The dataset of ``key``: its job's result when one was started, else ``make()``."""
        try:
            while key not in self.ready and key in self.pending:
                self._receive()
        except (OSError, EOFError) as err:
            self._give_up(err)
        out = self.ready.pop(key, None)
        if out is None:
            return make()
        self.used += 1
        return out

    def _receive(self) -> None:
        key, ds, error = worker.read(self.proc.stdout)
        self.pending.remove(key)
        if error is not None:
            log.warning("labelling the next fresh scenes in a worker failed (%s); in line", error)
        else:
            self.ready[key] = ds

    def _give_up(self, err: BaseException) -> None:
        log.warning("the fresh-scene worker stopped (%s); labelling in line from now on", err)
        self.failed, self.pending = True, []
        self.close()

    def close(self) -> None:
        """Stop the worker (idempotent); later jobs are labelled in line."""
        if self._finalizer is not None:
            self._finalizer()
        self.proc, self.pending = None, []
        self.ready.clear()
