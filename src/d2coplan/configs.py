"""Typed schemas behind the Hydra config tree (``d2coplan/conf``), stored in the ConfigStore.

Every option of every group opts into its schema (``defaults: - <name>_schema``), so a misspelt
or ill-typed key in any group fails at composition with Hydra's own message. The schemas of
components live beside their classes (``nn.configs``, ``mappers``, ``regimes``, ``experiments``,
``training.TrainConfig``, ``world.WorldConfig``); :func:`register_configs` fills the ConfigStore
from the registries in one loop. The work is done in :mod:`d2coplan.config`; this module is its
public face and also loads the experiments, whose schemas join on import.

To add a component: write its class and a config dataclass carrying ``_target_``, add it to its
kind's registry, and give its YAML ``defaults: [<name>_schema, _self_]``.
"""

from __future__ import annotations

from . import experiments as _experiments  # noqa: F401  (their evaluate/report schemas join)
from .config.store import config_dir, register_configs, schema_options, schemas
from .config.types import Config, DataConfig, DataSchema
from .paths import resolve_path
from .training import LOGGERS
from .world import WorldConfig

WorldSchema = WorldConfig
"""Former name of the world schema: the world group is typed by :class:`WorldConfig` itself."""

__all__ = [
    "LOGGERS",
    "Config",
    "DataConfig",
    "DataSchema",
    "WorldSchema",
    "config_dir",
    "register_configs",
    "resolve_path",
    "schema_options",
    "schemas",
]
