"""Monte Carlo coverage of the model-free modal estimates (``ffad_opt.modal_estimation``), seeded.

Logs are simulated like the campaign's test points (``ffad_opt.campaign``: the campaign truth,
default vehicle with C_Q1_alpha +15 %, zeta1 -30 %, omega1 -5 %; 3000 ft; an orthogonal
multisine on delta2..4 of 1.5 deg, 0.2-8 Hz, ``--duration-s`` at 50 Hz; sensor noise; the
structural accelerometers; Dryden turbulence ``--turbulence`` ft/s), each with its own noise
and turbulence seed.  The known values are the truth's linear-model roots at the log's
condition (``ffad_opt.flutter.classical.branch_roots``: its trimmed ``A(V, h)``); the
estimates are labelled with the *default* vehicle's roots, as ``envelope`` does.

Printed per airspeed and mode: how often the mode is found with an interval, the mean error
and its spread in the jackknife standard errors (sd of ``(estimate - truth) / se``), and the
coverage of the 95 % intervals of frequency and damping ratio.  Final line
``coverage_eta1: X`` (the mean over airspeeds of the two eta1 coverages; goal >= 0.90).

Usage: python bench/modal_estimation.py [--logs 40] [--speeds-kt 36,43] [--turbulence 1.0]
       [--duration-s 20] [--seed 0]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from ffad_opt.campaign import CampaignSpec, truth_vehicle
    from ffad_opt.eom import build_model
    from ffad_opt.flightlog import read_log
    from ffad_opt.flutter import FlutterModel
    from ffad_opt.flutter.classical import branch_roots
    from ffad_opt.modal_estimation import BRANCHES, METHOD, modal_estimate
    from ffad_opt.simulate import GustModel, Simulator, simulate
    from ffad_opt.units import KT_TO_FPS
    from ffad_opt.vehicle import load_vehicle

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=40, help="logs per airspeed (default 40)")
    ap.add_argument("--speeds-kt", default="36,43")
    ap.add_argument("--turbulence", type=float, default=1.0, metavar="SIGMA_W_FPS")
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    speeds = [float(x) for x in args.speeds_kt.split(",")]
    base = load_vehicle("ffad")
    truth = truth_vehicle(CampaignSpec(), base)
    fm_t, fm_d = FlutterModel(build_model(truth)), FlutterModel(build_model(base))
    model = build_model(truth)
    sim = Simulator(GustModel.of(model) if args.turbulence > 0 else model, 50.0)
    print(f"method: {METHOD}")
    t0 = time.perf_counter()
    covs = []
    with tempfile.TemporaryDirectory() as d:
        for kt in speeds:
            V = kt * KT_TO_FPS
            tr = branch_roots(fm_t, 3000.0, [V], BRANCHES)
            rf = branch_roots(fm_d, 3000.0, [V], BRANCHES)
            refs = {g: rf[g][0] for g in BRANCHES}
            stats = {g: {"found": 0, "zw": [], "zz": [], "cw": 0, "cz": 0} for g in BRANCHES}
            for i in range(args.logs):
                seed = 100000 * args.seed + 1000 * int(kt) + i
                res = simulate(3000.0, V, "multisine", ("delta2", "delta3", "delta4"), 1.5, args.duration_s, 50.0,
                               vehicle=truth, f0_hz=0.2, f1_hz=8.0, noise=True, seed=seed, structural_sensors=True,
                               turbulence_sigma_fps=args.turbulence, simulator=sim)
                p = Path(d) / "log.csv"
                res.write(p)
                m = modal_estimate(read_log(p), refs)
                for g in BRANCHES:
                    x = m.modes[g]
                    if x.frequency_radps_stderr is None:
                        continue
                    lam = tr[g][0]
                    w0, z0 = abs(lam.imag), -lam.real / abs(lam)
                    s = stats[g]
                    s["found"] += 1
                    s["zw"].append((x.frequency_radps - w0) / x.frequency_radps_stderr)
                    s["zz"].append((x.damping_ratio - z0) / x.damping_ratio_stderr)
                    s["cw"] += x.frequency_radps_interval[0] <= w0 <= x.frequency_radps_interval[1]
                    s["cz"] += x.damping_ratio_interval[0] <= z0 <= x.damping_ratio_interval[1]
            for g in BRANCHES:
                lam = tr[g][0]
                s = stats[g]
                n = s["found"]
                head = (f"{kt:g} kt {g:<12} truth {abs(lam.imag):7.3f} rad/s zeta {-lam.real / abs(lam):.4f}: "
                        f"found with interval {n}/{args.logs}")
                if n == 0:
                    print(head, flush=True)
                    continue
                zw, zz = np.array(s["zw"]), np.array(s["zz"])
                print(f"{head}; frequency err/se mean {zw.mean():+.2f} sd {zw.std(ddof=1) if n > 1 else 0:.2f}, "
                      f"covered {s['cw']}/{n}; damping err/se mean {zz.mean():+.2f} sd "
                      f"{zz.std(ddof=1) if n > 1 else 0:.2f}, covered {s['cz']}/{n}  ({time.perf_counter() - t0:.0f} s)",
                      flush=True)
                if g == "eta1":
                    covs += [s["cw"] / n, s["cz"] / n]
    print(f"coverage_eta1: {np.mean(covs):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
