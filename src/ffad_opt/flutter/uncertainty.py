"""Flutter boundary of an identified vehicle, with intervals: delta method and Monte Carlo.

``flutter-boundary --identified ID.json`` reads an ``identify --json`` result: the estimates
(``parameters[].estimate``) and their covariance (``covariance: {names, cramer_rao,
corrected}``; ``corrected`` by default).  The vehicle with those estimates is solved as usual,
and at every flutter point the exact sensitivities of :mod:`.sensitivity` give

* the **delta-method** interval ``V_f +- z sqrt(g^T C g)``, ``g = dV_f/dtheta`` (and the same for
  the frequency), ``z`` the normal quantile of the confidence level;
* with ``monte_carlo=N``, **sample quantiles** of the boundary re-solved at N parameter draws
  ``theta_j = theta_hat + L xi_j`` (``C = L L^T``; ``xi_j`` standard normal from the draw's own
  seed, :func:`ffad_opt.distributed.task_rng` keyed by the draw index), which shows where the
  first-order interval is not enough.  Draws run in chunks on Dask (:mod:`ffad_opt.distributed`);
  the result for a seed does not depend on the worker count.

Only vehicle parameters enter: the identification's nuisance quantities (initial states
``x0_*``, output biases ``bias_*``, the thrust offset) are marginalised out (their rows and
columns of the covariance are dropped, which is exact for a Gaussian).

Bad input is an :class:`~ffad_opt.errors.InputError` naming the file and the field: a file of
another vehicle, a covariance that is not symmetric positive semi-definite, a free parameter the
vehicle does not have; an identification that did not converge (unless accepted); covariance
names that do not match the parameter list.  The limits of the intervals (minimum Monte Carlo
draws, cost estimate, delta-interval checks) are :mod:`.interval_limits`.

Size: ~510 lines, one concept (the boundary of an identified vehicle with its intervals): the ID
file, the delta method, the Monte Carlo draws and the result share ``IdentifiedParameters`` and
``PointInterval``; the interval limits and the sensitivities are in their own modules.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ffad_opt import atmosphere
from ffad_opt.distributed import chunk_ranges, map_tasks, task_rng
from ffad_opt.errors import InputError
from ffad_opt.json_files import read_json_object
from ffad_opt.units import FPS_TO_KT
from ffad_opt.vehicle import PARAMETER_NAMES

from .interval_limits import (DRAWS_PER_TASK, MAX_HALF_WIDTH_FRACTION, MC_MAX_BYTES, MC_MAX_SECONDS,  # noqa: F401
                              MIN_TAIL_DRAWS, UNSOLVED_WARNING, check_draws, format_estimate, interval_checks,
                              min_draws, monte_carlo_estimate, normal_quantile, unsolved_warning)
from .sensitivity import BoundarySensitivity, ResolveProblem, resolve_points

__all__ = ["COVARIANCE_KINDS", "IdentifiedParameters", "PointInterval", "UncertainBoundary", "read_identified",
           "apply_consider", "delta_interval", "draw_parameters", "format_intervals", "identified_from_result", "identified_intervals",
           "monte_carlo", "select_identified", "uncertain_boundary"]

COVARIANCE_KINDS = {"corrected": "corrected", "cramer-rao": "cramer_rao"}
"""CLI name -> JSON key of the identify ``covariance`` field."""
NUISANCE_PREFIXES = ("x0_", "bias_")
NUISANCE_NAMES = ("thrust_offset",)
MAX_COVARIANCE_ENTRY = 1e100
"""Largest covariance entry read (a number no estimate's variance reaches; beyond it the delta
method's ``g^T C g`` and the eigen-factor overflow)."""


# ---------------------------------------------------------------------------------- ID files
@dataclass(frozen=True)
class IdentifiedParameters:
    """Identified vehicle parameters: estimates and covariance (vehicle units)."""

    path: str
    vehicle: str
    names: tuple
    estimates: np.ndarray
    covariance: np.ndarray
    kind: str                      # JSON key used: "corrected" or "cramer_rao"
    nuisance: tuple = ()           # names dropped (initial states, biases, thrust offset)
    warnings: tuple = ()           # about the identification (e.g. accepted although not converged)
    #: the identification's adequacy verdict ``{adequate, tests}`` (identify JSON ``adequacy``);
    #: None: the file records none ("adequacy unknown")
    adequacy: dict | None = None
    #: the identify JSON's ``consider`` block (``dtheta_dc``: the estimates' sensitivity to the
    #: parameters held fixed, ``identify --consider``); None: not recorded
    consider: dict | None = None
    #: the identify JSON's ``prior_update`` block (the joint estimate with the considered
    #: parameters updated by the data, ``identify --consider``); None: not recorded
    prior_update: dict | None = None
    #: the identification method of the file (``"oem"``, ``"fem"`` ...; None: not recorded)
    method: str | None = None

    def adequacy_dict(self) -> dict:
        """The verdict as every point carries it: the file's, or ``adequate: null`` with a note."""
        if self.adequacy is not None:
            return dict(self.adequacy)
        from ffad_opt.identify.core.adequacy import UNKNOWN

        return {"adequate": None, "tests": [], "note": f"{UNKNOWN}: the ID file records no adequacy verdict "
                "(identify --json writes one for FFAD logs); the interval assumes the model fits"}

    @property
    def stderr(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def factor(self) -> np.ndarray:
        """L with ``L L^T = C`` (Cholesky; eigen-factor if C is only semi-definite)."""
        C = self.covariance
        try:
            return np.linalg.cholesky(C)
        except np.linalg.LinAlgError:
            w, U = np.linalg.eigh(C)
            return U * np.sqrt(np.clip(w, 0.0, None))[None, :]

    def as_dict(self, units=None) -> dict:
        units = units or {}
        return {"file": self.path, "vehicle": self.vehicle, "covariance": self.kind,
                "parameters": [{"name": n, "estimate": float(v), "stderr": float(s), "unit": units.get(n, "-")}
                               for n, v, s in zip(self.names, self.estimates, self.stderr)],
                "marginalised": list(self.nuisance), "warnings": list(self.warnings)}


def _is_nuisance(name: str, kind: str | None) -> bool:
    return (kind in ("x0", "bias", "noise") or name.startswith(NUISANCE_PREFIXES) or name in NUISANCE_NAMES)


def _vehicle_names(vehicle_name: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(parameter names, timing element names)`` of the vehicle ``vehicle_name`` (the FFAD's
    :data:`PARAMETER_NAMES` for the FFAD; a family member's own layout otherwise).  Timing elements
    (servo, delay, sensor filter) do not enter the flutter boundary: they are marginalised out."""
    from ffad_opt.timing import timing_names
    from ffad_opt.vehicle import SURFACES, load_vehicle, parameter_names

    try:
        v = load_vehicle(vehicle_name)
    except Exception:   # noqa: BLE001 - an unknown name: the FFAD's names (the old behaviour)
        return PARAMETER_NAMES, timing_names(SURFACES)
    if all(n in v.params for n in PARAMETER_NAMES):
        return PARAMETER_NAMES, timing_names(v.surfaces)
    return parameter_names(v.n_modes, v.surfaces, v.stations), timing_names(v.surfaces)


def check_psd(C: np.ndarray, where: str) -> None:
    """Symmetric (to 1e-8 of its largest entry) and no eigenvalue below -1e-10 of the largest."""
    scale = float(np.abs(C).max()) if C.size else 0.0
    if not np.all(np.isfinite(C)):
        raise InputError(f"{where}: covariance has non-finite entries")
    if scale > MAX_COVARIANCE_ENTRY:   # its quadratic forms and eigenvalues would overflow
        raise InputError(f"{where}: covariance has an entry of {scale:.3g}, beyond any variance of vehicle "
                         f"parameters (limit {MAX_COVARIANCE_ENTRY:g})")
    if np.abs(C - C.T).max(initial=0.0) > 1e-8 * max(scale, 1e-300):
        raise InputError(f"{where}: covariance is not symmetric")
    w = np.linalg.eigvalsh(0.5 * (C + C.T)) if C.size else np.zeros(0)
    if w.size and w.min() < -1e-10 * max(w.max(), 0.0) - 1e-300:
        raise InputError(f"{where}: covariance is not positive semi-definite (eigenvalue {w.min():.3g}; "
                         f"largest {w.max():.3g})")


def convergence_warnings(doc: dict, where: str, accept_unconverged: bool = False) -> tuple:
    """The ID file's ``converged`` flag: ``false`` (``identify`` exit status 3, the estimates are the
    last iterate) is refused unless ``accept_unconverged``, then it is a warning; a file that does
    not record it gets a warning."""
    conv = doc.get("converged")
    if conv is None:
        return (f"{where}: the file does not record whether the identification converged (no 'converged' "
                "field, as identify --json writes): the prediction assumes it did",)
    if conv is True:
        return ()
    why = doc.get("message") if isinstance(doc.get("message"), str) else "not converged"
    if not accept_unconverged:
        raise InputError(f"{where}: the identification did not converge ({why}; identify exit status 3): its "
                         "estimates are the last iterate and its covariance is not that of an estimate; identify again (more "
                         "--max-iter) or give --accept-unconverged to predict from it anyway")
    return (f"{where}: the identification did not converge ({why}); predicted from its last iterate because of "
            "--accept-unconverged: the estimates and intervals are not those of a converged estimate",)


def check_covariance_names(names, params: list, C: np.ndarray, key: str, where: str) -> None:
    """Cross-check ``covariance.names`` against the ``parameters`` list: every estimated vehicle
    parameter must have a row, and where a parameter records its standard error (``stderr`` for
    ``cramer_rao``, ``stderr_corrected`` for ``corrected``) the matrix diagonal of its name must
    give it (to 1e-6 relative) - a permuted ``names`` list or an edited matrix is refused."""
    col = "stderr" if key == "cramer_rao" else "stderr_corrected"
    index = {n: i for i, n in enumerate(names)}
    for p in params:
        if not isinstance(p, dict) or not isinstance(p.get("name"), str):
            continue
        n = p["name"]
        if n not in index:
            if n in PARAMETER_NAMES and not _is_nuisance(n, p.get("kind")):
                raise InputError(f"{where}: parameter {n!r} has an estimate in 'parameters' but no row in "
                                 f"covariance.names ({', '.join(names)}): the file is inconsistent")
            continue
        sd = p.get(col)
        if isinstance(sd, bool) or not isinstance(sd, (int, float)) or not math.isfinite(sd):
            continue
        got = math.sqrt(max(float(C[index[n], index[n]]), 0.0))
        if abs(got - float(sd)) > 1e-6 * max(abs(float(sd)), got) + 1e-300:
            raise InputError(f"{where}: covariance.{key} does not match covariance.names: the diagonal entry of "
                             f"{n!r} gives a standard error {got:.6g}, 'parameters' records {col} {float(sd):.6g} "
                             "(names permuted or the matrix edited?)")


def read_identified(path, vehicle_name: str, kind: str = "corrected",
                    accept_unconverged: bool = False) -> IdentifiedParameters:
    """Read an ``identify --json`` file for vehicle ``vehicle_name`` (see the module doc).

    An identification that did not converge is refused unless ``accept_unconverged``
    (:func:`convergence_warnings`); the covariance is cross-checked against the parameter list
    (:func:`check_covariance_names`) and reindexed by name."""
    where = f"--identified {path}"
    if kind not in COVARIANCE_KINDS:
        raise InputError(f"--covariance {kind!r}: choose {' or '.join(COVARIANCE_KINDS)}")
    key = COVARIANCE_KINDS[kind]
    doc = read_json_object(path, where, "the JSON object written by identify --json")
    model = doc.get("model")
    if model is not None and model not in ("ffad", "vehicle-linear"):
        raise InputError(f"{where}: identified on model {model!r}, not a vehicle of the FFAD family")
    veh = doc.get("vehicle")
    if veh != vehicle_name:
        raise InputError(f"{where}: identified on vehicle {veh!r}, not {vehicle_name!r} (--vehicle)")
    cov = doc.get("covariance")
    if not isinstance(cov, dict):
        raise InputError(f"{where}: no 'covariance' object {{names, cramer_rao, corrected}} "
                         "(written by identify --json)")
    names = cov.get("names")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names) or not names:
        raise InputError(f"{where}: covariance.names must be a non-empty list of parameter names")
    if len(set(names)) != len(names):
        raise InputError(f"{where}: covariance.names repeats a name")
    if key not in cov or cov[key] is None:
        raise InputError(f"{where}: no covariance.{key} matrix")
    try:
        C = np.array(cov[key], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{where}: covariance.{key} is not a numeric matrix") from None
    if C.shape != (len(names), len(names)):
        raise InputError(f"{where}: covariance.{key} is {'x'.join(map(str, C.shape))}, "
                         f"expected {len(names)}x{len(names)} (covariance.names)")
    check_psd(C, f"{where}: covariance.{key}")
    params = doc.get("parameters")
    if not isinstance(params, list):
        raise InputError(f"{where}: no 'parameters' list (the estimates)")
    est, kinds = {}, {}
    for p in params:
        if isinstance(p, dict) and isinstance(p.get("name"), str):
            est[p["name"]] = p.get("estimate")
            kinds[p["name"]] = p.get("kind")
    check_covariance_names(names, params, C, key, where)
    warns = convergence_warnings(doc, where, accept_unconverged)
    ident = select_identified(names, est, C, vehicle_name, key, str(path), kinds, where)
    cons = doc.get("consider")
    if cons is not None and not (isinstance(cons, dict) and isinstance(cons.get("dtheta_dc", {}), dict)):
        raise InputError(f"{where}: 'consider' must be an object {{names, prior_sd, dtheta_dc}} "
                         "(written by identify --consider)")
    pu = doc.get("prior_update")
    if pu is not None and not (isinstance(pu, dict) and isinstance(pu.get("prior_sd"), dict)
                               and isinstance(pu.get("names"), list) and isinstance(pu.get("values"), dict)):
        raise InputError(f"{where}: 'prior_update' must be an object {{names, prior_sd, values, covariance_...}} "
                         "(written by identify --consider)")
    return replace(ident, warnings=ident.warnings + warns, adequacy=_read_adequacy(doc.get("adequacy"), where),
                   consider=cons, prior_update=pu,
                   method=doc.get("method") if isinstance(doc.get("method"), str) else None)


def updated_identified(ident: IdentifiedParameters, vehicle):
    """``(ident', update)``: the ID file's joint estimate with the considered parameters
    updated by the data (``prior_update``, :mod:`ffad_opt.identify.core.prior_update`) as the
    identified parameters (names, estimates, joint covariance of the file's kind), and the
    :class:`~ffad_opt.identify.core.prior_update.PriorUpdate`; ``(ident, None)`` when the file
    has none.  Its free parameters must be the file's and its priors the vehicle's."""
    from ffad_opt.identify.core.prior_update import PriorUpdate

    doc = ident.prior_update
    if doc is None:
        return ident, None
    where = ident.path
    try:
        pu = PriorUpdate.from_dict(doc, vehicle.priors)
    except (KeyError, TypeError, ValueError, OverflowError) as e:
        raise InputError(f"{where}: prior_update is malformed ({e})") from None
    if tuple(pu.free) != tuple(ident.names):
        raise InputError(f"{where}: prior_update's free parameters {', '.join(pu.free)} are not the estimates "
                         f"{', '.join(ident.names)}")
    n = len(pu.names)
    for key, C in (*pu.covariance.items(), *pu.data.items()):
        if C.shape != (n, n) or not np.all(np.isfinite(C)):
            raise InputError(f"{where}: prior_update covariance ({key}) is not a finite {n}x{n} matrix")
    if pu.prior_columns.shape != (n, len(pu.considered)) or not np.all(np.isfinite(pu.values)):
        raise InputError(f"{where}: prior_update is malformed (prior_columns or values)")
    pri = dict(vehicle.priors)
    off = [c for c, sd in zip(pu.considered, pu.sd) if c not in pri or not math.isclose(float(pri[c]), float(sd),
                                                                                        rel_tol=1e-9)]
    if off:
        raise InputError(f"{where}: prior_update was made with other priors than vehicle {vehicle.name!r} has "
                         f"({', '.join(off[:4])}{', ...' if len(off) > 4 else ''}): identify --consider again")
    nf = len(pu.free)
    moved = [c for j, c in enumerate(pu.considered)
             if not math.isclose(float(pu.start[nf + j]), float(vehicle.params[c]), rel_tol=1e-9, abs_tol=1e-15)]
    if moved:
        raise InputError(f"{where}: prior_update's prior means are not vehicle {vehicle.name!r}'s values "
                         f"({', '.join(moved[:4])}{', ...' if len(moved) > 4 else ''}): identify --consider again")
    key = "corrected" if ident.kind == "corrected" else "cramer-rao"
    C = np.asarray(pu.covariance[key], float)
    check_psd(C, f"{where}: prior_update covariance ({key})")
    warns = ident.warnings
    if not pu.converged:
        warns = warns + (f"the update of the considered parameters recorded in {where} did not converge "
                         f"({pu.iterations} iterations): its values are the last iterate",)
    return replace(ident, names=pu.names, estimates=np.asarray(pu.values, float), covariance=0.5 * (C + C.T),
                   warnings=warns), pu


def apply_update(ub: UncertainBoundary, update, alone: UncertainBoundary | None, vehicle) -> None:
    """Split the intervals of ``ub`` (solved at the updated estimate with the joint covariance,
    :func:`updated_identified`) into the noise and the priors' parts
    (:func:`.consider.update_point`); ``alone`` the boundary of the estimates alone (the
    considered parameters at the vehicle values, the file's own covariance): its point of the
    same altitude and genesis gives the estimated-only interval."""
    from .consider import update_point

    key = "corrected" if ub.identified.kind == "corrected" else "cramer-rao"
    z = normal_quantile(ub.confidence)
    same = {}
    if alone is not None:
        for p0, iv0 in zip(alone.result.points, alone.intervals):
            same.setdefault((round(p0.altitude_ft, 6), p0.genesis_mode), (p0.speed_ktas, iv0.speed_ktas_stderr))
    for pt, iv in zip(ub.result.points, ub.intervals):
        d = {"speed_ktas": pt.speed_ktas}
        update_point(d, iv.speed_ktas_sensitivity, update, key, same.get((round(pt.altitude_ft, 6), pt.genesis_mode)), z)
        iv.speed_ktas_interval_estimated = d.get("speed_ktas_interval_estimated")
        iv.speed_ktas_estimated = d.get("speed_ktas_estimated")
        iv.variance = d["variance"]
    ub.consider = {"parameters": {c: {"prior_sd": float(vehicle.priors[c]), "unit": vehicle.units.get(c, "-"),
                                      "source": vehicle.prior_sources.get(c, "")} for c in update.considered},
                   "mode": "update",
                   "estimate_sensitivity": "the joint estimate with the considered parameters updated by the data "
                                           "(ID file prior_update, identify --consider)",
                   "updated_values": dict(zip(update.considered, map(float, update.values[len(update.free):])))}


def _read_adequacy(doc, where: str) -> dict | None:
    """The ID file's ``adequacy`` object (``{adequate: bool, tests: [...]}``) or None when absent;
    anything else is refused in one line."""
    if doc is None:
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get("adequate"), bool) \
            or not isinstance(doc.get("tests", []), list):
        raise InputError(f"{where}: 'adequacy' must be an object {{adequate: true|false, tests: [...]}} "
                         "(written by identify --json)")
    return {"adequate": doc["adequate"], "tests": [t for t in doc.get("tests", []) if isinstance(t, dict)]}


def select_identified(names, estimates, covariance, vehicle_name: str, kind: str, source: str = "",
                      kinds=None, where: str | None = None) -> IdentifiedParameters:
    """The vehicle parameters among ``names`` (covariance order) with their estimates
    (``estimates``: name -> value) and covariance block; nuisance quantities (``x0_*``,
    ``bias_*``, thrust offset, or ``kinds[name]`` x0/bias) are marginalised out.  Used for ID
    files and for estimates in memory (:func:`identified_from_result`)."""
    where = where or (source or "identified parameters")
    names = list(names)
    C = np.asarray(covariance, float)
    kinds = kinds or {}
    keep, drop = [], []
    pnames, tnames = _vehicle_names(vehicle_name)
    pnames, tnames = set(pnames), set(tnames)
    for i, n in enumerate(names):
        if _is_nuisance(n, kinds.get(n)) or n in tnames:
            drop.append(n)
        elif n in pnames:
            keep.append(i)
        else:
            raise InputError(f"{where}: free parameter {n!r} is not a parameter of vehicle {vehicle_name!r}")
    if not keep:
        raise InputError(f"{where}: no vehicle parameter among the estimated ones ({', '.join(names)})")
    values = []
    for i in keep:
        v = estimates.get(names[i])
        if not isinstance(v, (int, float, np.floating)) or isinstance(v, bool) or not math.isfinite(v):
            raise InputError(f"{where}: no finite estimate of {names[i]!r} in 'parameters'")
        values.append(float(v))
    ix = np.array(keep)
    return IdentifiedParameters(path=source, vehicle=vehicle_name, names=tuple(names[i] for i in keep),
                                estimates=np.array(values), covariance=C[np.ix_(ix, ix)].copy(), kind=kind,
                                nuisance=tuple(drop))


def identified_from_result(result, vehicle_name: str, kind: str = "corrected",
                           source: str = "") -> IdentifiedParameters:
    """:class:`IdentifiedParameters` of an ``identify`` estimation result in memory
    (``names``, ``values``, ``covariance`` = Cramer-Rao, ``covariance_corrected``)."""
    if kind not in COVARIANCE_KINDS:
        raise InputError(f"covariance {kind!r}: choose {' or '.join(COVARIANCE_KINDS)}")
    key = COVARIANCE_KINDS[kind]
    C = getattr(result, "covariance_corrected", None) if key == "corrected" else result.covariance
    if C is None:
        raise InputError(f"{source or 'identification'}: no {key} covariance in the estimation result")
    C = np.asarray(C, float)
    check_psd(C, f"{source or 'identification'}: covariance.{key}")
    kinds = {n: getattr(p, "kind", None) for n, p in getattr(result, "params", {}).items()}
    return select_identified(result.names, dict(zip(result.names, map(float, result.values))), C, vehicle_name,
                             key, source, kinds)


# ---------------------------------------------------------------------------------- intervals
def delta_interval(value: float, grad, cov, z: float):
    """(lo, hi, stderr) of ``value +- z sqrt(grad^T cov grad)``."""
    g = np.asarray(grad, float)
    s = math.sqrt(max(float(g @ cov @ g), 0.0))
    return value - z * s, value + z * s, s


@dataclass
class PointInterval:
    """Uncertainty of one flutter point (KTAS, rad/s)."""

    speed_ktas_interval: list
    speed_keas_interval: list
    frequency_radps_interval: list
    speed_ktas_stderr: float
    frequency_radps_stderr: float
    speed_ktas_sensitivity: dict
    frequency_radps_sensitivity: dict
    monte_carlo: dict | None = None
    #: what is wrong with the delta-method interval (:func:`interval_checks`); empty if nothing
    warnings: list = field(default_factory=list)
    #: with considered parameters (:func:`apply_consider`): the variance split and the
    #: estimated-only interval (the interval fields above are then the total ones)
    variance: dict | None = None
    speed_ktas_interval_estimated: list | None = None
    #: with the considered parameters updated (:func:`apply_update`): the point of the estimates alone
    speed_ktas_estimated: float | None = None

    @property
    def suspect(self) -> bool:
        return bool(self.warnings)

    def as_dict(self) -> dict:
        d = {"speed_ktas_interval": self.speed_ktas_interval, "speed_keas_interval": self.speed_keas_interval,
             "frequency_radps_interval": self.frequency_radps_interval,
             "speed_ktas_stderr": self.speed_ktas_stderr, "frequency_radps_stderr": self.frequency_radps_stderr,
             "speed_ktas_sensitivity": self.speed_ktas_sensitivity,
             "frequency_radps_sensitivity": self.frequency_radps_sensitivity,
             "interval_suspect": self.suspect, "interval_warnings": list(self.warnings)}
        if self.variance is not None:
            d["speed_ktas_interval_estimated"] = self.speed_ktas_interval_estimated
            if self.speed_ktas_estimated is not None:
                d["speed_ktas_estimated"] = self.speed_ktas_estimated
            d["variance"] = self.variance
        if self.monte_carlo is not None:
            d["speed_ktas_mc_interval"] = self.monte_carlo["speed_ktas_interval"]
            d["frequency_radps_mc_interval"] = self.monte_carlo["frequency_radps_interval"]
            d["monte_carlo"] = {k: v for k, v in self.monte_carlo.items()
                                if k not in ("speed_ktas_interval", "frequency_radps_interval")}
            msg = unsolved_warning(int(self.monte_carlo.get("draws", 0)), int(self.monte_carlo.get("solved", 0)))
            if msg is not None:
                d["monte_carlo"]["warning"] = msg
        return d


# ---------------------------------------------------------------------------------- Monte Carlo
def draw_parameters(theta_hat, factor, seed: int, draws) -> np.ndarray:
    """Parameter draws (rows) ``theta_hat + L xi_j``, ``xi_j`` from the seed of draw index j."""
    theta_hat = np.asarray(theta_hat, float)
    L = np.asarray(factor, float)
    return np.array([theta_hat + L @ task_rng(seed, j).standard_normal(L.shape[1]) for j in draws]
                    ).reshape(-1, theta_hat.size)


def monte_carlo_task(draws: range, prob: ResolveProblem, theta_hat, factor, seed: int):
    """One Dask task: the boundary re-solved at the draws ``draws`` -> (V ft/s, |omega| rad/s)."""
    return resolve_points(prob, draw_parameters(theta_hat, factor, seed, draws))


def monte_carlo(prob: ResolveProblem, ident: IdentifiedParameters, n_draws: int, seed: int = 0, client=None,
                progress=None, draws_per_task: int = DRAWS_PER_TASK):
    """(V (n_draws, points) ft/s, |omega| rad/s) at ``n_draws`` draws from the identified covariance."""
    if isinstance(n_draws, bool) or not (isinstance(n_draws, int) and 2 <= n_draws <= 10_000_000):
        raise InputError(f"--monte-carlo {n_draws!r}: number of draws must be at least 2 (and at least "
                         "min_draws(confidence) for quantiles that are printed)")
    out = map_tasks(monte_carlo_task, chunk_ranges(n_draws, draws_per_task), client=client, progress=progress,
                    shared=(prob, ident.estimates, ident.factor(), int(seed)))
    return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])


def _mc_summary(v_kt, w, confidence):
    ok = np.isfinite(v_kt) & np.isfinite(w)
    q = (0.5 - 0.5 * confidence, 0.5 + 0.5 * confidence)
    if ok.sum() < min_draws(confidence):     # too few solved draws for these quantiles
        return {"speed_ktas_interval": None, "frequency_radps_interval": None, "draws": int(v_kt.size),
                "solved": int(ok.sum()), "minimum_draws": min_draws(confidence)}
    return {"speed_ktas_interval": [float(x) for x in np.quantile(v_kt[ok], q)],
            "frequency_radps_interval": [float(x) for x in np.quantile(w[ok], q)],
            "speed_ktas_median": float(np.median(v_kt[ok])), "speed_ktas_std": float(np.std(v_kt[ok], ddof=1)),
            "frequency_radps_std": float(np.std(w[ok], ddof=1)),
            "draws": int(v_kt.size), "solved": int(ok.sum()), "minimum_draws": min_draws(confidence)}


# ---------------------------------------------------------------------------------- the result
@dataclass
class UncertainBoundary:
    """A :class:`~ffad_opt.flutter.results.BoundaryResult` with an interval at every point."""

    result: object
    identified: IdentifiedParameters
    confidence: float
    intervals: list                 # PointInterval per result.points
    monte_carlo: dict = field(default_factory=dict)  # {draws, seed, workers | scheduler, seconds}
    units: dict = field(default_factory=dict)
    consider: dict = field(default_factory=dict)     # considered parameters (apply_consider)

    def adequacy_line(self) -> str | None:
        """The warning line of the identification's adequacy (None when adequate)."""
        from ffad_opt.identify.core.adequacy import adequacy_warning

        line = adequacy_warning(self.identified.adequacy_dict())
        return None if line is None else f"{self.identified.path or 'identification'}: {line}"

    def warnings(self) -> list:
        """The identification's warnings and adequacy, then one per suspect interval (:func:`interval_checks`)."""
        out = list(self.identified.warnings)
        if self.adequacy_line() is not None:
            out.append(self.adequacy_line())
        for p, iv in zip(self.result.points, self.intervals):
            for w in iv.warnings:
                out.append(f"at {p.altitude_ft:g} ft the {p.branch} flutter onset at {p.speed_ktas:.2f} KTAS: {w}")
        out += [str(n) for n in self.monte_carlo.get("notes", ())]
        if self.consider.get("note"):
            out.append(self.consider["note"])
        return out

    def as_dict(self) -> dict:
        d = self.result.as_dict()
        verdict = self.identified.adequacy_dict()
        for pd, iv in zip(d["points"], self.intervals):
            pd.update(iv.as_dict())
            pd["adequacy"] = verdict
        for rd in d.get("unstable_at_range_limits", []):
            rd.update({"speed_ktas_interval": None, "interval_note": "no interval: the onset is at or below the "
                       "lower range limit, outside the range searched (not solved)"})
        d["warnings"] = list(d.get("warnings", [])) + self.warnings()
        d["identified"] = {**self.identified.as_dict(self.units), "adequacy": verdict, "confidence": self.confidence,
                           "interval_method": "delta method (exact implicit-function sensitivities)"}
        if self.monte_carlo:
            d["identified"]["monte_carlo"] = dict(self.monte_carlo)
        if self.consider:
            d["identified"]["considered"] = dict(self.consider)
        return d


def uncertain_boundary(solver, result, ident: IdentifiedParameters, confidence: float = 0.95, n_draws: int = 0,
                       seed: int = 0, client=None, progress=None, units=None) -> UncertainBoundary:
    """Intervals for every point of ``result`` (solved by ``solver`` at the identified estimates)."""
    z = normal_quantile(confidence)
    bs = BoundarySensitivity(solver.fm, ident.names)
    if not np.allclose(bs.theta, ident.estimates, rtol=1e-12, atol=0.0):
        raise InputError("the flutter boundary was not solved at the identified estimates")
    sens = bs.all(result.points)
    cov = ident.covariance
    intervals = []
    for pt, s in zip(result.points, sens):
        gv = s.dspeed_fps * FPS_TO_KT
        lo, hi, sv = delta_interval(pt.speed_ktas, gv, cov, z)
        wlo, whi, sw = delta_interval(pt.frequency_radps, s.dfrequency_radps, cov, z)
        r = math.sqrt(float(atmosphere.density_ratio(pt.altitude_ft)))
        div = next((d for d in getattr(result, "divergence", []) if d["altitude_ft"] == pt.altitude_ft), None)
        intervals.append(PointInterval(
            speed_ktas_interval=[lo, hi], speed_keas_interval=[lo * r, hi * r],
            frequency_radps_interval=[wlo, whi], speed_ktas_stderr=sv, frequency_radps_stderr=sw,
            speed_ktas_sensitivity=dict(zip(ident.names, map(float, gv))),
            frequency_radps_sensitivity=dict(zip(ident.names, map(float, s.dfrequency_radps))),
            warnings=interval_checks(pt, (lo, hi), (wlo, whi), result.speed_range_kt, div, confidence)))
    mc = {}
    if n_draws and result.points:
        import time

        t0 = time.perf_counter()
        V, W = monte_carlo(ResolveProblem.of(bs, sens), ident, n_draws, seed, client, progress)
        for k, iv in enumerate(intervals):
            iv.monte_carlo = _mc_summary(V[:, k] * FPS_TO_KT, W[:, k], confidence)
        mc = {"draws": int(n_draws), "seed": int(seed), "seconds": time.perf_counter() - t0,
              "minimum_draws": min_draws(confidence),
              "method": "Newton re-solve of every point at each draw from the first-order prediction"}
    return UncertainBoundary(result=result, identified=ident, confidence=confidence, intervals=intervals,
                             monte_carlo=mc, units=dict(units or {}))


def apply_consider(ub: UncertainBoundary, solver, vehicle) -> None:
    """Widen the intervals of ``ub`` by the parameters of ``vehicle`` with a prior that were not
    estimated (:mod:`.consider`): the estimates' sensitivity ``D`` to them from the ID file's
    ``consider`` block (``identify --consider``), their direct effect on the flutter points from
    the exact sensitivities.  Without the block ``D`` is taken as 0 (the direct effect only) and
    a note says so.  The Monte Carlo draws, when run, stay those of the estimates' covariance."""
    from ffad_opt.identify.core.consider import ConsiderSensitivity, considered_names

    from .consider import consider_point

    ident = ub.identified
    names = considered_names(vehicle, ident.names)
    if not names:
        return
    dd = (ident.consider or {}).get("dtheta_dc") or {}
    D = np.zeros((len(ident.names), len(names)))
    missing = []
    for j, c in enumerate(names):
        col = [dd.get(f, {}).get(c) if isinstance(dd.get(f), dict) else None for f in ident.names]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in col):
            D[:, j] = col
        else:
            missing.append(c)
    cs = ConsiderSensitivity(tuple(ident.names), names, np.array([float(vehicle.priors[c]) for c in names]), D)
    z = normal_quantile(ub.confidence)
    if ub.result.points:
        sens = BoundarySensitivity(solver.fm, names).all(ub.result.points)
        for pt, iv, sc in zip(ub.result.points, ub.intervals, sens):
            d = {"speed_ktas": pt.speed_ktas, "speed_ktas_interval": iv.speed_ktas_interval,
                 "speed_ktas_stderr": iv.speed_ktas_stderr, "frequency_radps": pt.frequency_radps,
                 "frequency_radps_stderr": iv.frequency_radps_stderr,
                 "frequency_radps_sensitivity": iv.frequency_radps_sensitivity}
            consider_point(d, iv.speed_ktas_sensitivity, sc, cs, z, pt.altitude_ft)
            iv.speed_ktas_interval_estimated = d["speed_ktas_interval_estimated"]
            iv.speed_ktas_interval, iv.speed_keas_interval = d["speed_ktas_interval"], d["speed_keas_interval"]
            iv.frequency_radps_interval = d["frequency_radps_interval"]
            iv.speed_ktas_stderr, iv.frequency_radps_stderr = d["speed_ktas_stderr"], d["frequency_radps_stderr"]
            iv.variance = d["variance"]
    ub.consider = {"parameters": {c: {"prior_sd": float(vehicle.priors[c]), "unit": vehicle.units.get(c, "-"),
                                      "source": vehicle.prior_sources.get(c, "")} for c in names},
                   "estimate_sensitivity": "from the ID file (identify --consider)" if not missing else
                   ("partly from the ID file" if len(missing) < len(names) else "not in the ID file")}
    if missing:
        ub.consider["note"] = (f"the ID file records no sensitivity of the estimates to {len(missing)} considered "
                               f"parameter(s) ({', '.join(missing[:4])}{', ...' if len(missing) > 4 else ''}): their "
                               "part of the intervals is their direct effect only (identify --consider writes the "
                               "rest)")


def identified_intervals(solver, result, ident: IdentifiedParameters, confidence: float = 0.95,
                         n_draws: int | None = None, seed: int = 0, workers: int | None = None,
                         scheduler: str | None = None, progress=None, units=None, accept_long_run: bool = False,
                         notify=None) -> UncertainBoundary:
    """:func:`uncertain_boundary` with the Monte Carlo draws (``n_draws``; None = none) on Dask: a
    local cluster of ``workers`` processes (default: the CPUs; 0 = this process) or the cluster at
    ``scheduler``.  What ``flutter-boundary --identified`` calls.

    ``n_draws`` must be at least :func:`min_draws` (200 at 95 %).  A local cluster gets at most
    the CPUs this process may use (more workers are clamped, with a note).  The run's time and
    memory are estimated (:func:`monte_carlo_estimate`); above :data:`MC_MAX_SECONDS` or
    :data:`MC_MAX_BYTES` it is refused unless ``accept_long_run``; ``notify(line)`` gets the
    estimate when it is above a minute, and the clamp note."""
    from ffad_opt.distributed import check_workers, dask_client, default_workers

    normal_quantile(confidence)
    check_workers(workers)
    if n_draws is None:
        if workers is not None or scheduler is not None:
            raise InputError("--workers / --scheduler run the Monte Carlo draws: give --monte-carlo N too")
        return uncertain_boundary(solver, result, ident, confidence, units=units)
    check_draws(n_draws, confidence)
    notes = []
    cpus = default_workers()
    if scheduler is None and workers is not None and workers > cpus:
        notes.append(f"--workers {workers}: this machine lets this process use {cpus} CPU(s); the local cluster "
                     f"runs {cpus} worker process(es) (more would only compete for them; the result does not "
                     "depend on the worker count)")
        workers = cpus
    if result.points:
        est = monte_carlo_estimate(n_draws, len(result.points), workers if workers is not None else cpus)
        if not accept_long_run and (est["seconds"] > MC_MAX_SECONDS or est["memory_bytes"] > MC_MAX_BYTES):
            raise InputError(f"{format_estimate(est)}, above the limit of {MC_MAX_SECONDS / 3600:g} h or "
                             f"{MC_MAX_BYTES / 1024 ** 3:g} GB: use fewer draws (the quantiles' sampling error falls "
                             "as 1/sqrt(N)) or give --accept-long-run")
        if notify is not None and est["seconds"] > 60.0:
            notify(format_estimate(est) + (" (a remote cluster: scaled by its workers)" if scheduler else ""))
    else:
        est = None
    if notify is not None:
        for n in notes:
            notify(n)
    with dask_client(workers=workers, scheduler=scheduler) as client:
        ub = uncertain_boundary(solver, result, ident, confidence, n_draws, seed, client, progress, units)
    where = ({"scheduler": str(scheduler)} if scheduler is not None
             else {"workers": int(workers if workers is not None else cpus)})
    ub.monte_carlo.update(where)
    if est is not None and ub.monte_carlo:
        ub.monte_carlo["estimate"] = {"seconds": est["seconds"], "memory_bytes": est["memory_bytes"]}
    if notes:
        ub.monte_carlo["notes"] = notes
    return ub


def format_intervals(ub: UncertainBoundary) -> str:
    """Text table of the intervals (below the boundary table of ``flutter-boundary``)."""
    pct = f"{100 * ub.confidence:g} %"
    ident = ub.identified
    lines = [f"identified parameters ({ident.path}, {ident.kind.replace('_', '-')} covariance): "
             + ", ".join(f"{n} = {v:.6g} +- {s:.3g}" for n, v, s in zip(ident.names, ident.estimates, ident.stderr))]
    if ident.nuisance:
        lines.append(f"marginalised (not vehicle parameters): {', '.join(ident.nuisance)}")
    limits = getattr(ub.result, "range_limits", [])
    if not ub.intervals and not limits:
        lines += [f"warning: {w}" for w in ub.warnings()]
        return "\n".join(lines)
    mc = any(iv.monte_carlo is not None for iv in ub.intervals)
    head = (f"{'altitude_ft':>11}  {'branch':<13} {'KTAS':>8} {pct + ' KTAS (delta)':>22} {'rad/s':>8} "
            f"{pct + ' rad/s (delta)':>22}")
    if mc:
        head += f" {pct + ' KTAS (MC)':>22}"
    lines.append(head)
    for p, iv in zip(ub.result.points, ub.intervals):
        lo, hi = iv.speed_ktas_interval
        wlo, whi = iv.frequency_radps_interval
        row = (f"{p.altitude_ft:>11g}  {p.branch:<13} {p.speed_ktas:>8.3f} {f'[{lo:.3f}, {hi:.3f}]':>22} "
               f"{p.frequency_radps:>8.3f} {f'[{wlo:.3f}, {whi:.3f}]':>22}")
        if mc:
            m = iv.monte_carlo or {}
            q = m.get("speed_ktas_interval")
            row += f" {(f'[{q[0]:.3f}, {q[1]:.3f}]' if q else 'n/a'):>22}"
        lines.append(row + ("  [!] see warning" if iv.suspect else ""))
    for r in limits:
        lines.append(f"{r.altitude_ft:>11g}  {r.branch:<13} {'<= ' + format(r.speed_ktas, '.3f'):>8} "
                     f"no interval: {r.kind} {r.speed_ktas:g} KTAS (onset at or below it, not solved)")
    if ub.intervals and ub.intervals[0].variance is not None:
        v = ub.intervals[0].variance
        top = ", ".join(f"{c['name']} {100 * c['fraction_of_total']:.0f} %" for c in v["largest_considered"][:3])
        how = ("updated by the data: joint estimate with the priors" if "updated" in str(v.get("method", ""))
               else "not estimated: consider covariance")
        lines.append(f"intervals include {len(ub.consider.get('parameters', {}))} considered parameters (vehicle "
                     f"priors, {how}): at the first point {100 * v['considered_fraction']:.0f} % of the "
                     f"variance is the priors' part" + (f" (largest: {top})" if top else ""))
        if v.get("if_known"):
            from .narrowing import if_known_line

            lines.append("at the first point: " + if_known_line(
                {"variance": v, "speed_ktas_stderr": ub.intervals[0].speed_ktas_stderr}))
    if ub.intervals:
        sens = ub.intervals[0].speed_ktas_sensitivity
        lines.append("speed sensitivities (kt per parameter unit) at the first point: "
                     + ", ".join(f"d/d{n} {v:+.4g}" for n, v in sens.items()))
    if ub.monte_carlo.get("draws") and ub.intervals:
        solved = min((iv.monte_carlo or {}).get("solved", 0) for iv in ub.intervals)
        lines.append(f"Monte Carlo: {ub.monte_carlo['draws']} draws (seed {ub.monte_carlo['seed']}; "
                     f"{pct} quantiles need at least {min_draws(ub.confidence)} solved), "
                     f"at least {solved} solved at every point")
        msg = unsolved_warning(int(ub.monte_carlo["draws"]), solved)
        if msg is not None:
            lines.append(f"warning: {msg}")
    lines += [f"warning: {w}" for w in ub.warnings()]
    return "\n".join(lines)
