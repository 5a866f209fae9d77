"""The campaign view: flutter predictions from the first k subcritical logs, k = 1..n.

Before each speed step of an envelope expansion the question is "from the logs flown so far,
where is flutter, and how sure are we?".  :func:`envelope` answers it for every prefix of the
logs in flight order:

1. **Model-based prediction.**  The free vehicle parameters are estimated jointly from logs
   1..k (:func:`~ffad_opt.identify.models.aeroelastic.problem.identify_ffad_logs`: one segment per log, each
   at its own condition).  The flutter boundary of the identified vehicle is solved at the
   campaign altitude (:class:`~ffad_opt.flutter.FlutterSolver`), and every point gets the
   delta-method interval from the identification covariance (colour-corrected by default)
   with the exact implicit-function sensitivities (:func:`~ffad_opt.flutter.uncertainty.uncertain_boundary`).
2. **Classical predictions from the same logs** (:mod:`ffad_opt.flutter.classical`).  Every
   log is also identified alone (the test point's own model, as a modal estimate of one test
   point would be) and its characteristic roots at the log's airspeed and altitude give the
   damping ratio of the flutter branch and the Zimmerman-Weissenburger margin of the branch
   with its coupling partner.  Test points 1..k are extrapolated in dynamic pressure: damping
   linear through the two highest points and quadratic through all, margin ``F = a q^2 + b q + c``.
3. The default (start) vehicle's own prediction is reported beside them, and, when the logs
   carry JSON sidecars with ``truth_parameters`` (simulated campaigns, :mod:`ffad_opt.campaign`),
   the truth's flutter points and every prediction's error.

Branches are named by genesis mode: ``eta1`` is body-freedom flutter (BFF, 1st bending with
the short period), ``eta2`` the 1st-torsion flutter (BT).  Speeds in KTAS (and KEAS), ft/s;
frequencies rad/s; dynamic pressure psf.  The table and the plot are :mod:`ffad_opt.envelope_report`.

Options beyond the default view (absent: the output is the earlier versions'): ``auto_structure``
(timing elements chosen per step, :func:`ffad_opt.identify.models.aeroelastic.structure_choice.choose_by_step`),
``modal_estimates`` / ``classical_from="record"`` (the record's model-free modal estimates,
:mod:`ffad_opt.modal_estimation`, beside the model's and as the classical extrapolations' input).

Size: over 500 lines because the test point, step and result types carry the JSON of those
options beside the default fields, and the step loop that fills them is one function; the
methods themselves live in their own modules.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from ffad_opt.errors import IdentificationError, InputError
from ffad_opt.units import FPS_TO_KT

__all__ = ["BRANCHES", "TestPoint", "StepPrediction", "EnvelopeResult", "envelope", "identification_method",
           "predict_flutter", "sidecar_truth"]

BRANCHES = {"eta1": "BFF", "eta2": "BT"}
"""Flutter branches predicted (genesis mode -> short name)."""
DAMPING_FITS = ("linear", "quadratic")
ALTITUDE_SPREAD_FT = 100.0
"""Logs whose altitudes span more than this are noted: the predictions are at one altitude."""


@dataclass(frozen=True)
class TestPoint:
    """One log as a classical test point: its condition and its own model's roots."""

    log: str
    airspeed_fps: float
    altitude_ft: float
    qbar_psf: float
    damping: dict          # genesis -> damping ratio of the branch (positive stable)
    margin: dict           # genesis -> Zimmerman-Weissenburger F with the partner, (rad/s)^4
    frequency_radps: dict  # genesis -> |Im lambda|
    #: ``--modal-estimates``: the model-free estimates of the record (:class:`~ffad_opt.modal_estimation.ModalEstimate`)
    modal: object = None
    #: genesis -> the test point's own model root of every branch computed (flutter branches and partners)
    roots: dict = field(default_factory=dict)

    @property
    def airspeed_ktas(self) -> float:
        return self.airspeed_fps * FPS_TO_KT

    def as_dict(self) -> dict:
        d = {"log": self.log, "airspeed_ktas": self.airspeed_ktas, "airspeed_fps": self.airspeed_fps,
             "zeta": self.damping.get("eta1"), "flutter_margin": self.margin.get("eta1"),
             "altitude_ft": self.altitude_ft, "qbar_psf": self.qbar_psf, "damping_ratio": dict(self.damping),
             "flutter_margin_radps4": dict(self.margin), "frequency_radps": dict(self.frequency_radps)}
        if self.modal is not None:
            d["modal_estimate"] = self.modal.as_dict()
            d["modal_estimate"]["flutter_margin_radps4"] = self.record_margin()
            d["modal_estimate"]["model"] = {g: {"frequency_radps": float(abs(r.imag)),
                                                "damping_ratio": float(-r.real / abs(r))}
                                            for g, r in self.roots.items()}
        return d

    def record_damping(self) -> dict:
        """Genesis -> the record's damping ratio of the branch (None: not estimated)."""
        return {g: (self.modal.modes[g].damping_ratio if self.modal is not None and g in self.modal.modes else None)
                for g in BRANCHES}

    def record_margin(self) -> dict:
        """Genesis -> the Zimmerman-Weissenburger margin of the record's roots of the branch and
        its partner (None when either is not estimated)."""
        from ffad_opt.flutter.classical import PARTNER_BRANCH, flutter_margin

        out = {}
        for g in BRANCHES:
            a = self.modal.eigenvalue(g) if self.modal is not None else None
            b = self.modal.eigenvalue(PARTNER_BRANCH[g]) if self.modal is not None else None
            out[g] = None if a is None or b is None else flutter_margin(a, b)
        return out


