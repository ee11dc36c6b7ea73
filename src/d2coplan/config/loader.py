"""The loader: the one place below the entry points that touches a ``DictConfig``.

The entry points compose a config with Hydra and hand it here; :func:`load` turns it into the
typed :class:`~d2coplan.configs.Config` (every group's dataclass, validated), which is what the
library takes. :func:`compose` composes configs from Python through Hydra's compose API and
:func:`compose_config` types the result; :func:`patched` applies a nested mapping (a report scale,
an experiment's per-regime overrides) to a typed object with Hydra's merge rules. Below this module
no code sees a ``DictConfig``.
"""

from __future__ import annotations

import dataclasses
import importlib
import re
import sys
from collections.abc import Mapping, Sequence
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ..mappers import MAPPERS
from ..paths import resolve_checkpoint
from ..pipeline import world_of
from ..planners import canonical_name, planner_file
from ..regimes import REGIMES
from ..world import WorldConfig
from .store import config_dir, register_configs, schemas
from .types import Config

PLUGIN_GROUPS = ("mapper", "regime")
"""Groups whose options may come from the user's own modules (``examples/custom_*``)."""


def import_plugins(cfg: DictConfig) -> None:
    """Import the user's module named by a ``mapper``/``regime`` option's ``_target_`` so that it can
    register itself (the config is the user's own; checkpoints never take this path).

    A target in the standard library (``this.Nothing``, ``os.system``) is refused before anything
    is imported, and one whose module lacks the named object after the import is refused too.
    """
    for group in PLUGIN_GROUPS:
        node = cfg.get(group)
        target = node.get("_target_") if isinstance(node, DictConfig) else None
        module, _, attr = str(target).rpartition(".") if target else ("", "", "")
        if not module or module.startswith("d2coplan."):
            continue
        top = module.partition(".")[0]
        if top in sys.stdlib_module_names or top in sys.builtin_module_names:
            raise ValueError(
                f"{group}._target_={target!r} names the standard library module {top!r}; allowed: "
                f"a {group} registered by the user's own module (examples/custom_{group})"
            )
        if module not in sys.modules:
            importlib.import_module(module)
        if not hasattr(sys.modules[module], attr):
            raise ValueError(f"{group}._target_={target!r}: module {module!r} has no {attr!r}")


def _check_plugin_targets(obj: Config) -> None:
    """Refuse a ``mapper``/``regime`` whose ``_target_`` is not the one its registered schema names
    (a changed ``_target_`` used to be imported and then ignored: the option ran by its name)."""
    for group in PLUGIN_GROUPS:
        node = getattr(obj, group)
        target = getattr(node, "_target_", None)
        if target is None or not dataclasses.is_dataclass(node):
            continue
        default = next((f.default for f in dataclasses.fields(node) if f.name == "_target_"), None)
        if isinstance(default, str) and default != "???" and target != default:
            raise ValueError(
                f"{group}._target_={target!r} is not what {group}={getattr(node, 'name', '?')} is "
                f"built from; allowed: {default!r} (choose a {group} by name, {group}=<option>; "
                f"a new one registers itself: examples/custom_{group})"
            )


def _typed_plugins(obj: Config) -> None:
    """Type the options of plugin groups that came as plain dicts (a user's schema-less YAML)."""

    for group, registry in (("mapper", MAPPERS), ("regime", REGIMES)):
        node = getattr(obj, group)
        if isinstance(node, dict):
            name = node.get("name")
            if name not in registry:
                known = sorted(registry)
                raise ValueError(f"{group}.name={name!r} is not registered; known: {known}")
            entry = registry[name]
            setattr(obj, group, typed(node, entry.config))


def check_known_keys(node: Any, where: str = "") -> None:
    """Raise ``ValueError`` naming every key of ``node`` (at any depth) that its schema lacks.

    Hydra's ``+key=value`` adds a key even to a typed node, and ``OmegaConf.to_object`` then sets
    it as a stray attribute that nothing reads: ``+train.epoch=3`` would be dropped silently.
    Nodes without a dataclass schema (plain dicts: free-form options, schema-less plugin
    options typed later by :func:`typed`) are not checked here.
    """
    if isinstance(node, ListConfig):
        if node._is_none() or node._is_missing():  # e.g. data.team_sizes: null
            return
        for i, item in enumerate(node._iter_ex(resolve=False)):
            check_known_keys(item, f"{where}[{i}]")
        return
    if not isinstance(node, DictConfig) or node._is_none() or node._is_missing():
        return
    schema = OmegaConf.get_type(node)
    known = None
    if dataclasses.is_dataclass(schema):
        known = {f.name for f in dataclasses.fields(schema)}
    for key in node:
        path = f"{where}.{key}" if where else str(key)
        if known is not None and key not in known:
            hint = ""
            if where == "planner.gnn.layer":  # e.g. +heads after _target_=...GATv2Conv
                hint = (
                    "; another class's arguments need an option whose schema has them "
                    "(planner/gnn/layer=gat has heads) or your own layer YAML"
                )
            raise ValueError(
                f"unknown config key {path}: {schema.__name__} has no field {key!r} "  # type: ignore[union-attr]
                f"(allowed: {sorted(known)}); check the spelling of +{path}=...{hint}"
            )
        check_known_keys(node._get_node(key), path)


