"""Seeded Monte Carlo coverage of the Geri FILTER-ERROR standard errors (problems/geri/raw-mode1-fem.toml's
set-up: vehicle-linear model with servo, 25 ms delay and sensor filters, the real record's two
commands as inputs, process noise on the alpha equation).

For each seed: simulate a record at known parameters (TRUTH: flap effectiveness, mode-1 stiffness
coefficient, and the alpha-equation process noise F22) through the exact discretisation of the
vehicle-linear model *with* its altitude state (the filter model leaves it out: this checks that
too), process noise ``F22 w`` on the alpha equation (``w`` white, unit intensity; its discrete
covariance by Van Loan's method) and 40 % white measurement noise per output (the real record's
innovations are about that share of the signal; with 5 % the filter wants a gain for which the
once-per-sample correction is unstable in the sensor-filter states: docs/geri.md "Filter error"); identify with
``--method fem`` (``[fem] F22 = {start = 0.02}``, coefficients from the vehicle file's values)
and count whether ``estimate +- 1.96 stderr`` (Cramer-Rao, and colour-corrected) covers the
truth.  Prints one line per parameter and a final line ``coverage_cr_mean: X
coverage_corrected_mean: Y (N seeds)`` (nominal 0.95; binomial band of N seeds 0.95 +- 1.96
sqrt(0.95 * 0.05 / N)).  Needs ../shared/data/geri.  Usage: ``python bench/geri_coverage_fem.py
[N_SEEDS]`` (default 20).
"""
from __future__ import annotations

import io
import json
import os
import sys
import tempfile
from contextlib import redirect_stdout
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from scipy.linalg import expm  # noqa: E402

import test_geri_identify as T  # noqa: E402
from ffad_opt.cli import main  # noqa: E402
from ffad_opt.vehicle import load_vehicle  # noqa: E402

TRUTH = {"CL_delta_mid": 0.90, "Cm_delta_mid": -0.36, "C_Q1_delta_mid": 0.125, "C_Q1_eta1": -0.30}
F22 = 0.03          # rad/s/sqrt(Hz): the real record's estimate is 0.033 (docs/geri.md)
NOISE_FRAC = 0.4    # white measurement noise, fraction of each output's rms (module doc: why 40 %)


def _setup(tmp: Path):
    """The vehicle-linear model (with h) of the problem, its inputs (deviations, delays applied)
    and the trim outputs, from a probe record with the raw record's commands."""
    import pandas as pd

    from ffad_opt.identify.core.linear_simulator import delayed
    from ffad_opt.identify.problem_files.problem import load_problem
    from ffad_opt.identify.models.aeroelastic.linear import identify_linear

    raw = pd.read_csv(T.RAW)
    n = len(raw)
    frame = pd.DataFrame({"time_s": np.arange(n) * T.DT, "cmd_mid_rad": raw["cmd_mid_rad"],
                          "cmd_ob_rad": raw["cmd_ob_rad"], "theta_rad": 0.0349, "q_radps": 0.0})
    for k, c in T.COLUMNS.items():
        if k.startswith("accel"):
            frame[c] = -9.80665
    probe = tmp / "probe.csv"
    frame.to_csv(probe, index=False)
    ptxt = tmp / "probe.toml"
    ptxt.write_text(T._problem_text(probe, TRUTH, max_iter=1))
    li = identify_linear(load_problem(ptxt), load_vehicle("geri"))
    prob = li.problem
    p = prob.p_base.copy()
    for k, v in TRUTH.items():
        p[li.model.params.index(k)] = v
    U = np.array(prob.U, float, copy=True)
    for j, k in li.delays:
        U[:, j] = delayed(U[:, j], T.DT, p[k])[0]
    A, B, C, D = (np.asarray(v, float) for v in li.abcd(p))
    trim = dict(zip(li.model.outputs, T._trim_outputs(load_vehicle("geri"), li)))
    return frame, li.model, A, B, C, D, U, trim


