"""Nonlinear simulation of flight-test manoeuvres from trim, written as a CSV flight log.

:func:`simulate` trims the vehicle at the given altitude and airspeed (elevator trim, level
flight), adds a manoeuvre (:mod:`ffad_opt.maneuvers`) to the trim deflection of the chosen
surfaces, integrates the nonlinear CasADi model (:func:`ffad_opt.eom.build_model`) and returns
a :class:`SimulationResult` holding the states, the clean outputs and the flight log (absolute
values, as logged; ``docs/flight-logs.md``), optionally with sensor noise.

Integration
    Fixed-step classical RK4 with an internal step of at most ``max_step_s`` (default 0.002 s:
    the fastest elastic mode, ~146 rad/s, gives ``omega h = 0.29``), an integer number of
    steps per log sample.  One sample interval is one expanded SX ``casadi.Function``; the
    record is integrated by its ``mapaccum`` over chunks of :data:`CHUNK_SAMPLES` intervals
    (time and memory linear in the number of samples).

Inputs between samples
    The logged inputs are the samples ``u_k``; between samples the input is their **linear
    interpolation** (first-order hold).  That is the continuous input an output-error
    identifier assumes when it integrates with ``u_k``, ``(u_k + u_{k+1})/2``, ``u_{k+1}`` at
    the RK4 stages (``ffad_opt.identify``), so the logged inputs determine the truth input
    exactly.  The throttle (thrust coefficient) is held at trim; ``thrust_lbf`` logs the
    resulting thrust (it varies with dynamic pressure).

Outputs (columns)
    ``time_s, delta1_deg..delta4_deg, thrust_lbf, airspeed_fps, alpha_deg, theta_deg, q_degps,
    nz_g, altitude_ft``, the sample-``k`` outputs ``g(x_k, u_k, p)``.  With
    ``structural_sensors=True`` also :data:`STRUCTURAL_COLUMNS` (``accel_cb_fwd_fps2`` ...), the
    z specific force at the vehicle's accelerometer stations (``ffad_opt.eom``; off by default,
    so the default log is unchanged).

Turbulence
    ``turbulence_sigma_fps > 0`` adds a seeded Dryden vertical gust (:mod:`ffad_opt.turbulence`,
    ``sigma_w`` given, ``L_w`` of the trim altitude, the trim airspeed as the flight speed) that
    enters the aerodynamics as ``alpha_g = w_g / V`` (:func:`ffad_opt.eom.build_gust_functions`).
    The gust is the continuous process sampled exactly at every internal RK4 step (at most
    ``MAX_STEP_S``, 2 ms: 10 per sample at 50 Hz) and linearly interpolated between the steps
    (:meth:`ffad_opt.record_integrator.Simulator.run` ``fine``); the log's ``gust_fps`` is every
    ``substeps``-th of them.  (Before issue 14 it was sampled at the log rate and interpolated
    between log samples, which takes about half of the gust's power near the log's Nyquist
    frequency away: at 50 Hz the flown gust had 0.48 of the Dryden power at 140-152 rad/s, the
    third elastic mode; ``tests/test_turbulence.py``.)  The aircraft first flies
    :data:`TURBULENCE_BURN_IN_S` through the gust from trim with the trim inputs (not logged), so the log starts in turbulent flight rather than
    with a gust step hitting a trimmed aircraft.  Its generator is ``numpy.random.default_rng(numpy.random.SeedSequence(seed,
    spawn_key=(1,)))``, independent of the sensor-noise stream, so the same seed gives the same
    noise with or without turbulence.  ``0`` (the default) runs the gust-free model: the log is
    bit-for-bit the one without the option.

Sensor noise
    With ``noise=True``, zero-mean white Gaussian noise of the standard deviations
    :data:`NOISE_STD` (times ``noise_scale``) is added to the output columns, in the file's
    units; inputs (commands) and ``thrust_lbf`` are noise-free.  The generator is
    ``numpy.random.default_rng(seed)`` and the channels are drawn in :data:`NOISE_STD` order,
    so a seed reproduces the noise exactly; without a seed one is drawn and recorded.

Timing elements
    The vehicle's ``[timing]`` elements (or ``--set servo_tau_s=0.02`` ...; :mod:`ffad_opt.timing`)
    act in the truth: servos and input delays between the logged surface *commands* and the
    deflections (the log then says ``# surface_columns: commands``), output delays and sensor
    filters on the logged sensor channels (``body``: airspeed, alpha, theta, q, nz, altitude;
    ``structural``: the accelerometers).  Delays are Pade approximants of the order that keeps
    the phase error below :data:`~ffad_opt.timing.SIM_PADE_TOL_RAD` at the log's Nyquist
    frequency, and the RK4 step is shortened for the elements' fastest eigenvalue.  With every
    element none (the default) nothing is added: the log is bit-for-bit the one without them.

Divergence (documented choice: **refuse**)
    After integration every sample is checked against the model's validity range
    (:data:`LIMITS`: finite states, ``|alpha| <= alpha_max_deg``, airspeed within 50-150 % of
    trim, ``|theta| <= 60 deg``, ``|nz| <= 10 g``, altitude >= 0).  The first violation raises
    :class:`SimulationDivergedError` (an :class:`~ffad_opt.errors.InputError`, so the CLI
    prints one line and exits 2) naming the time and quantity, and the unstable modes of the
    linearised model at the trim point when there are any (e.g. above the body-freedom flutter
    speed, ~78 ft/s at 3000 ft for the default vehicle).  No log is written: a log of a
    diverging, out-of-model flight is no use for identification.

Size: ~510 lines, one concept (a simulated flight log): the manoeuvre or excitation, the timing
elements, turbulence, noise and the log's metadata are assembled in one place so a log records
exactly what made it; the integrator is :mod:`ffad_opt.record_integrator`.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ffad_opt.errors import InputError
from ffad_opt import maneuvers as _maneuvers
from ffad_opt.record_integrator import CHUNK_SAMPLES, MAX_STEP_S, GustModel, Simulator  # noqa: F401 (re-exported)
from ffad_opt.units import G0_FPS2

RATE_RANGE_HZ = (5.0, 2000.0)
MAX_SAMPLES = 1_000_000
"""Sample intervals per integration call of :meth:`Simulator.run` (memory/time linear in N)."""

NOISE_STD = {
    "airspeed_fps": 0.3,
    "alpha_deg": 0.2,
    "theta_deg": 0.1,
    "q_degps": 0.3,
    "nz_g": 0.02,
    "altitude_ft": 1.0,
}
"""Sensor noise standard deviations (file units) of a small-UAV air-data/IMU suite: pitot
airspeed 0.3 ft/s, vane alpha 0.2 deg, attitude 0.1 deg, gyro 0.3 deg/s, accelerometer 0.02 g,
baro altitude 1 ft.  Scaled by ``noise_scale``."""

TURBULENCE_BURN_IN_S = 5.0
"""Unlogged flight through the gust before the log starts (s): lets the short-period and
elastic responses settle into the gust history (the Dryden gust starts stationary)."""

STRUCTURAL_COLUMNS = ("accel_cb_fwd_fps2", "accel_cb_aft_fps2", "accel_wing_fwd_fps2", "accel_wing_aft_fps2")
"""Structural accelerometer columns (stations ``ffad_opt.vehicle.STATIONS``), written with
``structural_sensors=True``."""

STRUCTURAL_NOISE_STD = {c: 0.02 * G0_FPS2 for c in STRUCTURAL_COLUMNS}
"""Noise std of the structural accelerometers (ft/s^2): 0.02 g like ``nz_g``; drawn after
:data:`NOISE_STD`, so the other channels' noise does not depend on the option."""

