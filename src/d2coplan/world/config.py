"""World configuration: the paper's constants, validated."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

GRAPH_SHIFTS = ("spectral", "symmetric")


def _check_int(name: str, value: Any, low: int, high: int | None = None) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``low <= value (<= high)`` and integral."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {value!r} ({type(value).__name__})")
    if value < low or (high is not None and value > high):
        allowed = f"[{low}, {high}]" if high is not None else f">= {low}"
        raise ValueError(f"{name}={value} is out of range; allowed: {allowed}")


@dataclass(frozen=True)
class WorldConfig:
    """Geometry and randomness of one coverage scene (SPEC "The world"); defaults are the paper's.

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
    graph_shift: str = "spectral"  # "spectral" (A / lambda_max) or "symmetric" (D^-1/2 A D^-1/2)
    moving: bool = False  # targets move linearly (SPEC "Moving targets"); False = static scenes
    max_speed: int = 2  # moving targets: integer velocity per axis in [-v, v]
    shared_velocity: bool = False  # moving targets: one velocity for all targets of a scene
    history: int = 3  # moving targets: observed steps stacked for the map predictor
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.extra:
            raise TypeError(f"unknown WorldConfig field(s): {sorted(self.extra)}")
        _check_int("grid", self.grid, 1)
        _check_int("sensing_range", self.sensing_range, 0)
        _check_int("step", self.step, 0)
        fp = self.footprint_size
        if self.grid < fp:
            raise ValueError(
                f"grid={self.grid} is smaller than the largest action footprint "
                f"({fp} = step + 2*sensing_range + 1); allowed: grid >= {fp}"
            )
        if not float(self.comm_range) >= 0:
            raise ValueError(f"comm_range={self.comm_range} is out of range; allowed: >= 0")
        if not 0.0 < float(self.density) <= 1.0:
            raise ValueError(f"density={self.density} is out of range; allowed: (0, 1]")
        _check_int("min_components", self.min_components, 1)
        _check_int("max_components", self.max_components, self.min_components)
        sig = tuple(float(s) for s in self.sigmas)
        if len(sig) == 0 or min(sig) <= 0:
            raise ValueError(f"sigmas={self.sigmas} must be a non-empty list of values > 0")
        object.__setattr__(self, "sigmas", sig)
        if not 0.0 <= float(self.flip_prob) <= 1.0:
            raise ValueError(f"flip_prob={self.flip_prob} is out of range; allowed: [0, 1]")
        if self.graph_shift not in GRAPH_SHIFTS:
            raise ValueError(
                f"graph_shift={self.graph_shift!r} is unknown; allowed: {GRAPH_SHIFTS}"
            )
        _check_int("max_speed", self.max_speed, 0)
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
        d.pop("extra")
        d["sigmas"] = list(d["sigmas"])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> WorldConfig:
        """Build from a mapping (e.g. a Hydra node); unknown keys raise ``TypeError`` naming them."""
        d = dict(d)
        d.pop("_target_", None)
        known = {f for f in cls.__dataclass_fields__ if f != "extra"}
        unknown = {k: d.pop(k) for k in list(d) if k not in known}
        if "sigmas" in d:
            d["sigmas"] = tuple(d["sigmas"])
        return cls(**d, extra=unknown)