@dataclass
class StepPrediction:
    """Predictions from the first ``k`` logs."""

    k: int
    logs: list
    estimates: dict                  # free parameter -> value
    stderr: dict                     # free parameter -> standard error of the covariance used
    converged: bool
    points: dict                     # genesis -> prediction (speed, frequency, intervals)
    classical: dict                  # genesis -> {name: Extrapolation}
    test_points: list = field(default_factory=list)
    identify_s: float = 0.0
    #: the adequacy verdict of the joint identification (``{adequate, tests}``,
    #: :mod:`ffad_opt.identify.core.adequacy`); also on every point of ``points``
    adequacy: dict | None = None
    #: ``--auto-structure``: the :class:`~ffad_opt.identify.models.aeroelastic.structure_choice.StructureChoice` of this step
    structure: object = None
    #: the considered parameters updated by the data (``consider_mode = "update"``): the
    #: prediction's vehicle is the start vehicle with ``estimates`` and these
    #: (``{values, prior_sd, posterior_sd, iterations, converged}``); None otherwise
    considered_update: dict | None = None
    #: how the considered parameters entered this step's intervals: ``{mode, ...}`` with
    #: ``mode`` the one used (``"update"``, or ``"fixed"`` also when an update failed) and, held
    #: fixed, the linearisation of ``D`` (``linearisation``, ``noise_variance_factor``); None
    #: without considered parameters
    considered_effect: dict | None = None

    @property
    def adequate(self) -> bool | None:
        return None if self.adequacy is None else self.adequacy.get("adequate")

    def as_dict(self) -> dict:
        cl = {g: {n: e.as_dict() for n, e in c.items()} for g, c in self.classical.items()}
        d = {"k": self.k, "logs": list(self.logs), "estimates": dict(self.estimates),
             "stderr": dict(self.stderr), "converged": self.converged, "adequacy": self.adequacy,
             "prediction": self.points,
             "classical": cl.get("eta1", {}), "classical_bt": cl.get("eta2", {}),
             "test_points": [t.as_dict() for t in self.test_points], "identify_s": self.identify_s}
        if self.structure is not None:
            d["structure"] = self.structure.as_dict()
        if self.considered_update is not None:
            d["considered_update"] = self.considered_update
        if self.considered_effect is not None:
            d["considered_effect"] = self.considered_effect
        return d


@dataclass
class EnvelopeResult:
    vehicle: str
    free: tuple
    altitude_ft: float
    confidence: float
    covariance: str
    test_points: list
    steps: list
    default: dict                    # genesis -> the start vehicle's own prediction
    truth: dict | None = None        # genesis -> the truth's flutter point (from sidecars), if known
    units: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    elapsed_s: float = 0.0
    #: the joint identification of all the logs (``identify_ffad_logs``'s result; not in as_dict):
    #: what ``envelope --design-next`` designs the next test point from
    final: object = field(default=None, repr=False, compare=False)
    #: considered parameters (prior, not estimated): name -> {prior_sd, unit, source}
    considered: dict = field(default_factory=dict)
    #: ``--auto-structure``: the timing elements chosen after the last log (None: not asked)
    structure: object = None
    #: ``--modal-estimates`` / ``--classical-from``: what the classical extrapolations use (None: not asked)
    classical_from: str | None = None
    #: how the considered parameters entered (``"update"`` or ``"fixed"``, :data:`CONSIDER_MODES` resolved)
    consider_mode: str = "update"

    def as_dict(self) -> dict:
        d = self._as_dict()
        if self.structure is not None:
            d["structure"] = self.structure.as_dict()
        if self.classical_from is not None:
            d["classical_from"] = self.classical_from
        return d

    def _as_dict(self) -> dict:
        return {"vehicle": self.vehicle, "free": list(self.free),
                "free_units": {n: self.units.get(n, "-") for n in self.free}, "altitude_ft": self.altitude_ft,
                "confidence": self.confidence, "covariance": self.covariance,
                "interval_method": "delta method, exact implicit-function sensitivities of the boundary"
                + (("; the considered parameters updated by the data with their priors (joint posterior "
                    "covariance)" if self.consider_mode == "update" else
                    "; plus the considered parameters (Schmidt consider covariance of the estimates and their direct "
                    "effect)") if self.considered else ""),
                "considered": dict(self.considered),
                **({"consider_mode": self.consider_mode} if self.considered else {}),
                "branches": {g: BRANCHES[g] for g in self.default} or dict(BRANCHES),
                "test_points": [t.as_dict() for t in self.test_points],
                "steps": [s.as_dict() for s in self.steps], "default_model": self.default,
                "truth": self.truth, "default_error_kt": self._err(self.default.get("eta1")),
                "errors_kt": self.errors(), "notes": list(self.notes), "elapsed_s": self.elapsed_s}

    def _err(self, point, key="speed_ktas"):
        t = (self.truth or {}).get("eta1")
        v = point.get(key) if isinstance(point, dict) else point
        return None if t is None or v is None else float(v) - t["speed_ktas"]

    def errors(self) -> list:
        """Per step: the BFF predictions minus the truth's BFF speed (kt), when the truth is known."""
        t = (self.truth or {}).get("eta1")
        if t is None:
            return []
        out = []
        for s in self.steps:
            p = s.points.get("eta1")
            c = s.classical.get("eta1", {})
            e = {"k": s.k, "model_kt": self._err(p)}
            if p is not None:
                lo, hi = p["speed_ktas_interval"]
                e["model_interval_covers_truth"] = bool(lo <= t["speed_ktas"] <= hi)
                e["model_adequate"] = s.adequate
            for n, x in c.items():
                e[f"{n}_kt"] = self._err(x.speed_ktas)
            out.append(e)
        return out


