"""Coverage study: do the 95 % flutter-speed intervals of ``ffad-opt envelope`` cover the truth?

Each task is one seeded campaign (:mod:`ffad_opt.campaign`: the truth vehicle with C_Q1_alpha
+15 %, zeta1 -30 %, omega1 -5 %; logs at 3000 ft, 36, 40, 43 KTAS, multisines on delta2..4,
Dryden turbulence, sensor noise, structural sensors), run through the whole campaign view
(:func:`ffad_opt.envelope.envelope`: joint identification of logs 1..k from the default vehicle,
the boundary of the identified vehicle with delta-method intervals, the classical damping and
Zimmerman-Weissenburger extrapolations).  Campaign ``i`` has seed ``first_seed + i``, so the
results do not depend on the worker count; the tasks run on Dask
(:mod:`ffad_opt.distributed`: a local cluster of ``--workers`` processes, 0 = this process, or
``--scheduler ADDRESS``).

Printed: per k, the fraction of campaigns whose interval covers the truth's BFF speed (with
its 95 % Wilson interval), the mean and sd of the prediction error, the rms of the
standardised error (prediction - truth) / stderr, the mean interval width; the same errors
for the classical predictions and the default model; with ``--time``, the time of one
campaign (simulation + joint identification of all logs + prediction) after a warm-up run.
Final line ``coverage: X`` (k = all logs; goal 0.90-0.98).

Usage: python bench/campaign_coverage.py [--campaigns 50] [--first-seed 1000] [--workers 2]
       [--turbulence 1.0] [--covariance corrected|cramer-rao] [--json OUT.json] [--time]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from ffad_opt.campaign import flight_log

FREE = ("C_Q1_alpha", "zeta1", "omega1")
CLASSICAL = ("damping_linear", "damping_quadratic", "flutter_margin")
_CACHE: dict = {}   # per worker process: truth vehicle, simulator (a bench script, not the library)


def _setup(spec_kw):
    key = json.dumps(spec_kw, sort_keys=True)
    if key not in _CACHE:
        from ffad_opt.campaign import CampaignSpec, truth_vehicle
        from ffad_opt.eom import build_model
        from ffad_opt.simulate import GustModel, Simulator
        from ffad_opt.vehicle import load_vehicle

        spec = CampaignSpec(**spec_kw)
        truth = truth_vehicle(spec)
        model = build_model(truth)
        sim = Simulator(GustModel.of(model) if spec.turbulence_sigma_fps > 0 else model, spec.rate_hz)
        _CACHE[key] = (truth, sim, load_vehicle(spec.base_vehicle))
    return _CACHE[key]


def run_campaign(seed: int, spec_kw: dict, covariance: str, outputs=None, method: str = "oem",
                 gust: str | None = None, riccati: str | None = None) -> dict:
    """One campaign through the envelope; a JSON-able summary."""
    from ffad_opt.campaign import CampaignSpec, simulate_campaign
    from ffad_opt.envelope import envelope

    truth, sim, base = _setup(spec_kw)
    spec = CampaignSpec(**{**spec_kw, "seed": int(seed)})
    t0 = time.perf_counter()
    logs = [flight_log(r) for r in simulate_campaign(spec, truth, sim)]
    t_sim = time.perf_counter() - t0
    env = envelope(logs, base, FREE, altitude_ft=spec.altitude_ft, covariance=covariance, jit="on", truth=truth,
                   names=[f"{kt:g}kt" for kt in spec.speeds_kt], identify_options={"outputs": outputs, "method": method,
                                                                    **({"gust": gust} if gust else {}),
                                                                    **({"method_options": {"riccati": riccati}}
                                                                       if riccati else {})},
                   accept_unconverged=True)   # the study records each step's convergence
    d = env.as_dict()
    t = d["truth"]["eta1"]["speed_ktas"]
    steps = []
    for s in d["steps"]:
        p = s["prediction"].get("eta1")
        row = {"k": s["k"], "converged": s["converged"]}
        if p is not None:
            lo, hi = p["speed_ktas_interval"]
            row.update(speed_ktas=p["speed_ktas"], lo=lo, hi=hi, stderr=p["speed_ktas_stderr"],
                       covers=bool(lo <= t <= hi), z=(p["speed_ktas"] - t) / p["speed_ktas_stderr"])
            other = p.get("speed_ktas_stderr_cramer_rao", p.get("speed_ktas_stderr_corrected"))
            if other:
                row["z_other"] = (p["speed_ktas"] - t) / other
            if p.get("speed_ktas_stderr_estimated"):   # the interval without the considered parameters
                row["z_estimated"] = (p["speed_ktas"] - t) / p["speed_ktas_stderr_estimated"]
        for n in CLASSICAL:
            row[n] = s["classical"][n]["speed_ktas"]
        steps.append(row)
    return {"seed": int(seed), "truth_ktas": t, "default_ktas": d["default_model"]["eta1"]["speed_ktas"],
            "steps": steps, "simulate_s": t_sim, "envelope_s": d["elapsed_s"]}


def _wilson(k: int, n: int, z: float = 1.96):
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (c - h, c + h)


def time_one_campaign(spec_kw: dict, seed: int, method: str = "oem") -> dict:
    """Wall time of one campaign (simulate all logs, identify them jointly, predict), warm."""
    from ffad_opt.campaign import CampaignSpec, simulate_campaign, truth_vehicle
    from ffad_opt.envelope import predict_flutter
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs
    from ffad_opt.vehicle import load_vehicle

    out = {}
    sims: dict = {}
    for rep in ("cold (model builds, compile cache warm)", "warm (models and simulators reused)"):
        spec = CampaignSpec(**{**spec_kw, "seed": int(seed)})
        t0 = time.perf_counter()
        if rep.startswith("cold"):
            truth = truth_vehicle(spec)
            base = load_vehicle(spec.base_vehicle)
            simulator = None
        t1 = time.perf_counter()
        res = simulate_campaign(spec, truth, simulator)
        simulator = res[0].info["simulator"]
        logs = [flight_log(r) for r in res]
        t2 = time.perf_counter()
        ident = identify_ffad_logs(logs, base, free=FREE, jit="on", simulators=sims, method=method)
        t3 = time.perf_counter()
        pts, _ = predict_flutter(base, FREE, ident.result, spec.altitude_ft)
        t4 = time.perf_counter()
        out[rep] = {"simulate_s": t2 - t1, "identify_s": t3 - t2, "predict_s": t4 - t3, "total_s": t4 - t0,
                    "bff_ktas": pts["eta1"]["speed_ktas"], "interval": pts["eta1"]["speed_ktas_interval"]}
    return out


def main(argv=None) -> int:
    from ffad_opt.campaign import CampaignSpec
    from ffad_opt.distributed import StderrProgress, dask_client, map_tasks

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaigns", type=int, default=50)
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=None, help="local Dask worker processes (default: the CPUs)")
    ap.add_argument("--scheduler", default=None, help="existing Dask scheduler address")
    d = CampaignSpec()
    ap.add_argument("--turbulence", type=float, default=d.turbulence_sigma_fps, metavar="SIGMA_W_FPS")
    ap.add_argument("--duration-s", type=float, default=d.duration_s)
    ap.add_argument("--covariance", choices=("corrected", "cramer-rao"), default="corrected")
    ap.add_argument("--outputs", default=None,
                    help="comma-separated fitted outputs (default: every model output in the logs)")
    ap.add_argument("--method", choices=("auto", "oem", "fem"), default="auto",
                    help="identification method (auto: fem with turbulence, else oem; the envelope's rule)")
    ap.add_argument("--gust", choices=("dryden", "random-walk"), default=None,
                    help="gust state of the filter-error model (default: the library's, dryden)")
    ap.add_argument("--riccati", choices=("continuous-discrete", "discrete"), default=None,
                    help="fem: the filter's gain equation (default: the FFAD logs' default, discrete)")
    ap.add_argument("--json", default=None, help="write every campaign's summary to this file")
    ap.add_argument("--time", action="store_true", help="also time one campaign (simulation + identification)")
    args = ap.parse_args(argv)
    spec_kw = {"turbulence_sigma_fps": args.turbulence, "duration_s": args.duration_s}
    outputs = tuple(o.strip() for o in args.outputs.split(",")) if args.outputs else None
    method = args.method if args.method != "auto" else ("fem" if args.turbulence > 0 else "oem")
    seeds = list(range(args.first_seed, args.first_seed + args.campaigns))
    print(f"{args.campaigns} campaigns, seeds {seeds[0]}..{seeds[-1]}; free {', '.join(FREE)}; turbulence sigma_w "
          f"{args.turbulence:g} ft/s; {args.covariance} covariance; 95 % delta-method intervals; outputs "
          f"{', '.join(outputs) if outputs else 'all in the logs'}; method {method}"
          + (f"; gust {args.gust}" if args.gust else ""))
    if args.time:
        tm = time_one_campaign(spec_kw, seeds[0], method)
        for k, v in tm.items():
            print(f"one campaign, {k}: simulate {v['simulate_s']:.2f} s + identify {v['identify_s']:.2f} s + "
                  f"predict {v['predict_s']:.2f} s = {v['total_s']:.2f} s (BFF {v['bff_ktas']:.3f} KTAS)")
    bar = StderrProgress("campaigns", unit="campaigns") if sys.stderr.isatty() else None
    t0 = time.perf_counter()
    with dask_client(workers=args.workers, scheduler=args.scheduler) as client:
        res = map_tasks(run_campaign, seeds, client=client, progress=bar, shared=(spec_kw, args.covariance, outputs, method, args.gust, args.riccati))
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    n_logs = len(res[0]["steps"])
    truth = res[0]["truth_ktas"]
    print(f"truth BFF {truth:.3f} KTAS; default model {res[0]['default_ktas']:.3f} KTAS "
          f"(error {res[0]['default_ktas'] - truth:+.3f} kt); wall {wall:.1f} s "
          f"({'scheduler ' + args.scheduler if args.scheduler else f'workers {args.workers}'})")
    print(f"{'k':>2} {'coverage':>9} {'95 % (Wilson)':>15} {'mean err kt':>11} {'sd err kt':>9} {'rms z':>6} "
          f"{'mean width kt':>13} {'max |err| kt':>12}")
    cover_all = math.nan
    for k in range(n_logs):
        rows = [r["steps"][k] for r in res if "covers" in r["steps"][k]]
        c = sum(r["covers"] for r in rows)
        err = np.array([r["speed_ktas"] - truth for r in rows])
        z = np.array([r["z"] for r in rows])
        w = np.array([r["hi"] - r["lo"] for r in rows])
        lo, hi = _wilson(c, len(rows))
        print(f"{k + 1:>2} {c / len(rows):9.3f} {f'[{lo:.2f}, {hi:.2f}]':>15} {err.mean():+11.4f} {err.std(ddof=1):9.4f} "
              f"{np.sqrt(np.mean(z * z)):6.2f} {w.mean():13.4f} {np.abs(err).max():12.4f}")
        zo = np.array([r["z_other"] for r in rows if "z_other" in r])
        if zo.size:
            other = "Cramer-Rao" if args.covariance == "corrected" else "corrected"
            print(f"   with the {other} covariance instead: coverage {np.mean(np.abs(zo) < 1.959964):.3f}, "
                  f"rms z {np.sqrt(np.mean(zo * zo)):.2f}")
        ze = np.array([r["z_estimated"] for r in rows if "z_estimated" in r])
        if ze.size:
            print(f"   estimated part only ({args.covariance}, no considered parameters): coverage "
                  f"{np.mean(np.abs(ze) < 1.959964):.3f}, rms z {np.sqrt(np.mean(ze * ze)):.2f}")
        if k == n_logs - 1:
            cover_all = c / len(rows)
    print("classical predictions from all logs (error = prediction - truth, kt; '-' when no zero crossing):")
    for n in CLASSICAL:
        e = np.array([r["steps"][-1][n] - truth for r in res if r["steps"][-1][n] is not None])
        miss = sum(r["steps"][-1][n] is None for r in res)
        print(f"  {n:<18} mean {e.mean():+.3f}  sd {e.std(ddof=1):.3f}  max |err| {np.abs(e).max():.3f}"
              f"  (no crossing: {miss})" if e.size > 1 else f"  {n:<18} n/a")
    print(f"per campaign: simulate {np.mean([r['simulate_s'] for r in res]):.2f} s, envelope (5 identifications, "
          f"7 boundaries) {np.mean([r['envelope_s'] for r in res]):.2f} s on average")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"args": vars(args), "campaigns": res}, fh, indent=1)
    print(f"coverage: {cover_all:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
