"""Data-parallel training under ``torchrun``: the one place that touches ``torch.distributed``.

``torchrun --nproc_per_node=K -m d2coplan.train ...`` starts K processes with ``RANK``,
``WORLD_SIZE``, ``LOCAL_RANK`` and the rendezvous in their environment. :func:`process_group`
joins them into one group (``nccl`` when the run is on CUDA, else ``gloo``) and yields a
:class:`Dist`; :func:`wrap` puts the model in ``DistributedDataParallel``, which averages the
gradients. Without torchrun every helper here is a no-op on a :class:`Dist` of one rank, so a plain
``python -m d2coplan.train`` runs exactly as before.
"""

from __future__ import annotations

import contextlib
import datetime
import logging
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.distributed as td
from torch import nn

TIMEOUT = datetime.timedelta(minutes=60)
"""How long a rank waits at a collective (e.g. while rank 0 generates the dataset)."""
JOIN_TIMEOUT_ENV = "D2COPLAN_DDP_JOIN_TIMEOUT_S"
"""Environment variable: seconds every rank waits for all the others to join (default 300)."""
JOIN_TIMEOUT_S = 300.0
JOIN_POLL_S = 0.2
"""How often a joining rank looks again (a Python loop, so Ctrl-C stops it at once)."""


def join_timeout_s() -> float:
    """``$D2COPLAN_DDP_JOIN_TIMEOUT_S`` (a finite number > 0), else :data:`JOIN_TIMEOUT_S`."""
    import math

    raw = os.environ.get(JOIN_TIMEOUT_ENV)
    if raw is None or raw == "":
        return JOIN_TIMEOUT_S
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{JOIN_TIMEOUT_ENV}={raw!r} is out of range; allowed: finite and > 0")
    return value


def _join_store(rank: int, world_size: int, timeout_s: float) -> Any:
    """The rendezvous store of ``env://`` (torchrun's agent store, or one hosted by rank 0), once
    every rank has checked in; ``RuntimeError`` naming the ranks missing after ``timeout_s``.

    ``init_process_group`` alone would wait inside C++ for the whole collective timeout (an hour),
    deaf to Ctrl-C; here the waiting is a Python loop with a deadline.
    """
    import time

    host, port = os.environ.get("MASTER_ADDR", "127.0.0.1"), int(os.environ["MASTER_PORT"])
    agent = os.environ.get("TORCHELASTIC_USE_AGENT_STORE", "").lower() == "true"
    store = td.TCPStore(
        host,
        port,
        world_size,
        is_master=rank == 0 and not agent,
        timeout=datetime.timedelta(seconds=timeout_s),
        wait_for_workers=False,
    )
    prefix = f"d2coplan/join/{os.environ.get('TORCHELASTIC_RESTART_COUNT', '0')}/"
    store.set(f"{prefix}{rank}", "1")
    deadline = time.monotonic() + timeout_s
    keys = [f"{prefix}{r}" for r in range(world_size)]
    while True:
        missing = [r for r, k in enumerate(keys) if not store.check([k])]
        if not missing:
            return store
        if time.monotonic() > deadline:
            raise RuntimeError(
                f"rank {rank} of world_size={world_size}: rank(s) {missing} did not join within "
                f"{timeout_s:g} s ({host}:{port}); start every rank (torchrun --nproc_per_node="
                f"{world_size}), or raise {JOIN_TIMEOUT_ENV}"
            )
        time.sleep(JOIN_POLL_S)


