"""Acceptance bench of issue 14: are the flutter intervals honest when the aircraft has dynamics
or parameter errors the model lacks?

Campaigns as ``scripts/make_campaign.py`` makes them (:mod:`ffad_opt.campaign`: truth = the
default vehicle with C_Q1_alpha +15 %, zeta1 -30 %, omega1 -5 %; 36, 40, 43 KTAS at 3000 ft,
multisines on delta2..4, Dryden turbulence 1 ft/s, sensor noise, structural sensors), with one
more effect in the truth per case (the issue's table):

=========  ==============================================================================
true       nothing else
servo      first-order servo 0.02 s between the logged commands and the surfaces (``servo_tau_s``)
delay      every response channel 20 ms late (``output_delay_s``)
filter     20 Hz first-order anti-alias filter on every response channel (``sensor_filter_hz``)
modal      the wing accelerometers' modal deflections 10 % larger than the model's
damping    zeta2, zeta3 10 % lower than the model's (held fixed)
=========  ==============================================================================

Each campaign is predicted from all its logs like the last step of ``ffad-opt envelope``
(joint filter-error identification of C_Q1_alpha, zeta1, omega1 from the default vehicle, the
adequacy verdict, the consider covariance of the vehicle's priors, the BFF and BT points with
their 95 % intervals).  The timing cases are run twice: as they are (the element missing from
the model) and with it freed (``+servo_tau_s`` ...).  Per case: coverage of the truth's BFF and
BT speeds (both inside) by the total intervals (estimated + considered) and by the
estimated-only ones (what the interval was before issue 14), the fraction flagged inadequate,
the fraction *honest* (covered or flagged; ``hon.est``: the same with the estimated-only
intervals), the median BFF interval widths; per freed element, how often its own 95 %
interval covers its true value and how often the fit converged.  Final line ``honest_fraction: X``: over
every run of every case, the fraction covered or flagged.

Usage: python bench/model_form.py [--seeds 2] [--first-seed 1] [--cases true,servo,...] [--json OUT]
[--consider-mode update|fixed] [--freed-only]
Default (2 seeds, 9 configurations, 18 campaigns) ~15 min on the 2 shared cores once the compile
cache is warm (the first run compiles the filter libraries of the freed elements: a freed
``output_delay_s`` puts Pade states on every response channel, several minutes of C compile on
the loaded machine); ``--seeds 10`` for the study.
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
CASES = {
    "true": ({}, {}, None),
    "servo": ({"servo_tau_s": 0.02}, {}, "servo_tau_s"),
    "delay": ({"output_delay_s": 0.02}, {}, "output_delay_s"),
    "filter": ({"sensor_filter_hz": 20.0}, {}, "sensor_filter_hz"),
    "modal": ({}, {f"accel_wing_{s}_deflection{i}": 1.1 for s in ("fwd", "aft") for i in (1, 2, 3)}, None),
    "damping": ({}, {"zeta2": 0.9, "zeta3": 0.9}, None),
}


def run(case: str, seed: int, freed: bool, sims: dict, consider: bool = True, consider_mode: str = "auto") -> dict:
    from ffad_opt.campaign import CampaignSpec, simulate_campaign, truth_flutter, truth_vehicle
    from ffad_opt.envelope import predict_flutter
    from ffad_opt.identify.core.adequacy import ffad_adequacy
    from ffad_opt.envelope import considered_effect
    from ffad_opt.identify.core.consider import considered_names
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs
    from ffad_opt.vehicle import load_vehicle

    timing, factors, element = CASES[case]
    spec = CampaignSpec(seed=int(seed))
    base = load_vehicle(spec.base_vehicle)
    truth = truth_vehicle(spec)
    if factors:
        truth = truth.with_params({k: truth.params[k] * f for k, f in factors.items()}, note=f"model-form case {case}")
    if timing:
        truth = replace(truth, timing={**dict(truth.timing), **timing})
    t0 = time.perf_counter()
    sim_res = simulate_campaign(spec, truth)
    logs = [flight_log(r) for r in sim_res]
    from ffad_opt.identify.core.adequacy import stated_noise

    noise = {}
    for r in sim_res:   # the sidecars' noise.std (what sidecar_noise reads from files)
        for k, v in stated_noise(dict(r.noise_std)).items():
            noise[k] = max(noise.get(k, 0.0), v)
    free = FREE + ((element,) if freed and element else ())
    opts = {"method": "fem", "jit": "on"}
    ident = identify_ffad_logs(logs, base, free=free, simulators=sims, **opts)
    verdict = ffad_adequacy(ident, noise, base.params)
    cs = considered_effect(ident, logs, base, free, considered_names(base, free), opts, sims, consider_mode) \
        if consider else None
    pts, _ = predict_flutter(base, free, ident.result, spec.altitude_ft, consider=cs)
    tf = truth_flutter(truth, spec.altitude_ft)
    tv = tf["eta1"]["speed_ktas"]
    p = pts["eta1"]
    lo, hi = p["speed_ktas_interval"]
    elo, ehi = p.get("speed_ktas_interval_estimated", p["speed_ktas_interval"])
    bt = pts["eta2"]
    tb = tf["eta2"]["speed_ktas"]
    blo, bhi = bt["speed_ktas_interval"]
    eblo, ebhi = bt.get("speed_ktas_interval_estimated", bt["speed_ktas_interval"])
    failed = [t.name for t in verdict.tests if not t.passed]
    return {"case": case, "freed": bool(freed and element), "seed": int(seed), "truth_kt": tv,
            "prediction_kt": p["speed_ktas"], "error_kt": p["speed_ktas"] - tv,
            "bt_error_kt": bt["speed_ktas"] - tb, "bt_covered": bool(blo <= tb <= bhi),
            "bt_covered_estimated": bool(eblo <= tb <= ebhi),
            # covered: both branches (BFF and BT) inside their intervals
            "covered": bool(lo <= tv <= hi and blo <= tb <= bhi),
            "covered_estimated": bool(elo <= tv <= ehi and eblo <= tb <= ebhi),
            "bff_covered": bool(lo <= tv <= hi), "bff_covered_estimated": bool(elo <= tv <= ehi),
            "width_kt": hi - lo, "width_estimated_kt": ehi - elo,
            "z": (p["speed_ktas"] - tv) / p["speed_ktas_stderr"],
            "z_estimated": (p.get("speed_ktas_estimated", p["speed_ktas"]) - tv)
            / p.get("speed_ktas_stderr_estimated", p["speed_ktas_stderr"]), "adequate": verdict.adequate, "failed": failed,
            "advice": verdict.warning(), "converged": bool(ident.result.converged),
            "largest_considered": [c["name"] for c in p.get("variance", {}).get("largest_considered", [])[:3]],
            "seconds": time.perf_counter() - t0,
            **({f"{element}_estimate": float(ident.result[element].value),
                f"{element}_stderr": float(ident.result[element].stderr),
                f"{element}_covered": bool(abs(ident.result[element].value - timing[element])
                                           <= 1.959964 * ident.result[element].stderr)}
               if freed and element else {})}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2, help="campaigns per case (default 2; 10 for the study)")
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--json", default=None, metavar="OUT.json")
    ap.add_argument("--consider-mode", choices=("auto", "update", "fixed"), default="auto",
                    help="the considered parameters updated by the data, held fixed, or the tool's default (auto: "
                         "fixed for these filter-error campaigns)")
    ap.add_argument("--freed-only", action="store_true",
                    help="only the configurations with the element freed (the timing cases)")
    args = ap.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad or args.seeds < 1:
        print(f"model_form: error: unknown case(s) {', '.join(bad)} (valid: {', '.join(CASES)})" if bad
              else "model_form: error: --seeds must be at least 1", file=sys.stderr)
        return 2
    configs = ([] if args.freed_only else [(c, False) for c in cases]) + [(c, True) for c in cases if CASES[c][2]]
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    sims: dict = {}
    rows = []
    t0 = time.perf_counter()
    for case, freed in configs:
        for s in seeds:
            r = run(case, s, freed, sims, consider_mode=args.consider_mode)
            rows.append(r)
            print(f"  {case:<8} {'freed' if r['freed'] else '':<5} seed {s}: BFF error {r['error_kt']:+.3f} kt, "
                  f"BT error {r['bt_error_kt']:+.3f} kt, "
                  f"BFF width {r['width_kt']:.3f} (estimated {r['width_estimated_kt']:.3f}), covered "
                  f"{'yes' if r['covered'] else 'no'} (estimated {'yes' if r['covered_estimated'] else 'no'}), "
                  f"{'adequate' if r['adequate'] else 'FLAGGED ' + ','.join(r['failed'])}, {r['seconds']:.0f} s",
                  flush=True)
    print()
    print("covered: the truth's BFF and BT speeds inside their 95 % intervals (total: estimated + considered; "
          "cov.est: the estimated part only, the interval before issue 14); widths and errors: BFF, kt")
    print(f"{'case':<16} {'n':>3} {'covered':>8} {'cov.est':>8} {'flagged':>8} {'honest':>7} {'hon.est':>8} "
          f"{'med.width':>10} {'med.w.est':>10} {'mean err':>9} {'BT err':>8}")
    for case, freed in configs:
        rs = [r for r in rows if r["case"] == case and r["freed"] == freed]
        n = len(rs)
        cov = sum(r["covered"] for r in rs) / n
        cove = sum(r["covered_estimated"] for r in rs) / n
        flag = sum(not r["adequate"] for r in rs) / n
        hon = sum(r["covered"] or not r["adequate"] for r in rs) / n
        hone = sum(r["covered_estimated"] or not r["adequate"] for r in rs) / n
        name = case + (" (freed)" if freed else "")
        print(f"{name:<16} {n:>3} {cov:>8.2f} {cove:>8.2f} {flag:>8.2f} {hon:>7.2f} {hone:>8.2f} "
              f"{np.median([r['width_kt'] for r in rs]):>10.3f} {np.median([r['width_estimated_kt'] for r in rs]):>10.3f} "
              f"{np.mean([r['error_kt'] for r in rs]):>+9.3f} {np.mean([r['bt_error_kt'] for r in rs]):>+8.3f}")
    tr = [r for r in rows if r["case"] == "true"]
    if tr:
        print(f"true model: coverage {sum(r['covered'] for r in tr) / len(tr):.2f}, false alarms "
              f"{sum(not r['adequate'] for r in tr) / len(tr):.2f}, median width {np.median([r['width_kt'] for r in tr]):.3f} kt "
              f"= {np.median([r['width_kt'] for r in tr]) / np.median([r['width_estimated_kt'] for r in tr]):.1f}x the "
              "estimated-only (pre-issue-14) width")
        z = np.array([r["z"] for r in tr])
        ze = np.array([r["z_estimated"] for r in tr])
        print(f"true model: BFF error / stated stderr: rms {np.sqrt(np.mean(z ** 2)):.2f} (mean {z.mean():+.2f}; "
              f"estimated-only: rms {np.sqrt(np.mean(ze ** 2)):.2f}, mean {ze.mean():+.2f}; 1 if the stated "
              "stderr is the spread over campaigns, less if the interval is conservative)")
    fr = [r for r in rows if r["freed"]]
    if fr:
        print(f"element freed: coverage {sum(r['covered'] for r in fr) / len(fr):.2f} ({len(fr)} runs)")
        for case in dict.fromkeys(r["case"] for r in fr):
            el = CASES[case][2]
            rs = [r for r in fr if r["case"] == case]
            est = [r[el + "_estimate"] for r in rs]
            sd = f"sd over runs {np.std(est, ddof=1):.2g}, " if len(rs) > 1 else ""
            print(f"  {el}: its own 95 % interval covers {CASES[case][0][el]:g} in "
                  f"{sum(r[el + '_covered'] for r in rs)}/{len(rs)}, converged {sum(r['converged'] for r in rs)}/{len(rs)}, "
                  f"mean {np.mean(est):.4g} ({sd}median stated se {np.median([r[el + '_stderr'] for r in rs]):.2g})")
    print(f"considered parameters: {args.consider_mode}")
    print(f"elapsed_s: {time.perf_counter() - t0:.0f}")
    if args.json:
        from pathlib import Path

        Path(args.json).write_text(json.dumps(rows, indent=1))
    honest = sum(r["covered"] or not r["adequate"] for r in rows) / len(rows)
    hon_est = sum(r["covered_estimated"] or not r["adequate"] for r in rows) / len(rows)
    print(f"honest_fraction_estimated_only: {hon_est:.2f} (the intervals without the considered parameters)")
    print(f"honest_fraction: {honest:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
