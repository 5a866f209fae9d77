"""Benchmark: HFB-320 output-error estimation, ours vs scipy.optimize.least_squares.

Ours: Gauss-Newton with analytic forward sensitivities (CasADi), R re-estimated each iteration,
stop at relative change of det(R) < 1e-4 (the book's criterion).

Baseline: ``scipy.optimize.least_squares`` (trf) with its 2-point finite-difference Jacobian on
the same model, data and cost, simulating with the same CasADi record simulator (no
sensitivities).  Two variants:

* ``relax``: the same Maine-Iliff relaxation (weighted residuals e/sqrt(R_ii), R from the
  previous solution, until the relative change of det(R) < 1e-4);
* ``fixedR``: one weighted least-squares solve with R fixed at our converged R (cheapest
  possible baseline, needs the answer in advance).

Both reach the same det(R) (checked).  Times exclude building the model and simulator
(and the C compilation of the JIT runs).  Last line: ``ratio: X`` = baseline (relax) / ours.

With ``--multistart N`` it also measures the fraction of N random starts (uniform in
+-100 % of the optimum per parameter) that reach the optimum with plain Gauss-Newton,
Levenberg-Marquardt and the robust (equation-error guarded) pipeline.

BLAS is pinned to one thread (unless OPENBLAS_NUM_THREADS / OMP_NUM_THREADS are set): with
its default threading the baseline's dense linear algebra slows down by 2-8x whenever other
processes share the CPU, which made the ratio meaningless.

Runs with the CasADi virtual machine and (if a C compiler works) with JIT-compiled simulators,
the baseline always using the same simulator as ours.  Final line: JIT ratio (VM when no
compiler).

Usage: python bench/identify_hfb320.py [--no-jit] [--repeat N] [--multistart N] [--seed S]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402  (after the thread settings)
from scipy.optimize import least_squares  # noqa: E402

from ffad_opt.identify.core.engine import estimate, multistart
from ffad_opt.identify.core.oeproblem import setup
from ffad_opt.identify.methods.equation_error.estimate import robust_estimate
from ffad_opt.identify.problem_files.records import read_asc
from ffad_opt.identify.models.reference_cases import HFB320_X0 as BOOK_X0
from ffad_opt.identify.models.reference_cases import reference_model

def hfb320_model():
    return reference_model("hfb320")

PARAMS, BOOK_START = hfb320_model().params, dict(hfb320_model().defaults)
from ffad_opt.identify.core.simulator import build_simulator


def data_file() -> Path:
    env = os.environ.get("FFAD_SHARED")
    base = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared"
    return base / "data" / "hfb320" / "hfb320_1_10.asc"


def baseline(prob, theta0, mode="relax", R_fixed=None, tol=1e-4, max_outer=50):
    Z = prob.Z
    nfev = 0

    def resid(theta, w):
        nonlocal nfev
        nfev += 1
        with np.errstate(all="ignore"):
            e = (Z - prob.simulate(theta)) * w
        return np.where(np.isfinite(e), e, 1e6).ravel()

    def cost_of(theta):
        e = Z - prob.simulate(theta)
        return float(np.prod(np.mean(e * e, axis=0)))

    theta = theta0.copy()
    if mode == "fixedR":
        sol = least_squares(resid, theta, args=(1.0 / np.sqrt(np.diag(R_fixed)),), x_scale="jac")
        return sol.x, cost_of(sol.x), 1, nfev
    e = Z - prob.simulate(theta)
    r = np.mean(e * e, axis=0)
    cost = float(np.prod(r))
    for outer in range(1, max_outer + 1):
        sol = least_squares(resid, theta, args=(1.0 / np.sqrt(r),), x_scale="jac")
        theta = sol.x
        e = Z - prob.simulate(theta)
        r = np.mean(e * e, axis=0)
        new = float(np.prod(r))
        rel = abs(cost - new) / new
        cost = new
        if rel < tol:
            break
    return theta, cost, outer, nfev


def multistart_fractions(model, rec, prob, n, seed):
    ref = estimate(model, rec.t, rec.u, rec.y, PARAMS, start=BOOK_START, problem=prob, tol=1e-10,
                   max_iter=100)
    boxes = {k: (0.0, 2.0 * v) for k, v in ref.best_values.items()}

    def hit(c):
        return np.isfinite(c) and abs(c - ref.cost) <= 1e-3 * ref.cost

    for method in ("gauss-newton", "levenberg-marquardt"):
        t0 = time.perf_counter()
        ms = multistart(model, rec.t, rec.u, rec.y, PARAMS, boxes, n=n, seed=seed, problem=prob,
                        method=method)
        t_ms = time.perf_counter() - t0
        frac = np.mean([hit(c) for c in ms.costs])
        failed = sum(1 for e in ms.errors if e)
        local = sum(1 for c in ms.costs if np.isfinite(c) and not hit(c) and c < 10 * ref.cost)
        print(f"multistart {method}: {frac:.0%} of {n} starts reach the optimum "
              f"({failed} diverged at the start, {local} in a local minimum < 10x cost, "
              f"rest stuck at a far worse cost); {t_ms:.2f} s")
        t0 = time.perf_counter()
        ok = 0
        for s in ms.starts:
            r = robust_estimate(model, rec.t, rec.u, rec.y, PARAMS, start=dict(zip(PARAMS, s)),
                                problem=prob, method=method)
            ok += hit(r.cost)
        print(f"multistart {method} + equation-error start: {ok / n:.0%} of {n}; "
              f"{time.perf_counter() - t0:.2f} s")


def run_mode(rec, jit: bool, repeat: int, repeat_baseline: int):
    t0 = time.perf_counter()
    model = hfb320_model()
    sim = build_simulator(model, rec.dt, rec.n, wrt=PARAMS, jit=jit)
    prob = setup(model, rec.t, rec.u, rec.y, PARAMS, x0=BOOK_X0, simulator=sim)
    t_build = time.perf_counter() - t0
    compiled = sim.compiled
    label = "JIT-compiled" if compiled else "CasADi virtual machine"
    if jit and not compiled:
        print("JIT compilation unavailable (no working C compiler): skipped")
        return None
    print(f"--- simulator: {label} (model + simulator build {t_build:.3f} s)")

    times = []
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        res = estimate(model, rec.t, rec.u, rec.y, PARAMS, start=BOOK_START, problem=prob, tol=1e-4)
        times.append(time.perf_counter() - t0)
    t_ours = min(times)
    print(f"ours (Gauss-Newton, analytic sensitivities): {t_ours:.4f} s  (best of {len(times)}), "
          f"{res.iterations} iterations, {res.n_evaluations} sensitivity runs, det(R) = {res.cost:.6e}")

    theta0 = np.array([BOOK_START[p] for p in PARAMS])
    t_base = t_fixed = math.inf
    for _ in range(max(1, repeat_baseline)):
        t0 = time.perf_counter()
        th_b, cost_b, outer, nfev = baseline(prob, theta0, "relax")
        t_base = min(t_base, time.perf_counter() - t0)
        t0 = time.perf_counter()
        th_f, cost_f, _, nfev_f = baseline(prob, theta0, "fixedR", R_fixed=res.R)
        t_fixed = min(t_fixed, time.perf_counter() - t0)
    print(f"baseline relax (least_squares, 2-point FD): {t_base:.3f} s, {outer} R-updates, "
          f"{nfev} simulations, det(R) = {cost_b:.6e}")
    print(f"baseline fixedR (least_squares, 2-point FD, R given): {t_fixed:.3f} s, {nfev_f} simulations, "
          f"det(R) = {cost_f:.6e}")
    for name, c in (("relax", cost_b), ("fixedR", cost_f)):
        rel = abs(c - res.cost) / res.cost
        print(f"  cost agreement {name}: relative difference {rel:.1e}"
              + ("  WARNING: baseline did not reach our cost" if rel > 1e-4 else ""))
    dev = np.max(np.abs(th_b - res.values) / res.stderr)
    print(f"  max |baseline - ours| / stderr: {dev:.2e}")
    print(f"  ratio fixedR ({label}): {t_fixed / t_ours:.1f}")
    print(f"  ratio relax ({label}): {t_base / t_ours:.1f}")
    return model, prob, t_base / t_ours


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-jit", action="store_true", help="only the uncompiled (virtual machine) run")
    ap.add_argument("--repeat", type=int, default=10, help="repetitions of our estimate (best time)")
    ap.add_argument("--repeat-baseline", type=int, default=3, help="repetitions of the baseline (best time)")
    ap.add_argument("--multistart", type=int, default=0, metavar="N",
                    help="also measure the success fraction of N random starts")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    args = ap.parse_args(argv)
    path = data_file()
    if not path.is_file():
        print(f"data file {path} not found (set FFAD_SHARED)", file=sys.stderr)
        return 1
    rec = read_asc(path)
    vm = run_mode(rec, False, args.repeat, args.repeat_baseline)
    final = vm
    if not args.no_jit:
        final = run_mode(rec, True, args.repeat, args.repeat_baseline) or vm
    if args.multistart:
        multistart_fractions(final[0], rec, final[1], args.multistart, args.seed)
    print(f"ratio vm: {vm[2]:.1f}")
    print(f"ratio: {final[2]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
