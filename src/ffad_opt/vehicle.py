"""Vehicle data: schema, loader and the frozen :class:`Vehicle` object.

A vehicle file (TOML, in ``problems/``) has a ``[vehicle]`` table (name, description,
reference, elevator, thrust_model, optional ``extends``) and a ``[parameters]`` table whose
entries are ``NAME = { value = ..., unit = "...", source = "..." }``.  ``source`` cites the
paper's table or equation, or says "assumed" and why.  A file that ``extends`` another
inherits its parameters and may override some of them; it may also carry a free-form
``[calibration]`` table (the record of how overridden values were fitted) and a ``[timing]``
table of servo, delay and sensor-filter elements (entries like ``[parameters]``; names, units
and method in :mod:`ffad_opt.timing`; absent or 0 = none).

**Prior uncertainty** of a parameter (what the consider covariance of ``envelope`` and
``flutter-boundary --identified`` uses for the parameters that are held fixed): in its entry,
``prior_sd = ...`` (standard deviation, the parameter's unit) with ``prior_source = "..."``
(its source, or "assumed" and why), or, for an inherited entry, a ``[priors]`` table of
``NAME = { sd = ..., source = "..." }``.  No prior = known exactly.

The ``[vehicle]`` table may also declare the vehicle's layout (defaults: the FFAD's):
``modes = N`` (elastic modes, N >= 1), ``surfaces = ["delta1", ...]`` (named symmetric surface
pairs, the model's inputs in that order), ``stations = ["cb_fwd", ...]`` (accelerometer
stations with modal data) and ``mode_names`` (the modes' names, e.g. "1st bending").  The schema (the set of parameter names) follows the layout:
:func:`parameter_names`; :data:`PARAMETER_NAMES` is the FFAD's (3 modes, ``delta1..4``, four
stations).  An unknown or missing name is a :class:`~ffad_opt.errors.VehicleDataError` naming
the file and the field.
Units are the model's: ft, slug, lbf, s, rad, except where the name says otherwise
(``weight_lbf``, ``Iyy_lbin2``, ``xcg_in``, ``thrust_incidence_deg``).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from ffad_opt.errors import VehicleDataError

N_MODES = 3
SURFACES = ("delta1", "delta2", "delta3", "delta4")
STATIONS = ("cb_fwd", "cb_aft", "wing_fwd", "wing_aft")
"""Structural accelerometer stations: centre body forward/aft, wing forward/aft (one wing stands
for both sides in the symmetric model).  Each has ``accel_<station>_x_aft_ft`` (ft aft of the
cg), ``accel_<station>_y_ft`` (ft spanwise, right wing; informational: the model is symmetric)
and ``accel_<station>_deflection1..3`` (ft per unit eta_i, positive down).  The model's output
``accel_<station>`` is the z specific force there (``ffad_opt.eom``, ``docs/flight-logs.md``)."""
THRUST_MODELS = ("constant-thrust-coefficient", "constant-thrust")


def parameter_names(n_modes: int = N_MODES, surfaces: tuple = SURFACES, stations: tuple = STATIONS) -> tuple[str, ...]:
    """The parameter names of a vehicle with ``n_modes`` elastic modes, these surface pairs and
    accelerometer stations (``CD_deltasq<k>``: k = 1..len(surfaces), in surface order)."""
    return _schema(n_modes, tuple(surfaces), tuple(stations))


def _schema(n: int = N_MODES, surfaces: tuple = SURFACES, stations: tuple = STATIONS) -> tuple[str, ...]:
    names = ["weight_lbf", "Iyy_lbin2", "xcg_in", "S_ft2", "b_ft", "cbar_ft", "AR",
             "CL0", "CL_alpha", "Cm_alpha", "CL_q", "Cm_q", "CL_alphadot", "Cm_alphadot", "Cm0"]
    for s in surfaces:
        names += [f"CL_{s}", f"Cm_{s}"]
    names += ["CD0", "CD_alpha"]
    names += [f"CD_{s}" for s in surfaces]
    names += [f"CD_deltasq{k}" for k in range(1, len(surfaces) + 1)]
    names += ["thrust_incidence_deg", "thrust_offset_z_ft"]
    for i in range(1, n + 1):
        names += [f"omega{i}", f"zeta{i}", f"M{i}"]
    for i in range(1, n + 1):
        names += [f"CL_eta{i}", f"CL_etadotV{i}", f"Cm_eta{i}", f"Cm_etadotV{i}",
                  f"C_Q{i}_0", f"C_Q{i}_alpha", f"C_Q{i}_qV"]
        names += [f"C_Q{i}_{s}" for s in surfaces]
        names += [f"C_Q{i}_eta{j}" for j in range(1, n + 1)]
        names += [f"C_Q{i}_etadotV{j}" for j in range(1, n + 1)]
    names += [f"slope_cg{i}" for i in range(1, n + 1)]
    names += [f"deflection_cg{i}" for i in range(1, n + 1)]
    names += ["alpha_max_deg", "delta_max_deg", "CT_max"]
    names += ["mass_scale", "inertia_scale", "modal_force_scale"]
    for s in stations:
        names += [f"accel_{s}_x_aft_ft", f"accel_{s}_y_ft"]
        names += [f"accel_{s}_deflection{i}" for i in range(1, n + 1)]
    return tuple(names)


PARAMETER_NAMES: tuple[str, ...] = _schema()
_POSITIVE_FIXED = {"weight_lbf", "Iyy_lbin2", "S_ft2", "b_ft", "cbar_ft", "mass_scale", "inertia_scale",
                   "modal_force_scale", "alpha_max_deg", "delta_max_deg", "CT_max"}
_VEHICLE_KEYS = {"name", "description", "reference", "elevator", "thrust_model", "extends",
                 "modes", "surfaces", "stations", "mode_names", "imu"}
IMU_KINDS = {"mean-axes": ("theta", "q"), "centre-body": ("theta_cg", "q_cg")}
"""``[vehicle] imu``: what the logged pitch attitude and pitch rate measure -> the model outputs
(``mean-axes``: theta and q of the mean axes, the default and the FFAD's, as its paper's model;
``centre-body``: an IMU on the structure at the centre-line reference node, theta and q plus
the modal slopes, ``theta_cg``/``q_cg`` of :mod:`ffad_opt.eom`)."""
_RESERVED_INPUTS = {"thrust_coef", "thrust", "thrust_lbf", "throttle", "w_g"}


def _is_positive_name(name: str) -> bool:
    """Parameters that must be positive: the fixed set and every mode's omega<i> and M<i>."""
    if name in _POSITIVE_FIXED:
        return True
    return (name[:5] == "omega" and name[5:].isdigit()) or (name[:1] == "M" and name[1:].isdigit())