# ---------------------------------------------------------------------------------------------
def _boundary(vehicle, altitude_ft, speed_range_kt):
    from ffad_opt.eom import build_model
    from ffad_opt.flutter import FlutterSolver

    solver = FlutterSolver(build_model(vehicle))
    return solver, solver.boundary([altitude_ft], speed_range_kt)


def _point_dict(p) -> dict:
    return {"branch": p.branch, "speed_ktas": p.speed_ktas, "speed_keas": p.speed_keas, "speed_fps": p.speed_fps,
            "frequency_radps": p.frequency_radps}


def _condition(log) -> tuple[float, float]:
    """(airspeed ft/s, altitude ft) of a log as a test point: the trim condition in its header
    (``# airspeed_fps:``, ``# altitude_ft:``, written by ``simulate``) when present, else the
    means of its airspeed and altitude channels."""
    out = []
    for key, ch in (("airspeed_fps", "airspeed"), ("altitude_ft", "altitude")):
        v = None
        try:
            v = float(log.metadata.get(key)) if key in log.metadata else None
        except ValueError:
            v = None
        if v is None or not math.isfinite(v):
            if ch not in log.channels:
                raise InputError(f"log {log.source or ''}: no {ch} channel and no '# {key}:' header for its test "
                                 "condition")
            v = float(np.mean(log.channels[ch]))
        out.append(v)
    return out[0], out[1]


def _test_point(name, vehicle, V, h):
    """The test point's own model's roots at airspeed ``V`` (ft/s) and altitude ``h`` (ft)."""
    from ffad_opt.eom import build_model
    from ffad_opt.flutter import FlutterModel
    from ffad_opt.flutter.classical import PARTNER_BRANCH, branch_roots, damping_ratio, dynamic_pressure_psf, \
        flutter_margin

    fm = FlutterModel(build_model(vehicle))
    need = tuple(dict.fromkeys([b for g in BRANCHES for b in (g, PARTNER_BRANCH[g])]))
    roots = branch_roots(fm, h, [V], need)
    damp = {g: float(damping_ratio(roots[g][0])) for g in BRANCHES}
    marg = {g: flutter_margin(roots[g][0], roots[PARTNER_BRANCH[g]][0]) for g in BRANCHES}
    freq = {g: float(abs(roots[g][0].imag)) for g in BRANCHES}
    return TestPoint(name, float(V), float(h), float(dynamic_pressure_psf(V, h)), damp, marg, freq,
                     roots={b: complex(roots[b][0]) for b in need})


def sidecar_truth(paths, vehicle):
    """The truth vehicle of simulated logs: every log's JSON sidecar (same stem, ``.json``) has
    the same ``truth_parameters``; None when a sidecar is missing or they differ."""
    import json
    from pathlib import Path

    truth = None
    for p in paths:
        if p is None:
            return None
        side = Path(p).with_suffix(".json")
        try:
            tp = json.loads(side.read_text()).get("truth_parameters")
        except (OSError, ValueError, AttributeError):
            return None
        if not isinstance(tp, dict):
            return None
        if truth is None:
            truth = tp
        elif tp != truth:
            return None
    if truth is None:
        return None
    try:
        return vehicle.with_params({k: float(v) for k, v in truth.items() if k in vehicle.params},
                                   note="truth (sidecars)")
    except Exception:  # noqa: BLE001 - a malformed sidecar only hides the truth
        return None


