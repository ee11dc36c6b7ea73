"""Run exported per-robot programs with either backend, and on the library's scenes.

:class:`RobotPrograms` loads a folder written by :func:`~d2coplan.deploy.export_planner` (or its
``manifest.json``) with one backend: ``onnx`` (onnxruntime, one thread: what a robot runs, see
:mod:`d2coplan.deploy.robot`) or ``torch`` (the ``torch.export`` programs). Loading never runs code:
the manifest is validated field by field, every file's SHA-256 is checked, and a ``.pt2`` is opened
as a zip and refused unless every weight and constant is a raw tensor (``use_pickle: false``) and
every pickle it holds (its sample inputs) passes torch's ``weights_only`` unpickler; only then is
``torch.export.load`` called. :func:`robot_inputs` and :func:`run_scenes` feed it the library's
scenes; :func:`~d2coplan.deploy.robot.run_team` is the team of robots that share only messages.
"""

from __future__ import annotations

import io
import json
import os
import re
import zipfile
from pathlib import Path

import numpy as np
import torch

from ..world import Scenes, WorldConfig, shift_operator
from ..world.windows import local_windows
from .robot import Programs, TeamResult, neighbour_rows, run_team

__all__ = [
    "BACKENDS",
    "RobotPrograms",
    "TeamResult",
    "neighbour_rows",
    "robot_inputs",
    "run_scenes",
    "run_team",
]

BACKENDS = ("torch", "onnx")
#: members of a torch 2.x ``.pt2`` archive (under its one root folder) that hold no code
_PT2_MEMBER = re.compile(
    r"(archive_format|archive_version|byteorder|\.data/version|\.data/serialization_id|"
    r"models/model\.json|data/sample_inputs/model\.pt|"
    r"data/weights/(model_weights_config\.json|weight_\d+)|"
    r"data/constants/(model_constants_config\.json|tensor_\d+))"
)


class UnsafeProgramError(ValueError):
    """A ``.pt2`` that would need unpickling arbitrary objects to load."""


def check_pt2(path: Path) -> None:
    """Refuse a ``.pt2`` whose loading could run code (before ``torch.export.load`` touches it)."""
    try:
        zf = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise UnsafeProgramError(f"{path} is not a torch.export archive (not a zip)") from None
    with zf:
        names = zf.namelist()
        roots = {n.split("/", 1)[0] for n in names}
        if len(roots) != 1:
            raise UnsafeProgramError(
                f"{path}: a .pt2 archive has one root folder, found {sorted(roots)}"
            )
        root = roots.pop()
        for n in names:
            rel = n[len(root) + 1 :]
            if not _PT2_MEMBER.fullmatch(rel):
                raise UnsafeProgramError(
                    f"{path}: member {n!r} is not part of a plain .pt2 program"
                )
        for rel in (
            "data/weights/model_weights_config.json",
            "data/constants/model_constants_config.json",
        ):
            member = f"{root}/{rel}"
            if member not in names:
                continue
            try:
                config = json.loads(zf.read(member)).get("config", {})
            except (ValueError, AttributeError):
                raise UnsafeProgramError(f"{path}: {rel} is not valid JSON") from None
            for key, meta in config.items():
                if not isinstance(meta, dict) or meta.get("use_pickle") is not False:
                    raise UnsafeProgramError(
                        f"{path}: {rel} entry {key!r} is a pickled payload; the torch backend "
                        "loads raw tensors only"
                    )
                if not re.fullmatch(r"(weight|tensor)_\d+", str(meta.get("path_name", ""))):
                    raise UnsafeProgramError(
                        f"{path}: {rel} entry {key!r} is not a raw tensor file"
                    )
        sample = f"{root}/data/sample_inputs/model.pt"
        if sample in names:
            try:
                torch.load(io.BytesIO(zf.read(sample)), weights_only=True)
            except Exception:
                raise UnsafeProgramError(
                    f"{path}: its sample inputs are not plain tensors (refused by weights_only)"
                ) from None


class RobotPrograms(Programs):
    """One robot's exported stages: ``run(stage, *arrays) -> (state | logits, message | action)``.

    ``folder`` is the programs folder or its ``manifest.json``; ``backend`` ``onnx`` or ``torch``.
    """

    def __init__(
        self,
        folder: str | os.PathLike,
        backend: str = "onnx",
        threads: int = 1,
        checkpoint: str | os.PathLike | None = None,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend={backend!r} is unknown; allowed: {BACKENDS}")
        self.backend = backend
        super().__init__(folder, threads, checkpoint)

    def _load(self, files: list[Path], threads: int) -> None:
        if self.backend == "onnx":
            super()._load(files, threads)
            return
        for f in files:
            check_pt2(f)
        self._programs = [torch.export.load(str(f)).module() for f in files]

    def _run(self, stage: int, arrays: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        if self.backend == "onnx":
            return super()._run(stage, arrays)
        with torch.inference_mode():
            outs = self._programs[stage](*(torch.from_numpy(np.asarray(a)) for a in arrays))
        return tuple(o.numpy() for o in outs)


def robot_inputs(config: WorldConfig, scene: Scenes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One scene's robot inputs: windows float32 ``[N, 1, W, W]``, cells ``[N, 2]``, S ``[N, N]``."""
    if scene.batch_size[0] != 1:
        raise ValueError(f"robot_inputs takes one scene, got a batch of {scene.batch_size[0]}")
    win = local_windows(config, scene.robots, scene.targets)[0, :, None].float()
    pos = scene.robots[0].float()
    shift = shift_operator(config, scene.robots)[0]
    return win.numpy(), pos.numpy(), shift.numpy()


def run_scenes(
    programs: Programs, config: WorldConfig, scenes: Scenes
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-robot programs on every scene: actions long ``[B, N]`` and logits ``[B, N, A]``."""
    acts, logits = [], []
    for b in range(scenes.batch_size[0]):
        res = run_team(programs, *robot_inputs(config, scenes[b : b + 1]))
        acts.append(torch.from_numpy(res.actions))
        logits.append(torch.from_numpy(res.logits))
    return torch.stack(acts), torch.stack(logits)