def _is_damping_name(name: str) -> bool:
    """Modal damping ratios zeta<i>: |zeta| < 1 (an elastic mode oscillates in vacuo; the flutter
    branches are named from these in-vacuo roots, ffad_opt.flutter.tracking)."""
    return name[:4] == "zeta" and name[4:].isdigit()


def check_layout(n_modes, surfaces, stations, where: str = "vehicle") -> tuple[int, tuple, tuple]:
    """Validate a layout (modes >= 1, unique identifier names); one-line VehicleDataError."""
    if not isinstance(n_modes, int) or isinstance(n_modes, bool) or n_modes < 1:
        raise VehicleDataError(f"{where}: vehicle.modes must be an integer >= 1 (elastic modes), got {n_modes!r}")
    for key, names in (("surfaces", surfaces), ("stations", stations)):
        if not isinstance(names, (list, tuple)) or (key == "surfaces" and not names):
            raise VehicleDataError(f"{where}: vehicle.{key} must be a {'non-empty ' if key == 'surfaces' else ''}"
                                   f"list of names, got {names!r}")
        for n in names:
            if not isinstance(n, str) or not n.isidentifier():
                raise VehicleDataError(f"{where}: vehicle.{key} entry {n!r} is not a name (letters, digits, _)")
        dup = sorted({n for n in names if list(names).count(n) > 1})
        if dup:
            raise VehicleDataError(f"{where}: vehicle.{key} lists {', '.join(dup)} more than once")
    bad = [s for s in surfaces if s in _RESERVED_INPUTS or s.startswith(("eta", "etadot"))]
    if bad:
        raise VehicleDataError(f"{where}: vehicle.surfaces name(s) {', '.join(bad)} are reserved "
                               "(thrust and gust inputs, modal states)")
    return n_modes, tuple(surfaces), tuple(stations)
