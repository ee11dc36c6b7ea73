"""Evaluation experiments and their registry: ``python -m d2coplan.evaluate experiment=<preset>``.

Each experiment is a module with a config dataclass (the schema of ``conf/evaluate/<name>.yaml``)
and ``run(config, output_dir) -> dict`` taking the typed :class:`~d2coplan.configs.Config`
(``config.evaluate`` is its dataclass); :data:`EXPERIMENTS` lists them. Presets in
``conf/experiment/`` only select an ``evaluate`` option and override values (Hydra's
"configuring experiments" pattern). Adding an experiment: a module, one registry entry, one YAML.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..config.store import add_schemas
from ..registry import Entry, Registry
from . import closed_loop, dmp, generalization, report, rollout, scaling
from .report import ReportScaleConfig

if TYPE_CHECKING:
    from ..config.types import Config


Experiment = Entry
"""An experiment's registry entry: ``config`` (the ``evaluate`` schema) and ``build``
(``run(config, output_dir) -> dict``)."""

EXPERIMENTS = Registry(
    "experiment",
    {
        "scaling": Entry(scaling.ScalingConfig, scaling.run),
        "rollout": Entry(rollout.RolloutConfig, rollout.run),
        "generalization": Entry(generalization.GeneralizationConfig, generalization.run),
        "dmp": Entry(dmp.DMPExperimentConfig, dmp.run),
        "report": Entry(report.ReportConfig, report.run),
        "closed_loop": Entry(closed_loop.ClosedLoopConfig, closed_loop.run),
    },
)
"""``evaluate.kind`` -> its entry (the ConfigStore schema is ``evaluate/<name>_schema``)."""

add_schemas(EXPERIMENTS.schemas("evaluate"))
add_schemas({("report", "report_schema"): ReportScaleConfig})


def available() -> list[str]:
    """Names of the registered experiments."""
    return sorted(EXPERIMENTS)


def run(kind: str, config: Config, output_dir: str | Path) -> dict:
    """Run the experiment ``kind`` on the typed ``config`` into ``output_dir``."""
    if kind not in EXPERIMENTS:
        raise ValueError(f"unknown evaluate.kind={kind!r}; allowed: {available()}")
    entry = EXPERIMENTS[kind]
    if not isinstance(config.evaluate, entry.config):
        raise ValueError(
            f"evaluate.kind={kind} but the evaluate options are "
            f"{type(config.evaluate).__name__}, not {entry.config.__name__}: select them with "
            f"evaluate={kind} (or an experiment=<preset> that does)"
        )
    assert entry.build is not None
    return entry.build(config, Path(output_dir))


__all__ = ["EXPERIMENTS", "Experiment", "available", "run"]
