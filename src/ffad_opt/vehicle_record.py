"""The record of the vehicle an identification was made on, and its check where the estimates
are applied to a vehicle again (``flutter-boundary --identified ID.json``).

``identify --json`` writes ``vehicle_record`` (:func:`vehicle_record`)::

    {"name": "ffad", "given": "ffad",                   # vehicle.name; the --vehicle argument
     "file": "/.../problems/ffad.toml",                 # the resolved vehicle file
     "files": [{"path": ..., "sha256": ...}, ...],      # it and every file it extends (bytes)
     "parameters_sha256": "...",                        # the resolved vehicle (before overrides)
     "overrides": [{"name": "omega2", "value": 100.0, "from": "--set"}, ...],
     "identified_sha256": "..."}                        # the vehicle with the overrides applied

**Which hash decides.**  The check compares :func:`parameters_sha256`: a hash of the
*resolved parameter set* (every value of :data:`~ffad_opt.vehicle.PARAMETER_NAMES` as an exact
``float.hex``, the elevator and the thrust model: everything the equations take from a
vehicle file), not of the file bytes.  It covers a change in any file of the ``extends`` chain
(the values are resolved through it), it does not refuse an ID file for an edit that changes
no value (a comment, a ``source`` citation, a copy or move of the files), and the vehicle with
the overrides applied is hashed the same way (``identified_sha256``), so the overrides in the
record are checked to reproduce the vehicle that was identified.  The per-file byte hashes
(``files``) are informational: they say *which* file changed when the check fails.

**Overrides** are every change to the vehicle file's values before the estimation, in the
order applied: ``--set NAME=VALUE`` (``from: "--set"``), then the fixed values of an explicit
FFAD problem file (its non-free ``[parameters]`` entries, ``from: "problem FILE"``).

:func:`identified_vehicle` checks a record against the vehicle given (``--vehicle``) and
returns that vehicle with the recorded overrides applied; a mismatch is an
:class:`~ffad_opt.errors.InputError` of one line saying what differs (another vehicle, the
recorded file gone or changed).  An ID file without the record (written before it existed, or
by hand) is *not refused*: its estimates are applied to ``--vehicle`` as they are, with a
warning that the vehicle cannot be verified (the vehicle name is still checked by the reader).
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path
from typing import Mapping, Sequence

from ffad_opt.errors import InputError, VehicleDataError
from ffad_opt.json_files import read_json_object
from ffad_opt.vehicle import PARAMETER_NAMES, Vehicle, load_vehicle

__all__ = ["RECORD_KEY", "parameters_sha256", "file_sha256", "vehicle_record", "identified_vehicle",
           "read_identified_vehicle", "record_summary_line"]

RECORD_KEY = "vehicle_record"
"""Key of the record in an ``identify --json`` object."""
_HEX64 = re.compile(r"[0-9a-f]{64}")
_SHOWN = 12   # hash characters quoted in messages


def _param_names(vehicle: Vehicle) -> tuple[str, ...]:
    """The FFAD's PARAMETER_NAMES (order unchanged for the FFAD), or another family member's own names."""
    if all(n in vehicle.params for n in PARAMETER_NAMES):
        return PARAMETER_NAMES
    return tuple(vehicle.params)


def parameters_sha256(vehicle: Vehicle) -> str:
    """SHA-256 of the resolved vehicle: every parameter value (exact ``float.hex``), the
    elevator and the thrust model (not the name, units, sources or file layout)."""
    doc = {"elevator": vehicle.elevator, "thrust_model": vehicle.thrust_model,
           "parameters": {n: float(vehicle.params[n]).hex() for n in _param_names(vehicle)}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def file_sha256(path) -> str | None:
    """SHA-256 of a file's bytes (None when it cannot be read)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def _apply(vehicle: Vehicle, overrides: Sequence[Mapping]) -> Vehicle:
    for o in overrides:
        vehicle = vehicle.with_params({o["name"]: o["value"]}, note=f"{o['from']} (identification)")
    return vehicle


