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

The record
    ``[data]`` columns carry their unit (``{column = "accel_cb_fwd_mps2", unit = "m/s^2"}``,
    :mod:`.record_units`: converted to ft/s^2, rad, rad/s, checked against the column name and
    for plausibility); ``[reference] record = "deviations"`` (a record whose means are already
    removed, e.g. the source-conditioned one) or ``"absolute"`` (the trim input and the trim
    outputs of the start vehicle are subtracted); then the ``[conditioning]`` table
    (:mod:`.conditioning`), if any, is applied to inputs and outputs alike.

Reported beside the estimate: per output the R^2 and Theil's inequality coefficient of the
*simulated* output (:mod:`.fit_quality`), for every method (filter error: the deterministic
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
REFERENCE_KEYS = ("vehicle", "airspeed_fps", "altitude_ft", "record")
#: identification output -> output of ffad_opt.eom (the IMU and gyro on the centre body)
_EOM_OUTPUT = {"theta": "theta_cg", "q": "q_cg"}


@dataclass(frozen=True)
class Reference:
    vehicle: str
    airspeed_fps: float
    altitude_ft: float
    record: str = "deviations"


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
    return Reference(veh, vals["airspeed_fps"], vals["altitude_ft"], rec)


def output_units(vehicle) -> dict[str, tuple[float, str, str]]:
    """Output -> (display factor, display unit, internal unit), as the ``identify`` report wants."""
    deg = 180.0 / math.pi
    u = {"theta": (deg, "deg", "rad"), "q": (deg, "deg/s", "rad/s")}
    u.update({f"accel_{s}": (1.0, "ft/s^2", "ft/s^2") for s in vehicle.stations})
    return u


def linear_vehicle_model(vehicle, altitude_ft: float, airspeed_fps: float):
    """``(OutputErrorModel, trim OperatingPoint, abcd)``: the linear model of ``vehicle`` about its
    level trim at the condition (module doc); parameters all the vehicle's, defaults its values."""
    import casadi as ca

    from ffad_opt.eom import build_model, layout_of
    from ffad_opt.errors import TrimError
    from ffad_opt.trim import Trimmer

    from .model import OutputErrorModel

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
    f = ca.Function("f", [x, u, p], [ca.mtimes(A, x) + ca.mtimes(B, u)], ["x", "u", "p"], ["xdot"]).expand()
    g = ca.Function("g", [x, u, p], [ca.mtimes(C, x) + ca.mtimes(D, u)], ["x", "u", "p"], ["y"]).expand()
    model = OutputErrorModel(MODEL_NAME, lay.state_names, tuple(lay.surfaces), outs, lay.parameter_names,
                             f, g, constants={}, defaults=dict(vehicle.params))
    abcd = ca.Function("abcd", [p], [A, B, C, D], ["p"], ["A", "B", "C", "D"])
    return model, op, abcd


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


def _record(spec, model, trim_y, op, ref: Reference):
    """``(t, U, Z)`` of the record in the model's units as deviations, conditioned."""
    from .conditioning import condition, describe
    from .problem import load_problem_data
    from .record_units import UnitColumn, check_plausible, to_internal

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


def resolve_vehicle_starts(spec, vehicle):
    """``spec`` with every ``start = "vehicle"`` parameter (nan) at the vehicle file's value."""
    import dataclasses

    params = []
    for ps in spec.parameters:
        if math.isnan(ps.start):
            v = float(vehicle.params[ps.name])
            if not ps.lower <= v <= ps.upper:
                raise InputError(f"{spec.path}: parameters.{ps.name}: the vehicle's value {v:g} lies outside "
                                 f"the bounds [{ps.lower:g}, {ps.upper:g}]")
            ps = dataclasses.replace(ps, start=v)
        params.append(ps)
    return dataclasses.replace(spec, parameters=tuple(params))


def identify_linear(spec, vehicle, *, substeps: int | None = None) -> LinearIdentification:
    """Estimate ``spec`` (model ``"vehicle-linear"``, overrides applied) for ``vehicle``."""
    from .engine import estimate
    from .ffad import default_substeps
    from .fit_quality import fit_quality
    from .oeproblem import setup
    from .linear_simulator import build_linear_simulator

    t_build = time.perf_counter()
    ref = parse_reference(spec.reference, str(spec.path))
    model, op, abcd = linear_vehicle_model(vehicle, ref.altitude_ft, ref.airspeed_fps)
    from ffad_opt.eom import build_model

    m = build_model(vehicle)
    y_all = np.asarray(m.g(op.x, op.u, vehicle.vector()), float).ravel()
    from ffad_opt.eom import layout_of

    names = layout_of(vehicle).output_names
    trim_y = [y_all[names.index(_EOM_OUTPUT.get(o, o))] for o in model.outputs]
    from .ffad import check_names

    check_names(spec.free, model.params)
    check_names(list(spec.fixed), model.params)
    spec = resolve_vehicle_starts(spec, vehicle)
    t, U, Z, notes = _record(spec, model, trim_y, op, ref)
    dt = float(t[1] - t[0])
    # the filter-error recursion integrates f by RK4: substeps from the fastest mode
    nsub = default_substeps(vehicle.params, dt) if substeps is None else int(substeps)
    compiled = False
    sim = build_linear_simulator(model, abcd, dt, len(t), spec.free, len(spec.estimate_x0))
    if substeps is not None or spec.method != "oem":
        import dataclasses

        sim = dataclasses.replace(sim, substeps=nsub)
    prob = setup(model, t, U, Z, spec.free, x0=np.zeros(model.nx), fixed=dict(spec.fixed) or None,
                 estimate_x0=spec.estimate_x0, output_bias=spec.output_bias, outputs=spec.outputs,
                 weights=dict(spec.weights) or None, bounds=spec.bounds or None, simulator=sim)
    build_s = time.perf_counter() - t_build
    t0 = time.perf_counter()
    start = {k: v for k, v in spec.start.items()}
    if spec.method == "oem":
        res = estimate(model, t, U, Z, spec.free, start=start, problem=prob, max_iter=spec.max_iter,
                       tol=spec.tol, method=spec.optimizer)
    else:
        from .methods import run_method

        res = run_method(spec.method, prob, start, spec.method_options.get(spec.method, {}),
                         max_iter=spec.max_iter, tol=spec.tol, optimizer=spec.optimizer)
    identify_s = time.perf_counter() - t0
    # the deterministic simulation at the estimate (also for filter error)
    p = prob.p_base.copy()
    p[prob.p_idx] = [res.params[n].value for n in spec.free]
    x0 = prob.x0_base.copy()
    for j, s in enumerate(spec.estimate_x0):
        x0[model.states.index(s)] = res.params[f"x0_{s}"].value
    Ysim = sim.simulate(x0, prob.U, p)[:, prob.out_idx]
    for j, o in enumerate(prob.outputs):
        if f"bias_{o}" in res.params:
            Ysim[:, j] += res.params[f"bias_{o}"].value
    fit = fit_quality(prob.Z, Ysim, prob.outputs)
    return LinearIdentification(res, t, prob.Z, Ysim, fit, model, prob, op, ref, nsub, compiled, build_s,
                                identify_s, tuple(notes))
