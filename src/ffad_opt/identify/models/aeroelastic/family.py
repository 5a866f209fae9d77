"""The FFAD nonlinear model as an output-error model, and identification from FFAD flight logs.

* :func:`ffad_model` wraps :func:`ffad_opt.eom.build_model` as an
  :class:`~ffad_opt.identify.core.model.OutputErrorModel`: states ``V, alpha, theta, q, eta1..3,
  etadot1..3, h``; inputs ``delta1..delta4`` (rad) and the logged thrust ``thrust_lbf`` (the
  model forms C_T = T/(qbar S) with its *own* qbar), or ``thrust_coef`` held at ``thrust_offset``
  for a log without thrust; outputs named like the flight-log channels
  ``airspeed`` (ft/s), ``alpha``, ``theta`` (rad), ``q`` (rad/s), ``az`` (ft/s^2),
  ``altitude`` (ft) and the structural accelerometers ``accel_cb_fwd``, ``accel_cb_aft``,
  ``accel_wing_fwd``, ``accel_wing_aft`` (ft/s^2, z specific force at the vehicle's stations,
  :mod:`ffad_opt.eom`).  Its parameters are *all* vehicle parameters
  (:data:`ffad_opt.vehicle.PARAMETER_NAMES`), so any of them can be made free by name.
* :func:`build_ffad_simulator` is the engine's whole-record simulator with two additions the
  FFAD needs: **substeps** (the elastic modes reach 146 rad/s; one RK4 step of 0.02 s is
  unstable for them, so each sample interval is split into ``substeps`` RK4 steps with
  linearly interpolated inputs) and an optional **equilibrium initial state**: ``alpha`` and
  ``eta1..3`` solve ``qdot = 0``, ``etaddot = 0`` at the first sample's measured inputs,
  airspeed and altitude for the *current* parameter values (``q = 0``, ``etadot = 0``,
  ``theta = alpha + gamma0``), with the exact sensitivity ``dx0/dtheta`` (implicit-function
  theorem through CasADi's root-finder) added to the initial sensitivity matrix.  A log that
  starts in trimmed flight is then matched at ``t0`` by every candidate parameter set, instead
  of starting a transient from the default vehicle's trim.
* :func:`log_data` turns a :class:`~ffad_opt.flightlog.FlightLog` into the engine's arrays
  (resampled to a uniform grid when needed; the logged thrust in lbf as it is, never divided by a
  qbar from the noisy measured airspeed; absent inputs held at their trim values).
* :func:`identify_log` runs the whole thing and returns an :class:`FFADIdentification`.

Size: ~510 lines: the one module of this vehicle (issue 9: one module per vehicle), its model,
the equilibrium initial state and simulator that depend on that model, and the log conversion;
the problem assembly from options is :mod:`.problem`, the process noise :mod:`.noise`.
"""
from __future__ import annotations

import difflib
import math
import time
from dataclasses import dataclass, field, fields
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from ffad_opt.errors import IdentificationError, InputError

from ...core.model import OutputErrorModel
from ...core.simulator import Simulator, build_simulator

__all__ = [
    "OUTPUTS",
    "EXTRA_PARAMS",
    "X0_MODES",
    "THRUST_INPUTS",
    "ffad_model",
    "check_names",
    "default_substeps",
    "build_ffad_simulator",
    "FFADSimulator",
    "LogData",
    "log_data",
    "FFADIdentification",
    "identify_log",
]

#: model outputs, named like the flight-log channels (internal units)
#: (the structural accelerometers ``accel_cb_fwd`` ... ``accel_wing_aft``, ft/s^2, are fitted
#: when the log has them, like every other output present)
OUTPUTS = ("airspeed", "alpha", "theta", "q", "az", "altitude",
           "accel_cb_fwd", "accel_cb_aft", "accel_wing_fwd", "accel_wing_aft")
_EOM_OUTPUT = {"airspeed": "airspeed", "alpha": "alpha", "theta": "theta", "q": "q", "az": "az",
               "altitude": "h", **{o: o for o in OUTPUTS if o.startswith("accel_")}}
