"""Benchmark: output-error estimation, ours vs ``scipy.optimize.least_squares`` (FD Jacobian).

Cases

1. HFB-320 (DLR flight record, Jategaonkar test case 4; ``../shared/data/hfb320/hfb320_1_10.asc``,
   or ``$FFAD_SHARED``; skipped with a message when absent): 601 samples, 7 outputs, 11 free
   parameters, the book's start values and stopping criterion.
2. FFAD, the committed 30 s log ``data/flighttest/ffad_3000ft_60fps_multisine_perturbed.csv``
   with ``--free CL_alpha,Cm_alpha,Cm_q`` (plus the initial airspeed and altitude).
3. FFAD, a 60 s, 50 Hz log simulated here with :func:`ffad_opt.simulate.simulate` (multisine
   on delta2, delta3, delta4, perturbed CL_alpha, Cm_alpha, Cm_q, sensor noise, fixed seed)
   with 10 free parameters (plus the initial airspeed and altitude: 12 estimated).

Ours: Gauss-Newton with exact forward sensitivities (CasADi), R re-estimated every iteration
(Maine-Iliff), stop at a relative change of det(R) < 1e-4 (the book's criterion) or, before a
step, when its predicted relative decrease is below 1e-6 (tol / 100).

Baseline: ``least_squares`` (trf, 2-point finite-difference Jacobian, ``x_scale="jac"``) on the
same model, data and cost, calling the **same** simulator function as ours for its residuals
(the fast compiled one where ours is compiled), with the same relaxation: weighted residuals
``e / sqrt(R_ii)``, R from the previous solution, until the relative change of det(R) < 1e-4.
Both must reach the same det(R) (checked and printed).

Times exclude building the model and simulator (and the one-off C compilation, which is
cached on disk); they are the best of ``--repeat`` runs.  BLAS is pinned to one thread
(unless OPENBLAS_NUM_THREADS / OMP_NUM_THREADS are set) so that neither side uses a second
core.  Each case runs with the JIT-compiled simulator (if a C compiler works) and with
CasADi's virtual machine; the FFAD baselines run only compiled (uncompiled they would take
minutes; the estimate from their simulation count is printed).

Final line: ``ratio: X`` = the HFB-320 baseline/ours ratio, compiled (virtual machine when no
compiler works); the line before it gives the minimum over all cases that ran, which is the
final ratio when the HFB-320 data are absent.

Usage: python bench/identify.py [--repeat N] [--repeat-baseline N] [--no-jit] [--only hfb|ffad]
"""
from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402  (after the thread settings)
from scipy.optimize import least_squares  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FFAD_LOG = ROOT / "data" / "flighttest" / "ffad_3000ft_60fps_multisine_perturbed.csv"
FREE3 = ("CL_alpha", "Cm_alpha", "Cm_q")
FREE10 = ("CL_alpha", "Cm_alpha", "Cm_q", "CL_delta2", "Cm_delta2", "CL_delta3", "Cm_delta3",
          "CL_delta4", "Cm_delta4", "CD_alpha")
TRUTH = {"CL_alpha": 4.6, "Cm_alpha": -0.36, "Cm_q": -4.3}
SEED = 20261212


def hfb_file() -> Path:
    env = os.environ.get("FFAD_SHARED")
    base = Path(env) if env else ROOT.parent / "shared"
    return base / "data" / "hfb320" / "hfb320_1_10.asc"


# ------------------------------------------------------------------------------------------
# baseline
# ------------------------------------------------------------------------------------------
def baseline(prob, theta0, tol=1e-4, max_outer=50, max_nfev=None, time_limit=None):
    """least_squares (2-point FD Jacobian) with the Maine-Iliff relaxation on ``prob``."""
    Z = prob.Z
    nfev = 0
    t0 = time.perf_counter()

    def resid(theta, w):
        nonlocal nfev
        nfev += 1
        with np.errstate(all="ignore"):
            e = (Z - prob.simulate(theta)) * w
        return np.where(np.isfinite(e), e, 1e6).ravel()

    def det_r(theta):
        e = Z - prob.simulate(theta)
        return np.mean(e * e, axis=0)

    theta = np.clip(theta0, prob.lower, prob.upper)
    bounds = (prob.lower, prob.upper)
    r = det_r(theta)
    cost = float(np.prod(r))
    outer, stopped = 0, ""
    for outer in range(1, max_outer + 1):
        kw = {"max_nfev": max_nfev} if max_nfev else {}
        sol = least_squares(resid, theta, args=(1.0 / np.sqrt(r),), x_scale="jac", bounds=bounds, **kw)
        theta = sol.x
        r = det_r(theta)
        new = float(np.prod(r))
        rel = abs(cost - new) / new
        cost = new
        if rel < tol:
            break
        if time_limit and time.perf_counter() - t0 > time_limit:
            stopped = f"stopped at the time limit {time_limit:.0f} s"
            break
    return theta, cost, outer, nfev, stopped