_ENTRY_KEYS = {"value", "unit", "source"}
_PARAM_KEYS = _ENTRY_KEYS | {"prior_sd", "prior_source"}


def unknown_parameters_message(names, what: str = "parameter", valid: tuple = PARAMETER_NAMES,
                               where: str = "problems/ffad-as-printed.toml") -> str | None:
    """The one-line message for the names that are not vehicle parameters (``valid``: the
    vehicle's :attr:`Vehicle.parameter_names`; the closest valid name as a hint), or None when
    every name is one."""
    unknown = [n for n in names if n not in valid]
    if not unknown:
        return None
    import difflib

    hints = [m for n in unknown for m in difflib.get_close_matches(n, valid, 1)]
    return (f"unknown vehicle {what}(s) {', '.join(unknown)}"
            + (f" (did you mean {', '.join(hints)}?)" if hints else "")
            + f"; the names are those of {where}")


@dataclass(frozen=True)
class Vehicle:
    """Validated, immutable vehicle data.  ``params`` maps every name of
    :attr:`parameter_names` (the schema of the layout ``n_modes``, ``surfaces``, ``stations``;
    :data:`PARAMETER_NAMES` for the FFAD) to a float in the unit given by ``units``;
    ``sources`` gives its provenance."""

    name: str
    description: str
    reference: str
    elevator: str
    thrust_model: str
    params: Mapping[str, float]
    units: Mapping[str, str]
    sources: Mapping[str, str]
    calibration: Mapping[str, object] = field(default_factory=dict)
    path: str = ""
    files: tuple = ()   # every file read: this one and those it extends (never overwritten by a command)
    n_modes: int = N_MODES
    surfaces: tuple = SURFACES
    stations: tuple = STATIONS
    mode_names: tuple = ()   # names of the elastic modes (branch names of the flutter boundary)
    imu: str = "mean-axes"   # what the logged theta and q measure (IMU_KINDS)
    #: timing elements (``[timing]``, :mod:`ffad_opt.timing`): name -> value, and its provenance
    timing: Mapping[str, float] = field(default_factory=dict)
    timing_sources: Mapping[str, str] = field(default_factory=dict)
    #: prior standard deviations of parameters (their units) and their sources (module doc)
    priors: Mapping[str, float] = field(default_factory=dict)
    prior_sources: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self):
        where = self.path or self.name
        n, surfaces, stations = check_layout(self.n_modes, self.surfaces, self.stations, where)
        if (not isinstance(self.mode_names, (list, tuple)) or len(self.mode_names) > n
                or not all(isinstance(m, str) and m.strip() for m in self.mode_names)):
            raise VehicleDataError(f"{where}: vehicle.mode_names must be a list of at most {n} non-empty names "
                                   f"(one per elastic mode), got {self.mode_names!r}")
        object.__setattr__(self, "mode_names", tuple(self.mode_names))
        if self.imu not in IMU_KINDS:
            raise VehicleDataError(f"{where}: vehicle.imu = {self.imu!r}: choose {' or '.join(map(repr, IMU_KINDS))}")
        object.__setattr__(self, "surfaces", surfaces)
        object.__setattr__(self, "stations", stations)
        names = parameter_names(n, surfaces, stations)
        object.__setattr__(self, "parameter_names", names)
        missing = [n for n in names if n not in self.params]
        if missing:
            raise VehicleDataError(f"{where}: missing parameter(s) {', '.join(missing)}"
                                   f" ({n} mode(s), surfaces {', '.join(surfaces)}, stations {', '.join(stations) or 'none'})")
        unknown = [n for n in self.params if n not in names]
        if unknown:
            raise VehicleDataError(f"{self.path or self.name}: unknown parameter(s) {', '.join(unknown)}")
        for n, v in self.params.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise VehicleDataError(f"{self.path or self.name}: parameters.{n} must be a finite number, got {v!r}")
            if _is_positive_name(n) and v <= 0:
                raise VehicleDataError(f"{self.path or self.name}: parameters.{n} must be positive, got {v!r}")
            if _is_damping_name(n) and not abs(v) < 1:
                raise VehicleDataError(f"{self.path or self.name}: parameters.{n} = {v!r}: a modal damping ratio "
                                       "must be between -1 and 1 (an oscillating mode)")
        for s in stations:
            y, half = self.params[f"accel_{s}_y_ft"], 0.5 * self.params["b_ft"]
            if abs(y) > half:
                raise VehicleDataError(f"{self.path or self.name}: parameters.accel_{s}_y_ft = {y!r} is off the "
                                       f"span (|y| must be at most b_ft/2 = {half:g} ft)")
        if self.elevator not in surfaces:
            raise VehicleDataError(f"{self.path or self.name}: vehicle.elevator must be one of {', '.join(surfaces)}, got {self.elevator!r}")
        if self.thrust_model not in THRUST_MODELS:
            raise VehicleDataError(f"{self.path or self.name}: vehicle.thrust_model must be one of {', '.join(THRUST_MODELS)}, got {self.thrust_model!r}")
        object.__setattr__(self, "params", MappingProxyType({n: float(self.params[n]) for n in names}))
        for n, sd in dict(self.priors).items():
            if n not in names:
                raise VehicleDataError(f"{where}: priors.{n}: not a parameter of this vehicle")
            if not isinstance(sd, (int, float)) or isinstance(sd, bool) or not (math.isfinite(sd) and sd > 0):
                raise VehicleDataError(f"{where}: priors.{n}: the prior standard deviation must be a positive "
                                       f"number, got {sd!r}")
            if not str(dict(self.prior_sources).get(n, "")).strip():
                raise VehicleDataError(f"{where}: priors.{n}: no source (cite one, or say \"assumed\" and why)")

    # --- derived quantities (model units) ---------------------------------------------------
    def value(self, name: str) -> float:
        return self.params[name]

    def vector(self) -> list[float]:
        """Parameter values in :attr:`parameter_names` order (the model's ``p`` input)."""
        return [self.params[n] for n in self.parameter_names]

    def unknown_message(self, names, what: str = "parameter") -> str | None:
        """:func:`unknown_parameters_message` against this vehicle's parameter names."""
        return unknown_parameters_message(names, what, self.parameter_names, self.path or self.name)

    def with_params(self, overrides: Mapping[str, float], note: str = "override") -> "Vehicle":
        """A copy with some parameters replaced; unknown names are an error naming them."""
        msg = self.unknown_message(overrides)
        if msg is not None:
            raise VehicleDataError(msg)
        for k, v in overrides.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise VehicleDataError(f"{note}: {k} must be a finite number, got {v!r}")
            if _is_positive_name(k) and v <= 0:
                raise VehicleDataError(f"{note}: {k} must be positive, got {float(v)!r}")
            if _is_damping_name(k) and not abs(v) < 1:
                raise VehicleDataError(f"{note}: {k} = {float(v)!r}: a modal damping ratio must be between -1 and 1 "
                                       "(an oscillating mode)")
        params = dict(self.params)
        params.update({k: float(v) for k, v in overrides.items()})
        sources = dict(self.sources)
        sources.update({k: note for k in overrides})
        return replace(self, params=params, sources=MappingProxyType(sources))