#: parameters of the identification model beyond the vehicle's: ``thrust_offset`` is added to
#: the thrust input (C_T, or lbf); when the log has no thrust the input is 0 and the held
#: thrust is this parameter (started at the trim value, estimated by default)
EXTRA_PARAMS = ("thrust_offset",)
#: initial-state modes: "equilibrium" (parameter-consistent, see module doc), "trim" (trim of
#: the start vehicle at the first sample's altitude and airspeed, fixed)
X0_MODES = ("equilibrium", "trim")
THRUST_INPUTS = ("lbf", "coef")  #: the model's thrust input (see :func:`ffad_model`)
#: largest omega*h of one RK4 substep (RK4 is stable up to 2.83 on the imaginary axis; 0.75
#: keeps the amplitude error of a 146 rad/s mode below 1e-3 per step)
MAX_OMEGA_H = 0.75
_EQ_STATES = ("alpha", "eta1", "eta2", "eta3")


# --------------------------------------------------------------------------------------------
# the model
# --------------------------------------------------------------------------------------------
def model_outputs(vehicle=None) -> tuple:
    """The identification outputs of a vehicle: :data:`OUTPUTS` with the vehicle's own
    accelerometers ``accel_<station>`` (the FFAD's: exactly :data:`OUTPUTS`)."""
    if vehicle is None:
        return OUTPUTS
    return OUTPUTS[:6] + tuple(f"accel_{s}" for s in vehicle.stations)


def ffad_model(vehicle=None, thrust_input: str = "coef", outputs: Sequence[str] | None = None) -> OutputErrorModel:
    """The FFAD nonlinear model for ``vehicle`` (default: the built-in ``ffad``); last input
    ``thrust_lbf`` (``thrust_input="lbf"``: C_T = T/(qbar(V, h) S) from the model's own state for
    a constant-thrust-coefficient vehicle) or ``thrust_coef``; plus ``thrust_offset``.
    ``outputs``: a subset of :data:`OUTPUTS` (default all); an identification builds only the
    fitted ones, so sensitivities are computed and stored for those alone."""
    from ffad_opt import atmosphere
    from ffad_opt.eom import build_model, layout_of
    from ffad_opt.vehicle import load_vehicle

    if thrust_input not in THRUST_INPUTS:
        raise InputError(f"unknown thrust input {thrust_input!r}; valid: {', '.join(THRUST_INPUTS)}")
    if vehicle is None:
        vehicle = load_vehicle("ffad")
    lay = layout_of(vehicle)      # the vehicle's modes, surfaces and stations
    STATE_NAMES, INPUT_NAMES, OUTPUT_NAMES = lay.state_names, lay.input_names, lay.output_names  # noqa: N806
    PARAMETER_NAMES, ns = lay.parameter_names, len(lay.surfaces)  # noqa: N806
    valid_outputs = model_outputs(vehicle)
    outputs = valid_outputs if outputs is None else tuple(outputs)
    check_names(outputs, valid_outputs, "output")
    m = build_model(vehicle)
    x = ca.SX.sym("x", len(STATE_NAMES))
    u = ca.SX.sym("u", len(INPUT_NAMES))
    p = ca.SX.sym("p", len(PARAMETER_NAMES) + len(EXTRA_PARAMS))
    pv = p[:len(PARAMETER_NAMES)]
    thrust = u[ns] + p[len(PARAMETER_NAMES)]  # + thrust_offset
    inputs = INPUT_NAMES
    if thrust_input == "lbf":
        inputs = INPUT_NAMES[:ns] + ("thrust_lbf",)
        if vehicle.thrust_model == "constant-thrust-coefficient":
            V, h = x[STATE_NAMES.index("V")], x[STATE_NAMES.index("h")]
            qbar = 0.5 * atmosphere.density_slugft3(h) * V ** 2
            thrust = thrust / (qbar * pv[PARAMETER_NAMES.index("S_ft2")])
    ue = ca.vertcat(u[:ns], thrust)
    y_all = m.g(x, ue, pv)
    from ffad_opt.vehicle import IMU_KINDS

    eom_output = {**_EOM_OUTPUT, **dict(zip(("theta", "q"), IMU_KINDS[vehicle.imu]))}  # the vehicle's IMU
    y = ca.vertcat(*[y_all[OUTPUT_NAMES.index(eom_output.get(o, o))] for o in outputs])
    f = ca.Function("f", [x, u, p], [m.f(x, ue, pv)], ["x", "u", "p"], ["xdot"]).expand()
    g = ca.Function("g", [x, u, p], [y], ["x", "u", "p"], ["y"]).expand()
    return OutputErrorModel("ffad", STATE_NAMES, inputs, outputs, PARAMETER_NAMES + EXTRA_PARAMS,
                            f, g, constants={}, defaults={**dict(vehicle.params), "thrust_offset": 0.0})


