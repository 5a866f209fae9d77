"""Benchmark: the filter-error method (``--method fem``) and the stabilized output error
(``--method stabilized``), exact CasADi derivatives against the same methods with
finite-difference gradients.

Cases (records from ``../shared/data`` or ``$FFAD_SHARED/data``; skipped when absent):

1. HFB-320, FVSysID TC4-FEM (``problems/hfb320/fem.toml``): 601 samples, 7 outputs, 11
   aerodynamic parameters + F11..F44, the README's start values.  Goal: ours < 0.5 s.
   Baseline: the *same* filter-error method with the book's finite-difference sensitivities
   (``derivatives="forward"``: every parameter perturbed by 1e-4 of its value, the gain
   recomputed for each perturbation, one filter run each), and with central differences.
   least_squares cannot express the method (the R relaxation and the gain depend on the
   parameters), so this is the issue's "same method with FD gradients" baseline.
   Also printed: output error on the same data, the estimates of both, F, det(R), the
   residual whiteness (lag-1 autocorrelation, Ljung-Box Q(20)).
2. Unstable aircraft (TC8/TC9, ``problems/fvsysid/unstable-aircraft.toml``): stabilized
   output error against ``least_squares`` with a 2-point FD Jacobian on the same stabilized
   simulator (``bench/identify.py``'s baseline); filter error (F fixed) exact against
   forward differences.
3. FFAD, 10 s of the committed 3-2-1-1 log's inputs simulated with white process noise on
   alpha_dot and q_dot (3 free parameters + F22..F44, 11 states, 5 RK4 substeps): exact
   against forward differences (one run each; ``--no-ffad`` skips it).

Times exclude building the problems (and the one-off C compilation, cached on disk), are
the best of ``--repeat`` runs (the FD baselines of ``--repeat-baseline``), BLAS pinned to
one thread.  Final line: ``ratio: X`` = the smallest FD-baseline / ours ratio over the
compiled cases.

Usage: python bench/identify_fem.py [--repeat N] [--repeat-baseline N] [--no-jit] [--no-ffad]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from identify import baseline, time_best  # noqa: E402  (bench/identify.py)

ROOT = Path(__file__).resolve().parents[1]
NOISE = {"F11": 0.02, "F22": 0.002, "F33": 0.02, "F44": 0.02}


def shared() -> Path:
    env = os.environ.get("FFAD_SHARED")
    return (Path(env) if env else ROOT.parent / "shared") / "data"


def _sigma_diff(a, b):
    return float(np.max(np.abs((a.values - b.values) / b.stderr)))


def _fem_vs_fd(label, make, start, args, ratios, compiled):
    """Time ours (exact) and the FD variants of the same filter-error problem."""
    from ffad_opt.identify.methods.filter_error.estimate import estimate_filter_problem

    prob = make("exact")
    t_ours, res = time_best(lambda: estimate_filter_problem(prob, start), args.repeat)
    tag = "compiled" if compiled else "virtual machine"
    print(f"--- {label}, {tag}: ours (exact derivatives) {t_ours:.3f} s, {res.iterations} iterations, "
          f"{res.n_evaluations} sensitivity runs, det(R) = {res.cost:.6e}, converged: {res.converged}")
    for scheme in ("forward", "central"):
        if scheme == "central" and not args.central:
            continue
        pfd = make(scheme)
        t_fd, rfd = time_best(lambda: estimate_filter_problem(pfd, start), args.repeat_baseline)
        d = _sigma_diff(rfd, res)
        same = d < 0.05
        print(f"  same method, {scheme} differences: {t_fd:.3f} s, {rfd.iterations} iterations, det(R) = "
              f"{rfd.cost:.6e}, estimates within {d:.1e} sigma of ours; ratio {t_fd / t_ours:.1f}"
              + ("" if same else "  WARNING: not the same optimum"))
        if same and scheme == "forward":
            ratios.append((f"{label} {tag}", t_fd / t_ours, compiled))
    return res, t_ours


def hfb320(args, ratios):
    from ffad_opt.identify.core.diagnostics import residual_diagnostics
    from ffad_opt.identify.core.engine import estimate
    from ffad_opt.identify.methods.filter_error.estimate import fem_setup
    from ffad_opt.identify.problem_files.records import read_asc
    from ffad_opt.identify.models.reference_cases import HFB320_X0 as BOOK_X0
    from ffad_opt.identify.models.reference_cases import reference_model

    def hfb320_model():
        return reference_model("hfb320")

    PARAMS, BOOK_START = hfb320_model().params, dict(hfb320_model().defaults)

    path = shared() / "hfb320" / "hfb320_1_10.asc"
    if not path.is_file():
        print(f"=== HFB-320: record not found at {path}: skipped")
        return
    print("=== HFB-320 TC4-FEM (601 samples, 7 outputs, 11 parameters + F11..F44)")
    rec, m = read_asc(path), hfb320_model()
    start = {**BOOK_START, **NOISE}
    for jit in ((True, False) if not args.no_jit else (False,)):
        def make(der, jit=jit):
            return fem_setup(m, rec.t, rec.u, rec.y, PARAMS, NOISE, x0=BOOK_X0, derivatives=der, jit=jit)

        compiled = make("exact").record.compiled
        if jit and not compiled:
            print("  JIT unavailable: compiled run skipped")
            continue
        fem, t_fem = _fem_vs_fd("HFB-320 FEM", make, start, args, ratios, compiled)
        print(f"  goal ours < 0.5 s: {'met' if t_fem < 0.5 else 'NOT met'}")
    oem = estimate(m, rec.t, rec.u, rec.y, PARAMS, BOOK_START, x0=BOOK_X0, jit=not args.no_jit)
    t_oem, oem = time_best(lambda: estimate(m, rec.t, rec.u, rec.y, PARAMS, BOOK_START, x0=BOOK_X0,
                                            jit=not args.no_jit), 1)
    print(f"  output error on the same data: det(R) = {oem.cost:.6e}, {oem.iterations} iterations")
    print(f"  {'parameter':10s} {'OEM':>12s} {'sd':>9s} {'FEM':>12s} {'sd':>9s} {'shift/sd(OEM)':>14s}")
    for n in fem.names:
        o = oem.params.get(n)
        f = fem[n]
        if o is None:
            print(f"  {n:10s} {'':>12s} {'':>9s} {f.value:12.6g} {f.stderr:9.3g}")
        else:
            print(f"  {n:10s} {o.value:12.6g} {o.stderr:9.3g} {f.value:12.6g} {f.stderr:9.3g} "
                  f"{(f.value - o.value) / o.stderr:14.1f}")
    do, df = residual_diagnostics(oem.residuals, oem.outputs), residual_diagnostics(fem.residuals, fem.outputs)
    print(f"  {'output':8s} {'lag-1 OEM':>10s} {'lag-1 FEM':>10s} {'Q(20) OEM':>10s} {'Q(20) FEM':>10s}"
          f"   (critical {do.critical:.1f})")
    for i, o in enumerate(oem.outputs):
        print(f"  {o:8s} {do.acf[i, 0]:10.3f} {df.acf[i, 0]:10.3f} {do.ljung_box[i]:10.1f} {df.ljung_box[i]:10.1f}")


def unstable(args, ratios):
    from ffad_opt.identify.methods.filter_error.estimate import fem_setup
    from ffad_opt.identify.problem_files.records import read_unstable_asc
    from ffad_opt.identify.models.reference_cases import UNSTABLE_S, reference_model

    def unstable_aircraft_model():
        return reference_model("unstable-aircraft")

    UNSTABLE_START = dict(unstable_aircraft_model().defaults)
    from ffad_opt.identify.core.oeproblem import setup
    from ffad_opt.identify.methods.stabilized.estimate import stabilized_problem
    from ffad_opt.identify.core.engine import estimate_problem

    path = shared() / "fvsysid" / "unStabAC_sim.asc"
    if not path.is_file():
        print(f"=== unstable aircraft: record not found at {path}: skipped")
        return
    print("=== unstable aircraft TC8/TC9 (251 samples, 3 outputs, 5 free parameters)")
    rec, m = read_unstable_asc(path), unstable_aircraft_model()
    free = ("Zw", "Zde", "Mw", "Mq", "Mde")
    start = {k: UNSTABLE_START[k] for k in free}
    fixed, x0 = {"Zq": UNSTABLE_START["Zq"]}, {"w": 0.0, "q": 0.0}
    for jit in ((True, False) if not args.no_jit else (False,)):
        base = setup(m, rec.t, rec.u, rec.y, free, x0=x0, fixed=fixed, jit=jit)
        prob = stabilized_problem(base, UNSTABLE_S)
        compiled = prob.simulator.compiled
        if jit and not compiled:
            continue
        tag = "compiled" if compiled else "virtual machine"
        t_ours, res = time_best(lambda: estimate_problem(prob, start), args.repeat)
        theta0 = prob.start_vector(start)
        t_b, (th_b, cost_b, outer, nfev, _) = time_best(lambda: baseline(prob, theta0), args.repeat_baseline)
        rel = abs(cost_b - res.cost) / res.cost
        print(f"--- stabilized, {tag}: ours {t_ours * 1e3:.1f} ms, {res.iterations} iterations, det(R) = "
              f"{res.cost:.6e}; least_squares FD {t_b * 1e3:.1f} ms, {nfev} simulations, det(R) = {cost_b:.6e} "
              f"(relative difference {rel:.1e}); ratio {t_b / t_ours:.1f}")
        if rel <= 1e-4:
            ratios.append((f"stabilized {tag}", t_b / t_ours, compiled))
        fem_noise = {"F11": 5e-6, "F22": 5e-6}

        def make(der, jit=jit):
            return fem_setup(m, rec.t, rec.u, rec.y, free, fem_noise, noise_free=(), x0=x0, fixed=fixed,
                             derivatives=der, jit=jit)

        _fem_vs_fd("unstable aircraft FEM (F fixed)", make, {**start, **fem_noise}, args, ratios, compiled)


def ffad(args, ratios):
    from ffad_opt.flightlog import read_log
    from ffad_opt.identify.models.aeroelastic.family import identify_log
    from ffad_opt.identify.methods.filter_error.estimate import filter_problem_from
    from ffad_opt.identify.core.oeproblem import setup
    from ffad_opt.identify.core.sensitivity import rk4_step
    from ffad_opt.identify.core.simulator import build_simulator

    print("=== FFAD, 10 s with white process noise on alpha_dot, q_dot (11 states, 5 substeps, "
          "3 parameters + F22..F44)")
    free = ("CL_alpha", "Cm_alpha", "Cm_q")
    ident = identify_log(read_log(ROOT / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv"),
                         free=free, x0_mode="trim", estimate_x0=(), max_iter=1)
    b0 = ident.problem
    m, dt, ns = b0.model, b0.dt, b0.simulator.substeps
    n = int(round(10.0 / dt)) + 1
    U, p, x0 = b0.U[:n], b0.p_base.copy(), b0.x0_base.copy()
    F = np.zeros(m.nx)
    F[m.states.index("alpha")], F[m.states.index("q")] = 0.01, 0.05
    rng = np.random.default_rng(3)
    step = rk4_step(m, dt / ns)
    X = np.empty((n, m.nx))
    X[0] = x0
    for k in range(n - 1):
        x = X[k]
        for i in range(ns):
            x = np.asarray(step(x, U[k] + (U[k + 1] - U[k]) * (i / ns), U[k] + (U[k + 1] - U[k]) * ((i + 1) / ns),
                                p)).ravel()
        X[k + 1] = x + np.sqrt(dt) * F * rng.normal(size=m.nx)
    oi = [m.outputs.index(o) for o in b0.outputs]
    sd = {"airspeed": 0.3, "alpha": np.radians(0.2), "theta": np.radians(0.1), "q": np.radians(0.3),
          "az": 0.02 * 32.174, "altitude": 1.0}
    Z = np.array([np.asarray(m.g(X[k], U[k], p)).ravel()[oi] for k in range(n)])
    Z = Z + rng.normal(size=Z.shape) * np.array([sd[o] for o in b0.outputs])
    fixed = {k: float(v) for k, v in zip(m.params, p) if k not in free}
    truth = np.array([p[m.params.index(k)] for k in free])
    start = {k: 1.2 * v for k, v in zip(free, truth)}
    jit = not args.no_jit
    sim = build_simulator(m, dt, n, free, 0, substeps=ns, jit=jit)
    base = setup(m, np.arange(n) * dt, U, Z, free, x0=x0, simulator=sim, outputs=b0.outputs, fixed=fixed)

    def make(der):
        return filter_problem_from(base, derivatives=der)

    prob = make("exact")
    start = {**start, **{k: v for k, v in prob.start_values(prob.start_vector(None)).items() if k.startswith("F")}}
    saved = (args.repeat, args.repeat_baseline)
    args.repeat, args.repeat_baseline = 1, 1
    res, _ = _fem_vs_fd("FFAD FEM", make, start, args, ratios, prob.record.compiled)
    args.repeat, args.repeat_baseline = saved
    print("  estimates - truth in sigma: " + ", ".join(
        f"{k} {(res[k].value - t) / res[k].stderr:+.1f}" for k, t in zip(free, truth))
        + "; F: " + ", ".join(f"{k} {res[k].value:.4g}" for k in res.names if k.startswith("F")))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--repeat-baseline", type=int, default=1)
    ap.add_argument("--no-jit", action="store_true")
    ap.add_argument("--no-ffad", action="store_true")
    ap.add_argument("--central", action="store_true", help="also time central differences")
    args = ap.parse_args(argv)
    ratios: list[tuple[str, float, bool]] = []
    t0 = time.perf_counter()
    hfb320(args, ratios)
    unstable(args, ratios)
    if not args.no_ffad:
        ffad(args, ratios)
    print(f"(wall time {time.perf_counter() - t0:.0f} s)")
    if not ratios:
        print("no case reached the same optimum")
        return 1
    pool = [r for r in ratios if r[2]] or ratios
    print("=== summary (finite-difference baseline / ours, same optimum)")
    for n, r, _ in ratios:
        print(f"  {n}: {r:.1f}")
    name, worst, _ = min(pool, key=lambda x: x[1])
    print(f"smallest ratio over the {'compiled' if pool[0][2] else 'uncompiled'} cases: {name}")
    print(f"ratio: {worst:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