def _record(tmp: Path, seed: int, frame, model, A, B, C, D, U, trim) -> Path:
    from ffad_opt.identify.core.linear_simulator import discretize

    nx, n = len(A), len(U)
    Phi, G1, G2 = discretize(A, B, T.DT)
    Q = np.zeros((nx, nx))
    Q[model.states.index("alpha"), model.states.index("alpha")] = F22 ** 2
    M = expm(np.block([[-A, Q], [np.zeros((nx, nx)), A.T]]) * T.DT)      # Van Loan
    Qd = Phi @ M[:nx, nx:]
    Qd = 0.5 * (Qd + Qd.T)
    w, V = np.linalg.eigh(Qd)
    L = V * np.sqrt(np.clip(w, 0.0, None))
    rng = np.random.default_rng(seed)
    dU = np.vstack([U[1:] - U[:-1], np.zeros((1, U.shape[1]))])
    x = np.zeros(nx)
    X = np.empty((n, nx))
    for k in range(n):
        X[k] = x
        x = Phi @ x + G1 @ U[k] + G2 @ dU[k] + L @ rng.standard_normal(nx)
    Y = X @ C.T + U @ D.T
    out = frame.copy()
    for j, o in enumerate(model.outputs):
        y = Y[:, j] + rng.normal(0.0, NOISE_FRAC * float(np.sqrt(np.mean(Y[:, j] ** 2))), n) + trim[o]
        out[T.COLUMNS[o]] = y * (T.FT if o.startswith("accel") else 1.0)
    path = tmp / f"sim_{seed}.csv"
    out.to_csv(path, index=False)
    return path


def run(n_seeds: int) -> int:
    veh = load_vehicle("geri")
    start = {k: veh.params[k] for k in TRUTH}
    names = list(TRUTH) + ["F22"]
    truth = {**TRUTH, "F22": F22}
    hits = {k: [0, 0] for k in names}
    done, iters, f22 = 0, [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        setup = _setup(tmp)
        for seed in range(n_seeds):
            csv = _record(tmp, 2000 + seed, *setup)
            prob = tmp / "fit.toml"
            txt = T._problem_text(csv, start).replace('method = "oem"', 'method = "fem"').replace("tol = 1e-6",
                                                                                                 "tol = 1e-4")
            prob.write_text(txt + '\n[fem]\nF22 = { start = 0.02, free = true }\n')
            buf = io.StringIO()
            with redirect_stdout(buf):
                rc = main(["identify", "--problem", str(prob), "--json"])
            if rc != 0:
                print(f"seed {2000 + seed}: identify exit {rc}", file=sys.stderr)
                continue
            d = json.loads(buf.getvalue())
            if not d["converged"]:
                print(f"seed {2000 + seed}: not converged ({d['message']})", file=sys.stderr)
                continue
            iters.append(d["iterations"])
            est = {p["name"]: p for p in d["parameters"]}
            f22.append((est["F22"]["estimate"], est["F22"]["stderr"], est["F22"]["stderr_corrected"]))
            for k in names:
                e = est[k]
                hits[k][0] += abs(e["estimate"] - truth[k]) <= 1.96 * e["stderr"]
                hits[k][1] += abs(e["estimate"] - truth[k]) <= 1.96 * e["stderr_corrected"]
            done += 1
    if not done:
        print("no seed converged")
        return 1
    band = 1.96 * np.sqrt(0.95 * 0.05 / done)
    for k, (a, b) in hits.items():
        print(f"{k}: coverage CR {a / done:.3f}  corrected {b / done:.3f}")
    fa = np.array(f22)
    print(f"F22: truth {F22:g}, estimates mean {fa[:, 0].mean():.4g} sd {fa[:, 0].std(ddof=1) if len(fa) > 1 else 0:.2g}, "
          f"mean CR stderr {fa[:, 1].mean():.2g}, corrected {fa[:, 2].mean():.2g}")
    print(f"iterations: median {int(np.median(iters))}, max {max(iters)}")
    print(f"coverage_cr_mean: {np.mean([a for a, _ in hits.values()]) / done:.3f}  coverage_corrected_mean: "
          f"{np.mean([b for _, b in hits.values()]) / done:.3f} ({done} of {n_seeds} seeds converged; binomial band "
          f"0.95 +- {band:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(run(int(sys.argv[1]) if len(sys.argv) > 1 else 20))
