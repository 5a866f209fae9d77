"""Flight-log schema: channels, units, column names and the validated :class:`FlightLog` type
(the CSV format of ``docs/flight-logs.md``; :mod:`.reader` reads it, :mod:`.writer` writes it).

A flight log is a CSV file with one header row and one row per sample.  ``time_s`` is required
and strictly increasing; every other column names a quantity and its unit by suffix
(``alpha_deg``, ``airspeed_kt``, ``nz_g`` ...).  :func:`read_log` converts every column to the
model's internal unit system (ft, ft/s, rad, rad/s, ft/s^2, lbf, s) and returns a
:class:`FlightLog` keyed by canonical channel names; :func:`write_log` writes the canonical file
columns back.  Every problem with a file is a :class:`~ffad_opt.errors.FlightLogError` whose
one-line message names the file, the column and the row: "data row N" counts data rows from 1
(the first row after the header), "line L" is the 1-based line number in the file.

Size: ~570 lines, one concept (what a valid log is): the channel tables, the unit parsing, the
physical ranges and unit-slip checks all validate the same :class:`FlightLog`; reading and
writing files are :mod:`.reader` and :mod:`.writer`.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ffad_opt.errors import FlightLogError

__all__ = [
    "FlightLog",
    "SURFACE_COLUMNS_KEY",
    "SURFACE_COLUMN_KINDS",
    "surface_columns",
    "CHANNEL_UNITS",
    "INPUT_CHANNELS",
    "OUTPUT_CHANNELS",
    "STRUCTURAL_CHANNELS",
    "CANONICAL_COLUMNS",
    "PLAUSIBLE_RANGE",
    "plausible_range",
    "unit_slips",
    "ACCEPTED_UNITS",
    "EXCLUSIVE_CHANNELS",
    "METADATA_RE",
    "G0_FPS2",
    "GAP_FACTOR",
    "JITTER_TOLERANCE",
    "parse_column",
    "format_number",
    "short_cell",
    "check_time",
    "readonly_array",
]

# --- unit constants (exact definitions: international foot, nautical mile, standard gravity) ---
_M_PER_FT = 0.3048
_FT_PER_M = 1.0 / _M_PER_FT
G0_FPS2 = 9.80665 / _M_PER_FT
"""Standard gravity in ft/s^2 (9.80665/0.3048 = 32.17404855643...), used for ``nz_g``."""
_FPS_PER_KT = 1852.0 / 3600.0 / _M_PER_FT
_RAD_PER_DEG = math.pi / 180.0

GAP_FACTOR = 1.5
"""A time step larger than ``GAP_FACTOR`` times the median step is a gap and is refused."""

JITTER_TOLERANCE = 0.01
"""A log is uniform when every time step is within this fraction of the median step."""

# --- channels -----------------------------------------------------------------------------------
INPUT_CHANNELS = ("delta1", "delta2", "delta3", "delta4", "thrust", "throttle")
STRUCTURAL_CHANNELS = ("accel_cb_fwd", "accel_cb_aft", "accel_wing_fwd", "accel_wing_aft")
"""Structural accelerometers (z specific force at the stations ``ffad_opt.vehicle.STATIONS``)."""
OUTPUT_CHANNELS = ("airspeed", "alpha", "theta", "q", "az", "altitude") + STRUCTURAL_CHANNELS

_FAMILY_UNIT_SUFFIXES = ("deg", "rad", "fps2", "mps2")


def _family_name(name: str, prefix: str) -> bool:
    rest = name[len(prefix):]
    return (name.startswith(prefix) and rest.isidentifier() and not rest.startswith("_")
            and name.rpartition("_")[2] not in _FAMILY_UNIT_SUFFIXES)   # a file column, not a channel


def is_family_surface(name: str) -> bool:
    """A surface pair named by its vehicle (``delta_<name>``, e.g. Geri's ``delta_mid``), rad."""
    return _family_name(name, "delta_")


def is_family_accel(name: str) -> bool:
    """An accelerometer station named by its vehicle (``accel_<station>``), ft/s^2."""
    return _family_name(name, "accel_")


class _FamilyMap(dict):
    """The canonical table plus the vehicle-named channels (:func:`is_family_surface`,
    :func:`is_family_accel`) computed on lookup."""

    def __init__(self, base, surface, accel):
        super().__init__(base)
        self._make = (surface, accel)

    def _family(self, key):
        if isinstance(key, str) and is_family_surface(key):
            return self._make[0](key)
        if isinstance(key, str) and is_family_accel(key):
            return self._make[1](key)
        return None

    def __contains__(self, key):
        return dict.__contains__(self, key) or self._family(key) is not None

    def __missing__(self, key):
        value = self._family(key)
        if value is None:
            raise KeyError(key)
        return value


CHANNEL_UNITS = {
    "delta1": "rad",
    "delta2": "rad",
    "delta3": "rad",
    "delta4": "rad",
    "thrust": "lbf",
    "throttle": "nd",
    "airspeed": "ft/s",
    "alpha": "rad",
    "theta": "rad",
    "q": "rad/s",
    "az": "ft/s^2",
    "altitude": "ft",
    **{c: "ft/s^2" for c in STRUCTURAL_CHANNELS},
}
CHANNEL_UNITS = _FamilyMap(CHANNEL_UNITS, lambda k: "rad", lambda k: "ft/s^2")
"""Canonical channel name -> internal unit of the values in :attr:`FlightLog.channels` (also
the vehicle-named ``delta_<name>`` surfaces, rad, and ``accel_<station>`` accelerometers)."""

# file quantity -> (channel, {unit suffix: factor to the internal unit}); internal = file * factor
_QUANTITIES: dict[str, tuple[str, dict[str, float]]] = {
    **{f"delta{i}": (f"delta{i}", {"deg": _RAD_PER_DEG, "rad": 1.0}) for i in range(1, 5)},
    "thrust": ("thrust", {"lbf": 1.0}),
    "throttle": ("throttle", {"nd": 1.0}),
    "airspeed": ("airspeed", {"fps": 1.0, "mps": _FT_PER_M, "kt": _FPS_PER_KT}),
    "alpha": ("alpha", {"deg": _RAD_PER_DEG, "rad": 1.0}),
    "theta": ("theta", {"deg": _RAD_PER_DEG, "rad": 1.0}),
    "q": ("q", {"degps": _RAD_PER_DEG, "radps": 1.0}),
    "nz": ("az", {"g": -G0_FPS2}),  # nz = -az/g0: load factor, positive up
    "az": ("az", {"fps2": 1.0, "mps2": _FT_PER_M}),
    "altitude": ("altitude", {"ft": 1.0, "m": _FT_PER_M}),
    **{c: (c, {"fps2": 1.0, "mps2": _FT_PER_M}) for c in STRUCTURAL_CHANNELS},
}

ACCEPTED_UNITS = {"time": ("s",), **{q: tuple(u) for q, (_, u) in _QUANTITIES.items()}}
"""File quantity -> accepted unit suffixes (``alpha`` -> ``("deg", "rad")``)."""

CANONICAL_COLUMNS = {
    **{f"delta{i}": f"delta{i}_deg" for i in range(1, 5)},
    "thrust": "thrust_lbf",
    "throttle": "throttle_nd",
    "airspeed": "airspeed_fps",
    "alpha": "alpha_deg",
    "theta": "theta_deg",
    "q": "q_degps",
    "az": "nz_g",
    "altitude": "altitude_ft",
    **{c: f"{c}_fps2" for c in STRUCTURAL_CHANNELS},
}
CANONICAL_COLUMNS = _FamilyMap(CANONICAL_COLUMNS, lambda k: f"{k}_deg", lambda k: f"{k}_fps2")
"""Canonical channel -> the column :func:`write_log` writes for it (in this column order;
vehicle-named surfaces and accelerometers after the canonical inputs and outputs)."""

PLAUSIBLE_RANGE = {
    **{f"delta{i}": (-2 * math.pi, 2 * math.pi) for i in range(1, 5)},
    "thrust": (-1e5, 1e5),
    "throttle": (-100.0, 100.0),
    "airspeed": (-3000.0, 3000.0),
    "alpha": (-2 * math.pi, 2 * math.pi),
    "theta": (-4 * math.pi, 4 * math.pi),
    "q": (-100.0, 100.0),
    "az": (-1000 * G0_FPS2, 1000 * G0_FPS2),
    "altitude": (-2000.0, 200000.0),
    **{c: (-1000 * G0_FPS2, 1000 * G0_FPS2) for c in STRUCTURAL_CHANNELS},
}
"""Channel -> (low, high) in the internal unit: a value outside is not a measurement of any
aircraft this tool models (angles beyond +-360 deg, |q| over 5730 deg/s, |V| over 3000 ft/s,
accelerations over 1000 g, altitude outside -2000..200000 ft) but a corrupt sample or a unit
slip, refused by :class:`FlightLog` naming the channel and the sample.  Vehicle-named channels
(``delta_<surface>``, ``accel_<station>``) take the range of their kind: :func:`plausible_range`."""


def plausible_range(name: str) -> tuple:
    """(low, high) of channel ``name`` in the internal unit (:data:`PLAUSIBLE_RANGE`; a vehicle's
    named surface ``delta_*`` as a surface angle, a named station ``accel_*`` as an acceleration)."""
    if name in PLAUSIBLE_RANGE:
        return PLAUSIBLE_RANGE[name]
    if name.startswith("delta"):
        return PLAUSIBLE_RANGE["delta1"]
    if name.startswith("accel_"):
        return (-1000 * G0_FPS2, 1000 * G0_FPS2)
    return (-math.inf, math.inf)

_CHANNEL_ORDER = INPUT_CHANNELS + OUTPUT_CHANNELS
EXCLUSIVE_CHANNELS = (("thrust", "throttle"),)
METADATA_RE = re.compile(r"#\s*([A-Za-z_][A-Za-z0-9_.\-]*)\s*:(.*)$")
_MAX_CELL_REPR = 40


def _known_quantities() -> str:
    return ("time, delta1..delta4, thrust, throttle, airspeed, alpha, theta, q, nz, az, altitude, "
            + ", ".join(STRUCTURAL_CHANNELS))


def _file_column(channel: str, unit: str | None) -> tuple[str, float]:
    """The file column of ``channel`` in ``unit`` (default: its canonical column) and its factor."""
    for quantity, (ch, units) in _QUANTITIES.items():
        canonical = CANONICAL_COLUMNS[ch]
        u = unit or (canonical[len(quantity) + 1:] if canonical.startswith(quantity + "_") else None)
        if ch == channel and u in units:
            return f"{quantity}_{u}", units[u]
    return channel, 1.0


def _suffixes(quantity: str) -> str:
    return ", ".join(f"_{u}" for u in ACCEPTED_UNITS[quantity])


def short_cell(cell: str) -> str:
    text = repr(cell)
    return text if len(text) <= _MAX_CELL_REPR else text[: _MAX_CELL_REPR - 4] + "...'"


def parse_column(name: str) -> tuple[str, str, float]:
    """Parse a file column name into ``(channel, unit, factor)``; ``internal = value * factor``.

    ``time_s`` gives ``("time", "s", 1.0)``.  Raises :class:`FlightLogError` (without file
    context) for an unknown quantity or unit suffix.
    """
    quantity, sep, unit = name.partition("_")
    for multi in STRUCTURAL_CHANNELS:  # quantities whose name has underscores
        if name == multi or name.startswith(multi + "_"):
            quantity, sep, unit = multi, name[len(multi):len(multi) + 1], name[len(multi) + 1:]
    family = name.rpartition("_")
    if quantity not in _QUANTITIES and quantity != "time" and family[1]:
        fam = family[0]
        if is_family_surface(fam):
            units = {"deg": _RAD_PER_DEG, "rad": 1.0}
        elif is_family_accel(fam):
            units = {"fps2": 1.0, "mps2": _FT_PER_M}
        else:
            units = None
        if units is not None:
            if family[2] not in units:
                raise FlightLogError(f"column {name!r}: unknown unit suffix '_{family[2]}' for {fam}; "
                                     f"accepted: {', '.join('_' + u for u in units)}")
            return fam, family[2], units[family[2]]
    if quantity == "time":
        if unit == "s":
            return "time", "s", 1.0
        if not sep:
            raise FlightLogError(f"column {name!r} has no unit suffix; accepted for time: _s")
        raise FlightLogError(f"column {name!r}: unknown unit suffix '_{unit}' for time; accepted: _s")
    if quantity not in _QUANTITIES:
        hint = ""
        if name.lower() != name:
            try:
                parse_column(name.lower())
                hint = f" (column names are lower case: did you mean {name.lower()!r}?)"
            except FlightLogError:
                pass
        raise FlightLogError(
            f"unknown column {name!r}: quantity {quantity!r} is not recognised{hint}; "
            f"known quantities: {_known_quantities()}"
        )
    channel, units = _QUANTITIES[quantity]
    if not sep:
        raise FlightLogError(
            f"column {name!r} has no unit suffix; accepted for {quantity}: {_suffixes(quantity)}"
        )
    if unit not in units:
        raise FlightLogError(
            f"column {name!r}: unknown unit suffix '_{unit}' for {quantity}; "
            f"accepted: {_suffixes(quantity)}"
        )
    return channel, unit, units[unit]


def format_number(x) -> str:
    """A number as the shortest text that round-trips (no numpy repr decoration)."""
    return repr(float(x))


# --- validation shared by files and arrays --------------------------------------------------
def check_time(time_s: np.ndarray, where) -> None:
    """Strictly increasing, no gap.  ``where(i)`` describes sample index ``i`` (0-based)."""
    if time_s.size < 2:
        raise FlightLogError(f"needs at least 2 samples, found {time_s.size}")
    steps = np.diff(time_s)
    bad = np.flatnonzero(steps <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise FlightLogError(
            f"time_s is not strictly increasing at {where(i)}: "
            f"{format_number(time_s[i])} s follows {format_number(time_s[i - 1])} s"
        )
    median = float(np.median(steps))
    gaps = np.flatnonzero(steps > GAP_FACTOR * median)
    if gaps.size:
        i = int(gaps[0]) + 1
        raise FlightLogError(
            f"gap in time_s before {where(i)}: step {steps[i - 1]:.6g} s from {format_number(time_s[i - 1])} s "
            f"to {format_number(time_s[i])} s is more than {GAP_FACTOR}x the median step {median:.6g} s; "
            f"resample the log to a uniform rate or split it at the gap"
        )


def _sample_where(time_s: np.ndarray):
    def where(i: int) -> str:
        return f"sample {i + 1} (t={format_number(time_s[i])} s)"

    return where


# --- the log ----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class FlightLog:
    """A validated flight log in internal units.

    ``time_s`` (s) and every array in ``channels`` are read-only float64 arrays of equal
    length.  ``channels`` is keyed by canonical names (:data:`CHANNEL_UNITS`).
    ``units_in_file`` maps each channel to the unit suffix it had in the source file (``"kt"``,
    ``"g"`` ...); ``source`` is the path it was read from (or ``None``); ``metadata`` holds the
    ``# key: value`` comment lines at the top of the file.

    Construction validates: known channel names, equal lengths, finite values, at least 2
    samples, strictly increasing time without gaps, at least one output channel.
    """

    time_s: np.ndarray
    channels: dict[str, np.ndarray]
    units_in_file: dict[str, str] = field(default_factory=dict)
    source: Path | None = None
    metadata: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        time_s = readonly_array(self.time_s, "time_s")
        n = time_s.size
        channels: dict[str, np.ndarray] = {}
        for name in self.channels:
            if name not in CHANNEL_UNITS:
                raise FlightLogError(
                    f"unknown channel {name!r}; canonical channels: {', '.join(_CHANNEL_ORDER)}"
                )
        fam_in = [c for c in self.channels if c not in _CHANNEL_ORDER and is_family_surface(c)]
        fam_out = [c for c in self.channels if c not in _CHANNEL_ORDER and not is_family_surface(c)]
        order = INPUT_CHANNELS[:4] + tuple(fam_in) + INPUT_CHANNELS[4:] + OUTPUT_CHANNELS + tuple(fam_out)
        for name in order:  # canonical order (vehicle-named surfaces after the inputs, accelerometers last)
            if name in self.channels:
                arr = readonly_array(self.channels[name], name)
                if arr.size != n:
                    raise FlightLogError(
                        f"channel {name!r} has {arr.size} samples but time_s has {n}"
                    )
                channels[name] = arr
        for a, b in EXCLUSIVE_CHANNELS:
            if a in channels and b in channels:
                raise FlightLogError(f"give {a} or {b}, not both")
        where = _sample_where(time_s)
        for name, arr in (("time_s", time_s), *channels.items()):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                i = int(bad[0])
                raise FlightLogError(f"non-finite value {format_number(arr[i])} in {name} at sample {i + 1}")
        for name, arr in channels.items():
            lo, hi = plausible_range(name)
            bad = np.flatnonzero((arr < lo) | (arr > hi))
            if bad.size:
                i = int(bad[0])
                column, factor = _file_column(name, self.units_in_file.get(name))
                raise FlightLogError(
                    f"implausible value {arr[i] / factor:.6g} in {column} at {where(i)} "
                    f"({bad.size} sample(s) outside {min(lo / factor, hi / factor):.6g}.."
                    f"{max(lo / factor, hi / factor):.6g}): a corrupt "
                    "sample or a wrong unit suffix")
        check_time(time_s, where)
        if not any(c in channels for c in OUTPUT_CHANNELS):
            raise FlightLogError(
                "no output channel; give at least one of " + ", ".join(OUTPUT_CHANNELS)
            )
        object.__setattr__(self, "time_s", time_s)
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "units_in_file", {k: str(v) for k, v in self.units_in_file.items()})
        object.__setattr__(self, "metadata", {str(k): str(v) for k, v in self.metadata.items()})
        if self.source is not None:
            object.__setattr__(self, "source", Path(self.source))

    # -- views ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.time_s.size)

    def __repr__(self) -> str:
        return (
            f"FlightLog({len(self)} samples, {self.duration_s:.6g} s at {self.sample_rate_hz:.6g} Hz"
            f"{'' if self.is_uniform else ' (non-uniform)'}, channels={list(self.channels)}, "
            f"source={str(self.source) if self.source else None!r})"
        )

    def inputs(self) -> dict[str, np.ndarray]:
        """The input channels present (``delta1..delta4``, ``thrust``/``throttle``), in order."""
        return {k: v for k, v in self.channels.items() if k in INPUT_CHANNELS or is_family_surface(k)}

    def outputs(self) -> dict[str, np.ndarray]:
        """The output channels present (``airspeed, alpha, theta, q, az, altitude``), in order."""
        return {k: v for k, v in self.channels.items() if k in OUTPUT_CHANNELS}

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def dt_s(self) -> float:
        """Median time step, s."""
        return float(np.median(np.diff(self.time_s)))

    @property
    def sample_rate_hz(self) -> float:
        """1 / median time step, Hz."""
        return 1.0 / self.dt_s

    @property
    def is_uniform(self) -> bool:
        """True when every step is within :data:`JITTER_TOLERANCE` (1 %) of the median step."""
        steps = np.diff(self.time_s)
        median = float(np.median(steps))
        return bool(np.all(np.abs(steps - median) <= JITTER_TOLERANCE * median))

    # -- derived logs --------------------------------------------------------------------------
    def resample(self, rate_hz: float | None = None) -> "FlightLog":
        """Linearly interpolate every channel onto a uniform grid starting at ``time_s[0]``.

        ``rate_hz`` defaults to :attr:`sample_rate_hz`.  The grid does not extend past the
        last sample.
        """
        rate = self.sample_rate_hz if rate_hz is None else float(rate_hz)
        if not (math.isfinite(rate) and rate > 0.0):
            raise FlightLogError(f"resample rate must be a positive number of Hz, got {rate_hz!r}")
        dt = 1.0 / rate
        n = int(math.floor(self.duration_s / dt * (1.0 + 1e-12))) + 1
        grid = self.time_s[0] + dt * np.arange(n)
        channels = {k: np.interp(grid, self.time_s, v) for k, v in self.channels.items()}
        return FlightLog(grid, channels, dict(self.units_in_file), self.source, dict(self.metadata))

    def window(self, start_s: float | None = None, end_s: float | None = None) -> "FlightLog":
        """The samples with ``start_s <= time_s <= end_s`` (either bound may be ``None``)."""
        mask = np.ones(self.time_s.size, dtype=bool)
        if start_s is not None:
            mask &= self.time_s >= start_s
        if end_s is not None:
            mask &= self.time_s <= end_s
        if np.count_nonzero(mask) < 2:
            raise FlightLogError(
                f"window [{start_s}, {end_s}] s keeps {np.count_nonzero(mask)} samples of a log "
                f"spanning {format_number(self.time_s[0])}..{format_number(self.time_s[-1])} s; need at least 2"
            )
        return FlightLog(
            self.time_s[mask],
            {k: v[mask] for k, v in self.channels.items()},
            dict(self.units_in_file),
            self.source,
            dict(self.metadata),
        )

    def decimate(self, k: int) -> "FlightLog":
        """Every ``k``-th sample, starting with the first (no anti-alias filter: a plain
        subsample, for a log sampled well above its signal band)."""
        if isinstance(k, bool) or int(k) != k or k < 1:
            raise FlightLogError(f"decimation factor must be a positive integer, got {k!r}")
        k = int(k)
        if (len(self) - 1) // k + 1 < 2:
            raise FlightLogError(f"decimating {len(self)} samples by {k} keeps fewer than 2")
        return FlightLog(self.time_s[::k], {c: v[::k] for c, v in self.channels.items()},
                         dict(self.units_in_file), self.source, dict(self.metadata))


def readonly_array(values: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FlightLogError(f"{name}: values are not numeric ({exc})") from None
    if arr.ndim != 1:
        raise FlightLogError(f"{name}: expected a 1-D array, got shape {arr.shape}")
    arr.setflags(write=False)
    return arr


# --- reading ----------------------------------------------------------------------------------


SURFACE_COLUMNS_KEY = "surface_columns"
"""Metadata key saying what the surface columns ``delta1..4`` are: ``measured`` (deflections,
the default when the line is absent) or ``commands`` (servo and input-delay elements then act,
:mod:`ffad_opt.timing`)."""
SURFACE_COLUMN_KINDS = ("measured", "commands")


def surface_columns(log: "FlightLog") -> str:
    """``"measured"`` or ``"commands"`` from the log's ``# surface_columns:`` line (absent: measured)."""
    kind = log.metadata.get(SURFACE_COLUMNS_KEY, "measured").strip().lower()
    if kind not in SURFACE_COLUMN_KINDS:
        raise FlightLogError(f"{log.source or 'flight log'}: metadata '{SURFACE_COLUMNS_KEY}: {kind}' must be "
                             f"{' or '.join(SURFACE_COLUMN_KINDS)}")
    return kind


# --- unit plausibility ----------------------------------------------------------------------
ALPHA_MIN_RANGE_DEG = 0.3
"""An alpha series spanning less than this while q spans more than :data:`Q_MOVING_DEGPS`."""
Q_MOVING_DEGPS = 5.0
"""The pitch-rate range (deg/s) that says the aircraft pitched, so alpha must have moved."""


def unit_slips(log: "FlightLog", channels=None) -> list[str]:
    """Messages for channels whose magnitudes contradict their unit suffix (of ``channels``,
    default all), from the log alone:

    * ``alpha``: a range under 0.3 deg while ``q`` spans more than 5 deg/s (a pitching
      manoeuvre moves alpha by a fraction of the pitch-attitude change, i.e. degrees): radians
      labelled ``_deg``; a median ``|alpha|`` over 40 deg labelled ``_rad``: degrees as radians;
    * ``theta`` against ``q`` (``d theta/dt = q`` in wings-level flight): the least-squares
      slope of ``d theta/dt`` on ``q`` near 1/57.3 or 57.3 (within a factor 2) instead of 1: one
      of them has the wrong unit suffix (only when q spans more than 5 deg/s).
    """
    want = set(log.channels if channels is None else channels)
    ch, units = log.channels, log.units_in_file
    out = []
    deg = 180.0 / math.pi
    q_range = float(np.ptp(ch["q"])) * deg if "q" in ch else 0.0
    if "alpha" in ch and "alpha" in want:
        a = ch["alpha"]
        a_range = float(np.ptp(a)) * deg
        if units.get("alpha") == "deg" and a_range < ALPHA_MIN_RANGE_DEG and q_range > Q_MOVING_DEGPS:
            out.append(f"alpha_deg spans only {a_range:.3g} deg while q spans {q_range:.3g} deg/s: the alpha "
                       "column looks like radians labelled _deg (rename it alpha_rad)")
        elif units.get("alpha") == "rad" and float(np.median(np.abs(a))) * deg > 40.0:
            out.append(f"alpha_rad has a median of {float(np.median(np.abs(a))):.3g} rad "
                       f"({float(np.median(np.abs(a))) * deg:.0f} deg): the alpha column looks like degrees "
                       "labelled _rad (rename it alpha_deg)")
    if "theta" in ch and "q" in ch and ({"theta", "q"} & want) and q_range > Q_MOVING_DEGPS and len(log) > 4:
        dtheta = np.gradient(ch["theta"], log.time_s)
        q = ch["q"] - np.mean(ch["q"])
        k = float(np.dot(dtheta - np.mean(dtheta), q) / np.dot(q, q))
        if any(0.5 * f < abs(k) < 2.0 * f for f in (1 / deg, deg)):
            names = [_file_column(c, units.get(c))[0] for c in ("theta", "q")]
            out.append(f"d(theta)/dt = {k:.3g} x q, not 1 x q: {names[0]} and {names[1]} disagree by a factor of "
                       f"57.3 (deg/rad); one of them has the wrong unit suffix")
    return out