def _classical(points: Sequence[TestPoint], altitude_ft: float, source: str = "model") -> dict:
    """The classical extrapolations of the test points' damping and margin: from each log's
    own identified model (``source="model"``) or from the record's model-free estimates
    (``"record"``; a branch missing at any test point gives no extrapolation, said in its note)."""
    from ffad_opt.flutter.classical import Extrapolation, extrapolate_damping, extrapolate_flutter_margin

    V = [p.airspeed_fps for p in points]
    H = [p.altitude_ft for p in points]
    out = {}
    for g in BRANCHES:
        if source == "record":
            z = [p.record_damping()[g] for p in points]
            F = [p.record_margin()[g] for p in points]
        else:
            z = [p.damping[g] for p in points]
            F = [p.margin[g] for p in points]
        out[g] = {}
        for fit in DAMPING_FITS:
            if any(x is None for x in z):
                out[g][f"damping_{fit}"] = Extrapolation(
                    "damping", f"{fit} in dynamic pressure (record)", len(points), None, None, None, None,
                    note=f"the record gives no {g} damping at every test point (model-free estimate not found)")
            else:
                out[g][f"damping_{fit}"] = extrapolate_damping(V, z, H, fit, reference_altitude_ft=altitude_ft)
        if any(x is None for x in F):
            out[g]["flutter_margin"] = Extrapolation(
                "flutter-margin", "F = a q^2 + b q + c in dynamic pressure (record)", len(points), None, None, None,
                None, note=f"the record gives no {g} or partner root at every test point (model-free estimate "
                           "not found)")
        else:
            out[g]["flutter_margin"] = extrapolate_flutter_margin(V, F, H, reference_altitude_ft=altitude_ft)
    return out


def _modal(log, vehicle, V, h, confidence):
    """The record's model-free modal estimates (:func:`ffad_opt.modal_estimation.modal_estimate`),
    its roots named by the start vehicle's branch roots at the log's condition."""
    from ffad_opt.eom import build_model
    from ffad_opt.flutter import FlutterModel
    from ffad_opt.flutter.classical import branch_roots
    from ffad_opt.modal_estimation import BRANCHES as MODES, modal_estimate

    roots = branch_roots(FlutterModel(build_model(vehicle)), h, [V], MODES)
    return modal_estimate(log, {g: roots[g][0] for g in MODES}, confidence=confidence)


