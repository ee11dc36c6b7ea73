"""The fresh-scene labelling worker: ``python -m d2coplan.data.worker THREADS NICE``.

It reads ``(key, kwargs)`` jobs from stdin, runs :func:`~d2coplan.data.generate` on each and
writes ``(key, dataset, error)`` to stdout, both as length-prefixed pickles between the trainer and
this process it started (:class:`~d2coplan.pipeline.ahead.Ahead`), never read from a file. The
package's ``__init__`` does not import this module, so that ``-m`` runs it cleanly.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import struct
import sys
from typing import Any

import torch

from ..nn import deterministic_kernels, flush_denormals
from .dataset import generate


def send(stream: Any, obj: Any) -> None:
    """Write ``obj`` to ``stream`` as a length-prefixed pickle."""
    data = pickle.dumps(obj)
    stream.write(struct.pack("<Q", len(data)) + data)
    stream.flush()


def read(stream: Any) -> Any:
    """Read one :func:`send` object from ``stream`` (``EOFError`` at its end)."""
    head = stream.read(8)
    if len(head) < 8:
        raise EOFError("the other end closed the pipe")
    (size,) = struct.unpack("<Q", head)
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("the other end closed the pipe mid-message")
    return pickle.loads(data)  # from our own process pair over a pipe, never a file


def serve(threads: int, nice: int) -> None:
    """The worker's loop on stdin/stdout: ``(key, kwargs)`` jobs in, ``(key, dataset, error)``
    out; ``None`` or the end of stdin stops it."""
    jobs, results = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # a stray print must not corrupt the results
    with contextlib.suppress(OSError):  # not allowed here: the trainer's priority, then
        os.nice(nice)
    torch.set_num_threads(threads)
    deterministic_kernels(), flush_denormals()  # as the entry points set them
    while True:
        try:
            job = read(jobs)
        except EOFError:  # the trainer has gone
            return
        if job is None:
            return
        key, kwargs = job
        try:
            out = (key, generate(**kwargs), None)
        except Exception as err:  # noqa: BLE001 - reported to the trainer, which labels in line
            out = (key, None, f"{type(err).__name__}: {err}")
        send(results, out)


if __name__ == "__main__":
    serve(int(sys.argv[1]), int(sys.argv[2]))
