"""What a robot runs: load a programs folder, run its stages, exchange messages (numpy + onnxruntime).

This file imports nothing but the standard library, numpy and (when a program runs) onnxruntime, so
that a robot's computer needs no torch and no d2coplan: ``python -m d2coplan.export`` copies it
beside the programs as ``<out>/robot.py``, and ``from robot import Programs`` (or ``python robot.py
check <folder> <team.npz>``) is all a robot needs. :func:`load_manifest` validates every field of
``manifest.json`` before anything is loaded; :class:`Programs` runs one robot's stages with
onnxruntime; :func:`run_team` is a team of such robots that share only messages, round by round.

Trust: loading a folder runs no code of its own (ONNX graphs are data; the manifest is JSON read by
:func:`load_manifest`), and every program's SHA-256 is checked against the manifest. The checksums
sit in the same unsigned folder, so they catch accidents, not an attacker who can write the folder:
a programs folder must be trusted, like any model file, to compute what its author made it compute.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

MANIFEST = "manifest.json"
FORMAT = "d2coplan-robot-programs-v1"
FORMATS = ("torch", "onnx")
#: the largest ``max_neighbours`` a manifest may declare (see d2coplan.deploy.config)
MAX_NEIGHBOURS_LIMIT = 4096
#: the largest width of a state or message (floats) and side of a window a manifest may declare
MAX_WIDTH = 1 << 22
ENCODE_INPUTS = (("window", "pos"), ("window", "pos", "s_row", "mask"))
HOP_INPUTS = ("state", "messages", "s_row", "mask")
DTYPES = {"float32": np.float32, "bool": np.bool_, "int64": np.int64}
#: how a message travels: float32 as computed, float16, or int8 with one float32 scale per message
#: (the sender's cell, when a message ends with one, always as int16)
MESSAGE_DTYPES = ("float32", "float16", "int8")
_SHA = re.compile(r"[0-9a-f]{64}")


class ManifestError(ValueError):
    """A programs folder whose manifest is missing, malformed or out of range (file and field named)."""


def manifest_path(folder_or_manifest: str | os.PathLike) -> Path:
    """``<folder>/manifest.json`` for a programs folder or the manifest file itself."""
    p = Path(folder_or_manifest)
    return p if p.name == MANIFEST and not p.is_dir() else p / MANIFEST


def _int(value: Any, where: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ManifestError(
            f"{where}={value!r} is out of range; allowed: an integer in {low}..{high}"
        )
    return value


def _inside(folder: Path, rel: Any, where: str) -> Path:
    if not isinstance(rel, str) or not rel or os.path.isabs(rel) or "\\" in rel:
        raise ManifestError(f"{where}={rel!r} is not a relative path inside the folder")
    path = (folder / rel).resolve()
    try:
        path.relative_to(folder.resolve())
    except ValueError:
        raise ManifestError(f"{where}={rel!r} leaves the folder {folder}") from None
    return path


def _tensors(spec: Any, where: str, names: Sequence[str] | None) -> list[dict[str, Any]]:
    if not isinstance(spec, list) or not spec:
        raise ManifestError(f"{where} must be a non-empty list of tensors")
    for k, t in enumerate(spec):
        w = f"{where}[{k}]"
        if not isinstance(t, dict) or set(t) != {"name", "shape", "dtype"}:
            raise ManifestError(f"{w} must be {{name, shape, dtype}}, got {t!r}")
        if not isinstance(t["shape"], list) or not 1 <= len(t["shape"]) <= 4:
            raise ManifestError(f"{w}.shape={t['shape']!r} must be a list of 1 to 4 sizes")
        for j, s in enumerate(t["shape"]):
            _int(s, f"{w}.shape[{j}]", 1, MAX_WIDTH)
        if t["dtype"] not in DTYPES:
            raise ManifestError(f"{w}.dtype={t['dtype']!r} is unknown; allowed: {sorted(DTYPES)}")
    got = tuple(t["name"] for t in spec)
    if names is not None and got not in (tuple(names),):
        raise ManifestError(f"{where} names {list(got)}; expected {list(names)}")
    return spec


def load_manifest(folder_or_manifest: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """``(folder, manifest)`` of a programs folder (or its ``manifest.json``), every field checked.

    Raises :class:`ManifestError` naming the file and the field that is missing or out of range
    (paths must stay inside the folder, counts in range, stages non-empty and consistent).
    """
    path = manifest_path(folder_or_manifest)
    folder = path.parent
    if not path.is_file():
        raise ManifestError(f"{path} not found: write it with python -m d2coplan.export")
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ManifestError(f"{path}: not valid JSON ({err})") from None
    try:
        _check(m, folder)
    except ManifestError as err:
        raise ManifestError(f"{path}: field {err}") from None
    return folder, m


def _check(m: Any, folder: Path) -> None:
    if not isinstance(m, dict):
        raise ManifestError(f"(top level) must be an object, got {type(m).__name__}")
    for key in (
        "format",
        "formats",
        "max_neighbours",
        "window",
        "in_channels",
        "n_actions",
        "stages",
    ):
        if key not in m:
            raise ManifestError(f"{key} is missing")
    if m["format"] != FORMAT:
        raise ManifestError(f"format={m['format']!r} is not {FORMAT!r}")
    fmts = m["formats"]
    if not isinstance(fmts, list) or not fmts or any(f not in FORMATS for f in fmts):
        raise ManifestError(f"formats={fmts!r} must be a non-empty subset of {list(FORMATS)}")
    d = _int(m["max_neighbours"], "max_neighbours", 1, MAX_NEIGHBOURS_LIMIT)
    win = _int(m["window"], "window", 1, 4097)
    ch = _int(m["in_channels"], "in_channels", 1, 64)
    a = _int(m["n_actions"], "n_actions", 1, 1024)
    stages = m["stages"]
    if not isinstance(stages, list) or not stages:
        raise ManifestError(f"stages={stages!r} must be a non-empty list")
    if "message_rounds" in m:
        _int(m["message_rounds"], "message_rounds", len(stages) - 1, len(stages) - 1)
    prev_state = prev_msg = 0
    for i, s in enumerate(stages):
        w = f"stages[{i}]"
        if not isinstance(s, dict):
            raise ManifestError(f"{w} must be an object")
        for key in ("name", "inputs", "outputs", "files", "final"):
            if key not in s:
                raise ManifestError(f"{w}.{key} is missing")
        final = i == len(stages) - 1
        if s["final"] is not final:
            raise ManifestError(f"{w}.final={s['final']!r}; only the last stage is final")
        if i == 0:
            names = (
                tuple(t.get("name") for t in s["inputs"] if isinstance(t, dict))
                if isinstance(s["inputs"], list)
                else ()
            )
            if names not in ENCODE_INPUTS:
                raise ManifestError(
                    f"{w}.inputs names {list(names)}; allowed: {[list(n) for n in ENCODE_INPUTS]}"
                )
            ins = _tensors(s["inputs"], f"{w}.inputs", names)
            want = {"window": [1, ch, win, win], "pos": [1, 2], "s_row": [d], "mask": [d]}
        else:
            ins = _tensors(s["inputs"], f"{w}.inputs", HOP_INPUTS)
            want = {"state": [1, prev_state], "messages": [d, prev_msg], "s_row": [d], "mask": [d]}
        for k, t in enumerate(ins):
            if t["shape"] != want[t["name"]]:
                raise ManifestError(
                    f"{w}.inputs[{k}].shape={t['shape']} does not fit; expected {want[t['name']]}"
                )
        outs = _tensors(
            s["outputs"],
            f"{w}.outputs",
            ("logits", "action") if final else ("next_state", "message"),
        )
        if final:
            if outs[0]["shape"] != [1, a] or outs[1]["shape"] != [1]:
                raise ManifestError(f"{w}.outputs shapes must be [1, {a}] and [1]")
        else:
            if (
                len(outs[0]["shape"]) != 2
                or len(outs[1]["shape"]) != 2
                or outs[0]["shape"][0] != 1
                or outs[1]["shape"][0] != 1
            ):
                raise ManifestError(f"{w}.outputs shapes must be [1, S] and [1, M]")
            prev_state, prev_msg = outs[0]["shape"][1], outs[1]["shape"][1]
        files = s["files"]
        if not isinstance(files, dict) or set(files) != set(fmts):
            raise ManifestError(f"{w}.files must hold exactly the formats {fmts}, got {files!r}")
        for fmt, entry in files.items():
            fw = f"{w}.files.{fmt}"
            if not isinstance(entry, dict) or set(entry) != {"path", "sha256"}:
                raise ManifestError(f"{fw} must be {{path, sha256}}")
            _inside(folder, entry["path"], f"{fw}.path")
            if not isinstance(entry["sha256"], str) or not _SHA.fullmatch(entry["sha256"]):
                raise ManifestError(f"{fw}.sha256={entry['sha256']!r} is not a SHA-256 hex digest")
    if m.get("message_dtype", "float32") not in MESSAGE_DTYPES:
        raise ManifestError(
            f"message_dtype={m['message_dtype']!r} is unknown; allowed: {list(MESSAGE_DTYPES)}"
        )
    for i, s in enumerate(stages):
        if not isinstance(s.get("cell", False), bool):
            raise ManifestError(f"stages[{i}].cell={s['cell']!r} must be true or false")
    extra = m.get("extra", {})
    if not isinstance(extra, dict):
        raise ManifestError(f"extra={extra!r} must be an object")
    digest = extra.get("checkpoint_sha256")
    if digest is not None and (not isinstance(digest, str) or not _SHA.fullmatch(digest)):
        raise ManifestError(f"extra.checkpoint_sha256={digest!r} is not a SHA-256 hex digest")


def sha256(path: Path) -> str:
    """The SHA-256 hex digest of a file."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def checked_files(folder: Path, manifest: dict[str, Any], backend: str) -> list[Path]:
    """The stage files of ``backend``, each present and matching its SHA-256 (else ``ValueError``)."""
    if backend not in manifest["formats"]:
        raise ValueError(f"{folder} holds no {backend!r} programs (formats: {manifest['formats']})")
    out = []
    for i, s in enumerate(manifest["stages"]):
        entry = s["files"][backend]
        f = _inside(folder, entry["path"], f"stages[{i}].files.{backend}.path")
        if not f.is_file() or sha256(f) != entry["sha256"]:
            raise ValueError(f"{f} is missing or does not match its SHA-256 in {folder / MANIFEST}")
        out.append(f)
    return out


