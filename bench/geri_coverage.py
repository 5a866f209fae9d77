"""Seeded Monte Carlo coverage of the Geri identification's standard errors (vehicle-linear model
with servo, 25 ms delay and sensor filters; the real record's two commands as inputs).

For each seed: simulate a record at known parameters (tests/test_geri_identify.py TRUTH: flap
effectiveness, mode-1 stiffness coefficient, servo frequency, delay) with 5 % white output noise,
identify with output error from the vehicle file's start values, and count whether
``estimate +- 1.96 stderr`` (Cramer-Rao, and colour-corrected) covers the truth.  Prints one line
per parameter and a final line ``coverage_cr_mean: X  coverage_corrected_mean: Y (N seeds)``.
White noise: the Cramer-Rao interval is the right one (nominal 0.95; the binomial 95 % band of N
seeds is 0.95 +- 1.96 sqrt(0.95 * 0.05 / N)).  Needs ../shared/data/geri.
Usage: ``python bench/geri_coverage.py [N_SEEDS]`` (default 20).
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

import test_geri_identify as T  # noqa: E402
from ffad_opt.cli import main  # noqa: E402
from ffad_opt.vehicle import load_vehicle  # noqa: E402


def run(n_seeds: int) -> int:
    veh = load_vehicle("geri")
    start = {k: (veh.params[k] if k in veh.params else veh.timing[k]) for k in T.TRUTH}
    hits = {k: [0, 0] for k in T.TRUTH}
    done = 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for seed in range(n_seeds):
            csv = T._simulate_record(tmp, T.TRUTH, seed=1000 + seed)
            prob = tmp / "fit.toml"
            prob.write_text(T._problem_text(csv, start))
            buf = io.StringIO()
            with redirect_stdout(buf):
                rc = main(["identify", "--problem", str(prob), "--json"])
            if rc != 0:
                print(f"seed {1000 + seed}: identify exit {rc}", file=sys.stderr)
                continue
            est = {p["name"]: p for p in json.loads(buf.getvalue())["parameters"]}
            for k, v in T.TRUTH.items():
                e = est[k]
                hits[k][0] += abs(e["estimate"] - v) <= 1.96 * e["stderr"]
                hits[k][1] += abs(e["estimate"] - v) <= 1.96 * e["stderr_corrected"]
            done += 1
    band = 1.96 * np.sqrt(0.95 * 0.05 / max(done, 1))
    for k, (a, b) in hits.items():
        print(f"{k}: coverage CR {a / done:.3f}  corrected {b / done:.3f}")
    print(f"coverage_cr_mean: {np.mean([a for a, _ in hits.values()]) / done:.3f}  coverage_corrected_mean: "
          f"{np.mean([b for _, b in hits.values()]) / done:.3f} ({done} seeds; binomial band 0.95 +- {band:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(run(int(sys.argv[1]) if len(sys.argv) > 1 else 20))
