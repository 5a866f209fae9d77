"""Seeded Monte Carlo coverage of the filter-error standard errors (``--method fem``).

Each run simulates the HFB-320 model (FVSysID TC4) at known parameters -- the filter-error
estimate on the real record -- driven by the record's measured inputs, with white process
noise through ``F`` (covariance ``F^2 dt`` added to the state after every sample) and white
measurement noise (variances: half the innovation variances of the real record), and
estimates the 11 aerodynamic parameters and F11..F44 by filter error from the book's start.
Per parameter it prints the bias / sample sd, the sample sd over the mean Cramer-Rao error,
the 95 % coverage of +-1.96 Cramer-Rao errors (and of the colour-corrected errors), and the
joint chi-square / dof of the aerodynamic parameters (Mahalanobis distance of the estimate
from the truth with the Cramer-Rao covariance).  Final line: ``min_coverage: X`` = the
smallest 95 % coverage over the aerodynamic parameters.

The record (``../shared/data/hfb320/hfb320_1_10.asc`` or ``$FFAD_SHARED``) provides the
inputs and the truth; the run is skipped with a message when it is absent.

Usage: python bench/coverage_fem.py [--n 100] [--seed 0] [--no-jit]
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NOISE = {"F11": 0.02, "F22": 0.002, "F33": 0.02, "F44": 0.02}


def main(argv=None) -> int:
    from ffad_opt.errors import FfadError
    from ffad_opt.identify.methods.filter_error.estimate import estimate_fem, fem_setup
    from ffad_opt.identify.problem_files.records import read_asc
    from ffad_opt.identify.models.reference_cases import HFB320_X0 as BOOK_X0
    from ffad_opt.identify.models.reference_cases import reference_model

    def hfb320_model():
        return reference_model("hfb320")

    PARAMS, BOOK_START = hfb320_model().params, dict(hfb320_model().defaults)
    from ffad_opt.identify.core.sensitivity import rk4_step

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="number of simulated records")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-jit", action="store_true")
    args = ap.parse_args(argv)
    env = os.environ.get("FFAD_SHARED")
    path = (Path(env) if env else ROOT.parent / "shared") / "data" / "hfb320" / "hfb320_1_10.asc"
    if not path.is_file():
        print(f"HFB-320 record not found at {path} (set FFAD_SHARED): nothing to run")
        return 1
    rec, m = read_asc(path), hfb320_model()
    jit = not args.no_jit
    real = estimate_fem(m, rec.t, rec.u, rec.y, PARAMS, NOISE, BOOK_START, x0=BOOK_X0, jit=jit)
    names = real.names
    truth = real.values.copy()
    F = truth[11:]
    Rv = 0.5 * np.diag(real.R)
    p_true = m.param_vector(dict(zip(PARAMS, truth[:11])))
    x0 = np.array([BOOK_X0[s] for s in m.states])
    step = rk4_step(m, rec.dt)
    n = rec.n
    print(f"truth: the filter-error estimate on the record ({', '.join(f'{k} {v:.5g}' for k, v in zip(names, truth))})")
    print(f"{args.n} records, seed {args.seed}, {n} samples each, measurement noise = half the innovation variances")
    ss = np.random.SeedSequence(args.seed)
    est, sd, sdc, ok, chi2, iters = [], [], [], 0, [], []
    prob = None
    t0 = time.perf_counter()
    for i, child in enumerate(ss.spawn(args.n)):
        rng = np.random.default_rng(child)
        X = np.empty((n, m.nx))
        X[0] = x0
        for k in range(n - 1):
            X[k + 1] = (np.asarray(step(X[k], rec.u[k], rec.u[k + 1], p_true)).ravel()
                        + np.sqrt(rec.dt) * F * rng.normal(size=m.nx))
        Y = np.array([np.asarray(m.g(X[k], rec.u[k], p_true)).ravel() for k in range(n)])
        Z = Y + np.sqrt(Rv) * rng.normal(size=Y.shape)
        try:
            prob = fem_setup(m, rec.t, rec.u, Z, PARAMS, NOISE, x0=BOOK_X0, jit=jit) if prob is None else \
                fem_setup(m, rec.t, rec.u, Z, PARAMS, NOISE, x0=BOOK_X0, jit=jit)
            r = estimate_fem(m, rec.t, rec.u, Z, PARAMS, NOISE, BOOK_START, problem=prob)
        except FfadError as exc:
            print(f"  run {i}: failed ({exc})")
            continue
        if not r.converged:
            print(f"  run {i}: not converged ({r.message})")
            continue
        ok += 1
        est.append(r.values)
        sd.append(r.stderr)
        sdc.append(r.stderr_corrected if r.stderr_corrected is not None else np.full(len(names), np.nan))
        iters.append(r.iterations)
        d = r.values[:11] - truth[:11]
        chi2.append(float(d @ np.linalg.solve(r.covariance[:11, :11], d)))
    elapsed = time.perf_counter() - t0
    if not ok:
        print("no run converged")
        return 1
    est, sd, sdc = np.array(est), np.array(sd), np.array(sdc)
    z = (est - truth) / sd
    zc = (est - truth) / sdc
    print(f"{ok} of {args.n} runs converged ({np.mean(iters):.1f} iterations on average), {elapsed:.0f} s")
    print(f"{'parameter':10s} {'truth':>11s} {'bias/sd':>8s} {'sd/CR':>7s} {'cover CR':>9s} {'cover corr':>10s}")
    cov_aero = []
    for j, nm in enumerate(names):
        s_sample = float(np.std(est[:, j], ddof=1))
        cover = float(np.mean(np.abs(z[:, j]) < 1.96))
        coverc = float(np.mean(np.abs(zc[:, j]) < 1.96))
        if j < 11:
            cov_aero.append(cover)
        print(f"{nm:10s} {truth[j]:11.5g} {(np.mean(est[:, j]) - truth[j]) / s_sample:8.2f} "
              f"{s_sample / np.mean(sd[:, j]):7.2f} {cover:9.3f} {coverc:10.3f}")
    band = 1.96 * np.sqrt(0.95 * 0.05 / ok)
    print(f"binomial band of a 95 % coverage with {ok} runs: 0.950 +- {band:.3f}")
    print(f"aerodynamic parameters: joint chi-square / dof {np.mean(chi2) / 11:.3f}, inside the 95 % "
          f"ellipsoid: {np.mean(np.array(chi2) < 19.675):.3f}")
    print(f"min_coverage: {min(cov_aero):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
