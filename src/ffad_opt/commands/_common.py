"""Helpers shared by the sub-commands (argument parsing of lists/ranges, vehicle loading)."""
from __future__ import annotations

import json
import math
import sys

from ffad_opt.errors import InputError


def parse_modes(text: str | None, option: str, n_modes: int = 3) -> tuple[int, ...]:
    """'2,3' -> (2, 3); the one parser of mode lists (ffad_opt.reduce.parse_modes), modes
    1..n_modes (the vehicle's)."""
    from ffad_opt.reduce import parse_modes as _parse

    return _parse(text or None, option, n_modes)


def parse_names(text: str | None, option: str) -> tuple[str, ...] | None:
    """'a,b' -> ('a', 'b'); None stays None; an empty list or a name given twice is an InputError."""
    if text is None:
        return None
    out = [t.strip() for t in str(text).split(",") if t.strip()]
    if not out:
        raise InputError(f"{option}: empty list")
    twice = sorted({n for n in out if out.count(n) > 1})
    if twice:
        raise InputError(f"{option} {text!r}: {', '.join(twice)} given twice")
    return tuple(out)


def finite(value: float, option: str) -> float:
    if value is None or not math.isfinite(value):
        raise InputError(f"{option}={value!r} must be a finite number")
    return value


def parse_assignments(items, option: str) -> dict:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise InputError(f"{option}: {item!r} is not NAME=VALUE")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise InputError(f"{option}: value of {k.strip()!r} is not a number: {v!r}") from None
        finite(out[k.strip()], f"{option} {k.strip()}")
    return out


def load(args):
    """Vehicle from --vehicle, with --set overrides when the command has them."""
    from ffad_opt.vehicle import load_vehicle

    v = load_vehicle(args.vehicle)
    sets = getattr(args, "set", None)
    if sets:
        v = v.with_params(parse_assignments(sets, "--set"), note="--set")
    return v


def print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def outputs(args, *reads):
    """The command's writer (ffad_opt.output_files): --force from args; ``reads`` never overwritten."""
    from ffad_opt.output_files import OutputFiles

    return OutputFiles(force=getattr(args, "force", False), reads=reads)


def add_airspeed(p, required: bool = True) -> None:
    """--airspeed-fps | --airspeed-kt (true airspeed), mutually exclusive."""
    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument("--airspeed-fps", type=float, help="true airspeed, ft/s")
    g.add_argument("--airspeed-kt", type=float, help="true airspeed, knots (KTAS)")


def airspeed_fps(args) -> float:
    """True airspeed in ft/s from --airspeed-fps or --airspeed-kt (finite; range checked by the trim)."""
    from ffad_opt.units import KT_TO_FPS

    if getattr(args, "airspeed_fps", None) is not None:
        return finite(args.airspeed_fps, "--airspeed-fps")
    return finite(args.airspeed_kt, "--airspeed-kt") * KT_TO_FPS
