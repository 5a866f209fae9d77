"""Speed of the Geri filter-error recursion: the exact-discretisation record of
identify/methods/filter_error/linear.py against the RK4 record of identify/methods/filter_error/recursion.py (the path
``--method fem`` took on the vehicle-linear model before; 7 RK4 substeps per sample for the
sensor filters, a CasADi ``mapaccum`` over the record), in the same run, on the problem of
problems/geri/raw-mode1-fem.toml (1879 samples, 28 states, 19 sensitivity columns).

Prints the build time of each record, the time of one sensitivity run (outputs and their
derivatives with respect to every estimated quantity, the gain and its derivatives included) and
``speedup_sensitivity_run: X`` (RK4 / exact), after checking that both give the same outputs (to
1e-4 of each output's rms: the RK4 truncation error with 7 substeps, measured 1.0e-5).  BLAS on one thread.
Needs ../shared/data/geri.  Usage: ``python bench/geri_fem_speed.py``.
"""
from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "geri" / "raw-mode1-fem.toml"


class _Captured(Exception):
    pass


def _oe_problem():
    """The output-error problem ``--method fem`` builds its filter problem from."""
    from ffad_opt.identify import methods
    from ffad_opt.identify.problem_files.problem import load_problem
    from ffad_opt.identify.models.aeroelastic.linear import identify_linear
    from ffad_opt.vehicle import load_vehicle

    got = {}
    orig = methods.run_method

    def grab(method, prob, *a, **k):
        got["prob"] = prob
        raise _Captured

    methods.run_method = grab
    try:
        identify_linear(load_problem(PROBLEM), load_vehicle("geri"))
    except _Captured:
        pass
    finally:
        methods.run_method = orig
    return got["prob"]


def main() -> int:
    from ffad_opt.identify.methods.filter_error.setup import filter_problem_from

    base = _oe_problem()
    noise = {"F22": 0.02}
    rows = {}
    for label, b in (("exact", base),
                     ("rk4", dataclasses.replace(base, simulator=dataclasses.replace(base.simulator, mode="rk4")))):
        t0 = time.perf_counter()
        fp = filter_problem_from(b, noise)
        build = time.perf_counter() - t0
        th = fp.start_vector({})
        fp.ensure_R(th)
        fp.gain(th)                      # the gain and its derivatives (same for both records)
        t0 = time.perf_counter()
        Y, dY = fp.record.sensitivities(*_args(fp, th))
        run = time.perf_counter() - t0
        rows[label] = (build, run, Y, dY)
        how = "exact transition" if label == "exact" else f"RK4, {b.simulator.substeps} substeps"
        print(f"{label}: record build {build:.2f} s, one sensitivity run {run:.3f} s ({type(fp.record).__name__}, {how})")
    ye, yr = rows["exact"][2], rows["rk4"][2]
    dev = float(np.max(np.max(np.abs(ye - yr), axis=0) / np.sqrt(np.mean(yr ** 2, axis=0))))
    print(f"outputs agree: max |exact - rk4| / rms = {dev:.1e}")
    if not dev < 1e-4:
        print("the two records disagree")
        return 1
    print(f"speedup_sensitivity_run: {rows['rk4'][1] / rows['exact'][1]:.1f}")
    return 0


def _args(fp, th):
    p, _, x0 = fp.split(th)
    g = fp.gain(th)
    S0 = np.zeros((fp.model.nx, fp.n_theta))
    return x0, S0, fp.U, fp.Z, p, g.K, g.D


if __name__ == "__main__":
    raise SystemExit(main())