def check_names(names: Sequence[str], valid: Sequence[str], what: str = "parameter") -> None:
    """IdentificationError naming the first unknown name (with close matches)."""
    for n in names:
        if n not in valid:
            close = difflib.get_close_matches(n, list(valid), n=3, cutoff=0.6)
            if close:
                hint = f"; did you mean {', '.join(close)}?"
            elif what == "parameter":
                hint = "; names follow the vehicle data (e.g. CL_alpha, Cm_q, C_Q1_eta2, omega1)"
            else:
                hint = f"; {what} names are {', '.join(valid)}"
            raise IdentificationError(f"unknown {what} name {n!r}{hint}")


def default_substeps(vehicle_params: Mapping[str, float], dt: float) -> int:
    """RK4 substeps per sample so that ``omega_max * dt / substeps <= MAX_OMEGA_H``."""
    n = 3
    while f"omega{n + 1}" in vehicle_params:   # every mode of the vehicle (3 for the FFAD)
        n += 1
    wmax = max(float(vehicle_params.get(f"omega{i}", 0.0)) for i in range(1, n + 1))
    # the short period and the aeroelastic coupling can raise the fastest eigenvalue a bit
    return max(1, int(math.ceil(1.1 * wmax * dt / MAX_OMEGA_H)))


# --------------------------------------------------------------------------------------------
# substepped simulator: identify.simulator.build_simulator with substeps, plus the equilibrium x0
# --------------------------------------------------------------------------------------------
def _equilibrium_function(model: OutputErrorModel, gamma0: float, keep_theta: bool,
                          steady: ca.Function | None = None) -> ca.Function:
    """``x0eq(xg, u0, p) -> (x0, dx0/dxg, dx0/dp, residual_norm)``.

    ``alpha, eta1..3`` solve ``qdot = etaddot1..3 = 0`` with ``V, q, h`` from ``xg``,
    ``etadot = 0`` and ``theta = alpha + gamma0`` (or ``xg[theta]`` when ``keep_theta``);
    ``steady(x, u0, p) -> x``: the timing elements' states at their steady state (``.timing``).
    """
    nx, nu, npar = model.nx, model.nu, model.np
    modes = [int(s[3:]) for s in model.states if s.startswith("eta") and s[3:].isdigit()]   # 1..N
    iz = [model.states.index(s) for s in ("alpha",) + tuple(f"eta{i}" for i in modes)]
    ith = model.states.index("theta")
    ietad = [model.states.index(f"etadot{i}") for i in modes]
    ires = [model.states.index(s) for s in ("q",) + tuple(f"etadot{i}" for i in modes)]  # qdot, etaddot

    def assemble(z, xg, u0=None, p=None):
        parts = [xg[i] for i in range(nx)]
        for k, i in enumerate(iz):
            parts[i] = z[k]
        if not keep_theta:
            parts[ith] = z[0] + gamma0
        for i in ietad:
            parts[i] = 0
        return ca.vertcat(*parts) if steady is None else steady(ca.vertcat(*parts), u0, p)

    z = ca.SX.sym("z", len(iz))
    xg = ca.SX.sym("xg", nx)
    u0 = ca.SX.sym("u0", nu)
    p = ca.SX.sym("p", npar)
    xs = assemble(z, xg, u0, p)
    r = model.f(xs, u0, p)[ires]
    rfun = ca.Function("eq_res", [z, ca.vertcat(xg, u0, p)], [r])
    rf = ca.rootfinder("eq_x0", "newton", rfun, {"abstol": 1e-13, "max_iter": 30, "error_on_fail": False})
    rcheck = ca.Function("eq_chk", [z, xg, u0, p], [ca.norm_inf(r)])

    XG = ca.MX.sym("xg", nx)
    U0 = ca.MX.sym("u0", nu)
    P = ca.MX.sym("p", npar)
    zguess = ca.vertcat(XG[iz[0]], ca.MX.zeros(len(iz) - 1))
    Z = rf(zguess, ca.vertcat(XG, U0, P))
    z_s = ca.MX.sym("z", len(iz))
    if steady is None:
        X0 = ca.Function("asm", [z_s, XG], [assemble(z_s, XG)])(Z, XG)
    else:
        X0 = ca.Function("asm", [z_s, XG, U0, P], [assemble(z_s, XG, U0, P)])(Z, XG, U0, P)
    return ca.Function("x0_equilibrium", [XG, U0, P],
                       [X0, ca.jacobian(X0, XG), ca.jacobian(X0, P), rcheck(Z, XG, U0, P)],
                       ["xg", "u0", "p"], ["x0", "dx0_dxg", "dx0_dp", "residual"])


