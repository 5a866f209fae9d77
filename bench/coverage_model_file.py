"""Monte Carlo coverage of the standard errors printed for a model written as data: the
problem file problems/examples/lateral-nonlinear.toml (a lateral model with the nonlinear
roll-damping term ``Lpp p|p|``, equations in its ``[model]`` table, no Python).

Each run simulates its record (scripts/make_lateral_example.py: the file's own model at the
assumed truth, aileron 3-2-1-1 and rudder doublet, 1001 samples at 50 Hz, white Gaussian
sensor noise, seed = base seed + run index) and estimates the 10 parameters by output error
from the file's start values (about 30 % off).  Per parameter: bias / sd, the ratio sample sd /
mean Cramer-Rao stderr, and the fraction of runs with the truth inside +-1.96 stderr (95 %).

Final line: ``min_coverage: X``, the smallest per-parameter 95 % coverage over the runs.

Usage: python bench/coverage_model_file.py [--runs N] [--seed S] [--workers W]
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("make_lateral_example", ROOT / "scripts" / "make_lateral_example.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def one_run(seed: int):
    from ffad_opt.identify.core.engine import estimate
    from ffad_opt.identify.problem_files.problem import load_problem

    s = _script()
    spec = load_problem(s.PROBLEM)
    t, u, z, _, model = s.simulate(seed)
    res = estimate(model, t, u, z, free=spec.free, start=spec.start, x0=dict(spec.x0), tol=spec.tol,
                   max_iter=spec.max_iter)
    truth = np.array([s.TRUTH[k] for k in spec.free])
    return res.converged, np.asarray(res.values[:len(truth)]), np.asarray(res.stderr[:len(truth)]), truth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    t0 = time.perf_counter()
    seeds = [a.seed + i for i in range(a.runs)]
    if a.workers > 1:
        with ProcessPoolExecutor(a.workers) as ex:
            out = list(ex.map(one_run, seeds))
    else:
        out = [one_run(s) for s in seeds]
    conv = np.array([o[0] for o in out])
    est = np.array([o[1] for o in out])[conv]
    se = np.array([o[2] for o in out])[conv]
    truth = out[0][3]
    from ffad_opt.identify.problem_files.problem import load_problem

    names = load_problem(_script().PROBLEM).free
    print(f"{a.runs} runs (seeds {a.seed}..{a.seed + a.runs - 1}), {conv.sum()} converged, "
          f"{time.perf_counter() - t0:.1f} s")
    print(f"{'parameter':10s} {'truth':>9s} {'bias/sd':>8s} {'sd/stderr':>9s} {'cover95':>8s}")
    cover = []
    for j, n in enumerate(names):
        d = est[:, j] - truth[j]
        c = float(np.mean(np.abs(d) <= 1.96 * se[:, j]))
        cover.append(c)
        print(f"{n:10s} {truth[j]:9.4g} {d.mean() / d.std(ddof=1):8.3f} {d.std(ddof=1) / se[:, j].mean():9.3f} {c:8.3f}")
    print(f"min_coverage: {min(cover):.3f}")


if __name__ == "__main__":
    main()