def time_best(fn, repeat):
    best, out = math.inf, None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def compare(label, prob, ours_fn, theta0, repeat, repeat_baseline, run_baseline=True,
            time_limit=None):
    """Time ours and the baseline on ``prob``; returns the ratio (or None)."""
    t_ours, res = time_best(ours_fn, repeat)
    n = len(prob.Z)
    print(f"  ours: {t_ours:.4f} s (best of {max(1, repeat)}), {res.iterations} iterations, "
          f"{res.n_evaluations} simulations with sensitivities, det(R) = {res.cost:.6e}, "
          f"converged: {res.converged}")
    if not run_baseline:
        return t_ours, res, None, 0
    t_base, (th_b, cost_b, outer, nfev, stopped) = time_best(
        lambda: baseline(prob, theta0, time_limit=time_limit), repeat_baseline)
    print(f"  baseline (least_squares, 2-point FD, same simulator): {t_base:.3f} s "
          f"(best of {max(1, repeat_baseline)}), {outer} R-updates, {nfev} simulations, "
          f"det(R) = {cost_b:.6e}" + (f"  [{stopped}]" if stopped else ""))
    rel = abs(cost_b - res.cost) / res.cost
    same = rel <= 1e-4
    print(f"  same cost: relative difference of det(R) {rel:.1e} "
          + ("(<= 1e-4: same optimum)" if same else "WARNING: the baseline did not reach our cost"))
    with np.errstate(divide="ignore", invalid="ignore"):
        dev = np.max(np.abs(th_b - res.values) / res.stderr)
    print(f"  max |baseline - ours| / stderr: {dev:.2e};  {n} samples x {prob.Z.shape[1]} outputs, "
          f"{prob.n_theta} estimated")
    ratio = t_base / t_ours
    print(f"  ratio baseline/ours ({label}): {ratio:.1f}" + ("" if same else "  (baseline stopped early)"))
    return t_ours, res, (ratio if same or stopped else None), nfev


# ------------------------------------------------------------------------------------------
# cases
# ------------------------------------------------------------------------------------------
def hfb_case(args, ratios):
    from ffad_opt.identify.core.engine import estimate
    from ffad_opt.identify.core.oeproblem import setup
    from ffad_opt.identify.problem_files.records import read_asc
    from ffad_opt.identify.models.reference_cases import HFB320_X0 as BOOK_X0
    from ffad_opt.identify.models.reference_cases import reference_model

    def hfb320_model():
        return reference_model("hfb320")

    PARAMS, BOOK_START = hfb320_model().params, dict(hfb320_model().defaults)
    from ffad_opt.identify.core.simulator import build_simulator

    path = hfb_file()
    print(f"=== HFB-320 ({path})")
    if not path.is_file():
        print("  data file not found (set FFAD_SHARED): HFB-320 case skipped")
        return
    rec = read_asc(path)
    theta0 = np.array([BOOK_START[p] for p in PARAMS])
    for jit in ((True, False) if not args.no_jit else (False,)):
        t0 = time.perf_counter()
        model = hfb320_model()
        notes: list[str] = []
        sim = build_simulator(model, rec.dt, rec.n, wrt=PARAMS, jit=jit, notes=notes)
        prob = setup(model, rec.t, rec.u, rec.y, PARAMS, x0=BOOK_X0, simulator=sim)
        t_build = time.perf_counter() - t0
        if jit and not sim.compiled:
            print(f"  JIT unavailable ({'; '.join(notes) or 'no compiler'}): compiled run skipped")
            continue
        label = "compiled" if sim.compiled else "virtual machine"
        print(f"--- simulator: {label} (model + simulator build {t_build:.3f} s, sensitivities: "
              f"{sim.method})")
        _, res, ratio, _ = compare(
            f"HFB-320, {label}", prob,
            lambda: estimate(model, rec.t, rec.u, rec.y, PARAMS, start=BOOK_START, problem=prob, tol=1e-4),
            theta0, args.repeat, args.repeat_baseline)
        if ratio is not None:
            ratios.append((f"HFB-320 {label}", ratio, sim.compiled))


def ffad_60s_log(path: Path) -> Path:
    from ffad_opt.simulate import simulate

    res = simulate(3000.0, 60.0, "multisine", ("delta2", "delta3", "delta4"), 1.0, 60.0, 50.0,
                   overrides=TRUTH, noise=True, seed=SEED)
    res.write(path)
    return path