@dataclass(frozen=True)
class FFADSimulator(Simulator):
    """:class:`~ffad_opt.identify.core.simulator.Simulator` with substeps and an optional
    parameter-consistent (equilibrium) initial state; drop-in for ``engine.setup``."""

    x0_fn: ca.Function | None = None
    wrt_idx: tuple[int, ...] = ()
    eq_tol: float = 1e-8

    def _x0(self, x0, U, p):
        x0e, jx, jp, res = self.x0_fn(np.asarray(x0, float), np.asarray(U[0], float), np.asarray(p, float))
        if not float(res) <= self.eq_tol:
            nan = np.full(self.model.nx, np.nan)
            return nan, None, None
        return np.asarray(x0e).ravel(), np.asarray(jx), np.asarray(jp)

    def simulate(self, x0, U, p) -> np.ndarray:
        if self.x0_fn is not None:
            U = np.ascontiguousarray(U, dtype=float)
            x0, _, _ = self._x0(x0, U, p)
            if not np.all(np.isfinite(x0)):
                return np.full((self.n, self.model.ny), np.nan)
        return super().simulate(x0, U, p)

    def sensitivities(self, x0, S0, U, p):
        if self.x0_fn is not None:
            U = np.ascontiguousarray(U, dtype=float)
            x0e, jx, jp = self._x0(x0, U, p)
            if jx is None:
                return (np.full((self.n, self.model.ny), np.nan),
                        np.full((self.n, self.model.ny, self.m), np.nan))
            S0 = jx @ np.asarray(S0, float)
            if self.wrt_idx:
                S0[:, :len(self.wrt_idx)] += jp[:, list(self.wrt_idx)]
            x0 = x0e
        return super().sensitivities(x0, S0, U, p)

    def initial_state(self, x0, U, p) -> np.ndarray:
        """The initial state the simulator actually uses."""
        if self.x0_fn is None:
            return np.asarray(x0, float)
        return self._x0(x0, np.ascontiguousarray(U, dtype=float), p)[0]


