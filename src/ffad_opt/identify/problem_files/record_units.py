"""Units of a record's CSV columns: a problem file's ``{column = "q_radps", unit = "rad/s"}``
entries, their conversion to the tool's units (ft, ft/s, ft/s^2, rad, rad/s) and plausibility
checks that catch a record in the wrong units.

* :class:`UnitColumn` is one such entry; :func:`column_from_spec` parses it (one line
  :class:`~ffad_opt.errors.InputError` for an unknown unit or key).
* :func:`to_internal` gives ``(factor, internal unit)`` of a unit.
* :func:`check_name_suffix` refuses a column whose name states another unit than the one
  declared (``accel_cb_fwd_mps2`` declared ``ft/s^2``).
* :func:`check_plausible` refuses values no sensor of that kind gives in flight of a small
  aircraft in the declared unit (an angle beyond 3 rad, a rate beyond 20 rad/s, a vertical
  accelerometer with gravity whose mean is not near -g).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ffad_opt.errors import FlightLogError, InputError
from ffad_opt.units import DEG_TO_RAD, FT_PER_M, G0_FPS2, KT_TO_FPS

__all__ = ["UNITS", "UnitColumn", "column_from_spec", "to_internal", "check_name_suffix", "check_plausible"]

#: unit -> (factor to the internal unit, internal unit)
UNITS = {
    "rad": (1.0, "rad"), "deg": (DEG_TO_RAD, "rad"),
    "rad/s": (1.0, "rad/s"), "deg/s": (DEG_TO_RAD, "rad/s"),
    "ft/s^2": (1.0, "ft/s^2"), "m/s^2": (FT_PER_M, "ft/s^2"), "g": (G0_FPS2, "ft/s^2"),
    "ft/s": (1.0, "ft/s"), "m/s": (FT_PER_M, "ft/s"), "kt": (KT_TO_FPS, "ft/s"),
    "ft": (1.0, "ft"), "m": (FT_PER_M, "ft"),
}
#: column-name suffix -> the unit it states
_SUFFIX = {"_rad": "rad", "_deg": "deg", "_radps": "rad/s", "_degps": "deg/s", "_fps2": "ft/s^2",
           "_mps2": "m/s^2", "_g": "g", "_fps": "ft/s", "_mps": "m/s", "_kt": "kt", "_ft": "ft", "_m": "m"}


@dataclass(frozen=True)
class UnitColumn:
    """A CSV column by header name with the unit its values are in."""

    column: str
    unit: str

    def __str__(self) -> str:
        return self.column


def to_internal(unit: str) -> tuple[float, str]:
    if unit not in UNITS:
        raise InputError(f"unknown unit {unit!r}; known: {', '.join(UNITS)}")
    return UNITS[unit]


def column_from_spec(value, where: str) -> UnitColumn:
    if not isinstance(value, Mapping):
        raise InputError(f"{where}: must be a column name or {{column = \"NAME\", unit = \"UNIT\"}}")
    for k in value:
        if k not in ("column", "unit"):
            raise InputError(f"{where}: unknown key {k!r}; valid keys: column, unit")
    if not isinstance(value.get("column"), str) or not isinstance(value.get("unit"), str):
        raise InputError(f"{where}: give column = \"NAME\" and unit = \"UNIT\" (strings)")
    if value["unit"] not in UNITS:
        raise InputError(f"{where}: unknown unit {value['unit']!r}; known: {', '.join(UNITS)}")
    col = UnitColumn(value["column"], value["unit"])
    check_name_suffix(col, where)
    return col


def check_name_suffix(col: UnitColumn, where: str) -> None:
    for suffix in sorted(_SUFFIX, key=len, reverse=True):
        if col.column.endswith(suffix):
            if _SUFFIX[suffix] != col.unit:
                raise InputError(f"{where}: column {col.column!r} is named in {_SUFFIX[suffix]} but declared "
                                 f"{col.unit!r}")
            return


def check_plausible(path, signal: str, values_internal: np.ndarray, unit: str, conditioned: bool) -> None:
    """FlightLogError when ``values_internal`` (converted from ``unit``) cannot be a flight
    measurement of ``signal`` (``theta``/``alpha``/surfaces: rad; ``q``: rad/s;
    ``accel_*``: ft/s^2 specific force, positive down, with gravity unless the record is
    ``conditioned``, i.e. its means are removed)."""
    v = np.asarray(values_internal, float)
    if not np.all(np.isfinite(v)):
        k = int(np.argmax(~np.isfinite(v)))
        raise FlightLogError(f"{path}: {signal}: non-finite value at sample {k}")
    internal = UNITS[unit][1]
    peak = float(np.max(np.abs(v))) if len(v) else 0.0
    hint = f"; is the column really in {unit}?"
    if internal == "rad" and peak > 3.0:
        raise FlightLogError(f"{path}: {signal}: |value| up to {peak:.3g} rad after conversion from {unit}{hint}")
    if internal == "rad/s" and peak > 20.0:
        raise FlightLogError(f"{path}: {signal}: |value| up to {peak:.3g} rad/s after conversion from {unit}{hint}")
    if internal == "ft/s^2" and signal.startswith("accel_"):
        mean = float(np.mean(v))
        if not conditioned and not -2.0 * G0_FPS2 < mean < -0.5 * G0_FPS2:
            raise FlightLogError(
                f"{path}: {signal}: mean {mean:.4g} ft/s^2 after conversion from {unit}: a vertical accelerometer "
                f"in level flight reads about -{G0_FPS2:.4g} ft/s^2 (specific force with gravity, positive "
                f"down){hint}")
        if peak > 20.0 * G0_FPS2:
            raise FlightLogError(f"{path}: {signal}: |value| up to {peak:.4g} ft/s^2 after conversion from "
                                 f"{unit}{hint}")
    if internal == "ft/s" and not conditioned and not 0 < float(np.mean(v)) < 1000.0:
        raise FlightLogError(f"{path}: {signal}: mean {float(np.mean(v)):.4g} ft/s after conversion from {unit}{hint}")