def predict_flutter(vehicle, free, result, altitude_ft, speed_range_kt=(30.0, 120.0), confidence: float = 0.95,
                    kind: str = "corrected", notes: list | None = None, consider=None):
    """Flutter points of the identified vehicle (``vehicle`` with the first ``len(free)``
    estimates of ``result``, an identification result) at ``altitude_ft`` with delta-method
    intervals from its ``kind`` covariance (``corrected`` / ``cramer-rao``; nuisance quantities
    marginalised): ``({genesis: point dict}, {free name: stderr})``.  A suspect interval
    (:func:`~ffad_opt.flutter.uncertainty.interval_checks`) gets ``interval_warnings`` in its point
    dict; those warnings and the branches already unstable at the lower range limit are appended to
    ``notes`` when given."""
    from ffad_opt.flutter.consider import consider_point, update_point
    from ffad_opt.flutter.uncertainty import IdentifiedParameters, normal_quantile, uncertain_boundary

    # the vehicle parameters among the free ones (a freed timing element is not a flutter parameter)
    ix = [i for i, n in enumerate(free) if n in vehicle.params]
    free = tuple(free[i] for i in ix)
    nf = len(free)
    est = np.asarray(result.values, float)[ix]
    C = result.covariance_corrected if kind == "corrected" else result.covariance
    if C is None:
        raise InputError(f"the identification has no {kind} covariance")
    C = np.asarray(C, float)[np.ix_(ix, ix)]
    if not np.all(np.isfinite(C)):
        raise InputError("the identification covariance is not finite (a free parameter is not identifiable "
                         "from these logs)")
    from ffad_opt.identify.core.prior_update import PriorUpdate

    update = consider if isinstance(consider, PriorUpdate) else None
    names, est_all, C_all = tuple(free), est, C
    if update is not None:   # the joint estimate with the considered parameters updated by the data
        if tuple(update.free) != tuple(free):
            raise InputError(f"prior update of {', '.join(update.free)}: the prediction's free parameters are "
                             f"{', '.join(free)}")
        names, est_all = update.names, np.asarray(update.values, float)
        C_all = np.asarray(update.covariance["corrected" if kind == "corrected" else "cramer-rao"], float)
    ident = IdentifiedParameters(path="(envelope)", vehicle=vehicle.name, names=names, estimates=est_all,
                                 covariance=0.5 * (C_all + C_all.T),
                                 kind="corrected" if kind == "corrected" else "cramer_rao",
                                 nuisance=tuple(n for n in result.names if n not in free))
    veh = vehicle.with_params(dict(zip(names, map(float, est_all))),
                              note="identified (envelope)" + (", considered parameters updated" if update else ""))
    solver, res = _boundary(veh, altitude_ft, speed_range_kt)
    ub = uncertain_boundary(solver, res, ident, confidence)
    alone = {}
    if update is not None:   # the estimates alone, the considered parameters at the vehicle values
        id0 = IdentifiedParameters(path="(envelope)", vehicle=vehicle.name, names=tuple(free), estimates=est,
                                   covariance=0.5 * (C + C.T), kind=ident.kind, nuisance=ident.nuisance)
        s0, r0 = _boundary(vehicle.with_params(dict(zip(free, map(float, est))), note="identified (envelope)"),
                           altitude_ft, speed_range_kt)
        for p0, iv0 in zip(r0.points, uncertain_boundary(s0, r0, id0, confidence).intervals):
            alone.setdefault(p0.genesis_mode, (p0.speed_ktas, iv0.speed_ktas_stderr))
    # the other covariance's standard error of the same points (same sensitivities), for comparison
    other = result.covariance if kind == "corrected" else result.covariance_corrected
    other = None if other is None else np.asarray(other, float)[np.ix_(ix, ix)]
    okey = "speed_ktas_stderr_" + ("cramer_rao" if kind == "corrected" else "corrected")
    out = {}
    bsc = None
    for p, iv in zip(res.points, ub.intervals):
        if p.genesis_mode in BRANCHES and p.genesis_mode not in out:
            d = _point_dict(p)
            d.update({"speed_ktas_interval": iv.speed_ktas_interval, "speed_keas_interval": iv.speed_keas_interval,
                      "frequency_radps_interval": iv.frequency_radps_interval,
                      "speed_ktas_stderr": iv.speed_ktas_stderr, "frequency_radps_stderr": iv.frequency_radps_stderr,
                      "speed_ktas_sensitivity": iv.speed_ktas_sensitivity})
            if other is not None and np.all(np.isfinite(other)) and update is None:
                g = np.array([iv.speed_ktas_sensitivity[n] for n in free])
                d[okey] = float(np.sqrt(max(float(g @ other @ g), 0.0)))
            elif update is not None:
                g = np.array([iv.speed_ktas_sensitivity[n] for n in names])
                ok = "cramer-rao" if kind == "corrected" else "corrected"
                d[okey] = float(np.sqrt(max(float(g @ update.covariance[ok] @ g), 0.0)))
            d["frequency_radps_sensitivity"] = iv.frequency_radps_sensitivity
            if iv.warnings:
                d["interval_warnings"] = list(iv.warnings)
            out[p.genesis_mode] = d
            if update is not None:
                update_point(d, iv.speed_ktas_sensitivity, update, "corrected" if kind == "corrected" else "cramer-rao",
                             alone.get(p.genesis_mode), normal_quantile(confidence))
            elif consider is not None:
                if bsc is None:
                    from ffad_opt.flutter.sensitivity import BoundarySensitivity

                    bsc = BoundarySensitivity(solver.fm, consider.names)
                consider_point(d, iv.speed_ktas_sensitivity, bsc.all([p])[0], consider,
                               normal_quantile(confidence), float(altitude_ft))
    if notes is not None:
        # the adequacy of the identification is the caller's (envelope computes the verdict itself)
        skip = {ub.adequacy_line()}
        notes += [w for w in ub.warnings() if w not in notes and w not in skip] + [r.describe() for r in res.range_limits]
    return out, dict(zip(free, map(float, np.sqrt(np.clip(np.diag(C), 0, None)))))