def build_ffad_simulator(model: OutputErrorModel, dt: float, n: int, wrt: Sequence[str],
                         n_extra: int = 0, substeps: int = 4, equilibrium: bool = True,
                         gamma0: float = 0.0, keep_theta: bool = False, jit: bool = False,
                         jit_flags: Sequence[str] = ("-O2", "-march=native"), notes: list | None = None,
                         method: str = "auto", steady: ca.Function | None = None) -> FFADSimulator:
    """Whole-record simulator (:func:`~ffad_opt.identify.core.simulator.build_simulator`) with
    ``substeps`` RK4 steps per sample and the optional equilibrium initial state.

    The sensitivity recursion uses the chain rule through the RK4 stages with the sparse
    Jacobians of the FFAD equations (``method="auto"`` picks it: about half the operations
    of the step map's dense Jacobian).  ``jit=True`` compiles both whole-record evaluators
    (C, ``-O2 -march=native``, cached across runs, see :func:`~ffad_opt.identify.core.native.compile_cached`;
    the uncompiled functions with a note in ``notes`` when no compiler works).
    """
    from ...core.sensitivity import check_substeps

    if n < 2:
        raise InputError(f"need at least 2 samples, got {n}")
    substeps = check_substeps(substeps)
    wrt = tuple(wrt)
    idx = [model.index("params", w) for w in wrt]
    base = build_simulator(model, dt, n, wrt, n_extra, jit=jit, jit_flags=jit_flags,
                           substeps=int(substeps), method=method, notes=notes)
    x0_fn = _equilibrium_function(model, gamma0, keep_theta, steady) if equilibrium else None
    kw = {f.name: getattr(base, f.name) for f in fields(base) if f.init and f.name != "_buffers"}
    return FFADSimulator(**kw, x0_fn=x0_fn, wrt_idx=tuple(idx))


# --------------------------------------------------------------------------------------------
# flight log -> arrays
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LogData:
    """A flight log prepared for the engine (internal units, uniform grid)."""

    t: np.ndarray              # (N,) s, from 0
    U: np.ndarray              # (N, 5) delta1..4 rad, thrust (unit: thrust_input)
    Z: np.ndarray              # (N, ny) measured outputs, columns as ``outputs``
    outputs: tuple[str, ...]
    altitude_ft: float         # reference condition of the initial state / trim
    airspeed_fps: float
    trim: object               # ffad_opt.trim.OperatingPoint of the start vehicle
    resampled: bool
    notes: tuple[str, ...] = ()
    thrust_logged: bool = True
    #: U[:, 4]: "lbf" (logged) or "coef" (none logged: 0 + thrust_offset); see ffad_model
    thrust_input: str = "lbf"


def _initial_mean(values: np.ndarray, dt: float, window_s: float = 0.2) -> float:
    k = max(1, min(len(values), int(round(window_s / dt))))
    return float(np.mean(values[:k]))


