"""The loader: the one place below the entry points that touches a ``DictConfig``.

The entry points compose a config with Hydra and hand it here; :func:`load` turns it into the
typed :class:`~d2coplan.configs.Config` (every group's dataclass, validated), which is what the
library takes. :func:`compose` composes configs from Python through Hydra's compose API and
:func:`compose_config` types the result; :func:`patched` applies a nested mapping (a report scale,
an experiment's per-regime overrides) to a typed object with Hydra's merge rules. Below this module
no code sees a ``DictConfig``. The work is done in :mod:`d2coplan.config.loader`; this module is
its public face and loads every schema first (:mod:`d2coplan.configs`).
"""

from __future__ import annotations

from . import configs as _configs  # noqa: F401  (every schema, the experiments' included)
from .config.loader import (
    FIRST_CONFIG,
    PLUGIN_GROUPS,
    check_checkpoint,
    check_group_overrides,
    check_known_keys,
    check_planner,
    compose,
    compose_config,
    compose_rl,
    exit_on_bad_overrides,
    import_plugins,
    keep_first_config,
    load,
    override,
    patched,
    plain_config,
    restore_first_config,
    typed,
    world_config,
)

__all__ = [
    "FIRST_CONFIG",
    "PLUGIN_GROUPS",
    "check_checkpoint",
    "check_group_overrides",
    "check_known_keys",
    "check_planner",
    "compose",
    "compose_config",
    "compose_rl",
    "exit_on_bad_overrides",
    "import_plugins",
    "keep_first_config",
    "load",
    "override",
    "patched",
    "plain_config",
    "restore_first_config",
    "typed",
    "world_config",
]
