"""Monte Carlo coverage of the FFAD output-error standard errors (seeded).

One clean 3-2-1-1 log (elevator ``delta3``, 1 deg, 20 s at 50 Hz) is simulated from level
trim at 3000 ft, 60 ft/s with the default vehicle (the truth); ``--logs`` noisy copies get
independent sensor noise of the simulator's standard deviations (``simulate.NOISE_STD``:
airspeed 0.3 ft/s, alpha 0.2 deg, theta 0.1 deg, q 0.3 deg/s, nz 0.02 g, altitude 1 ft), either
white (``--noise white``) or AR(1) with ``--phi`` (``--noise ar1``: ``e_k = phi e_{k-1} +
sqrt(1 - phi^2) sigma w_k``, the same marginal sigma, started stationary).  The logged
thrust (lbf) and the surface deflections are noise-free, as in ``simulate``.

Each noisy log is identified with the defaults of ``identify`` on a FFAD log: free
``CL_alpha, Cm_alpha, Cm_q, CL_delta3, Cm_delta3`` plus the initial airspeed and altitude
(7 estimated quantities), equilibrium initial state, started from a seeded +-5 % perturbation
of the truth.  The problem (model, compiled simulator) is built once and reused; only the
measured outputs (and the inputs derived from the log) change between logs.

Printed per estimated quantity: bias / sd (sample mean error in sample standard deviations),
sample sd / mean Cramer-Rao sd, 95 % coverage of ``estimate +- 1.96 CR sd``, and the same two
for the colour-corrected errors (``stderr_corrected``, Bartlett sandwich); then the joint
Mahalanobis chi-square ``(theta - truth)^T C^-1 (theta - truth)`` with ``C`` the Cramer-Rao
covariance: its mean / dof (1 for calibrated errors; the sd of the mean over ``n`` logs is
``sqrt(2/(dof n))``) and the fraction inside the 95 % ellipsoid (the same with the corrected
covariance for coloured noise).  ``--noise both`` (default) runs the white study, then the
AR(1) one (goal: corrected-error coverage >= 85 %); final line ``chi2_per_dof: X`` of the
white study (goal 0.93-1.07, issue 7).

Runs: a plain loop in one process (40 ms per white log, ~100 ms per coloured log after the
~3 s build; 240 + 240 logs ~ 40 s), no parallelism needed.

Usage: python bench/coverage.py [--logs N] [--seed S] [--noise both|white|ar1] [--phi 0.9]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

FREE = ("CL_alpha", "Cm_alpha", "Cm_q", "CL_delta3", "Cm_delta3")
ALTITUDE_FT, AIRSPEED_FPS = 3000.0, 60.0
#: simulate.NOISE_STD in internal units, keyed by the log channel
_DEG = math.pi / 180.0


def noise_std_internal():
    from ffad_opt.simulate import NOISE_STD
    from ffad_opt.units import G0_FPS2

    return {"airspeed": NOISE_STD["airspeed_fps"], "alpha": NOISE_STD["alpha_deg"] * _DEG,
            "theta": NOISE_STD["theta_deg"] * _DEG, "q": NOISE_STD["q_degps"] * _DEG,
            "az": NOISE_STD["nz_g"] * G0_FPS2, "altitude": NOISE_STD["altitude_ft"]}


def clean_log(duration_s: float):
    from ffad_opt.flightlog import read_log
    from ffad_opt.simulate import simulate

    res = simulate(ALTITUDE_FT, AIRSPEED_FPS, "3211", ("delta3",), 1.0, duration_s, 50.0, noise=False)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "clean.csv"
        res.write(path)
        return read_log(path), dict(res.parameters)


def noisy(log, rng, sigma, kind: str, phi: float):
    from ffad_opt.flightlog import FlightLog

    ch = dict(log.channels)
    n = len(log)
    for name, s in sigma.items():
        w = rng.standard_normal(n)
        if kind == "ar1":
            e = np.empty(n)
            e[0] = w[0]
            c = math.sqrt(1.0 - phi * phi)
            for k in range(1, n):
                e[k] = phi * e[k - 1] + c * w[k]
            w = e
        ch[name] = np.asarray(ch[name]) + s * w
    return FlightLog(log.time_s, ch, dict(log.units_in_file))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--logs", type=int, default=240)
    ap.add_argument("--seed", type=int, default=20261215)
    ap.add_argument("--noise", choices=("both", "white", "ar1"), default="both")
    ap.add_argument("--phi", type=float, default=0.9)
    ap.add_argument("--duration", type=float, default=20.0, help="log length (s)")
    ap.add_argument("--no-jit", action="store_true")
    args = ap.parse_args(argv)
    if args.logs < 2:
        ap.error("--logs must be >= 2")

    t0 = time.perf_counter()
    log0, truth_params = clean_log(args.duration)
    kinds = ("white", "ar1") if args.noise == "both" else (args.noise,)
    chi = {}
    for kind in kinds:
        chi[kind] = study(args, kind, log0, truth_params, t0)
    print(f"chi2_per_dof: {chi[kinds[0]]:.3f}")
    return 0


def study(args, kind, log0, truth_params, t0) -> float:
    """One Monte Carlo study (noise ``kind``); prints the table, returns chi2 / dof (CR)."""
    from ffad_opt.errors import IdentificationError
    from ffad_opt.identify.core.engine import estimate
    from ffad_opt.identify.models.aeroelastic.family import identify_log, log_data

    sigma = noise_std_internal()
    rng = np.random.default_rng(args.seed + (0 if kind == "white" else 1))
    truth = {k: float(truth_params[k]) for k in FREE}
    truth.update({"x0_V": AIRSPEED_FPS, "x0_h": ALTITUDE_FT})

    first = identify_log(noisy(log0, rng, sigma, kind, args.phi), free=FREE, jit=not args.no_jit)
    prob, model = first.problem, first.problem.model
    from ffad_opt.trim import Trimmer
    from ffad_opt.eom import build_model
    from ffad_opt.vehicle import load_vehicle

    vehicle = load_vehicle("ffad")
    trimmer = Trimmer(build_model(vehicle), vehicle.elevator)
    names = prob.names
    assert set(names) == set(truth), names
    th_true = np.array([truth[n] for n in names])
    print(f"FFAD coverage: {args.logs} logs, 3-2-1-1 on delta3, {len(log0)} samples at 50 Hz, "
          f"{ALTITUDE_FT:g} ft / {AIRSPEED_FPS:g} ft/s, noise {kind}"
          + (f" (AR(1) phi = {args.phi:g})" if kind == "ar1" else "")
          + f", seed {args.seed}; estimated: {', '.join(names)}")
    print(f"  build {time.perf_counter() - t0:.1f} s; thrust input: {model.inputs[-1]}")

    est, sd_cr, sd_c, chi2, chi2c, fails, iters = [], [], [], [], [], 0, []
    t_loop = time.perf_counter()
    for i in range(args.logs):
        log = noisy(log0, rng, sigma, kind, args.phi)
        data = log_data(log, vehicle, prob.outputs, trimmer=trimmer)
        p = replace(prob, U=np.ascontiguousarray(data.U), Z=np.ascontiguousarray(data.Z),
                    x0_base=np.array(data.trim.x, float))
        start = {k: truth[k] * (1.0 + 0.05 * rng.uniform(-1, 1)) for k in FREE}
        start.update({"x0_V": data.airspeed_fps, "x0_h": data.altitude_ft})
        try:
            res = estimate(model, data.t, data.U, data.Z, prob.names[:len(FREE)], start=start,
                           problem=p)
        except IdentificationError as exc:
            fails += 1
            print(f"  log {i}: failed ({exc})", file=sys.stderr)
            continue
        if not res.converged:
            fails += 1
            continue
        d = res.values - th_true
        est.append(res.values)
        sd_cr.append(res.stderr)
        sd_c.append(np.asarray(res.stderr_corrected))
        chi2.append(float(d @ np.linalg.solve(res.covariance, d)))
        chi2c.append(float(d @ np.linalg.solve(res.covariance_corrected, d)))
        iters.append(res.iterations)
    wall = time.perf_counter() - t_loop
    est, sd_cr, sd_c, chi2, chi2c = map(np.asarray, (est, sd_cr, sd_c, chi2, chi2c))
    n = len(est)
    print(f"  {n} converged fits, {fails} failed / not converged; mean {np.mean(iters):.1f} iterations; "
          f"{wall:.1f} s ({1e3 * wall / max(n, 1):.0f} ms per log)")
    err = est - th_true
    sd = err.std(axis=0, ddof=1)
    w = max(len(s) for s in names)
    print(f"  {'quantity':<{w}} {'truth':>11} {'bias/sd':>8} {'sd/CR':>7} {'cov95 CR':>9} "
          f"{'sd/corr':>8} {'cov95 corr':>11} {'mean factor':>12}")
    for j, nm in enumerate(names):
        cov_cr = np.mean(np.abs(err[:, j]) <= 1.96 * sd_cr[:, j])
        cov_c = np.mean(np.abs(err[:, j]) <= 1.96 * sd_c[:, j])
        print(f"  {nm:<{w}} {th_true[j]: .4e} {err[:, j].mean() / sd[j]:+8.3f} "
              f"{sd[j] / sd_cr[:, j].mean():7.3f} {100 * cov_cr:8.1f}% {sd[j] / sd_c[:, j].mean():8.3f} "
              f"{100 * cov_c:10.1f}% {np.mean(sd_c[:, j] / sd_cr[:, j]):12.3f}")
    dof = len(names)
    inside = np.mean(chi2 <= stats.chi2.ppf(0.95, dof))
    print(f"  joint chi-square (Cramer-Rao covariance): mean {chi2.mean():.2f} for {dof} dof; "
          f"per dof {chi2.mean() / dof:.3f} (sd of the mean {math.sqrt(2.0 / (dof * n)):.3f}); "
          f"{100 * inside:.1f} % inside the 95 % ellipsoid")
    inside_c = np.mean(chi2c <= stats.chi2.ppf(0.95, dof))
    print(f"  joint chi-square (colour-corrected covariance): per dof {chi2c.mean() / dof:.3f}; "
          f"{100 * inside_c:.1f} % inside the 95 % ellipsoid")
    cov_all = np.mean(np.abs(err) <= 1.96 * sd_c)
    print(f"  corrected-error 95 % coverage over all quantities: {100 * cov_all:.1f} % "
          f"(lowest {100 * np.min(np.mean(np.abs(err) <= 1.96 * sd_c, axis=0)):.1f} %)")
    return float(chi2.mean() / dof)


if __name__ == "__main__":
    raise SystemExit(main())