def log_data(log, vehicle, outputs: Sequence[str] | None = None, altitude_ft: float | None = None,
             airspeed_fps: float | None = None, trimmer=None) -> LogData:
    """Arrays for the engine from a :class:`~ffad_opt.flightlog.FlightLog` (never modified).

    The reference altitude and airspeed (trim of ``vehicle``, initial state) are the means
    over the first 0.2 s of the log's ``altitude`` and ``airspeed`` channels unless given.
    """
    from ffad_opt import atmosphere
    from ffad_opt.eom import build_model
    from ffad_opt.trim import Trimmer
    from ffad_opt.errors import TrimError

    notes: list[str] = []
    resampled = False
    if not log.is_uniform:
        # at the mean rate (the median step of a jittered log is biased)
        log = log.resample((len(log) - 1) / log.duration_s)
        resampled = True
        notes.append(f"log is not uniformly sampled: resampled linearly at {log.sample_rate_hz:.6g} Hz")
    ch = log.channels
    dt = log.dt_s
    n = len(log)
    if airspeed_fps is None:
        if "airspeed" not in ch:
            raise IdentificationError("the log has no airspeed channel; give --airspeed-fps")
        airspeed_fps = _initial_mean(ch["airspeed"], dt)
    if altitude_ft is None:
        if "altitude" not in ch:
            raise IdentificationError("the log has no altitude channel; give --altitude-ft")
        altitude_ft = _initial_mean(ch["altitude"], dt)
    if trimmer is None:
        trimmer = Trimmer(build_model(vehicle), vehicle.elevator)
    try:
        op = trimmer.trim(float(altitude_ft), float(airspeed_fps), check_limits=False)
    except TrimError as exc:
        raise IdentificationError(f"cannot trim the start vehicle at the log's initial condition: {exc}") from None
    # the trim above skips the limits (a log may start beyond the alpha / surface limits of the
    # start vehicle), but not past static divergence: there the start is not an equilibrium
    # the record can be simulated from
    from ffad_opt.trim import static_stiffness_eigenvalues

    qbar = 0.5 * float(atmosphere.density_slugft3(float(altitude_ft))) * float(airspeed_fps) ** 2
    if not static_stiffness_eigenvalues(vehicle.params, qbar).min() > 0:
        raise IdentificationError(
            f"the log's initial condition ({float(altitude_ft):g} ft, {float(airspeed_fps):.1f} ft/s, dynamic "
            f"pressure {qbar:.1f} psf) is not trimmable: beyond the static aeroelastic divergence boundary of "
            "the start vehicle (check the airspeed unit of the log, or give --airspeed-fps)")

    U = np.empty((n, 5))
    for j in range(4):
        name = f"delta{j + 1}"
        if name in ch:
            U[:, j] = ch[name]
        else:
            U[:, j] = op.u[j]
            if name == vehicle.elevator or abs(op.u[j]) > 0:
                notes.append(f"the log has no {name} channel: held at its trim value "
                             f"{math.degrees(op.u[j]):.4g} deg")
    if "thrust" in ch:
        U[:, 4] = np.asarray(ch["thrust"], float)  # lbf: the model converts it (ffad_model)
    else:
        U[:, 4] = 0.0  # the held thrust is the parameter thrust_offset (see identify_log)
        what = "throttle_nd (no throttle-to-thrust map)" if "throttle" in ch else "thrust"
        notes.append(f"the log has no usable {what}: thrust held constant (thrust_offset, "
                     f"start = trim {op.u[4]:.5g})")

    avail = [o for o in OUTPUTS if o in ch]
    if outputs is None:
        outputs = tuple(avail)
    else:
        outputs = tuple(outputs)
        check_names(outputs, OUTPUTS, "output")
        missing = [o for o in outputs if o not in ch]
        if missing:
            raise IdentificationError(f"output(s) {', '.join(missing)} not in the log "
                                      f"(it has {', '.join(avail) or 'none'})")
    if not outputs:
        raise IdentificationError("the log has none of the outputs " + ", ".join(OUTPUTS))
    Z = np.column_stack([np.asarray(ch[o], float) for o in outputs])
    t = np.arange(n) * ((log.time_s[-1] - log.time_s[0]) / (n - 1))  # uniform within 1 %
    return LogData(t, U, Z, outputs, float(altitude_ft), float(airspeed_fps), op, resampled, tuple(notes),
                   "thrust" in ch, "lbf" if "thrust" in ch else "coef")


# --------------------------------------------------------------------------------------------
# running
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FFADIdentification:
    result: object             # engine.EstimationResult (best one for multistart)
    data: LogData
    x0: np.ndarray             # initial state used at the estimate
    substeps: int
    x0_mode: str
    build_s: float             # model/simulator build time
    multistart: object = None  # engine.MultiStartResult or None
    notes: tuple[str, ...] = field(default_factory=tuple)
    problem: object = None     # the engine.OEProblem that was estimated (reusable: problem=...)
    start: Mapping[str, float] | None = None  # start values of the free parameters used