@dataclass(frozen=True)
class Dist:
    """Where this process stands: ``rank`` of ``world_size`` (one rank without torchrun)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str | None = None  # gloo | nccl (None: no process group)

    @property
    def is_main(self) -> bool:
        """True on rank 0, the only rank that logs, prints and writes files."""
        return self.rank == 0

    @property
    def active(self) -> bool:
        """True when more than one rank trains (the model is wrapped in DDP)."""
        return self.world_size > 1


def launched() -> bool:
    """True when this process was started by torchrun (``WORLD_SIZE`` and ``RANK`` set)."""
    return "WORLD_SIZE" in os.environ and "RANK" in os.environ


def from_submitit() -> bool:
    """In a submitit job of several tasks (``hydra.launcher.tasks_per_node=K``), export the
    ``env://`` variables of its tasks (``RANK``, ``WORLD_SIZE``, ``MASTER_ADDR``...) through
    ``submitit.helpers.TorchDistributedEnvironment``; True when it did. A no-op under torchrun."""
    if launched() or "SUBMITIT_EXECUTOR" not in os.environ:
        return False
    import submitit

    if submitit.JobEnvironment().num_tasks < 2:
        return False
    # every task sees all the node's GPUs and takes cuda:LOCAL_RANK (as under torchrun)
    submitit.helpers.TorchDistributedEnvironment().export(set_cuda_visible_devices=False)
    return True


def requested_world_size() -> int:
    """The number of ranks this process was started among (torchrun or submitit tasks; else 1)."""
    from_submitit()
    return int(os.environ["WORLD_SIZE"]) if launched() else 1


def env_rank() -> int:
    """This process's rank from torchrun's environment (0 without torchrun)."""
    return int(os.environ.get("RANK", "0")) if launched() else 0


def current() -> Dist:
    """The :class:`Dist` of the process group already joined (one rank when there is none)."""
    if not (td.is_available() and td.is_initialized()):
        return Dist()
    return Dist(
        td.get_rank(),
        td.get_world_size(),
        int(os.environ.get("LOCAL_RANK", "0")),
        str(td.get_backend()),
    )


@contextlib.contextmanager
def process_group(device: torch.device) -> Iterator[tuple[Dist, torch.device]]:
    """Join torchrun's process group for a run on ``device``; yields ``(dist, device of this rank)``.

    ``nccl`` on CUDA (each rank on ``cuda:LOCAL_RANK``), ``gloo`` on CPU. A group already joined
    (e.g. by the caller) is used as is and left open; one joined here is destroyed on exit.
    The ranks come from torchrun, or from the tasks of a submitit job (:func:`from_submitit`).
    """
    from_submitit()
    if not launched() or int(os.environ["WORLD_SIZE"]) < 1:
        yield Dist(), device
        return
    own = not td.is_initialized()
    if own:
        rank, world_size = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
        # a missing rank fails within the join timeout, naming it (not after an hour, silently)
        store = _join_store(rank, world_size, join_timeout_s())
        group = {"store": store, "rank": rank, "world_size": world_size, "timeout": TIMEOUT}
        if device.type == "cuda":
            local = int(os.environ.get("LOCAL_RANK", "0"))
            torch.cuda.set_device(local)
            td.init_process_group("nccl", device_id=torch.device("cuda", local), **group)
        else:
            td.init_process_group("gloo", **group)
    dist = current()
    if device.type == "cuda":
        device = torch.device("cuda", dist.local_rank)
    if not dist.is_main:
        quiet_logging()
    try:
        yield dist, device
    finally:
        if own:
            td.destroy_process_group()


def quiet_logging() -> None:
    """On ranks other than 0: warnings and errors only, and no log file (rank 0 writes it)."""
    root = logging.getLogger()
    for h in list(root.handlers):
        if isinstance(h, logging.FileHandler):
            root.removeHandler(h)
            h.close()
    root.setLevel(logging.WARNING)


def hydra_overrides(argv: list[str]) -> list[str]:
    """``argv`` plus, on ranks other than 0, no ``.hydra/`` folder and no log file (rank 0 writes them).

    The user's own ``hydra.output_subdir`` / ``hydra/job_logging`` overrides are kept.
    """
    if env_rank() == 0:
        return argv
    extra = [
        f"{key}{value}"
        for key, value in (("hydra.output_subdir=", "null"), ("hydra/job_logging=", "none"))
        if not any(a.lstrip("+~").startswith(key) for a in argv)
    ]
    return [*argv, *extra]


def patch_argv() -> None:
    """Apply :func:`hydra_overrides` to ``sys.argv`` before ``@hydra.main`` parses it."""
    sys.argv[:] = [sys.argv[0], *hydra_overrides(sys.argv[1:])]


def barrier(dist: Dist) -> None:
    """Wait until every rank gets here (no-op with one rank)."""
    if dist.active:
        td.barrier()


def broadcast(obj: Any, dist: Dist) -> Any:
    """Rank 0's ``obj`` on every rank (picklable objects; no-op with one rank)."""
    if not dist.active:
        return obj
    box = [obj]
    td.broadcast_object_list(box, src=0)
    return box[0]


def gather(obj: Any, dist: Dist) -> list[Any]:
    """Every rank's ``obj``, in rank order, on every rank (``[obj]`` with one rank)."""
    if not dist.active:
        return [obj]
    out: list[Any] = [None] * dist.world_size
    td.all_gather_object(out, obj)
    return out


def all_sum(values: list[float], dist: Dist, device: torch.device | str = "cpu") -> list[float]:
    """The sum over ranks of each of ``values`` (float64; as is with one rank). ``device``: where
    the collective runs (a CUDA device with ``nccl``)."""
    if not dist.active:
        return list(values)
    t = torch.tensor(values, dtype=torch.float64, device=device)
    td.all_reduce(t)
    return t.tolist()


def spread(index: torch.Tensor, dist: Dist) -> torch.Tensor:
    """This rank's entries ``index[rank::world_size]`` (long ``[m]``): together the ranks cover
    all of ``index``, for evaluation passes whose sums are then :func:`all_sum`-med. One rank:
    all of it."""
    return index if not dist.active else index[dist.rank :: dist.world_size]


def shared_dir(path: str | Path, dist: Dist) -> Path:
    """Rank 0's output folder on every rank.

    Hydra's default run dir is a timestamp, which can differ by a second between ranks; a rank's
    own folder that differs from rank 0's and is empty is removed.
    """
    own = Path(path)
    main = Path(broadcast(str(own), dist))
    if main != own and own.is_dir() and not any(own.iterdir()):
        own.rmdir()
    return main


def shard(index: torch.Tensor, dist: Dist) -> torch.Tensor:
    """This rank's contiguous ``len(index) // world_size`` entries of ``index`` (long ``[m]``).

    Every rank gets the same count, so every rank takes the same number of steps per epoch (DDP
    needs that); the last ``len(index) % world_size`` entries are left out. One rank: all of it.
    """
    if not dist.active:
        return index
    m = len(index) // dist.world_size
    if m == 0:
        raise ValueError(
            f"{len(index)} training scenes cannot be split over world_size={dist.world_size} "
            "ranks; use more data.n_scenes or fewer ranks (torchrun --nproc_per_node)"
        )
    return index[dist.rank * m : (dist.rank + 1) * m]


def wrap(model: nn.Module, dist: Dist, device: torch.device) -> nn.Module:
    """``model`` in ``DistributedDataParallel`` (gradients averaged over ranks); as is with one rank."""
    if not dist.active:
        return model
    ids = [device.index] if device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=ids)


def describe(dist: Dist, batch_size: int) -> str:
    """One line for the log: ranks, backend and the effective batch size."""
    return (
        f"data-parallel: {dist.world_size} ranks ({dist.backend}) x batch_size {batch_size} "
        f"= effective batch {batch_size * dist.world_size} scenes per step"
    )
