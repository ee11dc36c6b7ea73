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

from pathlib import Path

from hydra.core.config_store import ConfigStore

from ..deploy.config import ExportConfig
from ..mappers import MAPPERS
from ..nn.configs import EDGE_CONFIGS, ENCODER_CONFIGS, LAYER_CONFIGS
from ..paths import CONFIG_DIR
from ..planners import PLANNERS
from ..regimes import REGIMES
from ..rl.config import RLConfig
from ..training import TrainConfig
from ..world import WorldConfig
from .types import Config, DataConfig

_ADDED: dict[tuple[str | None, str], type] = {}
"""Schemas of the layers above this one (the experiments), added when they are imported."""


def config_dir() -> Path:
    """The config folder (``$D2COPLAN_CONFIG_DIR`` or the packaged ``d2coplan/conf``), checked."""
    if not (CONFIG_DIR / "config.yaml").is_file():
        raise FileNotFoundError(
            f"config folder {CONFIG_DIR} has no config.yaml: unset $D2COPLAN_CONFIG_DIR to use the "
            "packaged configs, or point it at a full copy of d2coplan/conf"
        )
    return CONFIG_DIR


def add_schemas(entries: dict[tuple[str | None, str], type]) -> None:
    """Add ``(group, schema name) -> dataclass`` entries of a layer above (the experiments' own)."""
    _ADDED.update(entries)


def schemas() -> dict[tuple[str | None, str], type]:
    """Every ``(group, schema name) -> dataclass`` stored in the ConfigStore (the experiments'
    schemas once :mod:`d2coplan.experiments` is imported, as :mod:`d2coplan.configs` does)."""
    out: dict[tuple[str | None, str], type] = {
        (None, "config_schema"): Config,
        ("world", "world_schema"): WorldConfig,
        ("data", "data_schema"): DataConfig,
        ("train", "train_schema"): TrainConfig,
        (None, "rl_schema"): RLConfig,
        (None, "export_schema"): ExportConfig,
    }
    out.update(PLANNERS.schemas("planner"))
    out.update(ENCODER_CONFIGS.schemas("planner/encoder"))
    out.update(LAYER_CONFIGS.schemas("planner/gnn/layer"))
    out.update(EDGE_CONFIGS.schemas("planner/gnn/edges"))
    out.update(MAPPERS.schemas("mapper"))
    out.update(REGIMES.schemas("regime"))
    out.update(_ADDED)
    return out


def register_configs() -> None:
    """Store every schema in Hydra's ConfigStore (idempotent; the entry points call it on import)."""
    cs = ConfigStore.instance()
    for (group, name), node in schemas().items():
        cs.store(group=group, name=name, node=node)


def schema_options() -> set[str]:
    """ConfigStore entry names that are schemas, not user-facing options."""
    return {name for _, name in schemas()}