def envelope(logs, vehicle, free: Sequence[str], *, altitude_ft: float | None = None,
             speed_range_kt=(30.0, 120.0), confidence: float = 0.95, covariance: str = "corrected",
             jit: str = "auto", progress=None, names: Sequence[str] | None = None,
             identify_options: dict | None = None, truth=None, accept_unconverged: bool = False,
             stated_noise: dict | None = None, consider: bool = True, auto_structure: bool = False,
             modal_estimates: bool = False, classical_from: str = "model",
             consider_mode: str = "auto") -> EnvelopeResult:
    """Predictions from the first k of ``logs`` (paths or FlightLogs, flight order), k = 1..n.

    ``free``: vehicle parameters estimated (any Table 5 coefficient, modal frequency or
    damping ...).  ``altitude_ft``: where the boundary is predicted (default: the mean
    initial altitude of the logs, rounded to 10 ft).  ``covariance``: ``"corrected"``
    (colour-corrected, default) or ``"cramer-rao"``.  ``progress(done, total)`` is called after
    each identification; ``identify_options`` go to
    :func:`~ffad_opt.identify.models.aeroelastic.problem.identify_ffad_logs` (``max_iter``, ``tol``, ``outputs``...;
    the fitted outputs default to every model output present in all logs).
    ``truth``: the truth vehicle of simulated logs (default: from the logs' JSON sidecars).
    An identification that does not converge is an :class:`InputError` (its estimates are the last
    iterate) unless ``accept_unconverged``; then it is predicted from and noted in ``notes``.
    Every step carries the adequacy verdict of its joint identification
    (:func:`~ffad_opt.identify.core.adequacy.ffad_adequacy`; ``stated_noise``: sensor-noise standard
    deviations per output in internal units for its rms test, default from the logs' JSON
    sidecars), on the step and on each of its points, and an inadequate step is noted.
    ``auto_structure``: at each step k the joint fit of logs 1..k (with the elements chosen so
    far) is checked for adequacy and, when it fails, the timing elements are tried and kept by
    the likelihood-ratio test (:mod:`ffad_opt.identify.models.aeroelastic.structure_choice`); log k's own fit (its
    test point) uses the elements chosen at step k; the chosen elements are nuisance parameters
    of the prediction (they do not enter the flutter boundary of the airframe).
    ``modal_estimates``: every test point also gets the record's model-free estimates of the
    flutter-relevant modes (:mod:`ffad_opt.modal_estimation`); ``classical_from="record"`` (implies
    them) extrapolates those instead of the roots of each log's identified model (default
    ``"model"``).
    """
    from ffad_opt.flightlog import FlightLog, read_log
    from ffad_opt.flutter.inputs import parse_speed_range
    from ffad_opt.flutter.uncertainty import normal_quantile
    from ffad_opt.identify.core.adequacy import ffad_adequacy, sidecar_noise
    from ffad_opt.identify.core.consider import considered_names
    from ffad_opt.identify.models.aeroelastic.problem import UNCOMMON_NOTE, identify_ffad_logs, parameter_units

    t0 = time.perf_counter()
    normal_quantile(confidence)
    if classical_from not in ("model", "record"):
        raise InputError(f"classical_from {classical_from!r}: choose model or record")
    modal_estimates = modal_estimates or classical_from == "record"
    if covariance not in ("corrected", "cramer-rao"):
        raise InputError(f"covariance {covariance!r}: choose corrected or cramer-rao")
    if consider_mode not in CONSIDER_MODES:
        raise InputError(f"consider mode {consider_mode!r}: choose {' or '.join(CONSIDER_MODES)}")
    if isinstance(speed_range_kt, str):
        speed_range_kt = parse_speed_range(speed_range_kt)
    logs = list(logs)
    if not logs:
        raise InputError("no flight logs given")
    logs = [lg if isinstance(lg, FlightLog) else read_log(lg) for lg in logs]
    paths = [lg.source for lg in logs]
    labels = [str(p.name if p is not None else f"log{i + 1}") for i, p in enumerate(paths)] if names is None \
        else [str(n) for n in names]
    noise = dict(stated_noise) if stated_noise is not None else sidecar_noise(paths)
    opts = dict(identify_options or {})
    opts.setdefault("jit", jit)
    if opts.get("method") in (None, "auto"):   # filter error for turbulent logs (sidecars)
        opts["method"] = identification_method(paths)

    free = tuple(free)
    if not free:
        raise InputError("no free parameters (--free)")
    considered = considered_names(vehicle, free) if consider else ()
    requested_mode = consider_mode
    consider_mode = resolve_consider_mode(consider_mode, opts.get("method"), free)
    n = len(logs)
    total = 2 * n - 1
    done = 0
    sims: dict = {}

    def tick():
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    # each log alone: the classical test points (and the k = 1 joint estimate)
    notes = []

    def converged(r, what):
        if r.converged:
            return
        if not accept_unconverged:
            raise InputError(f"the identification from {what} did not converge ({r.message}): its estimates are "
                             "the last iterate; raise --max-iter or give --accept-unconverged to predict from it anyway")
        notes.append(f"warning: the identification from {what} did not converge ({r.message}); predicted from its "
                     "last iterate because of --accept-unconverged")

    joint, chosen_at, choices = {}, [()] * n, [None] * n
    if auto_structure:
        from ffad_opt.identify.models.aeroelastic.structure_choice import choose_by_step

        joint, chosen_at, choices = choose_by_step(logs, labels, paths, vehicle, free, opts, sims, tick, converged)
    single = []
    for i, (lab, lg) in enumerate(zip(labels, logs)):
        if auto_structure and i == 0:
            single.append(joint[1])
            continue
        single.append(identify_ffad_logs([lg], vehicle, free=free + chosen_at[i], simulators=sims, **opts))
        converged(single[-1].result, f"log {lab} alone")
        tick()
    conds = [_condition(lg) for lg in logs]
    if altitude_ft is None:
        altitude_ft = float(round(float(np.mean([c[1] for c in conds])), -1))
        h_lo, h_hi = min(c[1] for c in conds), max(c[1] for c in conds)
        if h_hi - h_lo > ALTITUDE_SPREAD_FT:
            notes.append(f"the logs were flown at {h_lo:.0f}..{h_hi:.0f} ft: every prediction is at their mean "
                         f"altitude {altitude_ft:g} ft (the flutter speed depends on altitude; give --altitude-ft "
                         "for another)")
    from ffad_opt import atmosphere

    atmosphere.check_altitude(float(altitude_ft))
    tests = []
    for i, (lab, s, (V, h)) in enumerate(zip(labels, single, conds)):
        est = {n: float(v) for n, v in zip(free, s.result.values[:len(free)]) if n in vehicle.params}
        tests.append(_test_point(lab, vehicle.with_params(est, note="identified (one log)"), V, h))
        if modal_estimates:
            tests[-1] = replace(tests[-1], modal=_modal(logs[i], vehicle, V, h, confidence))
    steps = []
    for k in range(1, n + 1):
        t1 = time.perf_counter()
        if auto_structure:
            ident = joint[k]
        else:
            ident = single[0] if k == 1 else identify_ffad_logs(logs[:k], vehicle, free=free, simulators=sims, **opts)
            if k > 1:
                tick()
                converged(ident.result, f"logs 1..{k}")
        r = ident.result
        if k == n:
            notes.extend(nt for nt in ident.notes if nt.startswith(UNCOMMON_NOTE))
        step_notes: list = []
        cs = None
        step_mode = resolve_consider_mode(requested_mode, opts.get("method"), free + chosen_at[k - 1])
        if consider and considered:
            cs, why = None, None
            if step_mode != consider_mode:   # auto, and the structure choice freed a delay in this step
                step_notes.append("the considered parameters held at the vehicle values (consider covariance) in this "
                                  "step: a delay is free (--consider-mode update to update them anyway)")
            if step_mode == "update":
                try:
                    cs = considered_effect(ident, logs[:k], vehicle, free + chosen_at[k - 1], considered, opts,
                                           sims, "update")
                except IdentificationError as e:
                    why = str(e)
                if cs is not None and not cs.converged:
                    why = (f"it did not converge in {cs.iterations} iterations"
                           + (f" ({'; '.join(cs.notes)})" if cs.notes else ""))
                    cs = None
                if why is not None:
                    step_notes.append(f"warning: the update of the considered parameters failed ({why}): they are "
                                      "held at the vehicle values (consider covariance) in this step")
                    step_mode = "fixed"
            if cs is None:
                cs = considered_effect(ident, logs[:k], vehicle, free + chosen_at[k - 1], considered, opts, sims,
                                       "fixed")
        pts, sd = predict_flutter(vehicle, free, r, float(altitude_ft), speed_range_kt, confidence, covariance,
                                  notes=step_notes, consider=cs)
        notes += [f"k = {k}: {w}" for w in step_notes]
        verdict = ffad_adequacy(ident, noise, vehicle.params)
        vd = verdict.as_dict()
        for p in pts.values():
            p["adequacy"] = vd
        if not verdict.adequate:
            notes.append(f"k = {k}: warning: {verdict.warning()}")
        steps.append(StepPrediction(k, labels[:k], dict(zip(free, map(float, r.values[:len(free)]))), sd,
                                    bool(r.converged), pts, _classical(tests[:k], float(altitude_ft), classical_from),
                                    tests[:k], time.perf_counter() - t1, vd, structure=choices[k - 1],
                                    considered_update=_update_record(cs) if consider and step_mode == "update"
                                    else None, considered_effect=_effect_record(cs, step_mode)))
    _, dres = _boundary(vehicle, float(altitude_ft), speed_range_kt)
    notes += [f"default model: {r.describe()}" for r in dres.range_limits]
    default = {}
    for p in dres.points:
        if p.genesis_mode in BRANCHES and p.genesis_mode not in default:
            default[p.genesis_mode] = _point_dict(p)
    tv = truth if truth is not None else sidecar_truth(paths, vehicle)
    truth_pts = None
    if tv is not None:
        _, tres = _boundary(tv, float(altitude_ft), speed_range_kt)
        truth_pts = {}
        for p in tres.points:
            if p.genesis_mode in BRANCHES and p.genesis_mode not in truth_pts:
                truth_pts[p.genesis_mode] = _point_dict(p)
    units = parameter_units(vehicle)
    notes.append(f"identification method: {opts['method']}")
    if modal_estimates:
        from ffad_opt.modal_estimation import METHOD

        notes.append(f"model-free modal estimates: {METHOD}; roots named by the start vehicle's; classical "
                     f"extrapolations from the {'record' if classical_from == 'record' else 'identified models'}")
    return EnvelopeResult(vehicle.name, free, float(altitude_ft), float(confidence), covariance, tests, steps,
                          default, truth_pts, {k: units.get(k, "-") for k in free}, notes, time.perf_counter() - t0,
                          final=ident,
                          considered={c: {"prior_sd": float(vehicle.priors[c]), "unit": vehicle.units.get(c, "-"),
                                          "source": vehicle.prior_sources.get(c, "")} for c in considered},
                          structure=choices[-1], classical_from=classical_from if modal_estimates else None,
                          consider_mode=consider_mode)


