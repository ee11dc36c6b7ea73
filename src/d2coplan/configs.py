"""Typed schemas behind the Hydra config tree (``conf/``), registered in the ConfigStore.

``conf/config.yaml`` starts from :class:`Config` (``d2coplan_schema``), which types the ``world``,
``planner``, ``data`` and ``train`` groups, so a misspelt key or a value of the wrong type fails at
composition with the key's full name (the group YAMLs stay schema-free, so other primary configs such
as ``conf/generate.yaml`` can reuse them). Groups whose options have different shapes (``mapper``,
``regime``, ``evaluate``) are open at the top level; each of their options names its own schema in
its defaults list (``evaluate/scaling.yaml`` -> ``scaling_schema``).

Everything here can also be built without Hydra: :func:`world_config` turns a ``world`` node (or a
plain dict) into a :class:`~d2coplan.world.WorldConfig`, :func:`train_options` a ``train`` node
into :class:`~d2coplan.training.TrainOptions`, and :func:`d2coplan_kwargs` a ``planner`` node into
keyword arguments of :class:`~d2coplan.nn.D2CoPlan`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from .paths import CONFIG_DIR

PLANNERS = ("gnn", "expert", "dg", "random")
"""Planner names the entry points understand (``planner=<name>``)."""

LOGGERS = ("csv", "tensorboard", "wandb", "none")


def config_dir() -> Path:
    """The ``conf/`` folder; raises a clear error when the package is not an editable install."""
    if not (CONFIG_DIR / "config.yaml").is_file():
        raise FileNotFoundError(
            f"config folder {CONFIG_DIR} not found: install d2coplan editable from the repository "
            "(pip install -e .) so that conf/ sits beside src/, or set $D2COPLAN_CONFIG_DIR"
        )
    return CONFIG_DIR


# ---------------------------------------------------------------------------------------------
# schemas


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
class EncoderSchema:
    kind: str = "crop"  # "crop" (egocentric crop + pos) or "full" (paper: CNN over the G x G map)
    channels: list[int] = field(default_factory=lambda: [4, 8, 16])
    kernel_size: int = 3
    dropout: float = 0.2


@dataclass
class GNNSchema:
    features: list[int] = field(default_factory=lambda: [512, 128])
    k_hops: int = 1
    # a Hydra partial: layer(in_channels, out_channels, **kw); keys depend on the layer class
    layer: dict[str, Any] = field(
        default_factory=lambda: {"_target_": "d2coplan.nn.GraphFilter", "_partial_": True}
    )


@dataclass
class HeadSchema:
    hidden: list[int] = field(default_factory=list)


@dataclass
class PlannerSchema:
    """One schema for every planner option; the classical planners only read ``name``."""

    name: str = MISSING
    checkpoint: str | None = None
    encoder: EncoderSchema = field(default_factory=EncoderSchema)
    gnn: GNNSchema = field(default_factory=GNNSchema)
    head: HeadSchema = field(default_factory=HeadSchema)
    dropout: float = 0.2


@dataclass
class DataSchema:
    n_scenes: int = MISSING
    n_robots: int = 20
    seed: int = 0
    cache_dir: str | None = None
    chunk: int = 2000


@dataclass
class TrainSchema:
    epochs: int = MISSING
    batch_size: int = 64
    lr: float = 5e-3
    weight_decay: float = 1e-5
    lr_min: float = 1e-6
    resume: bool = False
    logger: str = "csv"
    progress: bool = True
    eval_trials: int | None = None
    eval_batch_size: int = 256
    threads: int | None = None


@dataclass
class ScalingSchema:
    """``evaluate/scaling.yaml``: the paper's Fig. 4 and Fig. 5."""

    kind: str = "scaling"
    n_robots: list[int] = field(default_factory=lambda: [4, 6, 8, 10, 20, 30, 40, 50])
    trials: int = 20
    timing_trials: int = 5
    planners: list[str] = field(
        default_factory=lambda: ["expert", "dg", "random", "d2coplan", "expert_loop"]
    )
    batch_size: int = 100
    seed: int = 1234
    train_if_missing: bool = True


