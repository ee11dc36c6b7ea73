"""One registry type for every kind of component: planners, encoders, layers, edges, mappers,
regimes and experiments.

A :class:`Registry` maps a name (what ``<group>=<name>`` selects) to an :class:`Entry`: the config
dataclass (stored in Hydra's ConfigStore as ``<group>/<name>_schema``), what builds or runs the
component, and the kind's capability flags. :meth:`Registry.lookup` is the one lookup: it resolves
former names and refuses an unknown name with the names that are registered.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Entry:
    """A registered component: its config dataclass, its builder, and the kind's flags."""

    config: type | None  # the schema of conf/<group>/<name>.yaml (None: no options)
    build: Callable[..., Any] | None  # builds (or runs) what the name stands for
    flags: Mapping[str, Any] = field(default_factory=dict)  # e.g. uses_pretrained_planner

    def __getattr__(self, name: str) -> Any:
        flags = object.__getattribute__(self, "flags")
        if name in flags:
            return flags[name]
        raise AttributeError(f"{type(self).__name__} has no attribute or flag {name!r}")


class Registry(Mapping[str, Entry]):
    """``name -> Entry`` of one kind (``registry[name]`` as a mapping; :meth:`lookup` checks)."""

    def __init__(
        self,
        kind: str,
        entries: Mapping[str, Entry] | None = None,
        aliases: Mapping[str, str] | None = None,
    ) -> None:
        self.kind = kind
        self._entries: dict[str, Entry] = dict(entries or {})
        self.aliases: dict[str, str] = dict(aliases or {})

    def __getitem__(self, name: str) -> Entry:
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {sorted(self._entries)})"

    def canonical(self, name: str) -> str:
        """The registered name of ``name`` (a former name resolved with a deprecation warning);
        ``ValueError`` naming the allowed names when it is unknown."""
        if name in self.aliases:
            new = self.aliases[name]
            warnings.warn(
                f"{self.kind} name {name!r} is an alias of {new!r}", DeprecationWarning, 3
            )
            return new
        if name not in self._entries:
            raise ValueError(f"unknown {self.kind} {name!r}; allowed: {sorted(self._entries)}")
        return name

    def lookup(self, name: str) -> Entry:
        """The entry of ``name`` (former names resolved; an unknown one raises ``ValueError``)."""
        return self._entries[self.canonical(name)]

    def register(
        self,
        name: str,
        config: type | None = None,
        build: Callable[..., Any] | None = None,
        **flags: Any,
    ) -> Entry:
        """Add (or replace) ``name``: a user's own component, e.g. from ``examples/custom_*``."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"a {self.kind} needs a non-empty name, got {name!r}")
        entry = Entry(config, build, dict(flags))
        self._entries[name] = entry
        return entry

    def unregister(self, name: str) -> None:
        """Drop ``name`` (no error when it is not registered)."""
        self._entries.pop(name, None)

    def schemas(self, group: str) -> dict[tuple[str, str], type]:
        """``(group, "<name>_schema") -> config`` of every entry with a config (ConfigStore)."""
        return {(group, f"{k}_schema"): e.config for k, e in self._entries.items() if e.config}