def check_checkpoint(folder: Path, manifest: dict[str, Any], checkpoint: Path) -> None:
    """Raise ``ValueError`` unless ``checkpoint`` is the file the programs were exported from."""
    want = manifest.get("extra", {}).get("checkpoint_sha256")
    if want is None:
        raise ValueError(
            f"{folder / MANIFEST} records no checkpoint_sha256 to check {checkpoint} against"
        )
    got = sha256(checkpoint)
    if got != want:
        raise ValueError(
            f"{checkpoint} (SHA-256 {got[:12]}...) is not the checkpoint the programs in {folder} "
            f"were exported from (extra.checkpoint_sha256 {want[:12]}...)"
        )


class Programs:
    """One robot's exported stages (onnxruntime): ``run(stage, *arrays) -> (state | logits,
    message | action)``, the arrays in the order of the stage's ``inputs`` in the manifest."""

    backend = "onnx"

    def __init__(
        self,
        folder: str | os.PathLike,
        threads: int = 1,
        checkpoint: str | os.PathLike | None = None,
    ) -> None:
        self.folder, self.manifest = load_manifest(folder)
        if checkpoint is not None:
            check_checkpoint(self.folder, self.manifest, Path(checkpoint))
        self.max_neighbours = int(self.manifest["max_neighbours"])
        self.stages = self.manifest["stages"]
        self.input_names = [[t["name"] for t in s["inputs"]] for s in self.stages]
        self._load(checked_files(self.folder, self.manifest, self.backend), threads)

    def _load(self, files: list[Path], threads: int) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self._sessions = [
            ort.InferenceSession(str(f), opts, providers=["CPUExecutionProvider"]) for f in files
        ]

    @property
    def n_stages(self) -> int:
        """Number of stages (message rounds + 1)."""
        return len(self.stages)

    def _run(self, stage: int, arrays: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        feeds = dict(zip(self.input_names[stage], arrays, strict=True))
        return tuple(self._sessions[stage].run(None, feeds))

    def run(self, stage: int, *arrays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Run one stage on float32 (mask: bool) arrays shaped as the manifest says."""
        a, b = self._run(stage, arrays)
        return a, b


def payload_bytes(width: int, cell: bool, dtype: str) -> int:
    """Bytes of one message of ``width`` floats (the last 2 the sender's cell when ``cell``)."""
    if dtype not in MESSAGE_DTYPES:
        raise ValueError(f"message_dtype={dtype!r} is unknown; allowed: {MESSAGE_DTYPES}")
    c = 2 if cell else 0
    if dtype == "float32":
        return 4 * width
    if dtype == "float16":
        return 2 * (width - c) + 2 * c
    return (width - c) + 4 + 2 * c  # int8 values, a float32 scale, an int16 cell


def transmit(message: np.ndarray, cell: bool, dtype: str) -> np.ndarray:
    """What a receiver decodes of ``message [1, M]`` sent as ``dtype``: float32 ``[1, M]``.

    int8: ``q = round(m / s)`` in ``[-127, 127]`` with ``s = max |m| / 127`` (one scale per
    message; an all-zero message stays zero); the cell, when the message ends with one, as int16.
    """
    m = np.asarray(message, dtype=np.float32)
    if dtype == "float32":
        return m
    c = 2 if cell else 0
    body, tail = m[:, : m.shape[1] - c], m[:, m.shape[1] - c :]
    tail = np.rint(tail).astype(np.int16).astype(np.float32)
    if dtype == "float16":
        body = body.astype(np.float16).astype(np.float32)
    elif dtype == "int8":
        top = float(np.abs(body).max()) if body.size else 0.0
        scale = np.float32(top / 127.0 if top > 0 else 1.0)
        q = np.clip(np.rint(body / scale), -127, 127).astype(np.int8)
        body = q.astype(np.float32) * scale
    else:
        raise ValueError(f"message_dtype={dtype!r} is unknown; allowed: {MESSAGE_DTYPES}")
    return np.concatenate([body, tail], axis=1)


@dataclass
class TeamResult:
    """What a team decision gave: actions ``[N]``, logits ``[N, A]`` and per-robot costs."""

    actions: np.ndarray
    logits: np.ndarray
    compute_s: np.ndarray  # [N] seconds each robot spent in its own programs
    bytes_sent: np.ndarray  # [N] bytes each robot broadcast (payload_bytes of its messages)
    bytes_received: np.ndarray  # [N] bytes each robot received
    rounds: int = 0
    stage_s: list[np.ndarray] = field(default_factory=list)  # per stage: [N] seconds
    #: per round: what the air carried, every robot's message as received ``[N, width]``
    messages: list[np.ndarray] = field(default_factory=list)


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
    programs: Any,
    windows: np.ndarray,
    pos: np.ndarray,
    shift: np.ndarray,
    clock: Callable[[], float] = time.perf_counter,
    order: Sequence[int] | None = None,
    heard: np.ndarray | None = None,
    message_dtype: str | None = None,
    late: TeamResult | None = None,
) -> TeamResult:
    """One decision of a team of robots that share only messages (the deployment reference).

    ``windows [N, C, W, W]``, ``pos [N, 2]``, ``shift [N, N]`` (robot ``i`` reads row ``i`` only).
    Rounds are synchronous: every robot runs a stage, then every robot's message reaches its
    neighbours (in ascending id order, the same in every round). Returns actions, logits and
    per-robot compute seconds (read with ``clock``) and message bytes. ``order`` is the order in
    which robots run within a round (results do not depend on it). ``heard`` bool ``[N, R, N]``
    (lost messages, R >= the rounds): robot ``i`` gets ``j``'s message of round ``r`` only when
    ``heard[i, r, j]``; a lost one is a masked row of that round's inbox. Messages travel as
    ``message_dtype`` (default: the manifest's, float32 if it names none; :func:`transmit`), and
    the bytes count :func:`payload_bytes`. ``late`` (late messages, ``comm.delay = d``): the
    team's :class:`TeamResult` of step ``t - d``; robot ``i``'s inbox of round ``r`` then holds its
    neighbours' (of now) messages of round ``r`` of that decision, while its own state is of now.
    """
    n = windows.shape[0]
    d = programs.max_neighbours
    rows = neighbour_rows(shift, d)
    rounds = programs.n_stages - 1
    dtype = message_dtype or programs.manifest.get("message_dtype", "float32")
    if dtype not in MESSAGE_DTYPES:
        raise ValueError(f"message_dtype={dtype!r} is unknown; allowed: {MESSAGE_DTYPES}")
    if heard is not None:
        heard = np.asarray(heard, dtype=bool)
        if heard.ndim != 3 or heard.shape[0] != n or heard.shape[2] != n or heard.shape[1] < rounds:
            raise ValueError(
                f"heard has shape {list(heard.shape)}; expected [N, R, N] with N = {n} and "
                f"R >= {rounds} rounds"
            )
    if late is not None and (
        len(late.messages) < rounds or any(m.shape[0] != n for m in late.messages)
    ):
        got = [list(m.shape) for m in late.messages]
        raise ValueError(
            f"late holds messages {got}; expected {rounds} rounds of [N, width] with N = {n} (the "
            "TeamResult of the same team's decision d steps ago)"
        )
    windows = np.ascontiguousarray(windows, dtype=np.float32)
    pos = np.ascontiguousarray(pos, dtype=np.float32)
    order = list(range(n)) if order is None else [int(i) for i in order]
    if sorted(order) != list(range(n)):
        raise ValueError(f"order must be a permutation of range({n})")
    compute = np.zeros(n)
    stage_s = []
    sent = np.zeros(n, dtype=np.int64)
    received = np.zeros(n, dtype=np.int64)
    carried: list[np.ndarray] = []
    states: list[np.ndarray] = [np.empty(0, np.float32)] * n
    msgs: list[np.ndarray] = [np.empty(0, np.float32)] * n
    names0 = programs.input_names[0]
    per = np.zeros(n)
    for i in order:
        feeds = {
            "window": windows[i : i + 1],
            "pos": pos[i : i + 1],
            "s_row": rows[i][1],
            "mask": rows[i][2],
        }
        args = [feeds[k] for k in names0]
        t = clock()
        states[i], msgs[i] = programs.run(0, *args)
        per[i] = clock() - t
    stage_s.append(per)
    compute += per
    for stage in range(1, programs.n_stages):
        width = msgs[0].shape[-1]
        cell = bool(programs.stages[stage - 1].get("cell", False))
        size = payload_bytes(width, cell, dtype)
        msgs = [transmit(msgs[i], cell, dtype) for i in range(n)]  # what the air carries
        carried.append(np.concatenate(msgs, axis=0))
        air = carried[-1] if late is None else late.messages[stage - 1]  # late: d steps old
        if air.shape[1] != width:
            raise ValueError(
                f"late messages of round {stage - 1} are {air.shape[1]} wide, not {width}"
            )
        for i in range(n):
            sent[i] += size
        # the exchange: robot i's inbox holds its neighbours' messages of the last round, padded
        inboxes, masks = [], []
        for i in range(n):
            ids, _, mask = rows[i]
            got = np.ones(ids.size, dtype=bool) if heard is None else heard[i, stage - 1, ids]
            box = np.zeros((d, width), dtype=np.float32)
            for slot, j in enumerate(ids):
                if got[slot]:
                    box[slot] = air[j]
            received[i] += int(got.sum()) * size
            inboxes.append(box)
            masks.append(mask.copy())
            masks[i][: ids.size] &= got
        per = np.zeros(n)
        new_states, new_msgs = list(states), list(msgs)
        for i in order:
            s_row, mask = rows[i][1], masks[i]
            t = clock()
            new_states[i], new_msgs[i] = programs.run(stage, states[i], inboxes[i], s_row, mask)
            per[i] = clock() - t
        states, msgs = new_states, new_msgs
        stage_s.append(per)
        compute += per
    logits = np.concatenate(states, axis=0)
    actions = np.concatenate(msgs, axis=0).astype(np.int64).reshape(n)
    return TeamResult(
        actions, logits, compute, sent, received, programs.n_stages - 1, stage_s, carried
    )


def check(folder: str, team: str) -> int:
    """Run the team of ``team.npz`` (windows, pos, shift, actions) on the programs; 0 when equal."""
    data = np.load(team, allow_pickle=False)
    programs = Programs(folder)
    res = run_team(programs, data["windows"], data["pos"], data["shift"])
    want = data["actions"].astype(np.int64)
    same = int((res.actions == want).sum())
    n = want.size
    worst = max(res.compute_s) * 1e3 if n else math.nan
    print(
        f"robot check: {same}/{n} robots match the batched planner's actions; slowest robot {worst:.2f} ms (one cold run)"
    )
    return 0 if same == n else 1


if __name__ == "__main__":  # python robot.py check <programs folder> <team.npz>
    if len(sys.argv) != 4 or sys.argv[1] != "check":
        print("usage: python robot.py check <programs folder> <team.npz>", file=sys.stderr)
        sys.exit(2)
    sys.exit(check(sys.argv[2], sys.argv[3]))