LOG_COLUMNS = ("time_s", "delta1_deg", "delta2_deg", "delta3_deg", "delta4_deg", "thrust_lbf",
               "airspeed_fps", "alpha_deg", "theta_deg", "q_degps", "nz_g", "altitude_ft")

LIMITS = {
    "airspeed_ratio": (0.5, 1.5),
    "theta_deg": 60.0,
    "nz_g": 10.0,
    "altitude_ft": 0.0,
}
"""Validity range checked after integration (alpha uses the vehicle's ``alpha_max_deg``)."""


class SimulationDivergedError(InputError):
    """The simulated flight left the model's validity range (divergence, e.g. flutter)."""


@dataclass
class SimulationResult:
    """What :func:`simulate` returns.

    ``time_s`` (N,); ``u`` (N, 5) model inputs (rad, thrust coefficient); ``x`` (N, 11)
    states; ``y`` (N, 12) clean model outputs (``eom.OUTPUT_NAMES``, model units);
    ``log`` the flight log as a dict of file columns (:data:`LOG_COLUMNS`, file units, noise
    included); ``clean_log`` the same without noise; ``metadata`` the ``# key: value`` lines;
    ``op`` the trim :class:`~ffad_opt.trim.OperatingPoint`.
    """

    time_s: np.ndarray
    u: np.ndarray
    x: np.ndarray
    y: np.ndarray
    log: dict
    clean_log: dict
    metadata: dict
    op: object
    perturbations: dict
    noise_std: dict
    seed: int | None
    overrides: dict
    parameters: dict
    step_s: float
    substeps: int
    wall_s: float = 0.0
    info: dict = field(default_factory=dict)
    gust_fps: np.ndarray | None = None  # truth vertical gust w_g at the samples (ft/s, up), if any

    @property
    def n_samples(self) -> int:
        return int(self.time_s.size)

    def write(self, path) -> Path:
        """Write the log (with its metadata) via :func:`ffad_opt.flightlog.write_log`."""
        from ffad_opt.flightlog import write_log

        return write_log(path, self.log, self.metadata)

    def provenance(self) -> dict:
        """JSON-able record of how the log was made (for a sidecar file)."""
        return {
            "tool_version": self.metadata["tool_version"],
            "vehicle": self.metadata["vehicle"],
            "condition": {"altitude_ft": self.op.altitude_ft, "airspeed_fps": self.op.airspeed_fps,
                          "gamma_deg": 0.0},
            "trim": {k: v for k, v in self.op.as_dict().items()
                     if k in ("alpha_deg", "theta_deg", "controls_deg", "thrust_lbf", "thrust_coef", "eta",
                              "dynamic_pressure_psf")},
            "maneuver": self.info["maneuver"],
            "samples": self.n_samples,
            "rate_hz": self.info["rate_hz"],
            "duration_s": self.info["duration_s"],
            "integration": self.metadata["integration"],
            "overrides": dict(self.overrides),
            "noise": {"enabled": bool(self.noise_std), "scale": self.info["noise_scale"],
                      "std": dict(self.noise_std), "distribution": "white Gaussian, zero mean",
                      "rng": "numpy.random.default_rng(seed), channels drawn in the order of std"},
            "seed": self.seed,
            "turbulence": dict(self.info.get("turbulence", {"enabled": False, "sigma_w_fps": 0.0})),
            "structural_sensors": bool(self.info.get("structural_sensors", False)),
            "truth_parameters": dict(self.parameters),
            **({"timing": {k: v for k, v in self.info["timing"].items() if k != "x"}} if "timing" in self.info else {}),
        }


