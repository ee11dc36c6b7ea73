"""Mappers (observations -> the planner's map) and their registry: ``mapper=<name>``.

Adding a mapper is a class with ``maps``/``belief`` (:class:`Mapper`), a config dataclass carrying
its ``_target_`` registered in :data:`MAPPERS`, and ``conf/mapper/<name>.yaml`` opting into its
schema (see ``examples/custom_mapper``).
"""

from .base import MappedPlanner, Mapper, compose
from .dmp import DMPMapper, DMPMapperConfig
from .oracle import OracleMapper, OracleMapperConfig

MAPPERS: dict[str, type] = {"oracle": OracleMapperConfig, "dmp": DMPMapperConfig}
"""``mapper=<name>`` -> its config dataclass (the ConfigStore schema ``<name>_schema``); a config
has ``build(world, dmp=None) -> Mapper``."""


def register(name: str, config: type) -> None:
    """Add a mapper config (a user's own, e.g. ``examples/custom_mapper``) to :data:`MAPPERS`."""
    if not callable(getattr(config, "build", None)):
        raise TypeError(
            f"{config.__name__} needs a build(world, dmp=None) method returning a Mapper"
        )
    MAPPERS[name] = config


def build(config: object, world, dmp=None) -> Mapper:
    """The mapper of a config object (``config.build(world, dmp)``)."""
    return config.build(world, dmp)  # type: ignore[attr-defined]


__all__ = [
    "MAPPERS",
    "DMPMapper",
    "DMPMapperConfig",
    "MappedPlanner",
    "Mapper",
    "OracleMapper",
    "OracleMapperConfig",
    "build",
    "compose",
    "register",
]
