"""Result types of the flutter boundary: :class:`FlutterPoint` (one crossing),
:class:`RangeLimitState` (a branch already unstable at the lower end of the speed range) and
:class:`BoundaryResult` (all altitudes, with ``as_dict`` for JSON output)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ffad_opt.units import KT_TO_FPS

__all__ = ["FlutterPoint", "RangeLimitState", "BoundaryResult", "LOWER_LIMIT", "WHOLE_RANGE"]

LOWER_LIMIT = "unstable at lower range limit"
"""Kind of a :class:`RangeLimitState` whose branch restabilizes (or crosses again) inside the range."""
WHOLE_RANGE = "unstable over the whole range"
"""Kind of a :class:`RangeLimitState` whose branch has no crossing in the range: unstable from end to end."""


def _finite(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


@dataclass(frozen=True)
class FlutterPoint:
    """One crossing of the imaginary axis by a branch (units in the names)."""

    altitude_ft: float
    branch: str
    genesis_mode: str
    speed_fps: float
    speed_ktas: float
    speed_keas: float
    frequency_radps: float
    frequency_hz: float
    direction: str = "destabilizing"
    genesis_frequency_radps: float = float("nan")
    dgrowth_dV: float = float("nan")
    newton_iterations: int = 0
    trim_alpha_deg: float = float("nan")
    trim_elevator_deg: float = float("nan")
    #: the speed is at or above the static aeroelastic divergence speed at this altitude: the
    #: level trim there is statically unstable (``trim`` refuses it), outside the model's range
    beyond_static_divergence: bool = False
    #: trim limits the point's trim exceeds, e.g. ("alpha 12.39 deg > alpha_max_deg 12",)
    trim_limits_exceeded: tuple = ()
    eigenvector: np.ndarray | None = field(default=None, repr=False, compare=False)

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("eigenvector")
        d["dgrowth_dV_1ps_per_fps"] = d.pop("dgrowth_dV")  # d Re(lambda)/dV: (1/s) per (ft/s)
        d["trim_limits_exceeded"] = list(d["trim_limits_exceeded"])
        return _finite(d)


@dataclass(frozen=True)
class RangeLimitState:
    """A branch that is already unstable (Re lambda > 0) at the lower end of the speed range.

    Its flutter onset is at or below the lower limit, outside the range searched, so no crossing
    is solved for it: this record says so (``kind`` :data:`LOWER_LIMIT` when the branch crosses
    back inside the range, :data:`WHOLE_RANGE` when it has no crossing there).  The speed is the
    lower limit; frequency, growth rate and trim are the branch's there."""

    altitude_ft: float
    branch: str
    genesis_mode: str
    kind: str
    speed_fps: float
    speed_ktas: float
    speed_keas: float
    frequency_radps: float
    frequency_hz: float
    growth_rate_1ps: float          # Re(lambda) at the lower limit (> 0)
    damping_g: float                # 2 Re(lambda) / |lambda| (> 0 unstable)
    speed_range_kt: tuple
    trim_alpha_deg: float = float("nan")
    trim_elevator_deg: float = float("nan")
    beyond_static_divergence: bool = False
    trim_limits_exceeded: tuple = ()
    #: KTAS of the branch's first crossing inside the range (a restabilization), if any
    first_crossing_ktas: float = float("nan")

    @property
    def direction(self) -> str:
        return self.kind

    @property
    def newton_iterations(self) -> int:
        return 0

    def describe(self) -> str:
        """One sentence: what the record means."""
        lo, hi = self.speed_range_kt
        state = (f"unstable over the whole range {lo:g}-{hi:g} KTAS" if self.kind == WHOLE_RANGE
                 else f"already unstable at the lower range limit {lo:g} KTAS")
        back = (f"; it crosses back at {self.first_crossing_ktas:.2f} KTAS" if math.isfinite(self.first_crossing_ktas)
                else "")
        return (f"at {self.altitude_ft:g} ft the {self.branch} branch is {state} (growth rate "
                f"{self.growth_rate_1ps:+.4g} 1/s, g = {self.damping_g:+.3f}, {self.frequency_radps:.2f} rad/s at "
                f"{lo:g} KTAS{back}): its flutter onset is at or below {lo:g} KTAS, outside the range searched; "
                "lower --speed-range-kt to find it")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["direction"] = self.kind
        d["speed_range_kt"] = list(self.speed_range_kt)
        d["trim_limits_exceeded"] = list(d["trim_limits_exceeded"])
        d["message"] = self.describe()
        return _finite(d)


@dataclass
class BoundaryResult:
    vehicle: str
    model: str
    states: tuple
    residualize: tuple
    truncate: tuple
    speed_range_kt: tuple
    altitudes_ft: list
    points: list
    restabilizations: list
    stats: dict
    include_phugoid: bool = False
    singularities: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    #: static aeroelastic divergence per altitude: altitude_ft, speed_fps, speed_ktas, speed_keas,
    #: dynamic_pressure_psf (the trim is statically unstable above it; points there are marked)
    divergence: list = field(default_factory=list)
    #: :class:`RangeLimitState` per (altitude, branch) already unstable at the lower range limit
    range_limits: list = field(default_factory=list)

    def branches(self) -> list[str]:
        return sorted({p.branch for p in self.points})

    def as_dict(self) -> dict:
        no_flutter = [h for h in self.altitudes_ft if not any(p.altitude_ft == h for p in self.points + self.range_limits)]
        return {
            "vehicle": self.vehicle,
            "model": self.model,
            "states": list(self.states),
            "residualize": list(self.residualize),
            "truncate": list(self.truncate),
            "speed_range_kt": list(self.speed_range_kt),
            "speed_range_fps": [v * KT_TO_FPS for v in self.speed_range_kt],
            "altitudes_ft": list(self.altitudes_ft),
            "points": [p.as_dict() for p in self.points],
            "restabilizations": [p.as_dict() for p in self.restabilizations],
            "unstable_at_range_limits": [r.as_dict() for r in self.range_limits],
            "no_flutter_altitudes_ft": no_flutter,
            "singularities": list(self.singularities),
            "static_divergence": list(self.divergence),
            "warnings": list(self.warnings),
            "message": self.message(),
            "stats": self.stats,
        }

    def message(self) -> str:
        lo, hi = self.speed_range_kt
        tail = ""
        if self.range_limits:
            whole = sorted({r.branch for r in self.range_limits if r.kind == WHOLE_RANGE})
            low = sorted({r.branch for r in self.range_limits if r.kind != WHOLE_RANGE} - set(whole))
            parts = ([f"{', '.join(whole)} unstable over the whole range"] if whole else []) + \
                    ([f"{', '.join(low)} already unstable at the lower range limit {lo:g} KTAS"] if low else [])
            tail = f"; {'; '.join(parts)} (flutter onset at or below {lo:g} KTAS, not in the range)"
        if not self.points:
            alts = ", ".join(f"{h:g}" for h in self.altitudes_ft)
            if self.range_limits:
                return f"no flutter onset between {lo:g} and {hi:g} KTAS at {alts} ft{tail} ({self.model})"
            return f"no flutter between {lo:g} and {hi:g} KTAS at {alts} ft ({self.model})"
        return f"{len(self.points)} flutter point(s) between {lo:g} and {hi:g} KTAS{tail} ({self.model})"
