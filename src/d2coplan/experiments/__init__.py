"""Evaluation experiments and their registry: ``python -m d2coplan.evaluate experiment=<preset>``.

Each experiment is a module with a config dataclass (the schema of ``conf/evaluate/<name>.yaml``)
and ``run(config, output_dir) -> dict`` taking the typed :class:`~d2coplan.configs.Config`
(``config.evaluate`` is its dataclass); :data:`EXPERIMENTS` lists them. Presets in
``conf/experiment/`` only select an ``evaluate`` option and override values (Hydra's
"configuring experiments" pattern). Adding an experiment: a module, one registry entry, one YAML.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

from .closed_loop import ClosedLoopOptions
from .dmp import DMPExperimentOptions
from .generalization import GeneralizationOptions
from .report import ReportConfig
from .rollout import RolloutOptions
from .scaling import ScalingConfig

if TYPE_CHECKING:
    from ..configs import Config


class Experiment(NamedTuple):
    """A registry entry: the ``evaluate`` schema and the module whose ``run`` executes it."""

    config: type
    module: str


EXPERIMENTS: dict[str, Experiment] = {
    "scaling": Experiment(ScalingConfig, f"{__name__}.scaling"),
    "rollout": Experiment(RolloutOptions, f"{__name__}.rollout"),
    "generalization": Experiment(GeneralizationOptions, f"{__name__}.generalization"),
    "dmp": Experiment(DMPExperimentOptions, f"{__name__}.dmp"),
    "report": Experiment(ReportConfig, f"{__name__}.report"),
    "closed_loop": Experiment(ClosedLoopOptions, f"{__name__}.closed_loop"),
}
"""``evaluate.kind`` -> its entry (the ConfigStore schema is ``evaluate/<name>_schema``)."""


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
    module = importlib.import_module(entry.module)
    return module.run(config, Path(output_dir))


__all__ = ["EXPERIMENTS", "Experiment", "available", "run"]
