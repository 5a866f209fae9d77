"""Monte Carlo coverage of the standard errors of ``--method multiple-shooting`` on an
unstable plant flown closed loop.

Each run simulates a record of the unstable aircraft (``identify/models/reference_cases.py``:
:func:`closed_loop_record`, 301 samples at 0.05 s, true root +0.69 1/s, one-sample-delay
state feedback, pilot 3-2-1-1 and doublet, white Gaussian sensor noise, seed = base seed +
run index), estimates the 5 free parameters with multiple shooting (node every 10 samples)
from the README's start values, and compares the estimate with the truth:

* per parameter: bias / sd, the ratio sample sd / mean Cramer-Rao stderr, and the fraction
  of runs with the truth inside +-1.96 stderr (95 % coverage);
* jointly: the mean of the Wald chi-square ``d' M d`` (``M`` the information matrix of the
  run) over its dof (5) and the fraction inside the 95 % Cramer-Rao ellipsoid; and the same
  for the likelihood-ratio statistic ``2 (J(truth) - J(estimate))`` (``J = N/2 sum ln r_i``).

Runs in parallel processes (``--workers``, default 2).  Final line: ``min_coverage: X``, the
smallest per-parameter 95 % coverage of the printed (Cramer-Rao) standard errors.

Usage: python bench/coverage_unstable.py [--runs N] [--seed S] [--workers W]
"""
from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

FREE = ("Zw", "Zde", "Mw", "Mq", "Mde")


def one_run(seed: int):
    from ffad_opt.identify.models.reference_cases import UNSTABLE_TRUTH, closed_loop_record, reference_model

    def unstable_aircraft_model():
        return reference_model("unstable-aircraft")

    UNSTABLE_START = dict(unstable_aircraft_model().defaults)
    from ffad_opt.identify.methods.multiple_shooting.estimate import estimate_multiple_shooting
    from ffad_opt.identify.core.oeproblem import setup

    model = unstable_aircraft_model()
    t, de, z, _ = closed_loop_record(seed=seed)
    prob = setup(model, t, de, z, FREE, x0={"w": 0.0, "q": 0.0}, fixed={"Zq": UNSTABLE_TRUTH["Zq"]})
    res = estimate_multiple_shooting(prob, UNSTABLE_START, node_interval=10, tol=1e-8)
    truth = np.array([UNSTABLE_TRUTH[k] for k in FREE])
    d = res.values - truth
    # likelihood ratio: 2 (J(truth) - J(estimate)), J = N/2 sum_i ln r_i (R concentrated out)
    e = prob.Z - prob.simulate(truth)
    lr = len(z) * (np.sum(np.log(np.mean(e * e, axis=0))) - np.sum(np.log(np.diag(res.R))))
    return res.converged, d, res.stderr, float(d @ res.information @ d), float(lr)


def main(argv=None) -> int:
    from scipy.stats import chi2

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    seeds = [args.seed + i for i in range(args.runs)]
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as ex:
            out = list(ex.map(one_run, seeds, chunksize=4))
    else:
        out = [one_run(s) for s in seeds]
    ok = np.array([o[0] for o in out])
    D = np.array([o[1] for o in out])[ok]
    SD = np.array([o[2] for o in out])[ok]
    C2 = np.array([o[3] for o in out])[ok]
    LR = np.array([o[4] for o in out])[ok]
    n = len(D)
    print(f"{args.runs} runs (seeds {args.seed}..{args.seed + args.runs - 1}), {n} converged, "
          f"{time.perf_counter() - t0:.1f} s with {args.workers} worker(s)")
    print(f"  {'parameter':<10} {'bias/sd':>8} {'sd/CR':>7} {'95% cover':>10}")
    for j, k in enumerate(FREE):
        sd = D[:, j].std(ddof=1)
        cover = np.mean(np.abs(D[:, j]) <= 1.96 * SD[:, j])
        print(f"  {k:<10} {D[:, j].mean() / sd:8.3f} {sd / SD[:, j].mean():7.3f} {cover:10.3f}")
    dof = len(FREE)
    crit = chi2.ppf(0.95, dof)
    # binomial 2-sigma band of a 95 % coverage with n runs, for reading the table
    band = 2.0 * np.sqrt(0.95 * 0.05 / max(n, 1))
    print(f"  (a 95 % coverage from {n} runs reads 0.95 +- {band:.3f})")
    print(f"  joint, Wald (d' M d, the Cramer-Rao ellipsoid): mean / dof {C2.mean() / dof:.3g}, inside the "
          f"95 % ellipsoid {np.mean(C2 <= crit):.3f}")
    print(f"  joint, likelihood ratio 2 (J(truth) - J(estimate)): mean / dof {LR.mean() / dof:.3f} "
          f"(1 +- {2 * np.sqrt(2 / (dof * n)):.3f} expected), inside the 95 % region {np.mean(LR <= crit):.3f}")
    cover = [np.mean(np.abs(D[:, j]) <= 1.96 * SD[:, j]) for j in range(dof)]
    print(f"smallest per-parameter coverage ({FREE[int(np.argmin(cover))]})")
    print(f"min_coverage: {min(cover):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