def _effect_record(effect, mode: str) -> dict | None:
    """What a step records of how its considered parameters entered (:class:`StepPrediction`
    ``considered_effect``): the mode used and, held fixed, what ``D`` is linearised at."""
    if effect is None:
        return None
    d = {"mode": mode}
    if mode == "fixed":
        rec = effect.as_dict()
        d.update({k: rec[k] for k in ("linearisation", "noise_variance_factor") if k in rec})
    return d


def _update_record(update) -> dict | None:
    """What a step records of the update of its considered parameters (the prediction's vehicle
    is the start vehicle with the estimates and these values)."""
    from ffad_opt.identify.core.prior_update import PriorUpdate

    if not isinstance(update, PriorUpdate):
        return None
    nf = len(update.free)
    post = np.sqrt(np.clip(np.diag(update.covariance["cramer-rao"])[nf:], 0, None))
    return {"values": dict(zip(update.considered, map(float, update.values[nf:]))),
            "free_values": dict(zip(update.free, map(float, update.values[:nf]))),
            "prior_sd": dict(zip(update.considered, map(float, update.sd))),
            "posterior_sd": dict(zip(update.considered, map(float, post))),
            "iterations": int(update.iterations), "converged": bool(update.converged),
            "curvature": update.curvature, "notes": list(update.notes)}