def available_vehicles() -> list[str]:
    """Names of the built-in vehicle files (problems/*.toml with a [vehicle] table; problem
    files such as ffad-identify.toml are not vehicles)."""
    root = resources.files("ffad_opt.problems")
    names = []
    for p in root.iterdir():
        if p.name.endswith(".toml"):
            try:
                if isinstance(_read_toml(Path(str(p))).get("vehicle"), dict):
                    names.append(p.name[:-5])
            except VehicleDataError:
                continue
    return sorted(names)


def _resolve(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    """A built-in name (``ffad``) or a path; relative paths resolve next to ``relative_to`` first
    (the file that ``extends`` them), then against the working directory."""
    text = str(name_or_path)
    p = Path(text)
    if p.suffix != ".toml" and "/" not in text and "\\" not in text:
        candidate = Path(str(resources.files("ffad_opt.problems") / f"{text}.toml"))
        if candidate.exists():
            return candidate
        if not p.exists():
            raise VehicleDataError(
                f"unknown vehicle {text!r}; built-in vehicles: {', '.join(available_vehicles())} (or give a .toml path)")
    if not p.is_absolute() and relative_to is not None and (relative_to / p).exists():
        p = relative_to / p
    if p.is_dir():
        raise VehicleDataError(f"vehicle file {text!r} is a directory, not a vehicle .toml file")
    if p.exists():
        return p
    raise VehicleDataError(f"vehicle file {text!r} does not exist")


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise VehicleDataError(f"{path}: not valid TOML ({exc})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise VehicleDataError(f"{path}: cannot read ({exc})") from None


def _raw(path: Path, depth: int = 0) -> dict:
    if depth > 4:
        raise VehicleDataError(f"{path}: 'extends' chain too deep")
    doc = _read_toml(path)
    unknown_sections = set(doc) - {"vehicle", "parameters", "calibration", "timing", "priors"}
    if unknown_sections:
        raise VehicleDataError(f"{path}: unknown section(s) {', '.join(sorted(unknown_sections))}")
    head = doc.get("vehicle")
    if not isinstance(head, dict):
        raise VehicleDataError(f"{path}: missing [vehicle] table")
    bad = set(head) - _VEHICLE_KEYS
    if bad:
        raise VehicleDataError(f"{path}: unknown key(s) vehicle.{', vehicle.'.join(sorted(bad))}")
    params_in = doc.get("parameters", {})
    if not isinstance(params_in, dict):
        raise VehicleDataError(f"{path}: [parameters] must be a table")
    base: dict = {"vehicle": {}, "values": {}, "units": {}, "sources": {}, "calibration": {}, "files": (),
                  "timing": {}, "priors": {}}
    if "extends" in head:
        try:
            base_path = _resolve(head["extends"], path.parent)
        except VehicleDataError as exc:
            raise VehicleDataError(
                f"{path}: vehicle.extends = {head['extends']!r}: {exc} (looked next to {path} and in the working "
                "directory; a copied vehicle file needs the file it extends beside it, or an extends path to it)"
            ) from None
        base = _raw(base_path, depth + 1)
    out = {"vehicle": {**base["vehicle"], **{k: v for k, v in head.items() if k != "extends"}},
           "values": dict(base["values"]), "units": dict(base["units"]), "sources": dict(base["sources"]),
           "calibration": {**base["calibration"], **doc.get("calibration", {})},
           "files": (str(path),) + tuple(base["files"]), "timing": dict(base["timing"]),
           "priors": dict(base["priors"])}
    layout = check_layout(out["vehicle"].get("modes", N_MODES), out["vehicle"].get("surfaces", list(SURFACES)),
                          out["vehicle"].get("stations", list(STATIONS)), str(path))
    valid = set(parameter_names(*layout))
    timing_in = doc.get("timing", {})
    if not isinstance(timing_in, dict):
        raise VehicleDataError(f"{path}: [timing] must be a table")
    for name, entry in timing_in.items():
        if not isinstance(entry, dict) or "value" not in entry or "source" not in entry or set(entry) - _ENTRY_KEYS:
            raise VehicleDataError(f"{path}: timing.{name}: expected {{ value = ..., unit = ..., source = ... }}")
        out["timing"][name] = (entry["value"], entry["source"])
    for name, entry in params_in.items():
        where = f"{path}: parameters.{name}"
        if name not in valid:
            raise VehicleDataError(f"{where}: unknown parameter name (not in the schema of {layout[0]} mode(s), "
                                   f"surfaces {', '.join(layout[1])}, stations {', '.join(layout[2]) or 'none'})")
        if not isinstance(entry, dict):
            raise VehicleDataError(f"{where}: expected {{ value = ..., unit = ..., source = ... }}")
        bad = set(entry) - _PARAM_KEYS
        if bad:
            raise VehicleDataError(f"{where}: unknown key(s) {', '.join(sorted(bad))}")
        for key in ("value", "source"):
            if key not in entry:
                raise VehicleDataError(f"{where}: missing '{key}'")
        out["values"][name] = entry["value"]
        out["units"][name] = entry.get("unit", out["units"].get(name, "-"))
        out["sources"][name] = entry["source"]
        if "prior_sd" in entry or "prior_source" in entry:
            if "prior_sd" not in entry or "prior_source" not in entry:
                raise VehicleDataError(f"{where}: prior_sd and prior_source go together (the prior and its source)")
            out["priors"][name] = (entry["prior_sd"], entry["prior_source"])
        else:
            out["priors"].pop(name, None)   # a new value without a prior: its own (none)
    priors_in = doc.get("priors", {})
    if not isinstance(priors_in, dict):
        raise VehicleDataError(f"{path}: [priors] must be a table")
    for name, entry in priors_in.items():
        where = f"{path}: priors.{name}"
        if name not in valid:
            raise VehicleDataError(f"{where}: unknown parameter name")
        if not isinstance(entry, dict) or set(entry) != {"sd", "source"}:
            raise VehicleDataError(f"{where}: expected {{ sd = ..., source = \"...\" }}")
        out["priors"][name] = (entry["sd"], entry["source"])
    return out


def load_vehicle(name_or_path: str | Path = "ffad") -> Vehicle:
    """Load a built-in vehicle by name (``ffad``, ``ffad-as-printed``) or a TOML file by path."""
    path = _resolve(name_or_path)
    raw = _raw(path)
    head = raw["vehicle"]
    from ffad_opt.timing import check_values

    for key in ("name", "elevator", "thrust_model"):
        if key not in head:
            raise VehicleDataError(f"{path}: missing vehicle.{key}")
    n_modes, surfaces, stations = check_layout(head.get("modes", N_MODES), head.get("surfaces", list(SURFACES)),
                                               head.get("stations", list(STATIONS)), str(path))
    # per-surface timing names are those of the vehicle's own surfaces (FFAD: SURFACES, unchanged)
    timing = check_values({k: v for k, (v, _) in raw["timing"].items()}, surfaces, f"{path}: [timing]")
    params = {k: v for k, v in raw["values"].items() if k in set(parameter_names(n_modes, surfaces, stations))}
    return Vehicle(
        n_modes=n_modes, surfaces=surfaces, stations=stations, mode_names=tuple(head.get("mode_names", ())),
        imu=head.get("imu", "mean-axes"),
        name=str(head["name"]), description=str(head.get("description", "")),
        reference=str(head.get("reference", "")), elevator=str(head["elevator"]),
        thrust_model=str(head["thrust_model"]), params=params,
        units=MappingProxyType(raw["units"]), sources=MappingProxyType(raw["sources"]),
        calibration=MappingProxyType(raw["calibration"]), path=str(path), files=raw["files"],
        timing=MappingProxyType(timing), timing_sources=MappingProxyType({k: s for k, (_, s) in raw["timing"].items()}),
        priors=MappingProxyType({k: sd for k, (sd, _) in raw["priors"].items()}),
        prior_sources=MappingProxyType({k: src for k, (_, src) in raw["priors"].items()}),
    )
