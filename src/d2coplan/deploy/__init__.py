"""Deployment: a trained D2CoPlan as the programs each robot runs, and per-robot DG.

* :func:`robot_stages` cuts a network into per-robot stages split at the message rounds;
* :func:`export_planner` writes them as ONNX and ``torch.export`` files plus a manifest
  (``python -m d2coplan.export planner.checkpoint=PATH out=DIR``);
* :mod:`d2coplan.deploy.robot` is what a robot runs (numpy + onnxruntime only, no torch): load a
  manifest, run its stages, exchange messages; the export copies it beside the programs;
* :class:`RobotPrograms` runs one robot's stages (onnx or torch backend), :func:`run_team` a team
  that shares only messages;
* :func:`robot_dg` is one robot's DG (numpy) from the windows its neighbours send it.

Names are imported on first use, so that ``import d2coplan.deploy.robot`` pulls in no torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "MAX_NEIGHBOURS": "config",
    "ExportConfig": "config",
    "dg_message_bytes": "dg",
    "robot_dg": "dg",
    "team_dg": "dg",
    "StageInfo": "programs",
    "message_bytes": "programs",
    "robot_stages": "programs",
    "RobotPrograms": "runtime",
    "TeamResult": "robot",
    "robot_inputs": "runtime",
    "run_scenes": "runtime",
    "run_team": "robot",
    "load_manifest": "robot",
    "ManifestError": "robot",
    "export_planner": "writer",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
