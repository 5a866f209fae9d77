"""Simulate the record of problems/examples/lateral-nonlinear.toml from the model the problem
file itself declares (its [model] table): RK4 per sample interval (the estimator's own
discretisation), aileron 3-2-1-1 from 1 s and a rudder doublet at 8 s, seeded Gaussian sensor
noise.  Writes the CSV and a JSON sidecar with the truth, the seed and the noise.

Usage: python scripts/make_lateral_example.py [--out problems/examples/lateral-nonlinear.csv] [--seed 1]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "examples" / "lateral-nonlinear.toml"
#: assumed truth (a small aircraft at 60 m/s; plausible values, not from a source)
TRUTH = {"Yb": -0.15, "Ydr": 0.04, "Lb": -6.0, "Lp": -2.0, "Lr": 0.8, "Lda": -12.0, "Lpp": -0.8,
         "Nb": 2.5, "Nr": -0.4, "Ndr": -2.5}
#: sensor noise standard deviations (rad, rad/s, rad/s, rad, m/s^2)
NOISE = {"beta": 0.001, "p": 0.002, "r": 0.002, "phi": 0.002, "ay": 0.05}


def simulate(seed: int = 1, dt: float = 0.02, duration_s: float = 20.0):
    """``(t, u (N, 2), z (N, 5), y (N, 5))`` of the example model at :data:`TRUTH`."""
    from ffad_opt.identify.problem_files.problem import load_problem
    from ffad_opt.identify.core.sensitivity import rk4_step

    model = load_problem(PROBLEM).model_definition.build()
    n = int(round(duration_s / dt)) + 1
    t = np.arange(n) * dt
    u = np.zeros((n, 2))
    for a, b, s in ((1.0, 1.6, 1), (1.6, 2.0, -1), (2.0, 2.2, 1), (2.2, 2.4, -1)):
        u[(t >= a) & (t < b), 0] = 0.06 * s
    u[(t >= 8.0) & (t < 9.0), 1] = 0.08
    u[(t >= 9.0) & (t < 10.0), 1] = -0.08
    p = model.param_vector(TRUTH)
    step = rk4_step(model, dt)
    X = np.zeros((n, model.nx))
    for k in range(n - 1):
        X[k + 1] = np.array(step(X[k], u[k], u[k + 1], p)).ravel()
    y = np.array(model.g.map(n)(X.T, u.T, p)).T
    sig = np.array([NOISE[o] for o in model.outputs])
    z = y + np.random.default_rng(seed).normal(0.0, sig, y.shape)
    return t, u, z, y, model


def write(out: Path, seed: int = 1) -> None:
    t, u, z, _, model = simulate(seed)
    cols = ["t", *model.inputs, *model.outputs]
    data = np.column_stack([t, u, z])
    lines = [",".join(cols)] + [",".join(f"{v:.10g}" for v in row) for row in data]
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(
        {"made_by": "scripts/make_lateral_example.py", "model": str(PROBLEM.relative_to(ROOT)), "seed": seed,
         "dt_s": 0.02, "truth": TRUTH, "noise_std": NOISE}, indent=2) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(PROBLEM.with_suffix(".csv")))
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    write(Path(a.out), a.seed)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