def vehicle_record(vehicle: Vehicle, given: str,
                   overrides: Sequence[tuple[str, Mapping[str, float]]] = ()) -> dict:
    """The record of ``vehicle`` (as loaded from its file, before any override; ``given``: the
    ``--vehicle`` argument) with ``overrides``: ``(from, {name: value})`` groups in the order
    they were applied (names that are not vehicle parameters are left out)."""
    flat = [{"name": n, "value": float(v), "from": str(src)}
            for src, values in overrides for n, v in dict(values).items() if n in vehicle.params]
    return {"name": vehicle.name, "given": str(given),
            "file": str(Path(vehicle.path).resolve()) if vehicle.path else None,
            "files": [{"path": str(Path(f).resolve()), "sha256": file_sha256(f)} for f in vehicle.files],
            "parameters_sha256": parameters_sha256(vehicle), "overrides": flat,
            "identified_sha256": parameters_sha256(_apply(vehicle, flat))}


# ------------------------------------------------------------------------------------ check
def _parse(rec, where: str) -> dict:
    """The record with its fields type-checked (one-line InputError naming the field)."""
    at = f"{where}: {RECORD_KEY}"
    if not isinstance(rec, dict):
        raise InputError(f"{at} must be an object (written by identify --json), got {type(rec).__name__}")
    for key in ("parameters_sha256", "identified_sha256"):
        v = rec.get(key)
        if not isinstance(v, str) or not _HEX64.fullmatch(v):
            raise InputError(f"{at}.{key} must be a SHA-256 hex digest (64 characters 0-9a-f), got {v!r:.80}")
    for key in ("name", "given", "file"):
        if rec.get(key) is not None and not isinstance(rec.get(key), str):
            raise InputError(f"{at}.{key} must be a string, got {rec.get(key)!r:.80}")
    files = rec.get("files", [])
    if not isinstance(files, list) or not all(isinstance(f, dict) and isinstance(f.get("path"), str)
                                              for f in files):
        raise InputError(f"{at}.files must be a list of {{path, sha256}} objects")
    ov = rec.get("overrides")
    if not isinstance(ov, list):
        raise InputError(f"{at}.overrides must be a list of {{name, value, from}} objects, got {ov!r:.80}")
    for i, o in enumerate(ov):
        if not isinstance(o, dict) or set(o) != {"name", "value", "from"}:
            raise InputError(f"{at}.overrides[{i}] must be an object with exactly name, value, from")
        if not isinstance(o["name"], str) or o["name"] not in PARAMETER_NAMES:
            raise InputError(f"{at}.overrides[{i}].name {o['name']!r:.80} is not a vehicle parameter")
        v = o["value"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{at}.overrides[{i}].value of {o['name']} must be a finite number, got {v!r:.80}")
        if not isinstance(o["from"], str):
            raise InputError(f"{at}.overrides[{i}].from must be a string")
    return rec


def _short(h) -> str:
    return str(h)[:_SHOWN]


def _differences(a: Vehicle, b: Vehicle, n: int = 3) -> str:
    """The first ``n`` parameters (and elevator / thrust model) where ``a`` and ``b`` differ."""
    out = [f"{k} {getattr(a, k)} vs {getattr(b, k)}" for k in ("elevator", "thrust_model")
           if getattr(a, k) != getattr(b, k)]
    diff = [k for k in _param_names(a) if a.params.get(k) != b.params.get(k)]
    out += [f"{k} = {a.params[k]:.6g} vs {b.params[k]:.6g}" for k in diff[:n]]
    more = len(diff) - min(len(diff), n)
    return ", ".join(out) + (f" and {more} more" if more else "")


def _mismatch(rec: dict, vehicle: Vehicle, given: str, where: str) -> str:
    """One line: why the vehicle ``given`` is not the recorded one (file gone, changed, or
    another vehicle)."""
    name, file = rec.get("name"), rec.get("file")
    this = f"--vehicle {given} ({vehicle.path})"
    head = f"{where}: identified on vehicle {name!r}" + (f" from {file}" if file else "")
    if not file:
        return (f"{head}, whose parameters (sha256 {_short(rec['parameters_sha256'])}) differ from {this} "
                f"(sha256 {_short(parameters_sha256(vehicle))}): refusing to apply its estimates to another vehicle")
    if not Path(file).is_file():
        return (f"{head}, which no longer exists; {this} has other parameter values (sha256 "
                f"{_short(parameters_sha256(vehicle))}, recorded {_short(rec['parameters_sha256'])}): refusing to "
                "apply its estimates to another vehicle (restore the file, or re-identify)")
    try:
        recorded = load_vehicle(file)
    except VehicleDataError as exc:
        return f"{head}, which can no longer be read ({exc}); it cannot be compared with {this}"
    now = parameters_sha256(recorded)
    if now != rec["parameters_sha256"]:
        changed = [Path(f["path"]).name for f in rec.get("files", []) if file_sha256(f["path"]) != f.get("sha256")]
        return (f"{where}: the vehicle file {file} has changed since the identification (its parameters sha256 is "
                f"now {_short(now)}, recorded {_short(rec['parameters_sha256'])}"
                + (f"; changed: {', '.join(changed)}" if changed else "")
                + "): restore it, or re-identify with the file as it is")
    return (f"{head}, not on {this}: they differ in {_differences(recorded, vehicle)}; "
            f"give --vehicle {file}")


def identified_vehicle(doc: Mapping, vehicle: Vehicle, given: str, where: str) -> tuple[Vehicle, dict]:
    """Check the ``vehicle_record`` of the identify JSON object ``doc`` against ``vehicle``
    (loaded from ``given``, the ``--vehicle`` argument) and return ``(the vehicle with the
    recorded overrides applied, a summary for the output)``.  The summary has ``verified``
    (bool), ``file``, ``overrides`` and, without a record, ``warning``.  A record that does not
    match is a one-line :class:`~ffad_opt.errors.InputError`."""
    if RECORD_KEY not in doc:
        msg = (f"{where} has no {RECORD_KEY} (written before identify recorded its vehicle, or by hand): "
               f"cannot verify that it was identified on --vehicle {given} ({vehicle.path}); its estimates are "
               "applied to that vehicle as it is")
        return vehicle, {"verified": False, "file": vehicle.path, "overrides": [], "warning": msg}
    rec = _parse(doc[RECORD_KEY], where)
    if parameters_sha256(vehicle) != rec["parameters_sha256"]:
        raise InputError(_mismatch(rec, vehicle, given, where))
    try:
        out = _apply(vehicle, rec["overrides"])
    except VehicleDataError as exc:
        raise InputError(f"{where}: {RECORD_KEY}.overrides: {exc}") from None
    if parameters_sha256(out) != rec["identified_sha256"]:
        raise InputError(f"{where}: {RECORD_KEY}.overrides do not reproduce the identified vehicle (sha256 "
                         f"{_short(parameters_sha256(out))}, recorded identified_sha256 "
                         f"{_short(rec['identified_sha256'])}): the record was edited")
    return out, {"verified": True, "file": rec.get("file"), "parameters_sha256": rec["parameters_sha256"],
                 "overrides": [dict(o) for o in rec["overrides"]]}


def read_identified_vehicle(path, vehicle: Vehicle, given: str) -> tuple[Vehicle, dict]:
    """:func:`identified_vehicle` of the ``identify --json`` file ``path`` (``--identified``)."""
    where = f"--identified {path}"
    doc = read_json_object(path, where, "the JSON object written by identify --json")
    return identified_vehicle(doc, vehicle, given, where)


def record_summary_line(summary: Mapping) -> str:
    """One text line for the output: the vehicle checked and the overrides applied, or the
    warning of an unverified one."""
    if not summary.get("verified"):
        return f"warning: {summary.get('warning')}"
    ov = summary.get("overrides") or []
    return (f"identified vehicle verified ({summary.get('file')}, parameters sha256 "
            f"{_short(summary.get('parameters_sha256'))})"
            + ("; overrides applied: " + ", ".join(f"{o['name']} = {o['value']:g} ({o['from']})" for o in ov)
               if ov else "; no overrides"))
