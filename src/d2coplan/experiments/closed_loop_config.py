"""The options of ``experiment=closed_loop`` (``conf/evaluate/closed_loop.yaml``): the planners,
the settings (a cross product of team sizes x moving x covered_once x steps, then explicit
settings such as the covered_once ones with headroom) and the comparison, each checked."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

PLANNERS = ("random", "dg", "expert", "imitation", "rl", "dmp_dg")
"""``dmp_dg``: DG on the belief of ``evaluate.dmp_checkpoint``'s DMP (moving settings); it runs with
the DMP chain (``imitation`` behind the DMP) without being listed."""
SETTING_KEYS = ("n_robots", "steps", "moving", "covered_once")


@dataclass
class ClosedLoopSetting:
    """One explicit setting of ``evaluate.settings`` (checked by :class:`ClosedLoopConfig`)."""

    n_robots: int = 20  # robots per episode
    steps: int = 20  # episode length T
    moving: bool = False  # moving targets
    covered_once: bool = False  # a target counts once per episode


def headroom_settings() -> list[ClosedLoopSetting]:
    """The default extra settings: covered_once where the per-step Expert covers 68.5 %
    (5 robots, T = 5) and 77.3 % (10 robots, T = 3) of the targets (paper world, 64 episodes,
    seed 777; DG 66.8 % and 74.7 %)."""
    return [ClosedLoopSetting(5, 5, False, True), ClosedLoopSetting(10, 3, False, True)]


def _count(key: str, value: Any, low: int) -> int:
    """``value`` as an int ``>= low``, or an error naming ``key``, the value and the range."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{key}={value!r} must be an int >= {low}")
    if value < low:
        raise ValueError(f"{key}={value} is out of range; allowed: >= {low}")
    return int(value)


def _setting(i: int, entry: Any) -> ClosedLoopSetting:
    """Entry ``i`` of ``evaluate.settings`` (a setting or a mapping), checked."""
    key = f"evaluate.settings[{i}]"
    if isinstance(entry, Mapping):
        bad = sorted(str(k) for k in entry if k not in SETTING_KEYS)
        if bad:
            raise ValueError(f"{key} has unknown key(s) {bad}; allowed: {list(SETTING_KEYS)}")
        entry = ClosedLoopSetting(**{str(k): v for k, v in entry.items()})
    if not isinstance(entry, ClosedLoopSetting):
        raise TypeError(
            f"{key}={entry!r} must be a mapping with keys {list(SETTING_KEYS)}, e.g. "
            "{n_robots: 5, steps: 5, moving: false, covered_once: true}"
        )
    _count(f"{key}.n_robots", entry.n_robots, 1)
    _count(f"{key}.steps", entry.steps, 1)
    for name in ("moving", "covered_once"):
        if not isinstance(getattr(entry, name), bool):
            raise TypeError(f"{key}.{name}={getattr(entry, name)!r} must be a bool (true / false)")
    return entry


@dataclass
class ClosedLoopConfig:
    """The ``evaluate`` node of ``experiment=closed_loop`` (unknown keys raise)."""

    kind: str = "closed_loop"
    # dmp_dg is left out: it needs dmp_checkpoint, and runs with the DMP chain without being listed
    planners: list[str] = field(default_factory=lambda: [p for p in PLANNERS if p != "dmp_dg"])
    episodes: int = 64  # seeded episodes per setting (the same for every planner)
    # team sizes of the cross product n_robots x moving x covered_once x steps ([]: none)
    n_robots: list[int] = field(default_factory=lambda: [20])
    steps: list[int] = field(default_factory=lambda: [10, 20])  # episode lengths T
    moving: list[bool] = field(default_factory=lambda: [False, True])
    covered_once: list[bool] = field(default_factory=lambda: [False, True])
    # explicit settings after the cross product (default: the covered_once ones with headroom)
    settings: list[ClosedLoopSetting] = field(default_factory=headroom_settings)
    seed: int = 777
    rl_checkpoint: str | None = None  # rl_planner.pt of python -m d2coplan.rl
    dmp_checkpoint: str | None = None  # moving settings: the imitation planner reads this DMP
    reference: str = "expert"  # differences are in points of this planner's coverage
    n_boot: int = 2000

    def __post_init__(self) -> None:
        bad = [p for p in self.planners if p not in PLANNERS]
        if bad:
            raise ValueError(f"unknown planner(s) {bad}; allowed: {list(PLANNERS)}")
        if self.episodes < 2 or not self.steps or min(self.steps) < 1:
            raise ValueError("evaluate.episodes must be >= 2 and evaluate.steps >= 1")
        if isinstance(self.n_robots, int) and not isinstance(self.n_robots, bool):
            self.n_robots = [self.n_robots]  # a plain int (the former schema) is one team size
        if isinstance(self.n_robots, str | Mapping) or not isinstance(self.n_robots, Iterable):
            raise TypeError(f"evaluate.n_robots={self.n_robots!r} must be a list of ints >= 1")
        self.n_robots = [
            _count(f"evaluate.n_robots[{i}]", n, 1) for i, n in enumerate(self.n_robots)
        ]
        if isinstance(self.settings, str | Mapping) or not isinstance(self.settings, Iterable):
            raise TypeError(
                f"evaluate.settings={self.settings!r} must be a list of mappings with keys "
                f"{list(SETTING_KEYS)}"
            )
        self.settings = [_setting(i, s) for i, s in enumerate(self.settings)]
        if not self.n_robots and not self.settings:
            raise ValueError(
                "evaluate.n_robots=[] and evaluate.settings=[] leave no setting to run; allowed: "
                "at least one team size or one explicit setting"
            )
        for key in ("planners", "moving", "covered_once"):
            if not getattr(self, key) and (key == "planners" or not self.settings):
                raise ValueError(
                    f"evaluate.{key}=[] leaves nothing to run; allowed: a non-empty list "
                    f"(default {getattr(ClosedLoopConfig(), key)})"
                )
        if self.reference not in PLANNERS:
            raise ValueError(
                f"evaluate.reference={self.reference!r} is unknown; allowed: {list(PLANNERS)}"
            )
        if self.n_boot < 1:
            raise ValueError(f"evaluate.n_boot={self.n_boot} is out of range; allowed: >= 1")


ClosedLoopOptions = ClosedLoopConfig
"""Former name of :class:`ClosedLoopConfig`."""


def closed_loop_options(node: Any) -> ClosedLoopConfig:
    """The typed options (``config.evaluate`` already is; a plain mapping is checked here)."""
    if isinstance(node, ClosedLoopConfig):
        return node
    return ClosedLoopConfig(**dict(node or {}))