def load(cfg: DictConfig) -> Config:
    """The typed config of a composed ``cfg`` (raises ``ValueError`` naming a value that cannot work,
    or a key that its schema lacks)."""
    import_plugins(cfg)
    check_known_keys(cfg)
    try:
        obj = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        raise ValueError(f"invalid config: {err}") from None
    if not isinstance(obj, Config):
        raise TypeError(
            f"expected the d2coplan config (conf/config.yaml), got {type(obj).__name__}"
        )
    _typed_plugins(obj)
    _check_plugin_targets(obj)
    return obj


def world_config(node: Any) -> WorldConfig:
    """:class:`WorldConfig` from a ``world`` node, dataclass or plain dict (unknown keys raise)."""
    if isinstance(node, DictConfig):
        node = OmegaConf.to_container(node, resolve=True)
    return world_of(node)


def check_group_overrides(overrides: Sequence[str]) -> None:
    """Raise ``ValueError`` for ``group=null`` on a config group (Hydra answers it with a bare
    ``ValueError`` traceback): the hint names the group's ``none`` option, or ``~group``."""
    for arg in overrides:
        key, sep, value = str(arg).partition("=")
        key = key.strip().split("@")[0].strip("/")
        if not sep or value.strip() != "null" or not key or key.startswith(("+", "~")):
            continue
        group = config_dir() / key
        if group.is_dir():
            hint = f"{key}=none" if (group / "none.yaml").is_file() else f"~{key} (drop the group)"
            raise ValueError(
                f"{arg}: a config group cannot be set to null from the command line; use {hint}"
            )


def exit_on_bad_overrides(argv: Sequence[str]) -> None:
    """For the entry points: :func:`check_group_overrides` on ``argv`` as a one-line error (exit 2)."""
    try:
        check_group_overrides(argv)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


def compose(overrides: Sequence[str] = (), config_name: str = "config") -> DictConfig:
    """Compose ``conf/<config_name>.yaml`` with ``overrides`` through Hydra's compose API.

    Inside a running Hydra app the global Hydra instance is reused; otherwise it is initialised
    on the config folder for this call.
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    register_configs()
    check_group_overrides(overrides)
    if GlobalHydra.instance().is_initialized():
        return hydra_compose(config_name, overrides=list(overrides))
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        return hydra_compose(config_name, overrides=list(overrides))


def check_planner(cfg: Config, learned: bool) -> None:
    """Refuse a planner that the command cannot use (``train`` needs the learned one)."""

    name = canonical_name(str(cfg.planner.name))
    if learned and name != "d2coplan":
        raise ValueError(
            f"planner={cfg.planner.name} is not learned: python -m d2coplan.train needs "
            "planner=d2coplan (python -m d2coplan.evaluate compares expert, dg and random)"
        )


def typed(node: Any, schema: type) -> Any:
    """``node`` merged onto ``schema`` and built as that dataclass (ill-typed or unknown keys raise)."""
    base = OmegaConf.structured(schema)
    if node is not None:
        if not isinstance(node, DictConfig):
            node = dataclasses.asdict(node) if dataclasses.is_dataclass(node) else dict(node)
        base = OmegaConf.merge(base, node)
    return OmegaConf.to_object(base)


def compose_config(overrides: Sequence[str] = ()) -> Config:
    """The typed :class:`Config` of ``conf/config.yaml`` composed with ``overrides`` (Hydra's compose
    API, then :func:`load`): how library code builds a derived config, e.g. a group's option."""
    return load(compose(overrides))


def compose_rl(overrides: Sequence[str] = ()) -> Any:
    """The typed :class:`~d2coplan.rl.config.RLConfig` of ``conf/rl.yaml`` composed with
    ``overrides`` (e.g. for a report part that fine-tunes a planner)."""
    cfg = compose(overrides, config_name="rl")
    check_known_keys(cfg)
    return OmegaConf.to_object(cfg)


_BARE = re.compile(r"[\w./\-+:@]+")


def override(key: str, value: Any) -> str:
    """A Hydra command-line override ``key=value`` (``None`` as ``null``; other strings quoted
    unless they are plain words or paths)."""
    if value is None:
        text = "null"
    elif isinstance(value, bool):
        text = str(value).lower()
    elif isinstance(value, str) and not _BARE.fullmatch(value):
        text = "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
    else:
        text = str(value)
    return f"{key}={text}"