@dataclass
class Config:
    """The top-level config (``conf/config.yaml``)."""

    world: WorldSchema = MISSING
    planner: PlannerSchema = MISSING
    mapper: Any = MISSING
    regime: Any = MISSING
    data: DataSchema = MISSING
    train: TrainSchema = MISSING
    evaluate: Any = MISSING
    report: Any = None  # scale of experiment=report (conf/report): cpu | paper | tiny
    seed: int = 0
    device: str = "cpu"


def register_configs() -> None:
    """Store the schemas in Hydra's ConfigStore (idempotent; the entry points call it on import)."""
    cs = ConfigStore.instance()
    cs.store(name="d2coplan_schema", node=Config)
    cs.store(group="evaluate", name="scaling_schema", node=ScalingSchema)


SCHEMA_OPTIONS = {"scaling_schema"}
"""ConfigStore entries that are schemas, not user-facing options."""


# ---------------------------------------------------------------------------------------------
# building objects from config nodes (with or without Hydra)


def plain_dict(node: Any) -> dict:
    """A config node (DictConfig, mapping or None) as a plain, resolved ``dict``."""
    if node is None:
        return {}
    if isinstance(node, DictConfig):
        return OmegaConf.to_container(node, resolve=True)  # type: ignore[return-value]
    return dict(node)


def check_keys(d: dict, cls: type, where: str) -> None:
    """Raise ``ValueError`` naming ``where.key`` for every key of ``d`` that dataclass ``cls`` lacks."""
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(
            f"unknown key(s) {[f'{where}.{k}' for k in unknown]}; allowed: {sorted(known)}"
        )


def world_config(node: Any):
    """:class:`~d2coplan.world.WorldConfig` from a ``world`` node or plain dict (unknown keys raise)."""
    from .world import WorldConfig

    return WorldConfig.from_dict(plain_dict(node))


def check_planner_name(name: str) -> None:
    """Raise ``ValueError`` listing the allowed planners unless ``name`` is one of them."""
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; allowed planners: {list(PLANNERS)}")


def d2coplan_kwargs(planner: Any, world: Any) -> dict[str, Any]:
    """Keyword arguments of :class:`~d2coplan.nn.D2CoPlan` from a ``planner`` node (``name: gnn``).

    The ``gnn.layer`` node is instantiated with :func:`hydra.utils.instantiate` (it is a partial).
    """
    from hydra.utils import instantiate

    p = planner if isinstance(planner, DictConfig) else OmegaConf.create(plain_dict(planner))
    w = world if hasattr(world, "grid") else world_config(world)
    layer = instantiate(p.gnn.layer) if p.gnn.get("layer") is not None else None
    return {
        "grid": int(w.grid),
        "in_channels": 1,
        "n_actions": 5,
        "encoder": str(p.encoder.kind),
        "encoder_channels": tuple(int(c) for c in p.encoder.channels),
        "kernel_size": int(p.encoder.kernel_size),
        "encoder_dropout": float(p.encoder.dropout),
        "gnn_features": tuple(int(f) for f in p.gnn.features),
        "k_hops": int(p.gnn.k_hops),
        "layer": layer,
        "head_hidden": tuple(int(h) for h in p.head.hidden),
        "dropout": float(p.dropout),
        "step": int(w.step),
        "sensing_range": int(w.sensing_range),
    }


def train_options(train: Any, seed: int = 0):
    """:class:`~d2coplan.training.TrainOptions` from a ``train`` node or plain dict."""
    from .training import TrainOptions

    t = plain_dict(train)
    known = set(TrainOptions.__dataclass_fields__)
    return TrainOptions(**{k: v for k, v in t.items() if k in known}, seed=int(seed))


def resolve_path(path: str | None) -> Path | None:
    """Absolute path of ``path``, relative to the launch directory (never Hydra's run dir)."""
    if path is None:
        return None
    try:
        from hydra.utils import to_absolute_path

        return Path(to_absolute_path(str(path)))
    except ValueError:  # Hydra not initialised: relative to the process cwd
        return Path(path).resolve()
