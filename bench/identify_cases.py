"""Benchmark: the reference tool's test cases (FVSysID, ``../shared/data/fvsysid`` or
``$FFAD_SHARED/data/fvsysid``), ours vs ``scipy.optimize.least_squares`` with a
finite-difference Jacobian on the same simulator.

Cases (problem files under ``problems/fvsysid/``; each is skipped with a message when its
record is absent):

* TC11 ATTAS short period, two segments (626 + 626 samples, 2 outputs, 8 parameters; the
  book's set-up, both segments from segment 1's first sample).  Goal: ours < 50 ms.
* TC1 ATTAS lateral-directional, 1502 samples, 5 outputs, 22 parameters.  Goal: ours < 0.2 s.
* TC3 ATTAS lateral-directional p, r, two segments (1502 + 1502 samples, 12 parameters).
* TC11 with the natural set-up (each segment from its own first sample).
* TC8 unstable aircraft, plain output error (251 samples, 3 outputs, 5 parameters): both
  reach the same *stable* wrong optimum (the point of the case); the multiple-shooting estimate
  (node every 10 samples, IPOPT) that finds the unstable plant is timed beside it, as it is
  for every case (there it reaches the output-error optimum).

Ours: :func:`~ffad_opt.identify.core.engine.estimate_problem` (Gauss-Newton with exact CasADi
forward sensitivities, R relaxed every iteration, stop at a relative change of det(R) < 1e-4).
Baseline: ``bench/identify.py``'s :func:`baseline`: ``least_squares`` (trf, 2-point FD
Jacobian, ``x_scale="jac"``) on the residuals ``(z - y) / sqrt(r_i)`` from the *same*
simulator (``prob.simulate``), R relaxed between solves until det(R) changes by < 1e-4.
Both must reach the same det(R) (printed); the ratio counts only then.  Ours includes the
statistics every result carries (Cramer-Rao covariance, residual diagnostics and the
colour-corrected standard errors); the time of the Bartlett lags of the latter is printed
separately (and the ratio without them).

Times exclude building the model and simulator (and the one-off C compilation, cached on
disk) and are the best of ``--repeat`` runs; BLAS is pinned to one thread.  Every case runs
with the compiled simulator (when a C compiler works) and with CasADi's virtual machine.

Final line: ``ratio: X`` = the smallest baseline/ours ratio over the compiled cases (all
cases when no compiler works).

Usage: python bench/identify_cases.py [--repeat N] [--repeat-baseline N] [--no-jit] [--only TC1,...]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


sys.path.insert(0, str(Path(__file__).resolve().parent))
from identify import baseline, time_best  # noqa: E402  (bench/identify.py)

ROOT = Path(__file__).resolve().parents[1]
GOALS = {"TC11": 0.050, "TC1": 0.200}


def shared_dir() -> Path:
    env = os.environ.get("FFAD_SHARED")
    return (Path(env) if env else ROOT.parent / "shared") / "data" / "fvsysid"


def build(problem: str, jit: bool):
    """``(prob, start)``: the output-error problem of a problem file (one record or its
    segments), the simulator compiled or not."""
    from ffad_opt.identify.problem_files.problem import default_model_factories, load_problem
    from ffad_opt.identify.problem_files.segments import base_problem

    spec = load_problem(ROOT / "problems" / "fvsysid" / f"{problem}.toml")
    prob, _ = base_problem(spec, default_model_factories()[spec.model](), jit=jit)
    return prob, dict(spec.start)


def run_case(label, problem, args, ratios, ms=False):
    from ffad_opt.identify.core.engine import estimate_problem

    print(f"=== {label} (problems/fvsysid/{problem}.toml)")
    for jit in ((True, False) if not args.no_jit else (False,)):
        t0 = time.perf_counter()
        prob, start = build(problem, jit)
        t_build = time.perf_counter() - t0
        sims = [getattr(s, "simulator", None) for s in getattr(prob, "segments", (prob,))]
        compiled = all(getattr(s, "compiled", False) for s in sims)
        if jit and not compiled:
            print("  JIT unavailable: compiled run skipped")
            continue
        tag = "compiled" if compiled else "virtual machine"
        theta0 = prob.start_vector(start)
        t_ours, res = time_best(lambda: estimate_problem(prob, start, tol=1e-4), args.repeat)
        t_core, _ = time_best(lambda: estimate_problem(prob, start, tol=1e-4, bandwidth=0), args.repeat)
        goal = GOALS.get(label.split()[0])
        print(f"--- {tag} (set-up {t_build:.2f} s): ours {t_ours * 1e3:.1f} ms (best of {args.repeat})"
              + (f", goal < {goal * 1e3:.0f} ms: {'met' if t_ours < goal else 'NOT met'}" if goal else "")
              + f"; {res.iterations} iterations, {res.n_evaluations} simulations, det(R) = {res.cost:.6e}, "
              f"converged: {res.converged}")
        print(f"  of which the colour-corrected errors ({res.correction_window.split(',')[1].strip()}): "
              f"{(t_ours - t_core) * 1e3:.1f} ms (ours with bandwidth 0: {t_core * 1e3:.1f} ms)")
        t_base, (th_b, cost_b, outer, nfev, stopped) = time_best(lambda: baseline(prob, theta0),
                                                                 args.repeat_baseline)
        rel = abs(cost_b - res.cost) / res.cost
        same = rel <= 1e-4
        print(f"  baseline (least_squares, 2-point FD, same simulator): {t_base * 1e3:.1f} ms, {outer} "
              f"R-updates, {nfev} simulations, det(R) = {cost_b:.6e}; relative difference {rel:.1e}"
              + ("" if same else "  WARNING: not the same optimum"))
        ratio = t_base / t_ours
        print(f"  ratio baseline/ours: {ratio:.1f} (baseline/ours without the Bartlett lags: "
              f"{t_base / t_core:.1f})")
        if same:
            ratios.append((f"{label} {tag}", ratio, compiled))
        if ms and compiled:
            from ffad_opt.identify.methods.multiple_shooting.estimate import estimate_multiple_shooting

            t_ms, rms = time_best(lambda: estimate_multiple_shooting(prob, start), 1)
            print(f"  multiple shooting (IPOPT, incl. its NLP build): {t_ms:.3f} s, {rms.iterations} "
                  f"R-updates, {rms.n_evaluations} IPOPT iterations, det(R) = {rms.cost:.6e}")


CASES = {
    "TC11": lambda a, r: run_case("TC11 short period, 2 segments", "attas-short-period", a, r, ms=True),
    "TC11n": lambda a, r: run_case("TC11 natural x0 set-up", "attas-short-period-natural", a, r, ms=True),
    "TC1": lambda a, r: run_case("TC1 lateral, 5 outputs, 22 parameters", "attas-lateral", a, r, ms=True),
    "TC3": lambda a, r: run_case("TC3 lateral p, r, 2 segments", "attas-lateral-pr", a, r, ms=True),
    "TC8": lambda a, r: run_case("TC8 unstable aircraft, plain OEM", "unstable-aircraft", a, r, ms=True),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=10, help="repetitions of our estimate (best time)")
    ap.add_argument("--repeat-baseline", type=int, default=3, help="repetitions of the baseline")
    ap.add_argument("--no-jit", action="store_true", help="only the uncompiled (virtual machine) runs")
    ap.add_argument("--only", help="comma-separated cases: " + ",".join(CASES))
    args = ap.parse_args(argv)
    if not (shared_dir() / "fAttasElv1.mat").is_file():
        print(f"FVSysID records not found in {shared_dir()} (set FFAD_SHARED): nothing to run")
        return 1
    ratios: list[tuple[str, float, bool]] = []
    for name in (args.only.split(",") if args.only else CASES):
        if name not in CASES:
            print(f"unknown case {name!r}; valid: {', '.join(CASES)}")
            return 2
        CASES[name](args, ratios)
    if not ratios:
        print("no case reached the same optimum")
        return 1
    pool = [r for r in ratios if r[2]] or ratios
    print("=== summary (baseline time / our time, same det(R))")
    for n, r, _ in ratios:
        print(f"  {n}: {r:.1f}")
    name, worst, _ = min(pool, key=lambda x: x[1])
    print(f"smallest ratio over the {'compiled' if pool[0][2] else 'uncompiled'} cases: {name}")
    print(f"ratio: {worst:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
