"""The report's options: the scale (``conf/report/<scale>.yaml``) and ``conf/evaluate/report.yaml``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import DictConfig, OmegaConf

from ...hydra_config import check_keys, compose, plain_dict

PARTS = ("scaling", "table1", "table2", "dmp")
REPORT_FILE = "REPORT.md"
FIGURES = "figures"


@dataclass
class ScaleOptions:
    """``conf/report/<scale>.yaml`` (package ``report``): how big every part runs."""

    scale: str = "cpu"  # name shown in the report
    note: str = ""  # one line on what this scale is for
    device: str | None = None  # overrides cfg.device (null: keep it)
    world: dict = field(default_factory=dict)  # merged onto cfg.world for every part
    planner: dict = field(default_factory=dict)  # merged onto cfg.planner
    data: dict = field(default_factory=dict)  # merged onto cfg.data (training scenes)
    train: dict = field(default_factory=dict)  # merged onto cfg.train (training schedule)
    train_n_robots: int = 20  # team size of the planner used by scaling, Table II and DMP
    scaling: dict = field(default_factory=dict)  # merged onto conf/evaluate/scaling.yaml
    generalization: dict = field(default_factory=dict)  # trials, batch_size, seed, baselines
    table1: dict = field(default_factory=lambda: {"train": [10, 20, 30], "test": [10, 20, 30]})
    table2: dict = field(default_factory=lambda: {"train": 0.15, "test": [0.05, 0.15, 0.25, 0.5]})
    dmp: dict = field(default_factory=lambda: {"enabled": True, "evaluate": {}})
    parts: list[str] = field(default_factory=lambda: list(PARTS))  # which parts run

    def __post_init__(self) -> None:
        bad = [p for p in self.parts if p not in PARTS]
        if bad:
            raise ValueError(f"report.parts has {bad}; allowed: {list(PARTS)}")


@dataclass
class ReportOptions:
    """``evaluate`` node of ``conf/experiment/report.yaml``."""

    kind: str = "report"
    report: ScaleOptions = field(default_factory=ScaleOptions)
    title: str = "D2CoPlan reproduction report"
    docs_dir: str | None = None  # also copy REPORT.md + figures/ here (relative: launch dir)
    cache_dir: str | None = None  # checkpoint cache root (null: data.cache_dir)


@dataclass
class ReportConfig:
    """``conf/evaluate/report.yaml`` (the scale is the top-level ``report`` group)."""

    kind: str = "report"
    title: str = "D2CoPlan reproduction report"  # first line of REPORT.md
    docs_dir: str | None = None  # also copy REPORT.md + figures/ here (relative: launch dir)
    cache_dir: str | None = None  # checkpoint cache root (null: data.cache_dir)


def options(node: Any, report: Any = None) -> ReportOptions:
    """:class:`ReportOptions` from the ``evaluate`` node and the top-level ``report`` scale node
    (unknown keys raise, naming them)."""
    d = plain_dict(node)
    check_keys(d, ReportOptions, "evaluate")
    scale = dict(d.pop("report", None) or {})
    if report is not None:
        scale = plain_dict(report)
    check_keys(scale, ScaleOptions, "report")
    return ReportOptions(report=ScaleOptions(**scale), **d)


def _copy(cfg: Any) -> DictConfig:
    node = cfg if isinstance(cfg, DictConfig) else OmegaConf.create(cfg)
    out = OmegaConf.create(OmegaConf.to_container(node, resolve=True))
    OmegaConf.set_struct(out, False)
    return out


def base_config(cfg: DictConfig, scale: ScaleOptions) -> DictConfig:
    """``cfg`` with the scale's world / planner / data / train merged in (no checkpoint)."""
    base = _copy(cfg)
    for key in ("world", "planner", "data", "train"):
        base[key] = OmegaConf.merge(base[key], getattr(scale, key))
    base.planner.checkpoint = None
    if scale.device is not None:
        base.device = scale.device
    base.data.n_robots = int(scale.train_n_robots)
    base.evaluate = {}
    return base


def _group_node(group: str, option: str) -> dict:
    """Option ``option`` of ``group`` as composed by Hydra (interpolations left unresolved)."""
    composed = compose([f"{group}={option}"])
    return OmegaConf.to_container(composed[group], resolve=False)  # type: ignore[return-value]
