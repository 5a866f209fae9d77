"""Parsing and validation of the flutter-boundary inputs (modes, altitudes, speed range)."""
from __future__ import annotations

import math

from ffad_opt import atmosphere
from ffad_opt.errors import InputError

__all__ = ["DEFAULT_SPEED_RANGE_KT", "DEFAULT_SWEEP_POINTS", "parse_modes", "parse_altitudes",
           "parse_speed_range"]

DEFAULT_SPEED_RANGE_KT = (30.0, 120.0)
DEFAULT_SWEEP_POINTS = 10


def parse_modes(text, option: str = "--modes", n_modes: int = 3) -> tuple[int, ...]:
    """Mode-list parser shared with ``linearize`` (see :func:`ffad_opt.reduce.parse_modes`)."""
    from ffad_opt.reduce import parse_modes as _parse

    return _parse(text, option, n_modes)


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise InputError(f"{what}: {text!r} is not a finite number")
    return v


def parse_altitudes(altitudes_ft=None, altitude_range_ft=None) -> list[float]:
    """Altitude list from ``"0,1000,3000"`` or ``"0:10000:500"`` (inclusive); default 3000 ft."""
    if altitudes_ft is not None and altitude_range_ft is not None:
        raise InputError("give either --altitudes-ft or --altitude-range-ft, not both")
    if altitude_range_ft is not None:
        parts = str(altitude_range_ft).split(":")
        if len(parts) != 3:
            raise InputError(f"--altitude-range-ft {altitude_range_ft!r}: expected START:STOP:STEP in ft, e.g. 0:10000:500")
        lo, hi, step = (_number(p.strip(), f"--altitude-range-ft {altitude_range_ft!r}") for p in parts)
        if step <= 0:
            raise InputError(f"--altitude-range-ft {altitude_range_ft!r}: STEP must be positive")
        if hi < lo:
            raise InputError(f"--altitude-range-ft {altitude_range_ft!r}: STOP is below START (negative range)")
        n = int(math.floor((hi - lo) / step + 1e-9)) + 1
        if n > 2001:
            raise InputError(f"--altitude-range-ft {altitude_range_ft!r}: {n} altitudes; at most 2001")
        alts = [lo + k * step for k in range(n)]
    elif altitudes_ft is not None:
        if isinstance(altitudes_ft, (list, tuple)):
            alts = [float(a) for a in altitudes_ft]
        else:
            items = [t.strip() for t in str(altitudes_ft).split(",")]
            if not items or any(t == "" for t in items):
                raise InputError(f"--altitudes-ft {altitudes_ft!r}: expected a comma-separated list of altitudes in ft")
            alts = [_number(t, f"--altitudes-ft {altitudes_ft!r}") for t in items]
            twice = sorted({a for a in alts if alts.count(a) > 1})
            if twice:
                raise InputError(f"--altitudes-ft {altitudes_ft!r}: {', '.join(f'{a:g}' for a in twice)} ft given twice")
    else:
        alts = [3000.0]
    for a in alts:
        if not math.isfinite(a):
            raise InputError(f"altitude {a!r} ft is not a finite number")
        atmosphere.check_altitude(a)
        if a > 60000.0:
            raise InputError(f"altitude {a:g} ft is above 60000 ft, outside the flight envelope this model can trim in")
    return sorted(set(float(a) for a in alts))


def parse_speed_range(text) -> tuple[float, float]:
    """``"30:120"`` (knots true airspeed) -> (30.0, 120.0)."""
    if text is None:
        return DEFAULT_SPEED_RANGE_KT
    if isinstance(text, (list, tuple)):
        lo, hi = (float(t) for t in text)
    else:
        parts = str(text).split(":")
        if len(parts) != 2:
            raise InputError(f"--speed-range-kt {text!r}: expected LOW:HIGH in knots (true airspeed), e.g. 30:120")
        lo, hi = (_number(p.strip(), f"--speed-range-kt {text!r}") for p in parts)
    if lo <= 0 or hi <= 0:
        raise InputError(f"--speed-range-kt {text!r}: speeds must be positive")
    if hi <= lo:
        raise InputError(f"--speed-range-kt {text!r}: HIGH must exceed LOW (empty or negative range)")
    if hi > 400:
        raise InputError(f"--speed-range-kt {text!r}: {hi:g} kt is beyond this low-speed model (at most 400 kt)")
    return float(lo), float(hi)
