"""Run exported per-robot programs: one robot's stages, and a team of robots that exchange messages.

:class:`RobotPrograms` loads a folder written by :func:`~d2coplan.deploy.export_planner` with one
backend (``torch``: the ``torch.export`` programs; ``onnx``: onnxruntime, one thread) and runs a
stage on numpy arrays. :func:`run_team` is the deployment reference: a Python loop over robots in
which robot ``i`` sees only its own window and cell, its row of the graph shift operator, and the
messages its neighbours sent in the previous round.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..world import Scenes, WorldConfig, shift_operator
from ..world.windows import local_windows
from .writer import FORMAT, MANIFEST

BACKENDS = ("torch", "onnx")


class RobotPrograms:
    """One robot's exported stages: ``run(stage, *arrays) -> (state | logits, message | action)``."""

    def __init__(self, folder: str | os.PathLike, backend: str = "onnx", threads: int = 1) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend={backend!r} is unknown; allowed: {BACKENDS}")
        self.folder = Path(folder)
        path = self.folder / MANIFEST
        if not path.is_file():
            raise FileNotFoundError(f"{path} not found: write it with python -m d2coplan.export")
        self.manifest: dict[str, Any] = json.loads(path.read_text())
        if self.manifest.get("format") != FORMAT:
            raise ValueError(f"{path} is not a {FORMAT!r} manifest")
        if backend not in self.manifest["formats"]:
            raise ValueError(
                f"{self.folder} holds no {backend!r} programs (formats: {self.manifest['formats']})"
            )
        self.backend = backend
        self.max_neighbours = int(self.manifest["max_neighbours"])
        self.stages = self.manifest["stages"]
        files = [self.folder / s["files"][backend]["path"] for s in self.stages]
        for stage, f in zip(self.stages, files, strict=True):
            want = stage["files"][backend]["sha256"]
            if not f.is_file() or hashlib.sha256(f.read_bytes()).hexdigest() != want:
                raise ValueError(f"{f} is missing or does not match its SHA-256 in {path}")
        if backend == "torch":
            self._programs = [torch.export.load(str(f)).module() for f in files]
            self._run = self._run_torch
        else:
            import onnxruntime as ort

            opts = ort.SessionOptions()
            opts.intra_op_num_threads = int(threads)
            opts.inter_op_num_threads = 1
            opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
            opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
            self._sessions = [
                ort.InferenceSession(str(f), opts, providers=["CPUExecutionProvider"])
                for f in files
            ]
            self._names = [[i["name"] for i in s["inputs"]] for s in self.stages]
            self._run = self._run_onnx

    @property
    def n_stages(self) -> int:
        """Number of stages (message rounds + 1)."""
        return len(self.stages)

    def _run_torch(self, stage: int, arrays: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        with torch.inference_mode():
            outs = self._programs[stage](*(torch.from_numpy(a) for a in arrays))
        return tuple(o.numpy() for o in outs)

    def _run_onnx(self, stage: int, arrays: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        feeds = dict(zip(self._names[stage], arrays, strict=True))
        return tuple(self._sessions[stage].run(None, feeds))

    def run(self, stage: int, *arrays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Run one stage on float32 (mask: bool) arrays shaped as the manifest says."""
        a, b = self._run(stage, arrays)
        return a, b


@dataclass
class TeamResult:
    """What a team decision gave: actions ``[N]``, logits ``[N, A]`` and per-robot costs."""

    actions: np.ndarray
    logits: np.ndarray
    compute_s: np.ndarray  # [N] seconds each robot spent in its own programs
    bytes_sent: np.ndarray  # [N] bytes each robot broadcast (float32 messages)
    bytes_received: np.ndarray  # [N] bytes each robot received
    rounds: int = 0
    stage_s: list[np.ndarray] = field(default_factory=list)  # per stage: [N] seconds


def robot_inputs(config: WorldConfig, scene: Scenes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One scene's robot inputs: windows float32 ``[N, 1, W, W]``, cells ``[N, 2]``, S ``[N, N]``."""
    if scene.batch_size[0] != 1:
        raise ValueError(f"robot_inputs takes one scene, got a batch of {scene.batch_size[0]}")
    win = local_windows(config, scene.robots, scene.targets)[0, :, None].float()
    pos = scene.robots[0].float()
    shift = shift_operator(config, scene.robots)[0]
    return win.numpy(), pos.numpy(), shift.numpy()


def neighbour_rows(shift: np.ndarray, max_neighbours: int) -> list[tuple[np.ndarray, ...]]:
    """Per robot: neighbour ids (ascending), padded ``s_row [D]`` and ``mask [D]`` from ``S [N, N]``."""
    rows = []
    for i in range(shift.shape[0]):
        ids = np.flatnonzero(shift[i])
        if ids.size > max_neighbours:
            raise ValueError(
                f"robot {i} has {ids.size} neighbours but the programs take at most "
                f"max_neighbours={max_neighbours}; export again with a larger max_neighbours"
            )
        s_row = np.zeros(max_neighbours, dtype=np.float32)
        mask = np.zeros(max_neighbours, dtype=bool)
        s_row[: ids.size] = shift[i, ids]
        mask[: ids.size] = True
        rows.append((ids, s_row, mask))
    return rows


def run_team(
    programs: RobotPrograms,
    windows: np.ndarray,
    pos: np.ndarray,
    shift: np.ndarray,
    clock: Callable[[], float] = time.perf_counter,
    order: Sequence[int] | None = None,
) -> TeamResult:
    """One decision of a team of robots that share only messages (the deployment reference).

    ``windows [N, C, W, W]``, ``pos [N, 2]``, ``shift [N, N]`` (robot ``i`` reads row ``i`` only).
    Rounds are synchronous: every robot runs a stage, then every robot's message reaches its
    neighbours. Returns actions, logits and per-robot compute seconds (read with ``clock``, e.g.
    ``time.thread_time`` for CPU time on a loaded machine) and message bytes. ``order`` is the
    order in which robots run within a round (results do not depend on it; timings of the robot
    that runs first after another stage's programs include their cache misses).
    """
    n = windows.shape[0]
    d = programs.max_neighbours
    rows = neighbour_rows(shift, d)
    windows = np.ascontiguousarray(windows, dtype=np.float32)
    pos = np.ascontiguousarray(pos, dtype=np.float32)
    compute = np.zeros(n)
    stage_s = []
    states: list[np.ndarray] = [np.empty(0, np.float32)] * n
    msgs: list[np.ndarray] = [np.empty(0, np.float32)] * n
    sent = np.zeros(n, dtype=np.int64)
    received = np.zeros(n, dtype=np.int64)
    order = list(range(n)) if order is None else [int(i) for i in order]
    if sorted(order) != list(range(n)):
        raise ValueError(f"order must be a permutation of range({n})")
    per = np.zeros(n)
    for i in order:
        t = clock()
        states[i], msgs[i] = programs.run(0, windows[i : i + 1], pos[i : i + 1])
        per[i] = clock() - t
    stage_s.append(per)
    compute += per
    for stage in range(1, programs.n_stages):
        width = msgs[0].shape[-1]
        for i in range(n):
            sent[i] += msgs[i].nbytes
        # the exchange: robot i's inbox holds its neighbours' messages of the last round, padded
        inboxes = []
        for i in range(n):
            ids = rows[i][0]
            box = np.zeros((d, width), dtype=np.float32)
            for slot, j in enumerate(ids):
                box[slot] = msgs[j][0]
            received[i] += ids.size * width * 4
            inboxes.append(box)
        per = np.zeros(n)
        new_states, new_msgs = list(states), list(msgs)
        for i in order:
            _, s_row, mask = rows[i]
            t = clock()
            new_states[i], new_msgs[i] = programs.run(stage, states[i], inboxes[i], s_row, mask)
            per[i] = clock() - t
        states, msgs = new_states, new_msgs
        stage_s.append(per)
        compute += per
    logits = np.concatenate(states, axis=0)
    actions = np.concatenate(msgs, axis=0).astype(np.int64)
    return TeamResult(actions, logits, compute, sent, received, programs.n_stages - 1, stage_s)


def run_scenes(
    programs: RobotPrograms, config: WorldConfig, scenes: Scenes
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-robot programs on every scene: actions long ``[B, N]`` and logits ``[B, N, A]``."""
    acts, logits = [], []
    for b in range(scenes.batch_size[0]):
        res = run_team(programs, *robot_inputs(config, scenes[b : b + 1]))
        acts.append(torch.from_numpy(res.actions))
        logits.append(torch.from_numpy(res.logits))
    return torch.stack(acts), torch.stack(logits)
