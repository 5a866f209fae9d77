"""Acceptance bench of issue 14 (whiteness): with the true model, do the filter-error innovations
pass Ljung-Box?

Campaigns as ``scripts/make_campaign.py`` makes them (:mod:`ffad_opt.campaign`: truth = the
default vehicle with C_Q1_alpha +15 %, zeta1 -30 %, omega1 -5 %; 36, 40, 43 KTAS at 3000 ft, 20 s
multisines on delta2..4, Dryden turbulence sigma_w 1 ft/s, sensor noise, structural
accelerometers).  Each campaign is identified jointly from its three logs by the filter error
(``identify_ffad_logs(..., method="fem")``, free C_Q1_alpha, zeta1, omega1, the default Dryden
gust state; ``--riccati continuous-discrete`` the book's first-order gain instead of the
exactly sampled filter's, for comparison); the innovations' Ljung-Box Q(20) of each output is compared with the chi-square
95 % point (31.4).  Per output: the fraction of campaigns passing, the median Q(20) and the
median lag-1 autocorrelation.  Final line ``ljung_box_pass_fraction: X``: the fraction of all
(campaign, output) pairs passing.

Usage: python bench/whiteness.py [--seeds 10] [--first-seed 1] [--riccati FORM] [--json OUT]
About 3-5 s per campaign on the 2 shared cores once the filter library is compiled.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np

from ffad_opt.campaign import flight_log

FREE = ("C_Q1_alpha", "zeta1", "omega1")


def run(seed: int, simulators: dict, spec=None, riccati: str | None = None) -> dict:
    """One campaign: per output Q(20), lag-1 autocorrelation, pass/fail."""
    from ffad_opt.campaign import CampaignSpec, simulate_campaign, truth_vehicle
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs
    from ffad_opt.vehicle import load_vehicle

    spec = replace(spec or CampaignSpec(), seed=int(seed))
    base = load_vehicle(spec.base_vehicle)
    sims = simulate_campaign(spec, truth_vehicle(spec, base))
    logs = [flight_log(r) for r in sims]
    mo = {"riccati": riccati} if riccati else None
    r = identify_ffad_logs(logs, base, free=FREE, method="fem", simulators=simulators, method_options=mo)
    d = r.result.diagnostics
    return {"seed": int(seed), "outputs": list(d.outputs), "q": [float(v) for v in d.ljung_box],
            "r1": [float(v) for v in d.acf[:, 0]], "critical": float(d.critical),
            "passed": [bool(q <= d.critical) for q in d.ljung_box],
            "estimates": {n: float(v) for n, v in zip(r.result.names, r.result.values) if n in FREE or n.startswith("F")}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--riccati", choices=("continuous-discrete", "discrete"),
                    help="the filter's steady-state gain (default: the FFAD logs' default, discrete)")
    ap.add_argument("--json", help="write the per-campaign results here")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        print("whiteness: error: --seeds must be >= 1", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    simulators: dict = {}
    runs = []
    for s in range(args.first_seed, args.first_seed + args.seeds):
        t = time.perf_counter()
        runs.append(run(s, simulators, riccati=args.riccati))
        r = runs[-1]
        print(f"seed {s}: Q(20) " + " ".join(f"{q:.0f}" for q in r["q"])
              + f"  passed {sum(r['passed'])}/{len(r['passed'])}  ({time.perf_counter() - t:.1f} s)", flush=True)
    outs = runs[0]["outputs"]
    Q = np.array([r["q"] for r in runs])
    R1 = np.array([r["r1"] for r in runs])
    P = np.array([r["passed"] for r in runs], dtype=float)
    print(f"\n{len(runs)} campaigns (seeds {args.first_seed}-{args.first_seed + args.seeds - 1}), "
          f"Ljung-Box Q(20) critical {runs[0]['critical']:.1f}")
    print(f"{'output':16s} {'pass':>6s} {'median Q':>9s} {'median r1':>10s}")
    for i, o in enumerate(outs):
        print(f"{o:16s} {P[:, i].mean():6.2f} {np.median(Q[:, i]):9.1f} {np.median(R1[:, i]):+10.3f}")
    print(f"{'all channels':16s} {P.mean():6.2f}")
    print(f"elapsed {time.perf_counter() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"runs": runs}, fh, indent=1)
    print(f"ljung_box_pass_fraction: {P.mean():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