def ffad_case(args, ratios, label, log_path, free):
    from ffad_opt.flightlog import read_log
    from ffad_opt.identify.core.engine import estimate
    from ffad_opt.identify.core.oeproblem import start_vector
    from ffad_opt.identify.models.aeroelastic.family import identify_log

    log = read_log(log_path)
    base_nfev = 0
    print(f"=== FFAD {label}: {log_path.name}, {len(log)} samples at {log.sample_rate_hz:.0f} Hz, "
          f"free: {','.join(free)} (+ x0 V, h)")
    for jit in ((True, False) if not args.no_jit else (False,)):
        t0 = time.perf_counter()
        first = identify_log(log, free=free, jit=jit, max_iter=0)  # builds (and compiles) once
        t_first = time.perf_counter() - t0
        prob, start = first.problem, first.start
        sim = prob.simulator
        if jit and not sim.compiled:
            print(f"  JIT unavailable ({'; '.join(first.notes)}): compiled run skipped")
            continue
        t0 = time.perf_counter()
        identify_log(log, free=free, jit=jit, max_iter=0)
        t_build = time.perf_counter() - t0
        tag = "compiled" if sim.compiled else "virtual machine"
        print(f"--- simulator: {tag} ({sim.substeps} RK4 substeps per sample, sensitivities: "
              f"{sim.method}); set-up {t_build:.2f} s"
              + (f" (first set-up {t_first:.2f} s, incl. the C compilation unless already cached)"
                 if sim.compiled else ""))
        model = prob.model
        names = tuple(model.params[i] for i in prob.p_idx)
        theta0 = start_vector(prob, start)
        run_base = sim.compiled or args.no_jit
        t_ours, res, ratio, nfev = compare(
            f"FFAD {label}, {tag}", prob,
            lambda: estimate(model, None, prob.U, prob.Z, names, start=start, problem=prob, tol=1e-4),
            theta0, max(1, min(args.repeat, 3)), 1, run_baseline=run_base, time_limit=args.ffad_time_limit)
        if run_base:
            base_nfev = nfev
        else:
            t_sim, _ = time_best(lambda: prob.simulate(theta0), 2)
            print(f"  baseline not run uncompiled: one simulation takes {t_sim:.3f} s here"
                  + (f", the {base_nfev} simulations of the compiled baseline about "
                     f"{t_sim * base_nfev:.0f} s (ratio about {t_sim * base_nfev / t_ours:.0f})"
                     if base_nfev else ""))
        for k in free:
            p = res[k]
            print(f"    {k:<10} {p.value: .5f} +/- {p.stderr:.2e}"
                  + (f"   (truth {TRUTH[k]})" if k in TRUTH else ""))
        if ratio is not None:
            ratios.append((f"FFAD {label} {tag}", ratio, sim.compiled))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=10, help="repetitions of our estimate (best time)")
    ap.add_argument("--repeat-baseline", type=int, default=3, help="repetitions of the HFB-320 baseline")
    ap.add_argument("--no-jit", action="store_true", help="only the uncompiled (virtual machine) runs")
    ap.add_argument("--only", choices=("hfb", "ffad"), help="run one group of cases")
    ap.add_argument("--ffad-time-limit", type=float, default=300.0,
                    help="stop a FFAD baseline after this many seconds (reported)")
    args = ap.parse_args(argv)
    ratios: list[tuple[str, float, bool]] = []
    if args.only in (None, "hfb"):
        hfb_case(args, ratios)
    if args.only in (None, "ffad"):
        ffad_case(args, ratios, "30 s log (committed)", FFAD_LOG, FREE3)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            path = ffad_60s_log(Path(tmp) / "ffad_3000ft_60s_50hz_multisine.csv")
            print(f"(60 s log simulated in {time.perf_counter() - t0:.1f} s: multisine on delta2, delta3, "
                  f"delta4, 1 deg, truth {TRUTH}, noise, seed {SEED})")
            ffad_case(args, ratios, "60 s 50 Hz log, 10 free parameters", path, FREE10)
    if not ratios:
        print("no case ran")
        return 1
    compiled = [r for r in ratios if r[2]] or ratios
    kind = "compiled" if compiled[0][2] else "uncompiled"
    print("=== summary (baseline time / our time, same cost)")
    for n, r, _ in ratios:
        print(f"  {n}: {r:.1f}")
    name, worst, _ = min(compiled, key=lambda r: r[1])
    print(f"minimum over the {kind} cases: {worst:.1f} ({name})")
    hfb = [r for r in compiled if r[0].startswith("HFB-320")]
    if hfb:
        print(f"final ratio = HFB-320, {kind} (the issue's headline case; the minimum is printed above)")
        print(f"ratio: {hfb[0][1]:.1f}")
    else:
        print(f"final ratio = minimum over the {kind} cases ({name}; HFB-320 data absent)")
        print(f"ratio: {worst:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