def identify_log(log, vehicle=None, free: Sequence[str] = ("CL_alpha", "Cm_alpha", "Cm_q", "CL_delta3", "Cm_delta3"),
                 *, start: Mapping[str, float] | None = None,
                 bounds: Mapping[str, tuple[float, float]] | None = None,
                 fixed: Mapping[str, float] | None = None,
                 outputs: Sequence[str] | None = None, weights: Mapping[str, float] | None = None,
                 estimate_x0: Sequence[str] = ("V", "h"), output_bias: Sequence[str] = (),
                 x0_mode: str = "equilibrium", gamma0_rad: float = 0.0,
                 altitude_ft: float | None = None, airspeed_fps: float | None = None,
                 substeps: int | None = None, max_iter: int = 50, tol: float = 1e-4,
                 method: str = "gauss-newton", jit: bool = False,
                 multistart: int = 0, seed: int = 0,
                 boxes: Mapping[str, tuple[float, float]] | None = None, estimator: str = "oem",
                 method_options: Mapping | None = None, progress=None) -> FFADIdentification:
    """Output-error identification of ``free`` vehicle parameters from a FFAD flight log.

    ``start`` overrides the vehicle's values as start values, ``fixed`` overrides values of
    non-free parameters.  ``x0_mode="equilibrium"`` (default) makes the initial state
    consistent with the parameters (see module doc); ``estimate_x0`` may then name ``V``,
    ``q``, ``h`` and ``theta``.  The default estimates the initial airspeed and altitude
    (nuisance parameters): taking them from noisy first samples biases the lift derivatives
    by several standard errors (0.3 ft/s airspeed noise: CL_alpha -0.6 %, 5 sigma).  ``multistart=n`` draws ``n`` starts from ``boxes`` (default:
    the bounds, else +-30 % around the start).  ``method`` is the optimizer; ``estimator`` the
    estimation method (:mod:`.methods`: oem, fem, ...) with its ``method_options``.
    """
    from ffad_opt.trim import Trimmer
    from ffad_opt.vehicle import PARAMETER_NAMES, load_vehicle

    from ...core.engine import estimate, multistart as _multistart
    from ...core.engine import check_problem_size
    from ...core.oeproblem import check_data_count, setup

    t_build = time.perf_counter()
    if vehicle is None:
        vehicle = load_vehicle("ffad")
    from ffad_opt.timing import timing_names
    from ffad_opt.vehicle import SURFACES

    valid = PARAMETER_NAMES + EXTRA_PARAMS + timing_names(SURFACES)
    free = tuple(free)
    if not free and not estimate_x0 and not output_bias:
        raise IdentificationError("nothing to estimate: no free parameters")
    check_names(free, valid)
    check_names(list(start or {}), valid)
    check_names(list(fixed or {}), valid)
    check_names(list(bounds or {}), valid)
    if len(set(free)) != len(free):
        raise IdentificationError(f"duplicate names in the free parameters: {', '.join(free)}")
    if x0_mode not in X0_MODES:
        raise InputError(f"unknown initial-state mode {x0_mode!r}; valid: {', '.join(X0_MODES)}")
    estimate_x0 = tuple(estimate_x0)
    from ffad_opt.eom import STATE_NAMES, build_model

    check_names(estimate_x0, STATE_NAMES, "state")
    if x0_mode == "equilibrium":
        bad = [s for s in estimate_x0 if s not in ("V", "q", "h", "theta")]
        if bad:
            raise IdentificationError(f"initial state(s) {', '.join(bad)} come from the equilibrium "
                                      "(x0 mode 'equilibrium'); estimate only V, q, h, theta, or use x0 mode 'trim'")
    start_vals = {**dict(fixed or {}), **dict(start or {})}
    veh_vals = {k: v for k, v in start_vals.items() if k in PARAMETER_NAMES}
    v_start = vehicle.with_params(veh_vals, note="identification start") if veh_vals else vehicle
    trimmer = Trimmer(build_model(v_start), v_start.elevator)
    data = log_data(log, v_start, outputs, altitude_ft, airspeed_fps, trimmer)
    extra = {k: v for k, v in start_vals.items() if k in EXTRA_PARAMS}
    notes = list(data.notes)
    if not data.thrust_logged:
        if "thrust_offset" not in extra:
            extra["thrust_offset"] = float(data.trim.u[4])
        if "thrust_offset" not in free and "thrust_offset" not in (fixed or {}):
            free = free + ("thrust_offset",)
            notes.append("thrust_offset (the held thrust) is estimated because the log has no thrust")
    n_out = sum(1 for o in data.outputs if (weights or {}).get(o, 1.0) != 0)
    check_data_count(len(data.t), n_out, len(free) + len(estimate_x0) + len(tuple(output_bias)))
    # the engine checks this too; here it refuses before the simulator is built
    check_problem_size(len(data.t), len(data.outputs), len(free) + len(estimate_x0) + len(tuple(output_bias)))
    model = ffad_model(v_start, data.thrust_input, outputs=data.outputs)   # only the fitted outputs
    dt = float(data.t[1] - data.t[0])
    from ffad_opt.flightlog import surface_columns

    from .timing import timing_setup, with_timing

    tsetup = timing_setup(v_start, SURFACES, data.outputs, free, dt, surface_columns(log) == "commands",
                          start, fixed, bounds)
    model, steady = with_timing(model, tsetup)   # the model itself when every element is none
    notes += list(tsetup.notes)
    nsub = max(default_substeps(v_start.params, dt), tsetup.substeps(dt)) if substeps is None else int(substeps)
    x0 = np.array(data.trim.x, float)
    if steady is not None:   # the elements' states at their steady state (trim x0 mode; a guess otherwise)
        from ffad_opt.timing import steady_state
        from ffad_opt.timing import Augmented

        pvec = [({**extra}.get(n, model.defaults.get(n, 0.0))) for n in model.params]
        x0 = steady_state(Augmented(model.f, model.g, steady, tsetup.plan), x0, data.U[0], pvec)
    sim = build_ffad_simulator(model, dt, len(data.t), free, len(estimate_x0), substeps=nsub,
                               equilibrium=(x0_mode == "equilibrium"), gamma0=gamma0_rad,
                               keep_theta="theta" in estimate_x0, jit=jit, notes=notes, steady=steady)
    bnds = {**{k: tuple(v) for k, v in tsetup.bounds.items()},
            **{k: tuple(v) for k, v in (bounds or {}).items() if k in free and k not in tsetup.bounds}}
    prob = setup(model, data.t, data.U, data.Z, free, x0=x0,
                 fixed={k: v for k, v in extra.items() if k not in free} or None,
                 estimate_x0=estimate_x0, output_bias=tuple(output_bias), outputs=data.outputs,
                 weights=weights, bounds=bnds or None, simulator=sim)
    build_s = time.perf_counter() - t_build
    st = {k: (extra[k] if k in extra else v_start.params[k] if k in v_start.params else model.defaults[k])
          for k in free}
    ms = None
    kw = dict(max_iter=max_iter, tol=tol, method=method, progress=progress)  # progress(runs, None)
    if multistart and multistart > 0:
        if estimator != "oem":
            raise InputError(f"multistart works with the oem method, not {estimator!r}")
        if boxes is None:
            boxes = {}
            for k in free:
                s0 = st[k]
                lo, hi = bnds.get(k, (-math.inf, math.inf))
                w = 0.3 * abs(s0) if s0 != 0 else 0.1
                boxes[k] = (max(lo, s0 - w), min(hi, s0 + w))
        ms = _multistart(model, data.t, data.U, data.Z, free, boxes, n=int(multistart), seed=int(seed),
                         start=st, problem=prob, **kw)
        res = ms.best
    elif estimator != "oem":
        from ...methods import run_method

        res = run_method(estimator, prob, st, method_options, max_iter=max_iter, tol=tol, optimizer=method)
    else:
        res = estimate(model, data.t, data.U, data.Z, free, start=st, problem=prob, **kw)
    if estimator == "oem" or not res.x0:
        p, x0g, _ = prob.split(res.values)
        x0_used = sim.initial_state(x0g, prob.U, p)
    else:   # another method's theta layout (fem: F entries): the initial state it simulated
        x0_used = np.array([res.x0[s] for s in model.states], float)
    return FFADIdentification(res, data, np.asarray(x0_used), nsub, x0_mode, build_s, ms, tuple(notes),
                              prob, dict(st))
