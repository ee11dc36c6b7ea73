"""Write a trained planner as the programs one robot runs each decision (ONNX and ``torch.export``).

A Hydra app on its own primary config ``conf/export.yaml`` (typed by
:class:`~d2coplan.deploy.config.ExportConfig`)::

    python -m d2coplan.export planner.checkpoint=PATH [out=DIR] [max_neighbours=32]
        [formats=[torch,onnx]] [message_dtype=float32|float16|int8]

``out`` defaults to ``robot_programs/`` beside the checkpoint (for ``planner.checkpoint=pretrained``,
the shipped planner: ``robot_programs/`` in the launch directory, never inside the installed
package). Every value is checked before any work, and a failure (a value out of range, a part that
cannot be exported) is one line on stderr and exit status 2. See :mod:`d2coplan.deploy.programs` for what each program reads and writes, and
``<out>/manifest.json`` for the exported shapes.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from .configs import config_dir, register_configs
from .deploy.config import ExportConfig
from .deploy.writer import export_planner
from .nn.checkpoint import load_model
from .paths import PRETRAINED, resolve_checkpoint, resolve_path
from .planners import planner_file

register_configs()

#: what export refuses with one line (anything else is a bug and keeps its traceback)
EXPECTED = (ValueError, TypeError, FileNotFoundError, ImportError, NotADirectoryError)


def typed(cfg: DictConfig) -> ExportConfig:
    """The typed export config of a composed ``cfg`` (ranges checked by the dataclass)."""
    try:
        run = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        raise ValueError(f"invalid export config: {err}") from None
    if not isinstance(run, ExportConfig):
        raise TypeError(f"expected the export config (conf/export.yaml), got {type(run).__name__}")
    return run


def export(run: ExportConfig) -> Path:
    """Export the checkpoint of ``run``; returns the manifest's path."""

    ckpt = resolve_checkpoint(run.planner.checkpoint)
    assert ckpt is not None
    ckpt = planner_file(ckpt)
    if not ckpt.is_file():
        raise FileNotFoundError(f"planner.checkpoint={run.planner.checkpoint} does not exist")
    shipped = str(run.planner.checkpoint) == PRETRAINED  # never write into the installed package
    default = resolve_path("robot_programs") if shipped else ckpt.parent / "robot_programs"
    out = resolve_path(run.out) if run.out else default
    assert out is not None
    if out.exists() and not out.is_dir():
        raise ValueError(f"out={run.out} is a file; allowed: a folder (new or existing)")
    model, extra = load_model(ckpt, trusted_modules=run.planner.trusted_modules)
    meta = {
        "checkpoint": str(ckpt),
        "checkpoint_sha256": hashlib.sha256(ckpt.read_bytes()).hexdigest(),
    }
    if "world" in extra:
        meta["world"] = extra["world"]
    elif "world_config" in extra:  # written by older code
        meta["world"] = extra["world_config"]
    return export_planner(model, out, run.max_neighbours, run.formats, meta, run.message_dtype)


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="export")
def main(cfg: DictConfig) -> str:
    """Hydra entry point; returns the manifest's path."""
    try:
        path = export(typed(cfg))
    except EXPECTED as err:
        print(f"export failed: {err}", file=sys.stderr, flush=True)
        sys.exit(2)
    print(f"wrote {path}", flush=True)
    return str(path)


if __name__ == "__main__":
    main()
