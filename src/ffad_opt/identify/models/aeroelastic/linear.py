"""The linear model of a vehicle of the family about a reference trim, with its coefficients
free, and identification from a problem file's record (problem ``model = "vehicle-linear"``).

The model
    ``x' = A(p) x + B(p) u``, ``y = C(p) x + D(p) u``: the exact Jacobians of the nonlinear
    equations (:mod:`ffad_opt.eom`) at the level trim of the start vehicle at the reference
    airspeed and altitude, with the trim state and input held and the vehicle parameters ``p``
    symbolic (every dimensional derivative is then the coefficient expression the equations
    define; nothing is linearised twice).  States are deviations from that trim (``V alpha
    theta q eta1..N etadot1..N h``), inputs the surface deviations (rad), outputs ``theta``
    (``theta_cg``: the IMU on the centre body), ``q`` (``q_cg``: pitch-rate gyro, ``q + sum
    slope_i etadot_i``) and the accelerometers ``accel_<station>`` (ft/s^2, specific force,
    positive down); initial state zero.  This is the form the Geri source identified in (a
    linear model about its record's condition, zero initial state).

Timing (:mod:`ffad_opt.timing`)
    The vehicle file's ``[timing]`` elements act as parts of the model: servos (states appended
    after the vehicle's) when ``[reference] surface_columns = "commands"`` (the raw Geri record),
    sensor filters on every record.  An **input delay** is applied exactly to the sampled inputs
    (``u(t_k - tau)`` by linear interpolation of the record, the first sample held before it;
    its sensitivity is minus the interpolated slope), not by a Pade approximant: at the record's
    151.7 Hz a Pade approximant of 25 ms needs 9 states per input and cannot take more than
    about 27 ms.  A problem file may give timing names in ``[parameters]`` (``start =
    "vehicle"``, a number, ``free``) like any parameter.  ``surface_columns = "deflections"``
    (the source-conditioned record, whose inputs are modelled deflections): servo and delay do
    not act, a freed one is refused.

The record
    ``[data]`` columns carry their unit (``{column = "accel_cb_fwd_mps2", unit = "m/s^2"}``,
    :mod:`ffad_opt.identify.problem_files.record_units`: converted to ft/s^2, rad, rad/s, checked against the column name and
    for plausibility); ``[reference] record = "deviations"`` (a record whose means are already
    removed, e.g. the source-conditioned one) or ``"absolute"`` (the trim input and the trim
    outputs of the start vehicle are subtracted); then the ``[conditioning]`` table
    (:mod:`ffad_opt.identify.problem_files.conditioning`), if any, is applied to inputs and outputs alike.

Filter error (``--method fem``)
    The model leaves out the altitude state ``h``: its only coupling is the density gradient
    (``d alpha'/dh = 1.26e-5`` 1/(ft s) for Geri at 23 m/s), so its mode is a pure integrator
    (eigenvalue 5e-15) that no output observes, driven by any process noise on ``alpha``,
    ``theta`` or ``q``: the filter's Riccati equation then has no stabilizing solution (with
    ``h`` kept, whether the solver counts the Hamiltonian's eigenvalue pair at 0 as stable is
    decided by rounding: F22 alone ran, F22 with F44 failed).  The
    filter recursion is the exact discretisation of :mod:`ffad_opt.identify.methods.filter_error.linear` (no RK4 substeps);
    input delays are fixed shifts of the inputs.

Reported beside the estimate: per output the R^2 and Theil's inequality coefficient of the
*simulated* output (:mod:`ffad_opt.identify.core.fit_quality`), for every method (filter error: the deterministic
simulation at its estimate, not the one-step prediction).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ffad_opt.errors import IdentificationError, InputError

__all__ = ["MODEL_NAME", "RECORD_KINDS", "REFERENCE_KEYS", "Reference", "parse_reference",
           "output_units", "linear_vehicle_model", "resolve_vehicle_starts", "LinearIdentification", "identify_linear"]

MODEL_NAME = "vehicle-linear"
RECORD_KINDS = ("deviations", "absolute")
REFERENCE_KEYS = ("vehicle", "airspeed_fps", "altitude_ft", "record", "surface_columns")
SURFACE_COLUMNS = ("commands", "deflections")
#: identification output -> output of ffad_opt.eom (the IMU and gyro on the centre body)
_EOM_OUTPUT = {"theta": "theta_cg", "q": "q_cg"}


@dataclass(frozen=True)
class Reference:
    vehicle: str
    airspeed_fps: float
    altitude_ft: float
    record: str = "deviations"
    surface_columns: str = "commands"

    @property
    def commands(self) -> bool:
        return self.surface_columns == "commands"


def parse_reference(table: Mapping, where: str) -> Reference:
    """The ``[reference]`` table (required for this model)."""
    if not table:
        raise InputError(f"{where}: model {MODEL_NAME!r} needs a [reference] table "
                         f"({', '.join(REFERENCE_KEYS)})")
    for k in table:
        if k not in REFERENCE_KEYS:
            raise InputError(f"{where}: unknown key 'reference.{k}'; valid keys in [reference]: "
                             f"{', '.join(REFERENCE_KEYS)}")
    for k in ("vehicle", "airspeed_fps", "altitude_ft"):
        if k not in table:
            raise InputError(f"{where}: missing required key 'reference.{k}'")
    veh = table["vehicle"]
    if not isinstance(veh, str):
        raise InputError(f"{where}: reference.vehicle: must be a vehicle name or path, got {veh!r}")
    vals = {}
    for k in ("airspeed_fps", "altitude_ft"):
        v = table[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{where}: reference.{k}: must be a finite number, got {v!r}")
        vals[k] = float(v)
    if not vals["airspeed_fps"] > 0:
        raise InputError(f"{where}: reference.airspeed_fps: must be positive, got {vals['airspeed_fps']:g}")
    rec = table.get("record", "deviations")
    if rec not in RECORD_KINDS:
        raise InputError(f"{where}: reference.record: must be one of {', '.join(RECORD_KINDS)}; got {rec!r}")
    sc = table.get("surface_columns", "commands")
    if sc not in SURFACE_COLUMNS:
        raise InputError(f"{where}: reference.surface_columns: must be one of {', '.join(SURFACE_COLUMNS)}; "
                         f"got {sc!r}")
    return Reference(veh, vals["airspeed_fps"], vals["altitude_ft"], rec, sc)


def output_units(vehicle) -> dict[str, tuple[float, str, str]]:
    """Output -> (display factor, display unit, internal unit), as the ``identify`` report wants."""
    deg = 180.0 / math.pi
    u = {"theta": (deg, "deg", "rad"), "q": (deg, "deg/s", "rad/s")}
    u.update({f"accel_{s}": (1.0, "ft/s^2", "ft/s^2") for s in vehicle.stations})
    return u


def linear_vehicle_model(vehicle, altitude_ft: float, airspeed_fps: float, altitude_state: bool = True):
    """``(OutputErrorModel, trim OperatingPoint)``: the linear model of ``vehicle`` about its level
    trim at the condition (module doc), no timing elements; parameters all the vehicle's,
    defaults its values.  ``altitude_state=False`` leaves the state ``h`` out (filter error:
    module doc)."""
    import casadi as ca

    from ffad_opt.eom import build_model, layout_of
    from ffad_opt.errors import TrimError
    from ffad_opt.trim import Trimmer

    from ...core.model import OutputErrorModel

    lay = layout_of(vehicle)
    m = build_model(vehicle)
    try:
        op = Trimmer(m, vehicle.elevator).trim(float(altitude_ft), float(airspeed_fps), check_limits=False)
    except TrimError as exc:
        raise IdentificationError(f"cannot trim {vehicle.name} at the reference condition: {exc}") from None
    ns = len(lay.surfaces)
    x = ca.SX.sym("x", lay.nx)
    u = ca.SX.sym("u", ns)
    p = ca.SX.sym("p", len(lay.parameter_names))
    xs, us = ca.DM(np.asarray(op.x, float)), ca.DM(np.asarray(op.u, float))
    xe = ca.SX.sym("xe", lay.nx)
    ue = ca.SX.sym("ue", ns)
    ufull = ca.vertcat(us[:ns] + ue, us[ns])
    fx, gx = m.f(xs + xe, ufull, p), m.g(xs + xe, ufull, p)
    outs = ("theta", "q") + tuple(f"accel_{s}" for s in lay.stations)
    idx = [lay.output_names.index(_EOM_OUTPUT.get(o, o)) for o in outs]
    jac = ca.Function("linear_abcd", [xe, ue, p], [ca.jacobian(fx, xe), ca.jacobian(fx, ue),
                                                    ca.jacobian(gx, xe)[idx, :], ca.jacobian(gx, ue)[idx, :]])
    A, B, C, D = jac(ca.DM.zeros(lay.nx), ca.DM.zeros(ns), p)
    states = tuple(lay.state_names)
    if not altitude_state:
        keep = [i for i, s in enumerate(states) if s != "h"]
        A, B, C = A[keep, keep], B[keep, :], C[:, keep]
        states = tuple(states[i] for i in keep)
        x = ca.SX.sym("x", len(keep))
    f = ca.Function("f", [x, u, p], [ca.mtimes(A, x) + ca.mtimes(B, u)], ["x", "u", "p"], ["xdot"])
    g = ca.Function("g", [x, u, p], [ca.mtimes(C, x) + ca.mtimes(D, u)], ["x", "u", "p"], ["y"])
    model = OutputErrorModel(MODEL_NAME, states, tuple(lay.surfaces), outs, lay.parameter_names,
                             f, g, constants={}, defaults=dict(vehicle.params))
    return model, op


@dataclass(frozen=True)
class TimedLinear:
    """The linear model with its timing elements: ``model`` (states: the vehicle's, then the
    servo / filter states; parameters: the vehicle's, then the element parameters, then the
    input delays), ``abcd(p) -> A, B, C, D`` of it, the input ``delays`` ``((input index,
    parameter index), ...)`` applied to the sampled inputs, the element ``values`` and ``notes``."""

    model: object
    abcd: object
    delays: tuple
    values: Mapping[str, float]
    plan: object
    notes: tuple[str, ...] = ()

    def delay_values(self, p) -> list[float]:
        return [float(np.asarray(p, float)[k]) for _, k in self.delays]


def timed_linear_model(base, values: Mapping[str, float], free, dt: float, commands: bool,
                       bounds: Mapping[str, tuple] | None = None) -> TimedLinear:
    """``base`` (:func:`linear_vehicle_model`) with the timing ``values`` (vehicle file, then the
    problem file's) as model elements (module doc); ``free``: the names estimated."""
    import casadi as ca

    from ffad_opt import timing as T

    from ...core.model import OutputErrorModel

    surfaces = tuple(base.inputs)
    names = set(T.timing_names(surfaces))
    values = T.check_values({k: v for k, v in values.items() if k in names}, surfaces, "timing")
    free_t = [f for f in free if f in names]
    notes = []
    if not commands:
        from .timing import without_input_elements

        values = without_input_elements(values, free_t, names, notes, "the record's surface columns are "
                                        "deflections", " (reference.surface_columns)", "fit a record of commands")
    delays = {}
    for sname in surfaces:
        d = T.specific_name("input_delay_s", sname)
        d = d if d in values or d in free_t else "input_delay_s"
        if values.get(d, 0.0) > 0 or d in free_t:
            delays[sname] = d
    plan_values = {k: v for k, v in values.items() if not k.startswith("input_delay")}
    plan_free = [f for f in free_t if not f.startswith("input_delay")]
    pl = T.plan(plan_values, surfaces, T.sensor_groups(base.outputs), free=plan_free,
                nyquist_radps=math.pi / dt, bounds=bounds or {})
    aug = T.augment(base.f, base.g, pl, base.inputs, base.outputs)
    delay_names = tuple(n for n in dict.fromkeys(delays.values()) if n not in pl.param_names)
    params = tuple(base.params) + pl.param_names + delay_names
    nb = len(base.params) + len(pl.param_names)
    nx, nu = aug.f.size1_in(0), aug.f.size1_in(1)
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", len(params))
    fx, gx = aug.f(x, u, p[:nb]), aug.g(x, u, p[:nb])
    z = ca.DM.zeros(nx + nu)
    mats = [ca.substitute(ca.jacobian(e, v), ca.vertcat(x, u), z) for e, v in ((fx, x), (fx, u), (gx, x), (gx, u))]
    abcd = ca.Function("abcd", [p], mats, ["p"], ["A", "B", "C", "D"])
    f = ca.Function("f", [x, u, p], [fx], ["x", "u", "p"], ["xdot"])
    g = ca.Function("g", [x, u, p], [gx], ["x", "u", "p"], ["y"])
    defaults = {**dict(base.defaults), **{n: values.get(n, 0.0) for n in pl.param_names + delay_names}}
    model = OutputErrorModel(MODEL_NAME, tuple(base.states) + pl.state_names, base.inputs, base.outputs, params,
                             f, g, constants={}, defaults=defaults)
    dl = tuple((surfaces.index(sn), params.index(n)) for sn, n in delays.items())
    if delays:
        notes.append("input delay applied to the sampled inputs (linear interpolation): "
                     + ", ".join(f"{sn} {values.get(n, 0.0) * 1e3:g} ms" for sn, n in delays.items()))
    if not pl.empty:
        notes.append(f"timing elements: {T.describe(pl, values)}")
    return TimedLinear(model, abcd, dl, types_proxy(values), pl, tuple(notes))


def types_proxy(d):
    import types

    return types.MappingProxyType(dict(d))


@dataclass(frozen=True)
class LinearIdentification:
    result: object                      # engine.EstimationResult
    t: np.ndarray
    Z: np.ndarray                       # conditioned measured outputs (fitted columns)
    Y_sim: np.ndarray                   # simulated outputs at the estimate
    fit: dict                           # fit_quality.fit_quality(...) of the simulated outputs
    model: object
    problem: object                     # the OEProblem (output error)
    trim: object                        # OperatingPoint of the start vehicle
    reference: Reference
    substeps: int
    compiled: bool
    build_s: float
    identify_s: float
    notes: tuple[str, ...] = field(default_factory=tuple)
    p_full: object = None               # the model's parameter vector at the estimate
    abcd: object = None                 # A, B, C, D of the model (with its timing elements)
    delays: tuple = ()                  # the input delays ((input column, parameter index), ...)


def _record(spec, model, trim_y, op, ref: Reference):
    """``(t, U, Z)`` of the record in the model's units as deviations, conditioned."""
    from ...problem_files.conditioning import condition, describe
    from ...problem_files.problem import load_problem_data
    from ...problem_files.record_units import UnitColumn, check_plausible, to_internal

    inputs = tuple(spec.data.inputs)
    if set(inputs) != set(model.inputs):
        raise IdentificationError(f"{spec.path}: data.inputs {list(inputs)} must name exactly the model inputs "
                                  f"{list(model.inputs)}")
    bad = [o for o in spec.data.outputs if o not in model.outputs]
    if bad:
        raise IdentificationError(f"{spec.path}: data.outputs {bad[0]!r} is not an output of the {MODEL_NAME} "
                                  f"model ({', '.join(model.outputs)})")
    want = {**{k: "rad" for k in inputs}, "theta": "rad", "q": "rad/s",
            **{o: "ft/s^2" for o in model.outputs if o.startswith("accel_")}}
    cols = {**spec.data.inputs, **spec.data.outputs}
    for k, col in cols.items():
        if not isinstance(col, UnitColumn):
            raise InputError(f"{spec.path}: data.{'inputs' if k in inputs else 'outputs'}.{k}: give the column's "
                             f"unit, {{column = \"{col}\", unit = \"...\"}}")
        if to_internal(col.unit)[1] != want[k]:
            raise InputError(f"{spec.path}: data.{'inputs' if k in inputs else 'outputs'}.{k}: unit {col.unit!r} "
                             f"is not a unit of {want[k]}")
    t, u, y = load_problem_data(spec)
    path = spec.data_path()
    deviations = ref.record == "deviations"
    for j, k in enumerate(inputs):
        check_plausible(path, k, u[:, j], cols[k].unit, deviations)
    for j, o in enumerate(spec.outputs):
        check_plausible(path, o, y[:, j], cols[o].unit, deviations)
    U = u[:, [inputs.index(n) for n in model.inputs]]
    Z = np.array(y, float)
    if not deviations:
        U = U - np.asarray(op.u, float)[:len(model.inputs)]
        Z = Z - np.array([trim_y[model.outputs.index(o)] for o in spec.outputs])
    dt = float(t[1] - t[0])
    notes = [f"conditioning: {describe(spec.conditioning)}"
             + ("" if spec.conditioning.active else " (the record is used as read)")]
    if spec.conditioning.active:
        U = condition(U, dt, spec.conditioning, str(spec.path))
        Z = condition(Z, dt, spec.conditioning, str(spec.path))
    return t, U, Z, notes


def _vehicle_value(vehicle, name):
    if name in vehicle.params:
        return float(vehicle.params[name])
    if name in getattr(vehicle, "timing", {}):
        return float(vehicle.timing[name])
    from ffad_opt import timing as T

    if name in T.timing_names(vehicle.surfaces):
        return 0.0     # an element the vehicle file does not declare: none
    raise InputError(f"parameter {name!r} is neither a parameter of vehicle {vehicle.name!r} nor one of its "
                     f"timing elements")


def resolve_vehicle_starts(spec, vehicle, dt: float | None = None):
    """``spec`` with every ``start = "vehicle"`` parameter (nan) at the vehicle file's value (or
    its ``[timing]`` value); a freed timing element that is none starts at
    :func:`ffad_opt.timing.free_start` and gets :func:`ffad_opt.timing.free_bounds` unless the
    problem gives bounds."""
    import dataclasses

    from ffad_opt import timing as T

    tnames = set(T.timing_names(vehicle.surfaces))
    params = []
    for ps in spec.parameters:
        if math.isnan(ps.start):
            v = _vehicle_value(vehicle, ps.name)
            if ps.name in tnames and ps.free and not v > 0:
                v = T.free_start(ps.name, 0.0, dt or 0.01)
            if not ps.lower <= v <= ps.upper:
                raise InputError(f"{spec.path}: parameters.{ps.name}: the vehicle's value {v:g} lies outside "
                                 f"the bounds [{ps.lower:g}, {ps.upper:g}]")
            ps = dataclasses.replace(ps, start=v)
        if ps.name in tnames and ps.free and not (math.isfinite(ps.lower) and math.isfinite(ps.upper)):
            lo, hi = T.free_bounds(ps.name, ps.start)
            ps = dataclasses.replace(ps, lower=max(lo, ps.lower), upper=min(hi, ps.upper))
        params.append(ps)
    return dataclasses.replace(spec, parameters=tuple(params))


def identify_linear(spec, vehicle) -> LinearIdentification:
    """Estimate ``spec`` (model ``"vehicle-linear"``, overrides applied) for ``vehicle``."""
    import dataclasses

    from ffad_opt import timing as T
    from ffad_opt.eom import build_model, layout_of

    from ...core.engine import estimate
    from ...core.fit_quality import fit_quality
    from ...core.linear_simulator import build_linear_simulator, delayed
    from ...core.oeproblem import setup

    t_build = time.perf_counter()
    ref = parse_reference(spec.reference, str(spec.path))
    # filter error: without the altitude state (module doc, "Filter error")
    base, op = linear_vehicle_model(vehicle, ref.altitude_ft, ref.airspeed_fps,
                                    altitude_state=spec.method != "fem")
    m = build_model(vehicle)
    y_all = np.asarray(m.g(op.x, op.u, vehicle.vector()), float).ravel()
    names = layout_of(vehicle).output_names
    trim_y = [y_all[names.index(_EOM_OUTPUT.get(o, o))] for o in base.outputs]
    tnames = set(T.timing_names(vehicle.surfaces))
    valid = set(base.params) | tnames
    for n in [p.name for p in spec.parameters]:
        if n not in valid:
            import difflib

            close = difflib.get_close_matches(n, sorted(valid), 3)
            raise InputError(f"{spec.path}: parameters.{n}: not a parameter of vehicle {vehicle.name!r} nor a timing "
                             f"element" + (f"; did you mean {', '.join(close)}?" if close else ""))
    t, U, Z, notes = _record(spec, base, trim_y, op, ref)
    dt = float(t[1] - t[0])
    spec = resolve_vehicle_starts(spec, vehicle, dt)
    tvals = {**dict(getattr(vehicle, "timing", {})),
             **{p.name: p.start for p in spec.parameters if p.name in tnames}}
    tb = {p.name: (p.lower, p.upper) for p in spec.parameters if p.name in tnames and p.free}
    tl = timed_linear_model(base, tvals, spec.free, dt, ref.commands, tb)
    model = tl.model
    notes = list(notes) + list(tl.notes)
    if spec.method == "fem":
        notes.append("filter error: the altitude state is left out (an integrator no output sees); the filter "
                     "recursion is the exact discretisation of the linear model")
    if spec.method != "oem" and any(model.params[k] in spec.free for _, k in tl.delays):
        raise IdentificationError(f"{spec.path}: a freed input delay needs method oem (the other methods use the "
                                  "continuous model, to which the delay is applied as a fixed shift of the inputs)")
    delays = tl.delays
    Uin = U
    if spec.method != "oem" and delays:    # the continuous model: the inputs shifted beforehand
        p0 = np.array([tl.values.get(n, vehicle.params.get(n, 0.0)) for n in model.params], float)
        Uin = np.array(U, float, copy=True)
        for j, k in delays:
            Uin[:, j] = delayed(U[:, j], dt, p0[k])[0]
        delays = ()
    sim = build_linear_simulator(model, tl.abcd, dt, len(t), spec.free, len(spec.estimate_x0), delays)
    if spec.method != "oem":   # filter error etc. integrate f by RK4: substeps for the fastest element
        A0 = np.asarray(tl.abcd(np.array([model.defaults.get(n, 0.0) for n in model.params]))[0], float)
        w = float(np.max(np.abs(np.linalg.eigvals(A0))))
        sim = dataclasses.replace(sim, substeps=max(1, int(math.ceil(w * dt / T.STEP_OMEGA_H))))
    fixed = {**{n: v for n, v in spec.fixed.items()}}
    fixed.update({n: tl.values.get(n, 0.0) for n in model.params if n in tnames and n not in spec.free
                  and n not in fixed})
    prob = setup(model, t, Uin, Z, spec.free, x0=np.zeros(model.nx), fixed=fixed or None,
                 estimate_x0=spec.estimate_x0, output_bias=spec.output_bias, outputs=spec.outputs,
                 weights=dict(spec.weights) or None, bounds=spec.bounds or None, simulator=sim)
    build_s = time.perf_counter() - t_build
    start = dict(spec.start)
    # the fit of the start model (every parameter at its start value), for comparison
    p_start = prob.p_base.copy()
    p_start[prob.p_idx] = [start[n] for n in spec.free]
    fit_start = fit_quality(prob.Z, sim.simulate(prob.x0_base, prob.U, p_start)[:, prob.out_idx], prob.outputs)
    t0 = time.perf_counter()
    if spec.method == "oem":
        res = estimate(model, t, Uin, Z, spec.free, start=start, problem=prob, max_iter=spec.max_iter,
                       tol=spec.tol, method=spec.optimizer)
    else:
        from ...methods import run_method

        res = run_method(spec.method, prob, start, spec.method_options.get(spec.method, {}),
                         max_iter=spec.max_iter, tol=spec.tol, optimizer=spec.optimizer)
    identify_s = time.perf_counter() - t0
    # the deterministic simulation at the estimate (also for filter error: not the one-step prediction)
    p = prob.p_base.copy()
    p[prob.p_idx] = [res.params[n].value for n in spec.free]
    x0 = prob.x0_base.copy()
    for s_ in spec.estimate_x0:
        x0[model.states.index(s_)] = res.params[f"x0_{s_}"].value
    Ysim = sim.simulate(x0, prob.U, p)[:, prob.out_idx]
    for j, o in enumerate(prob.outputs):
        if f"bias_{o}" in res.params:
            Ysim[:, j] += res.params[f"bias_{o}"].value
    fit = fit_quality(prob.Z, Ysim, prob.outputs)
    fit["start"] = {"outputs": fit_start["outputs"], "r2_mean": fit_start["r2_mean"]}
    return LinearIdentification(res, t, prob.Z, Ysim, fit, model, prob, op, ref, sim.substeps, False, build_s,
                                identify_s, tuple(notes), p_full=p, abcd=tl.abcd, delays=tl.delays)
