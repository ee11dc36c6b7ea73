"""Mappers (observations -> the planner's map) and their registry: ``mapper=<name>``.

Adding a mapper is a class with ``maps``/``belief`` (:class:`Mapper`), a config dataclass carrying
its ``_target_`` registered in :data:`MAPPERS`, and ``conf/mapper/<name>.yaml`` opting into its
schema (see ``examples/custom_mapper``).
"""

from ..registry import Entry, Registry
from .base import MappedPlanner, Mapper, compose
from .dmp import DMPMapper, DMPMapperConfig
from .oracle import OracleMapper, OracleMapperConfig

MAPPERS = Registry(
    "mapper",
    {
        "oracle": Entry(OracleMapperConfig, OracleMapperConfig.build, {"needs_regime": False}),
        "dmp": Entry(DMPMapperConfig, DMPMapperConfig.build, {"needs_regime": True}),
    },
)
"""``mapper=<name>`` -> its config dataclass (the ConfigStore schema ``<name>_schema``) and
``build(config, world, dmp=None) -> Mapper`` (the config's own ``build`` method); the flag
``needs_regime``: ``python -m d2coplan.train`` trains it under ``regime`` (the Oracle: the static
planner alone)."""


def register(name: str, config: type) -> None:
    """Add a mapper config (a user's own, e.g. ``examples/custom_mapper``) to :data:`MAPPERS`."""
    if not callable(getattr(config, "build", None)):
        raise TypeError(
            f"{config.__name__} needs a build(world, dmp=None) method returning a Mapper"
        )
    MAPPERS.register(name, config, config.build, needs_regime=True)


def build(config: object, world, dmp=None) -> Mapper:
    """The mapper of a config object, built by its registered entry (``config.name``)."""
    entry = MAPPERS.lookup(str(config.name))  # type: ignore[attr-defined]
    assert entry.build is not None
    return entry.build(config, world, dmp)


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