def _schema_of_target(target: str) -> type | None:
    """The one ConfigStore schema whose ``_target_`` default is ``target`` (``None``: none or many)."""

    found = set()
    for cls in schemas().values():
        for f in dataclasses.fields(cls):
            if f.name == "_target_" and f.default == target:
                found.add(cls)
    return found.pop() if len(found) == 1 else None


def _retarget(obj: Any, patch: Mapping[str, Any]) -> Any:
    """``obj`` rebuilt as the schema of the ``_target_`` that ``patch`` names (its fields that the
    new schema has are kept), recursively; ``obj`` itself when the target does not change."""
    target = patch.get("_target_")
    if target is not None and target != getattr(obj, "_target_", target):
        cls = _schema_of_target(str(target))
        if cls is not None and cls is not type(obj):
            kept = {
                f.name: getattr(obj, f.name)
                for f in dataclasses.fields(cls)
                if f.init and f.name != "_target_" and hasattr(obj, f.name)
            }
            obj = cls(**kept)
    changes = {}
    for key, sub in patch.items():
        value = getattr(obj, key, None)
        if dataclasses.is_dataclass(value) and isinstance(sub, Mapping):
            new = _retarget(value, sub)
            if new is not value:
                changes[key] = new
    return dataclasses.replace(obj, **changes) if changes else obj


def _check_patch_keys(obj: Any, patch: Mapping[str, Any], where: str) -> None:
    """Raise ``ValueError`` naming every key of ``patch`` (at any depth) that ``obj`` lacks."""
    known = {f.name for f in dataclasses.fields(obj)}
    unknown = sorted(set(patch) - known)
    if unknown:
        raise ValueError(f"unknown {where or 'config'} key(s) {unknown}; allowed: {sorted(known)}")
    for key, sub in patch.items():
        value = getattr(obj, key)
        if dataclasses.is_dataclass(value) and isinstance(sub, Mapping):
            _check_patch_keys(value, sub, f"{where}.{key}" if where else key)


def patched(obj: Any, patch: Mapping[str, Any] | None, where: str = "") -> Any:
    """A copy of the config dataclass ``obj`` with the nested mapping ``patch`` merged in, as Hydra
    merges a YAML onto its schema: values are type-checked and converted, the dataclasses' own
    checks run again, a ``_target_`` of another registered schema switches to that schema, and an
    unknown key raises ``ValueError`` naming ``where.key`` (``where``: the dotted path of ``obj`` in
    the run's config, empty for the whole :class:`Config`). ``obj`` itself when ``patch`` is empty."""
    if not patch:
        return obj
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        raise TypeError(
            f"{where or 'config'}: expected a config dataclass, got {type(obj).__name__}"
        )
    obj = _retarget(obj, patch)
    _check_patch_keys(obj, patch, where)
    try:
        merged = OmegaConf.merge(OmegaConf.structured(obj), dict(patch))
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        raise ValueError(f"invalid {where or 'config'}: {err}") from None


def check_checkpoint(cfg: Config) -> None:
    """Refuse a ``planner.checkpoint`` that does not exist (instead of ignoring it)."""

    ckpt = getattr(cfg.planner, "checkpoint", None)
    if ckpt:
        path = resolve_checkpoint(ckpt)
        path = None if path is None else planner_file(path)
        if path is None or not path.is_file():
            raise FileNotFoundError(f"planner.checkpoint={ckpt} does not exist (resolved: {path})")


FIRST_CONFIG = "config.first.yaml"


def keep_first_config(output_dir: Any, resume: bool) -> Any:
    """Keep a copy of the run's first ``.hydra/config.yaml`` (Hydra rewrites it on every start)."""
    import shutil
    from pathlib import Path

    hydra_dir = Path(output_dir) / ".hydra"
    first = hydra_dir / FIRST_CONFIG
    if (hydra_dir / "config.yaml").is_file() and (not first.is_file() or not resume):
        shutil.copyfile(hydra_dir / "config.yaml", first)
    return first if first.is_file() else None


def restore_first_config(output_dir: Any, first: Any) -> None:
    """Put the run's original config back after a refused resume."""
    import shutil
    from pathlib import Path

    shutil.copyfile(first, Path(output_dir) / ".hydra" / "config.yaml")


def plain_config(cfg: Any) -> Any:
    """A composed config, or the ``.hydra/config.yaml`` file Hydra saved one to, as plain
    containers with the interpolations unresolved (what :mod:`d2coplan.run_config` compares)."""
    import os

    node = OmegaConf.load(cfg) if isinstance(cfg, str | os.PathLike) else cfg
    return OmegaConf.to_container(node, resolve=False) if isinstance(node, DictConfig) else node
