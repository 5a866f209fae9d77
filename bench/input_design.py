"""Designed vs default excitation of the third test point of a campaign (issue 17 acceptance).

For each seeded campaign (truth vehicle and logs as in ``scripts/make_campaign.py``: 36, 40 and
43 KTAS at 3000 ft, 20 s logs at 50 Hz, light Dryden turbulence, sensor noise): logs 1-2 are
flown with the default multisine (1.5 deg on delta2..4) and identified (filter error, free
C_Q1_alpha, zeta1, omega1); ``design-input`` designs log 3 at 43 KTAS from that identification
(objective flutter-speed, peak deflection 1.5 deg per surface, peak wing acceleration
``--max-accel-g``, default 1.0 g: an assumed structural limit; the default multisine flown at
1.5 deg reaches ~1.2 g there); log 3 is then flown twice with the same noise and turbulence
seed: with the designed excitation and with the default multisine scaled to the largest
amplitude that meets the same peak deflection and the same predicted peak wing acceleration.
Each is identified jointly with logs 1-2 and the 95 % delta-method interval of the BFF speed is
scored against the truth.

Prints per seed: widths (predicted and achieved, default and designed), coverage; then medians,
the coverage of both, the design time (3 surfaces; 50 Hz), and last ``width_ratio: X``, the
median of (default width / designed width) achieved.

    python bench/input_design.py --seeds 30          # the full study (~12 min; docs/input-design.md)
    python bench/input_design.py                     # default: 8 seeds (3-6 min on 2 shared cores)
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path


def campaign_seed(study_seed: int, i: int) -> int:
    from ffad_opt.campaign import log_seed

    return log_seed(study_seed, i)


def identify(logs, base, free):
    from ffad_opt.flightlog import read_log
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs

    with tempfile.TemporaryDirectory() as tmp:
        read = []
        for k, res in enumerate(logs):
            path = Path(tmp) / f"log{k}.csv"
            res.write(path)
            read.append(read_log(path))
        return identify_ffad_logs(read, base, free=tuple(free), method="fem")


def bff_interval(base, r, altitude_ft, confidence=0.95):
    from ffad_opt.eom import build_model
    from ffad_opt.flutter import FlutterSolver
    from ffad_opt.flutter.uncertainty import identified_from_result, uncertain_boundary

    ident = identified_from_result(r.result, base.name, "corrected")
    veh = base.with_params(dict(zip(ident.names, ident.estimates)), note="identified")
    solver = FlutterSolver(build_model(veh))
    res = solver.boundary([altitude_ft])
    ub = uncertain_boundary(solver, res, ident, confidence)
    bff = [(p, iv) for p, iv in zip(res.points, ub.intervals) if p.genesis_mode == "eta1"]
    p, iv = min(bff, key=lambda q: q[0].speed_fps)
    return ident, veh, p, iv.speed_ktas_interval


def run_seed(i, args, base, truth, truth_bff, simulator):
    from ffad_opt.campaign import CampaignSpec, log_seed
    from ffad_opt.design.plan import DesignSpec, design_input
    from ffad_opt.simulate import simulate
    from ffad_opt.units import KT_TO_FPS
    from ffad_opt.identify.models.aeroelastic.noise import GUST_NOISE

    cs = campaign_seed(args.study_seed, i)
    spec = CampaignSpec(seed=cs, duration_s=args.duration_s)
    kw = dict(vehicle=truth, noise=True, structural_sensors=True, turbulence_sigma_fps=spec.turbulence_sigma_fps,
              simulator=simulator)

    def fly(k, **extra):
        kt = spec.speeds_kt[k]
        m = dict(maneuver="multisine", surfaces=spec.surfaces, amplitude_deg=spec.amplitude_deg,
                 duration_s=spec.duration_s, rate_hz=spec.rate_hz, f0_hz=spec.f0_hz, f1_hz=spec.f1_hz)
        m.update(extra)
        return simulate(spec.altitude_ft, kt * KT_TO_FPS, m.pop("maneuver"), m.pop("surfaces"), m.pop("amplitude_deg"),
                        m.pop("duration_s"), m.pop("rate_hz"), seed=log_seed(cs, k), **m, **kw)

    l1, l2 = fly(0), fly(1)
    r2 = identify([l1, l2], base, args.free)
    ident2, veh2, p2, iv2 = bff_interval(base, r2, spec.altitude_ft)
    sig = r2.result.params[GUST_NOISE].value if GUST_NOISE in r2.result.params else 0.0
    ds = DesignSpec(airspeed_fps=spec.speeds_kt[2] * KT_TO_FPS, altitude_ft=spec.altitude_ft, surfaces=spec.surfaces,
                    duration_s=spec.duration_s, rate_hz=spec.rate_hz, band_hz=(spec.f0_hz, spec.f1_hz),
                    max_deflection_deg=spec.amplitude_deg, max_accel_g=args.max_accel_g, objective=args.objective)
    t0 = time.perf_counter()
    des = design_input(ds, veh2, ident2, dict(r2.result.rms), sig)
    design_s = time.perf_counter() - t0
    out = {"index": i, "seed": cs, "truth_bff_ktas": truth_bff, "design_s": design_s,
           "default_amplitude_deg": des.default_amplitude_deg,
           "predicted": {"before": des.width_before_kt, "designed": des.width_after_kt, "default": des.width_default_kt},
           "prior_width_kt": iv2[1] - iv2[0], "designed_harmonics": des.summary["designed"]["harmonics"]}
    for kind, l3 in (("default", fly(2, amplitude_deg=des.default_amplitude_deg)),
                     ("designed", fly(2, excitation=des.excitation))):
        r3 = identify([l1, l2, l3], base, args.free)
        _, _, p3, (lo, hi) = bff_interval(base, r3, spec.altitude_ft)
        out[kind] = {"bff_ktas": p3.speed_ktas, "interval": [lo, hi], "width_kt": hi - lo,
                     "covered": bool(lo <= truth_bff <= hi), "converged": bool(r3.result.converged)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--study-seed", type=int, default=17)
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--max-accel-g", type=float, default=1.0)
    ap.add_argument("--objective", default="flutter-speed")
    ap.add_argument("--free", default="C_Q1_alpha,zeta1,omega1")
    ap.add_argument("--json", default=None, help="write the per-seed records here")
    args = ap.parse_args(argv)
    args.free = tuple(args.free.split(","))

    from ffad_opt.campaign import CampaignSpec, truth_flutter, truth_vehicle
    from ffad_opt.eom import build_model
    from ffad_opt.simulate import GustModel, Simulator
    from ffad_opt.vehicle import load_vehicle

    base = load_vehicle("ffad")
    spec0 = CampaignSpec(duration_s=args.duration_s)
    truth = truth_vehicle(spec0, base)
    truth_bff = truth_flutter(truth, spec0.altitude_ft)["eta1"]["speed_ktas"]
    simulator = Simulator(GustModel.of(build_model(truth)), spec0.rate_hz)
    print(f"truth BFF {truth_bff:.3f} KTAS at {spec0.altitude_ft:g} ft; {args.seeds} campaigns, third log at "
          f"{spec0.speeds_kt[2]:g} KTAS, limits {spec0.amplitude_deg:g} deg, {args.max_accel_g:g} g peak wing accel")
    print(f"{'seed':>4} {'prior':>7} {'pred_dsg':>8} {'pred_def':>8} {'ach_dsg':>8} {'ach_def':>8} {'cov':>5} "
          f"{'A_def':>5} {'t_s':>5}")
    rows, t_all = [], time.perf_counter()
    for i in range(args.seeds):
        try:
            r = run_seed(i, args, base, truth, truth_bff, simulator)
        except Exception as exc:   # a failed campaign is reported and counted, not hidden
            print(f"{i:4d} failed: {type(exc).__name__}: {exc}")
            rows.append({"index": i, "failed": str(exc)})
            continue
        rows.append(r)
        print(f"{i:4d} {r['prior_width_kt']:7.4f} {r['predicted']['designed']:8.4f} {r['predicted']['default']:8.4f} "
              f"{r['designed']['width_kt']:8.4f} {r['default']['width_kt']:8.4f} "
              f"{int(r['designed']['covered'])}{int(r['default']['covered']):>2}   {r['default_amplitude_deg']:5.2f} "
              f"{r['design_s']:5.1f}", flush=True)
    ok = [r for r in rows if "failed" not in r]
    if not ok:
        print("no campaign completed")
        return 1
    ratios = [r["default"]["width_kt"] / r["designed"]["width_kt"] for r in ok]
    pred_ratio = [r["predicted"]["default"] / r["predicted"]["designed"] for r in ok]
    acc_dsg = [r["predicted"]["designed"] / r["designed"]["width_kt"] for r in ok]
    acc_def = [r["predicted"]["default"] / r["default"]["width_kt"] for r in ok]
    cov_dsg = sum(r["designed"]["covered"] for r in ok) / len(ok)
    cov_def = sum(r["default"]["covered"] for r in ok) / len(ok)
    prior_share = [(r["predicted"]["designed"] / r["predicted"]["before"]) ** 2 for r in ok]
    print(f"campaigns: {len(ok)} of {len(rows)} completed, {time.perf_counter() - t_all:.0f} s")
    print(f"predicted width ratio default/designed: median {statistics.median(pred_ratio):.3f}")
    print(f"predicted / achieved width: designed median {statistics.median(acc_dsg):.3f}, "
          f"default median {statistics.median(acc_def):.3f}")
    print(f"variance after the designed log / before it (prior): median {statistics.median(prior_share):.3f}")
    print(f"coverage of the 95 % BFF interval: designed {cov_dsg:.3f}, default {cov_def:.3f} (n = {len(ok)})")
    print(f"design time, 3 surfaces at 50 Hz: median {statistics.median(r['design_s'] for r in ok):.2f} s, "
          f"max {max(r['design_s'] for r in ok):.2f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float) + "\n")
    print(f"width_ratio: {statistics.median(ratios):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
