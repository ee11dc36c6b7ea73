"""Deployment: a trained D2CoPlan as the programs each robot runs, and per-robot DG.

* :func:`robot_stages` cuts a network into per-robot stages split at the message rounds;
* :func:`export_planner` writes them as ONNX and ``torch.export`` files plus a manifest
  (``python -m d2coplan.export planner.checkpoint=PATH out=DIR``);
* :class:`RobotPrograms` runs one robot's stages, :func:`run_team` a team that shares only messages;
* :func:`robot_dg` is one robot's DG from the windows its neighbours send it.
"""

from .dg import dg_message_bytes, robot_dg, team_dg
from .programs import MAX_NEIGHBOURS, StageInfo, message_bytes, robot_stages
from .runtime import RobotPrograms, TeamResult, robot_inputs, run_scenes, run_team
from .writer import export_planner

__all__ = [
    "MAX_NEIGHBOURS",
    "RobotPrograms",
    "StageInfo",
    "TeamResult",
    "dg_message_bytes",
    "export_planner",
    "message_bytes",
    "robot_dg",
    "robot_inputs",
    "robot_stages",
    "run_scenes",
    "run_team",
    "team_dg",
]
