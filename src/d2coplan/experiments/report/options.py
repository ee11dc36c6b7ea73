"""The report's options: the scale (``conf/report/<scale>.yaml``) and ``conf/evaluate/report.yaml``,
and the typed configs of its parts.

A scale's ``world`` / ``planner`` / ``data`` / ``train`` dicts are applied to the run's typed
config with :func:`d2coplan.hydra_config.patched` (Hydra's merge rules, checked against each
schema); the options of the experiments a part runs are their group's option composed through
Hydra (:func:`group_option`) with the scale's dict applied the same way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ...config.loader import compose_config, patched
from ..generalization import GeneralizationConfig

if TYPE_CHECKING:
    from ...config.types import Config
    from ..generalization import GeneralizationConfig
    from ..scaling import ScalingConfig

PARTS = ("scaling", "table1", "table2", "dmp", "closed_loop")
COMPARE_KEYS = ("label", "planner", "data", "train", "parts")
"""``report.compare``: the second planner's name, its planner / data / train dicts (applied on top
of the scale's), and the parts it runs in (default: all the scale's parts), on the same scenes."""
REPORT_FILE = "REPORT.md"
FIGURES = "figures"


@dataclass
class ReportScaleConfig:
    """``conf/report/<scale>.yaml`` (package ``report``): how big every part runs."""

    scale: str = "cpu"  # name shown in the report
    note: str = ""  # one line on what this scale is for
    device: str | None = None  # replaces the run's device (null: keep it)
    world: dict = field(default_factory=dict)  # applied to the run's world for every part
    planner: dict = field(default_factory=dict)  # applied to the run's planner
    data: dict = field(default_factory=dict)  # applied to the run's data (training scenes)
    train: dict = field(default_factory=dict)  # applied to the run's train (schedule)
    train_n_robots: int = 20  # team size of the planner used by scaling, Table II and DMP
    scaling: dict = field(default_factory=dict)  # applied to conf/evaluate/scaling.yaml
    generalization: dict = field(default_factory=dict)  # trials, batch_size, seed, baselines
    table1: dict = field(default_factory=lambda: {"train": [10, 20, 30], "test": [10, 20, 30]})
    table2: dict = field(default_factory=lambda: {"train": 0.15, "test": [0.05, 0.15, 0.25, 0.5]})
    dmp: dict = field(default_factory=lambda: {"enabled": True, "evaluate": {}})
    closed_loop: dict = field(default_factory=dict)  # {rl: conf/rl.yaml dict, evaluate: ...}
    parts: list[str] = field(default_factory=lambda: list(PARTS))  # which parts run
    label: str = "D2CoPlan"  # name of the planner the scale's planner/data/train dicts describe
    compare: dict = field(default_factory=dict)  # a second planner beside it (COMPARE_KEYS)

    def __post_init__(self) -> None:
        bad = [p for p in self.parts if p not in PARTS]
        if bad:
            raise ValueError(f"report.parts has {bad}; allowed: {list(PARTS)}")
        if self.compare:
            extra = sorted(set(self.compare) - set(COMPARE_KEYS))
            if extra or not str(self.compare.get("label", "")).strip():
                raise ValueError(
                    f"report.compare needs a label and only keys {list(COMPARE_KEYS)}; got "
                    f"{sorted(self.compare)}"
                )
            bad = [p for p in self.compare.get("parts", PARTS) if p not in PARTS]
            if bad:
                raise ValueError(f"report.compare.parts has {bad}; allowed: {list(PARTS)}")


ScaleOptions = ReportScaleConfig
"""Former name of :class:`ReportScaleConfig`."""


@dataclass
class ReportConfig:
    """``conf/evaluate/report.yaml`` (the scale is the top-level ``report`` group)."""

    kind: str = "report"
    title: str = "D2CoPlan reproduction report"  # first line of REPORT.md
    docs_dir: str | None = None  # also copy REPORT.md + figures/ here (relative: launch dir)
    cache_dir: str | None = None  # checkpoint cache root (null: data.cache_dir)


def base_config(config: Config, scale: ReportScaleConfig) -> Config:
    """``config`` with the scale's world / planner / data / train applied, its device and
    ``train_n_robots``, no checkpoint and no ``evaluate`` options (each part sets its own)."""
    planner = patched(config.planner, scale.planner, "report.planner")
    data = patched(config.data, scale.data, "report.data")
    return dataclasses.replace(
        config,
        world=patched(config.world, scale.world, "report.world"),
        planner=dataclasses.replace(planner, checkpoint=None),
        data=dataclasses.replace(data, n_robots=int(scale.train_n_robots)),
        train=patched(config.train, scale.train, "report.train"),
        device=config.device if scale.device is None else scale.device,
        evaluate=None,
    )


def compare_config(config: Config, scale: ReportScaleConfig) -> Config | None:
    """The base config of ``report.compare`` (the scale's base with its dicts applied), or None."""
    if not scale.compare:
        return None
    base = base_config(config, scale)
    c = scale.compare
    return dataclasses.replace(
        base,
        planner=patched(base.planner, c.get("planner") or {}, "report.compare.planner"),
        data=patched(base.data, c.get("data") or {}, "report.compare.data"),
        train=patched(base.train, c.get("train") or {}, "report.compare.train"),
    )


def group_option(group: str, option: str) -> Any:
    """The typed option ``option`` of ``group`` (``conf/<group>/<option>.yaml``, composed by Hydra)."""
    return getattr(compose_config([f"{group}={option}"]), group)


def scaling_options(scale: ReportScaleConfig) -> ScalingConfig:
    """``conf/evaluate/scaling.yaml`` with the scale's ``scaling`` dict applied."""
    return patched(group_option("evaluate", "scaling"), scale.scaling, "report.scaling")


def generalization_options(
    scale: ReportScaleConfig, axis: str, test: list, cache_dir: str | None
) -> GeneralizationConfig:
    """Tables I/II options: the scale's ``generalization`` dict with ``axis``, ``test`` and the
    cache (unknown keys raise, naming them)."""

    patch = {**scale.generalization, "axis": axis, "test": list(test), "cache_dir": cache_dir}
    return patched(GeneralizationConfig(), patch, "report.generalization")