def _finite(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{name}={value!r} must be a finite number")
    return float(value)


def _time_grid(duration_s: float, rate_hz: float) -> np.ndarray:
    duration_s = _finite(duration_s, "duration_s")
    rate_hz = _finite(rate_hz, "rate_hz")
    if duration_s <= 0:
        raise InputError(f"duration_s={duration_s:g} must be positive")
    lo, hi = RATE_RANGE_HZ
    if not lo <= rate_hz <= hi:
        raise InputError(f"rate_hz={rate_hz:g} must be between {lo:g} and {hi:g} Hz")
    n = int(math.floor(duration_s * rate_hz + 1e-6)) + 1
    if n < 2:
        raise InputError(f"duration_s={duration_s:g} at {rate_hz:g} Hz gives fewer than 2 samples")
    if n > MAX_SAMPLES:
        raise InputError(f"{n} samples ({duration_s:g} s at {rate_hz:g} Hz) is more than {MAX_SAMPLES}")
    return np.arange(n) / rate_hz


def _check_limits(t, X, Y, op, vehicle, linear_info, turbulent: bool = False) -> None:
    from ffad_opt.eom import layout_of

    OUTPUT_NAMES = layout_of(vehicle).output_names  # noqa: N806
    V0 = op.airspeed_fps
    alpha_max = vehicle.params["alpha_max_deg"]
    iy = {n: i for i, n in enumerate(OUTPUT_NAMES)}
    lo_v, hi_v = LIMITS["airspeed_ratio"]
    checks = []
    bad = ~np.all(np.isfinite(X), axis=1) | ~np.all(np.isfinite(Y), axis=1)
    checks.append((bad, lambda k: "the states became non-finite"))
    alpha = np.degrees(X[:, 1])
    checks.append((np.abs(alpha) > alpha_max,
                   lambda k: f"alpha reached {alpha[k]:.2f} deg (limit +-{alpha_max:g} deg, alpha_max_deg)"))
    V = X[:, 0]
    checks.append(((V < lo_v * V0) | (V > hi_v * V0),
                   lambda k: f"airspeed reached {V[k]:.2f} ft/s (limit {lo_v * V0:.1f}..{hi_v * V0:.1f} ft/s)"))
    theta = np.degrees(X[:, 2])
    checks.append((np.abs(theta) > LIMITS["theta_deg"],
                   lambda k: f"theta reached {theta[k]:.1f} deg (limit +-{LIMITS['theta_deg']:g} deg)"))
    nz = Y[:, iy["nz"]]
    checks.append((np.abs(nz) > LIMITS["nz_g"],
                   lambda k: f"nz reached {nz[k]:.2f} g (limit +-{LIMITS['nz_g']:g} g)"))
    hh = X[:, layout_of(vehicle).h_index]
    checks.append((hh < LIMITS["altitude_ft"], lambda k: f"altitude reached {hh[k]:.1f} ft (ground)"))
    first = None
    for mask, msg in checks:
        with np.errstate(invalid="ignore"):
            idx = np.nonzero(mask)[0]
        if idx.size and (first is None or idx[0] < first[0]):
            first = (int(idx[0]), msg)
    if first is None:
        return
    k, msg = first
    text = msg(k)
    unstable = linear_info()
    hint = (f"; the linearised model at this trim has unstable mode(s) {unstable}: flutter/divergence above the "
            "stability boundary, fly slower" if unstable
            else "; reduce --turbulence (sigma_w), the amplitude or the duration" if turbulent
            else "; reduce the amplitude or the duration")
    raise SimulationDivergedError(
        f"simulation left the model's validity range at t={t[k]:.3f} s: {text} "
        f"({op.altitude_ft:g} ft, {op.airspeed_fps:g} ft/s){hint}; no log written")


def _unstable_modes(model, op) -> str:
    try:
        from ffad_opt.linearize import Linearizer

        lin = Linearizer(model).linearize(op)
        ev = np.linalg.eigvals(lin.A)
    except Exception:  # pragma: no cover - diagnostics only
        return ""
    # the slightly unstable phugoid (~0.6 rad/s, growth < 0.02 1/s) is normal for this vehicle:
    # report fast oscillatory (flutter) or strongly divergent modes only
    bad = sorted({(round(float(e.real), 3), round(abs(float(e.imag)), 2)) for e in ev
                  if e.real > 1e-3 and (abs(e.imag) > 2.0 or e.real > 0.1)}, key=lambda z: -z[0])
    return ", ".join(f"{w:g} rad/s growth {s:g} 1/s" if w > 0 else f"real, growth {s:g} 1/s" for s, w in bad)


def _fmt(v: float) -> str:
    return repr(float(v))


def simulate(altitude_ft: float, airspeed_fps: float, maneuver: str, surfaces: Sequence[str] | str = ("delta3",),
             amplitude_deg: float = 1.0, duration_s: float = 20.0, rate_hz: float = 50.0, *,
             vehicle="ffad", overrides: Mapping[str, float] | None = None, start_s: float = 1.0,
             pulse_s: float | None = None, f0_hz: float | None = None, f1_hz: float | None = None,
             sweep: str = "linear", noise: bool = False, noise_scale: float = 1.0, seed: int | None = None,
             max_step_s: float = MAX_STEP_S, simulator: Simulator | None = None,
             structural_sensors: bool = False, turbulence_sigma_fps: float = 0.0,
             progress=None, excitation=None) -> SimulationResult:
    """Simulate ``maneuver`` on ``surfaces`` from level trim at ``altitude_ft``, ``airspeed_fps``.

    ``vehicle`` is a name/path for :func:`~ffad_opt.vehicle.load_vehicle` or a
    :class:`~ffad_opt.vehicle.Vehicle`; ``overrides`` replaces coefficients (``--set``).
    ``amplitude_deg`` is the peak perturbation of each surface; ``pulse_s`` the doublet pulse
    or 3-2-1-1 unit; ``f0_hz``/``f1_hz`` the chirp sweep or multisine band.  Noise, structural
    sensors and turbulence (``turbulence_sigma_fps``, Dryden sigma_w in ft/s): see the module
    docstring.  Raises :class:`~ffad_opt.errors.InputError` for bad arguments,
    :class:`~ffad_opt.errors.TrimError` if the condition cannot be trimmed and
    :class:`SimulationDivergedError` if the flight diverges.  ``excitation``: a designed multisine
    (:class:`ffad_opt.design.excitation.Excitation`, ``design-input``) flown instead of
    ``maneuver`` (whose name is then ``"excitation"``); its surfaces, duration and rate are the
    file's.
    """
    from ffad_opt import __version__
    from ffad_opt import timing as _timing
    from ffad_opt.eom import build_model, layout_of
    from ffad_opt.trim import Trimmer
    from ffad_opt.vehicle import IMU_KINDS, Vehicle, load_vehicle

    wall0 = time.perf_counter()
    if isinstance(surfaces, str):
        surfaces = tuple(s.strip() for s in surfaces.split(",") if s.strip())
    surfaces = tuple(surfaces)
    t = _time_grid(duration_s, rate_hz)
    amplitude_deg = _finite(amplitude_deg, "amplitude_deg")
    start_s = _finite(start_s, "start_s")
    noise_scale = _finite(noise_scale, "noise_scale")
    if noise_scale < 0:
        raise InputError(f"noise_scale={noise_scale:g} must be non-negative")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise InputError(f"seed={seed!r} must be a non-negative integer")
    sigma_w = _finite(turbulence_sigma_fps, "turbulence_sigma_fps")
    if sigma_w < 0:
        raise InputError(f"turbulence_sigma_fps={sigma_w:g} must be non-negative")
    gust = sigma_w > 0
    veh = vehicle if isinstance(vehicle, Vehicle) else load_vehicle(vehicle)
    lay = layout_of(veh)
    SURFACES, OUTPUT_NAMES, INPUT_NAMES = veh.surfaces, lay.output_names, lay.input_names  # noqa: N806 (the vehicle's)
    NX = len(lay.state_names)  # noqa: N806
    if excitation is not None:
        bad = [s for s in excitation.surfaces if s not in SURFACES]
        if bad:
            raise InputError(f"excitation: unknown surface(s) {', '.join(bad)}; surfaces are {', '.join(SURFACES)}")
        if abs(t[-1] - excitation.duration_s) > 1e-9 or abs(float(rate_hz) - excitation.rate_hz) > 1e-9:
            raise InputError(f"excitation: designed for {excitation.duration_s:g} s at {excitation.rate_hz:g} Hz, the "
                             f"record is {t[-1]:g} s at {float(rate_hz):g} Hz")
        maneuver, surfaces, start_s = "excitation", excitation.surfaces, excitation.start_s
        amplitude_deg = max(excitation.peak_deg().values())
        pert = excitation.signals(t)
    else:
        pert = _maneuvers.generate(maneuver, t, surfaces, amplitude_deg, start_s=start_s, pulse_s=pulse_s,
                                   f0_hz=f0_hz, f1_hz=f1_hz, sweep=sweep, valid_surfaces=SURFACES)

    overrides = {k: float(v) for k, v in (overrides or {}).items()}
    veh_over, timing_over = _timing.split_overrides(overrides, SURFACES)
    if veh_over:
        veh = veh.with_params(veh_over, note="set for the simulation")
    tvals = _timing.check_values({**dict(getattr(veh, "timing", {})), **timing_over}, SURFACES, "--set")
    sensors = _timing.sensor_groups(("airspeed", "alpha", "theta", "q", "nz", "h")
                                    + (tuple(lay.accel_outputs) if structural_sensors else ()))
    tplan = _timing.plan(tvals, SURFACES, sensors, nyquist_radps=math.pi * float(rate_hz),
                         tol_rad=_timing.SIM_PADE_TOL_RAD)
    inner = getattr(simulator, "model", None)
    inner = inner.base if isinstance(inner, _timing.TimedModel) else inner
    if (simulator is not None and simulator.model.vehicle.params == veh.params and simulator.rate_hz == float(rate_hz)
            and isinstance(inner, GustModel) == gust
            and getattr(simulator.model, "plan", _timing.Plan()) == tplan
            and dict(getattr(simulator.model, "values", {})) == {n: tvals[n] for n in tplan.param_names}):
        model = inner.base if gust else inner
    else:
        model = build_model(veh)
        inner = GustModel.of(model) if gust else model
        step = max_step_s
        if not tplan.empty:
            inner = _timing.timed_model(inner, tplan, tvals, INPUT_NAMES + (("w_g",) if gust else ()), OUTPUT_NAMES)
            step = min(max_step_s, _timing.STEP_OMEGA_H / tplan.fastest_radps(tvals))
        simulator = Simulator(inner, rate_hz, step)
    op = Trimmer(model, veh.elevator).trim(float(altitude_ft), float(airspeed_fps))
    timed = isinstance(simulator.model, _timing.TimedModel)
    p_sim = simulator.model.parameters(op.p) if timed else op.p

    def x_start_of(x, u):   # the timing elements at their steady state for the trim
        return _timing.steady_state(simulator.model.aug, x, u, p_sim) if timed else x

    dmax = veh.params["delta_max_deg"]
    U = np.tile(op.u, (t.size, 1))
    for s, d in pert.items():
        j = SURFACES.index(s)
        U[:, j] += d
        worst = float(np.max(np.abs(np.degrees(U[:, j]))))
        if worst > dmax + 1e-9:
            raise InputError(f"{s}: trim {math.degrees(op.u[j]):.2f} deg plus the manoeuvre reaches {worst:.2f} deg, "
                             f"beyond the surface limit +-{dmax:g} deg (delta_max_deg); reduce --amplitude-deg")

    if (noise or gust) and seed is None:
        seed = int(np.random.SeedSequence().entropy % (2**32))
    w_g, turb = None, {"enabled": False, "sigma_w_fps": 0.0}
    if gust:
        from ffad_opt import turbulence

        L_w = turbulence.length_scale_w_ft(op.altitude_ft)
        nb = int(round(TURBULENCE_BURN_IN_S * float(rate_hz)))
        m = simulator.substeps      # the gust at every RK4 step node (exact samples of the process)
        w_fine = turbulence.gust_samples((nb + t.size - 1) * m + 1, simulator.step_s, sigma_w, L_w,
                                         op.airspeed_fps,
                                         np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,))))
        w_all = w_fine[::m]
        Xb, _ = simulator.run(x_start_of(op.x, np.append(op.u, 0.0)),
                              np.column_stack([np.tile(op.u, (nb + 1, 1)), w_all[:nb + 1]]), p_sim,
                              fine=w_fine[:nb * m + 1])
        x_start, w_g, w_fine = Xb[-1], w_all[nb:], w_fine[nb * m:]
        turb = {"enabled": True, "model": "Dryden vertical gust (MIL-HDBK-1797 / MIL-F-8785C)",
                "sigma_w_fps": sigma_w, "L_w_ft": L_w, "length_model": "mil-hdbk-1797 (L_w = h to 1000 ft, 1750 ft above 2000 ft)",
                "airspeed_fps": op.airspeed_fps, "seed": seed,
                "rng": "numpy.random.default_rng(numpy.random.SeedSequence(seed, spawn_key=(1,)))",
                "entry": "alpha_g = w_g / V in the aerodynamic coefficients (w_g positive up); "
                         "sampled exactly at every RK4 step, linearly interpolated between steps",
                "step_s": simulator.step_s,
                "burn_in_s": nb / float(rate_hz), "rms_fps": float(np.sqrt(np.mean(w_g**2)))}
    X, Y = (simulator.run(x_start, np.column_stack([U, w_g]), p_sim, progress=progress, fine=w_fine) if gust
            else simulator.run(x_start_of(op.x, op.u), U, p_sim, progress=progress))   # progress: ffad_opt.progress
    X_timing, X = X[:, NX:], X[:, :NX]
    _check_limits(t, X, Y, op, veh, lambda: _unstable_modes(model, op), turbulent=gust)

    iy = {n: i for i, n in enumerate(OUTPUT_NAMES)}
    imu_theta, imu_q = IMU_KINDS[veh.imu]   # what the logged attitude and rate measure
    clean = {
        "time_s": t,
        **{f"{s}_deg": np.degrees(U[:, j]) for j, s in enumerate(SURFACES)},
        "thrust_lbf": Y[:, iy["thrust"]],
        "airspeed_fps": Y[:, iy["airspeed"]],
        "alpha_deg": np.degrees(Y[:, iy["alpha"]]),
        "theta_deg": np.degrees(Y[:, iy[imu_theta]]),
        "q_degps": np.degrees(Y[:, iy[imu_q]]),
        "nz_g": Y[:, iy["nz"]],
        "altitude_ft": Y[:, iy["h"]],
    }
    if structural_sensors:
        clean.update({f"{a}_fps2": Y[:, iy[a]] for a in layout_of(veh).accel_outputs})
    log = dict(clean)
    noise_std: dict[str, float] = {}
    if noise:
        rng = np.random.default_rng(seed)
        noise_std = {k: v * noise_scale for k, v in NOISE_STD.items()}
        if structural_sensors:
            noise_std.update({f"{a}_fps2": STRUCTURAL_NOISE_STD.get(f"{a}_fps2", 0.02 * G0_FPS2) * noise_scale
                              for a in layout_of(veh).accel_outputs})
        for col, std in noise_std.items():
            log[col] = clean[col] + std * rng.standard_normal(t.size)
    else:
        seed = None if seed is None else int(seed)

    man = {"name": maneuver, "surfaces": list(surfaces), "amplitude_deg": amplitude_deg, "start_s": start_s}
    if maneuver == "doublet":
        man["pulse_s"] = _maneuvers.DEFAULT_DOUBLET_PULSE_S if pulse_s is None else float(pulse_s)
    elif maneuver == "3211":
        man["unit_s"] = _maneuvers.DEFAULT_3211_DT_S if pulse_s is None else float(pulse_s)
    elif maneuver == "excitation":
        man.update({"period_s": excitation.period_s, "designed": True,
                    "harmonics": {s: [int(k) for k in excitation.harmonics[s]] for s in excitation.surfaces},
                    "amplitudes_deg": {s: [math.degrees(float(a)) for a in excitation.amplitudes_rad[s]]
                                       for s in excitation.surfaces},
                    "phases_rad": {s: [float(p) for p in excitation.phases_rad[s]] for s in excitation.surfaces}})
    elif maneuver == "multisine":
        man["band_hz"] = [_maneuvers.DEFAULT_MULTISINE_BAND_HZ[0] if f0_hz is None else float(f0_hz),
                          _maneuvers.DEFAULT_MULTISINE_BAND_HZ[1] if f1_hz is None else float(f1_hz)]
        n_win = t.size - int(np.searchsorted(t, start_s - 1e-9))
        man["period_s"] = n_win / float(rate_hz)
        man["harmonics"] = {s: [int(k) for k in ks] for s, ks in zip(surfaces, _maneuvers.multisine_harmonics(
            len(surfaces), man["period_s"], man["band_hz"], nyquist_hz=0.5 * float(rate_hz)))}
    else:
        man["f0_hz"] = _maneuvers.DEFAULT_CHIRP_BAND_HZ[0] if f0_hz is None else float(f0_hz)
        man["f1_hz"] = _maneuvers.DEFAULT_CHIRP_BAND_HZ[1] if f1_hz is None else float(f1_hz)
        man["sweep"] = sweep

    trim = op.as_dict()
    meta = {
        "generator": "ffad-opt simulate (nonlinear CasADi model, from trim)",
        "tool_version": __version__,
        "vehicle": veh.name,
        "vehicle_source": Path(veh.path).name if veh.path else veh.name,
        "altitude_ft": _fmt(op.altitude_ft),
        "airspeed_fps": _fmt(op.airspeed_fps),
        "trim.alpha_deg": _fmt(trim["alpha_deg"]),
        "trim.theta_deg": _fmt(trim["theta_deg"]),
        **{f"trim.{s}_deg": _fmt(v) for s, v in trim["controls_deg"].items()},
        "trim.thrust_coef": _fmt(trim["thrust_coef"]),
        "trim.thrust_lbf": _fmt(trim["thrust_lbf"]),
        "maneuver": maneuver,
        "surfaces": ",".join(surfaces),
        "amplitude_deg": _fmt(amplitude_deg),
        "maneuver.detail": json.dumps({k: v for k, v in man.items() if k not in ("harmonics", "amplitudes_deg", "phases_rad")}, sort_keys=True),
        "duration_s": _fmt(t[-1]),
        "rate_hz": _fmt(rate_hz),
        "integration": (f"RK4, step {simulator.step_s:g} s ({simulator.substeps} per sample), "
                        "inputs linearly interpolated between samples"),
        "set": ", ".join(f"{k}={v!r}" for k, v in overrides.items()) or "none",
        "noise": "white Gaussian, std " + ", ".join(f"{k}={v:g}" for k, v in noise_std.items())
                 if noise_std else "none",
        "noise_scale": _fmt(noise_scale) if noise else "none",
        "seed": str(seed) if seed is not None else "none",
    }
    if not tplan.empty:
        meta["timing"] = _timing.describe(tplan, tvals)
        if any(e.side == "input" for e in tplan.elements):
            meta["surface_columns"] = "commands"
    if gust:
        meta["turbulence"] = (f"Dryden vertical gust (MIL-HDBK-1797), sigma_w {sigma_w:g} ft/s, L_w {L_w:g} ft, "
                              f"alpha_g = w_g/V, seed {seed} (stream spawn_key 1)")
    res = SimulationResult(
        time_s=t, u=U, x=X, y=Y, log=log, clean_log=clean, metadata=meta, op=op, perturbations=pert,
        noise_std=noise_std, seed=seed, overrides=overrides, parameters=dict(veh.params),
        step_s=simulator.step_s, substeps=simulator.substeps,
        info={"maneuver": man, "rate_hz": float(rate_hz), "duration_s": float(t[-1]), "noise_scale": noise_scale,
              "vehicle_path": veh.path, "simulator": simulator, "turbulence": turb,
              "structural_sensors": bool(structural_sensors),
              **({"timing": {"elements": _timing.describe(tplan, tvals),
                             "values": {n: tvals[n] for n in tplan.param_names},
                             "states": list(tplan.state_names), "x": X_timing}} if not tplan.empty else {})},
        gust_fps=w_g,
    )
    res.wall_s = time.perf_counter() - wall0
    return res
