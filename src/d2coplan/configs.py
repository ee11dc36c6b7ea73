"""Typed schemas behind the Hydra config tree (``d2coplan/conf``), stored in the ConfigStore.

Every option of every group opts into its schema (``defaults: - <name>_schema``), so a misspelt
or ill-typed key in any group fails at composition with Hydra's own message. The schemas of
components live beside their classes (``nn.configs``, ``mappers``, ``regimes``, ``experiments``,
``training.TrainConfig``); :func:`register_configs` fills the ConfigStore from the registries in
one loop. Values that are well-typed but cannot work (``train.lr=inf``) are refused by the
dataclasses' own checks when the loader (:mod:`d2coplan.hydra_config`) builds the typed objects.

To add a component: write its class and a config dataclass carrying ``_target_``, add it to its
kind's registry, and give its YAML ``defaults: [<name>_schema, _self_]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from .nn.configs import EDGE_CONFIGS, ENCODER_CONFIGS, LAYER_CONFIGS
from .paths import CONFIG_DIR
from .paths import resolve_path as resolve_path
from .planners.base import PLANNER_SCHEMAS
from .training import LOGGERS as LOGGERS
from .training import TrainConfig


def config_dir() -> Path:
    """The config folder (``$D2COPLAN_CONFIG_DIR`` or the packaged ``d2coplan/conf``), checked."""
    if not (CONFIG_DIR / "config.yaml").is_file():
        raise FileNotFoundError(
            f"config folder {CONFIG_DIR} has no config.yaml: unset $D2COPLAN_CONFIG_DIR to use the "
            "packaged configs, or point it at a full copy of d2coplan/conf"
        )
    return CONFIG_DIR


@dataclass
class WorldSchema:
    """:class:`~d2coplan.world.WorldConfig` fields (SPEC "The world")."""

    grid: int = 100
    sensing_range: int = 6
    step: int = 20
    comm_range: float = 20.0
    density: float = 0.15
    min_components: int = 10
    max_components: int = 30
    sigmas: list[float] = field(default_factory=lambda: [20.0, 30.0, 40.0, 50.0])
    flip_prob: float = 0.5
    graph_shift: str = "spectral"
    moving: bool = False
    max_speed: int = 2
    shared_velocity: bool = False
    history: int = 3


@dataclass
class DataSchema:
    """The Expert-labelled static dataset (``conf/data``)."""

    n_scenes: int = MISSING
    n_robots: int = 20
    seed: int = 0
    cache_dir: str | None = None
    chunk: int = 2000
    fresh_per_epoch: int | None = None  # train on this many new labelled scenes each epoch

    def __post_init__(self) -> None:
        if self.fresh_per_epoch is not None and self.fresh_per_epoch < 1:
            raise ValueError(
                f"data.fresh_per_epoch={self.fresh_per_epoch} is out of range; allowed: >= 1 or null"
            )
        for name, low in (("n_scenes", 5), ("n_robots", 1), ("chunk", 1)):
            v = getattr(self, name)
            if v < low:
                hint = " (60/20/20 splits need 5)" if name == "n_scenes" else ""
                raise ValueError(f"data.{name}={v} is out of range; allowed: >= {low}{hint}")


@dataclass
class Config:
    """The top-level config (``conf/config.yaml``); groups whose options differ in shape are ``Any``
    here and typed by their option's own schema."""

    world: WorldSchema = MISSING
    planner: Any = MISSING
    mapper: Any = MISSING
    regime: Any = MISSING
    data: DataSchema = MISSING
    train: TrainConfig = MISSING
    evaluate: Any = MISSING
    report: Any = None  # scale of experiment=report (conf/report): cpu | paper | tiny
    seed: int = 0
    device: str = "cpu"


def schemas() -> dict[tuple[str | None, str], type]:
    """Every ``(group, schema name) -> dataclass`` stored in the ConfigStore."""
    from .deploy.config import ExportConfig
    from .experiments import EXPERIMENTS
    from .experiments.report import ScaleOptions
    from .mappers import MAPPERS
    from .regimes import REGIMES
    from .rl.config import RLConfig

    out: dict[tuple[str | None, str], type] = {
        (None, "config_schema"): Config,
        ("world", "world_schema"): WorldSchema,
        ("data", "data_schema"): DataSchema,
        ("train", "train_schema"): TrainConfig,
        ("report", "report_schema"): ScaleOptions,
        (None, "rl_schema"): RLConfig,
        (None, "export_schema"): ExportConfig,
    }
    out.update({("planner", f"{k}_schema"): v for k, v in PLANNER_SCHEMAS.items()})
    out.update({("planner/encoder", f"{k}_schema"): v for k, v in ENCODER_CONFIGS.items()})
    out.update({("planner/gnn/layer", f"{k}_schema"): v for k, v in LAYER_CONFIGS.items()})
    out.update({("planner/gnn/edges", f"{k}_schema"): v for k, v in EDGE_CONFIGS.items()})
    out.update({("mapper", f"{k}_schema"): v for k, v in MAPPERS.items()})
    out.update({("regime", f"{k}_schema"): v.config for k, v in REGIMES.items()})
    out.update({("evaluate", f"{k}_schema"): v.config for k, v in EXPERIMENTS.items()})
    return out


def register_configs() -> None:
    """Store every schema in Hydra's ConfigStore (idempotent; the entry points call it on import)."""
    cs = ConfigStore.instance()
    for (group, name), node in schemas().items():
        cs.store(group=group, name=name, node=node)


def schema_options() -> set[str]:
    """ConfigStore entry names that are schemas, not user-facing options."""
    return {name for _, name in schemas()}