CONSIDER_MODES = ("auto", "update", "fixed")
"""How the considered parameters (a prior in the vehicle file, not free) enter a prediction:
``"update"`` estimates them with the free ones, their priors as pseudo-measurements
(:mod:`ffad_opt.identify.core.prior_update`); ``"fixed"`` holds them at the vehicle values and
adds Schmidt's consider covariance (:mod:`ffad_opt.identify.core.consider`); ``"auto"`` (the
default, :func:`resolve_consider_mode`) updates them, and holds them fixed when a delay is
free."""


def resolve_consider_mode(mode: str, method: str | None, free: Sequence[str] = ()) -> str:
    """``"update"`` or ``"fixed"`` for ``mode`` (:data:`CONSIDER_MODES`), the identification
    ``method`` and the ``free`` names: ``"auto"`` updates, for output error and for filter error
    (its prior part checked by ``bench/consider_mc.py --mode update``, its intervals by
    ``bench/model_form.py``; docs/flutter-prediction.md "Which mode when"), except when a
    delay is free (``input_delay*``/``output_delay*``): its Pade states on every delayed signal
    make the joint problem of the update (the free and all considered parameters, its observed
    Hessian 2n sensitivity runs) take tens of minutes per step, so ``auto`` holds the
    considered parameters fixed there (``"update"`` asks for it)."""
    if mode == "auto":
        return "fixed" if any(_is_delay(f) for f in free) else "update"
    return mode


def _is_delay(name: str) -> bool:
    return str(name).startswith(("input_delay", "output_delay"))


def considered_effect(ident, logs, vehicle, free, considered, identify_options, simulators, mode: str = "auto"):
    """The considered parameters' part of a prediction from the identification ``ident`` of
    ``logs`` (:data:`CONSIDER_MODES`): a
    :class:`~ffad_opt.identify.core.prior_update.PriorUpdate` or a
    :class:`~ffad_opt.identify.core.consider.ConsiderSensitivity` (what
    :func:`predict_flutter` takes as ``consider``); None without considered parameters."""
    mode = resolve_consider_mode(mode, dict(identify_options or {}).get("method"), free)
    if mode == "update":
        from ffad_opt.identify.core.prior_update import update_considered

        return update_considered(ident, logs, vehicle, free, considered, identify_options, simulators)
    from ffad_opt.identify.core.consider import consider_sensitivity

    return consider_sensitivity(ident, logs, vehicle, free, considered, identify_options, simulators)


def identification_method(paths) -> str:
    """``"fem"`` when a log's JSON sidecar records turbulence (``turbulence.sigma_w_fps > 0``:
    output error would take the gust response for measurement noise and understate its
    errors), else ``"oem"`` (also for logs without sidecars)."""
    import json
    from pathlib import Path

    for p in paths:
        if p is None:
            continue
        try:
            tb = json.loads(Path(p).with_suffix(".json").read_text()).get("turbulence") or {}
            if float(tb.get("sigma_w_fps", 0.0)) > 0 and tb.get("enabled", True):
                return "fem"
        except (OSError, ValueError, AttributeError, TypeError):
            continue
    return "oem"
