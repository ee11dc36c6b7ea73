"""World configuration: the paper's constants, validated."""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

GRAPH_SHIFTS = ("spectral", "symmetric", "degree")


def _check_int(name: str, value: Any, low: int, high: int | None = None) -> None:
    """Raise naming ``name``, ``value`` and the range unless ``value`` is an int in ``[low, high]``."""
    allowed = f"[{low}, {high}]" if high is not None else f">= {low}"
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name}={value!r} must be an int ({allowed}), got {type(value).__name__}")
    if value < low or (high is not None and value > high):
        raise ValueError(f"{name}={value} is out of range; allowed: {allowed}")


def _is_real(value: Any) -> bool:
    """True for ints and floats (numpy scalars included), False for bools, strings and the rest."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _as_builtin(value: Any) -> Any:
    """A real that is neither int nor float (e.g. ``np.float32``) as a float, so it is JSON-able."""
    return value if isinstance(value, int | float) else float(value)


def _check_real(name: str, value: Any, ok: Callable[[float], bool], allowed: str) -> None:
    """Raise naming ``name``, ``value`` and ``allowed`` unless ``value`` is a finite real with ``ok``."""
    if not _is_real(value):
        raise TypeError(
            f"{name}={value!r} must be a real number in {allowed}, got {type(value).__name__}"
        )
    if not (math.isfinite(value) and ok(float(value))):
        raise ValueError(f"{name}={value} is out of range; allowed: finite, {allowed}")


def _check_bool(name: str, value: Any) -> None:
    """Raise ``TypeError`` naming ``name`` and ``value`` unless it is a bool."""
    if not isinstance(value, bool):
        raise TypeError(f"{name}={value!r} must be a bool (true/false), got {type(value).__name__}")


def _check_sigmas(value: Any) -> tuple[float, ...]:
    """``value`` as a tuple of floats, or an error unless it is a non-empty list of finite numbers > 0."""
    allowed = "a non-empty list of finite numbers > 0"
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise TypeError(f"sigmas={value!r} must be {allowed}, got {type(value).__name__}")
    for s in value:
        if not _is_real(s):
            raise TypeError(
                f"sigmas={list(value)!r} holds {s!r} ({type(s).__name__}); each must be a number"
            )
    sig = tuple(float(s) for s in value)
    if len(sig) == 0 or not all(math.isfinite(s) and s > 0 for s in sig):
        raise ValueError(f"sigmas={list(value)!r} is out of range; allowed: {allowed}")
    return sig


@dataclass(unsafe_hash=True)  # not frozen: Hydra types the world group with it (read-only nodes)
class WorldConfig:
    """Geometry and randomness of one scene (docs/conventions.md); defaults are the paper's.

    Every field is validated at construction with an error naming the field, the value and the
    allowed range.
    """

    grid: int = 100  # G: the ground is G x G cells
    sensing_range: int = 6  # r_s: Chebyshev radius a robot sees
    step: int = 20  # d_s: length of one motion primitive
    comm_range: float = 20.0  # r_c: Euclidean neighbour radius
    density: float = 0.15  # fraction of G^2 cells drawn (with replacement) as targets
    min_components: int = 10  # mixture: number of Gaussian bumps, uniform in [min, max]
    max_components: int = 30
    sigmas: tuple[float, ...] = (20.0, 30.0, 40.0, 50.0)  # bump widths, drawn uniformly
    flip_prob: float = 0.5  # probability that a bump is negated
    graph_shift: str = "spectral"  # "spectral" (A / lambda_max), "symmetric", "degree" (D^-1 A)
    moving: bool = False  # targets move linearly (docs/conventions.md); False = static scenes
    max_speed: int = 2  # moving targets: integer velocity per axis in [-v, v]
    shared_velocity: bool = False  # moving targets: one velocity for all targets of a scene
    history: int = 3  # moving targets: observed steps stacked for the map predictor

    def __post_init__(self) -> None:
        _check_int("grid", self.grid, 1)
        _check_int("sensing_range", self.sensing_range, 0)
        _check_int("step", self.step, 0)
        fp = self.footprint_size
        if self.grid < fp:
            raise ValueError(
                f"grid={self.grid} is smaller than the largest action footprint "
                f"({fp} = step + 2*sensing_range + 1); allowed: grid >= {fp}"
            )
        _check_real("comm_range", self.comm_range, lambda v: v >= 0, ">= 0")
        _check_real("density", self.density, lambda v: 0.0 < v <= 1.0, "(0, 1]")
        _check_real("flip_prob", self.flip_prob, lambda v: 0.0 <= v <= 1.0, "[0, 1]")
        for name in ("comm_range", "density", "flip_prob"):
            object.__setattr__(self, name, _as_builtin(getattr(self, name)))
        _check_int("min_components", self.min_components, 1)
        _check_int("max_components", self.max_components, self.min_components)
        object.__setattr__(self, "sigmas", _check_sigmas(self.sigmas))
        if not isinstance(self.graph_shift, str) or self.graph_shift not in GRAPH_SHIFTS:
            raise (ValueError if isinstance(self.graph_shift, str) else TypeError)(
                f"graph_shift={self.graph_shift!r} is unknown; allowed: {GRAPH_SHIFTS}"
            )
        _check_bool("moving", self.moving)
        _check_int("max_speed", self.max_speed, 0)
        _check_bool("shared_velocity", self.shared_velocity)
        _check_int("history", self.history, 1)

    @property
    def footprint_size(self) -> int:
        """Long side of a move footprint: ``step + 2 * sensing_range + 1`` (33 at paper values)."""
        return self.step + 2 * self.sensing_range + 1

    @property
    def n_target_draws(self) -> int:
        """Number of cells drawn with replacement from the mixture: ``round(density * G^2)``."""
        return max(1, round(self.density * self.grid * self.grid))

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict view (used as part of dataset cache keys)."""
        d = asdict(self)
        d["sigmas"] = list(d["sigmas"])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> WorldConfig:
        """Build from a mapping (e.g. a Hydra node); unknown keys raise ``TypeError`` naming them."""
        d = dict(d)
        d.pop("_target_", None)
        unknown = sorted(k for k in d if k not in cls.__dataclass_fields__)
        if unknown:
            raise TypeError(f"unknown WorldConfig field(s): {unknown}")
        if isinstance(d.get("sigmas"), list):
            d["sigmas"] = tuple(d["sigmas"])
        return cls(**d)
