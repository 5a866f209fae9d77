"""Check of the considered variance (issue 14, item 4): the first-order consider variance of the
BFF speed against a Monte Carlo over the priors with the estimate made again at every draw.

One campaign (``scripts/make_campaign.py`` defaults: seed 1, three 20 s logs at 36, 40, 43 KTAS,
3000 ft, turbulence 1 ft/s; joint filter error of C_Q1_alpha, zeta1, omega1 as ``envelope``
does).  The considered parameters are the FFAD vehicle's priors (``problems/ffad.toml``
``[priors]``) that are not free.  Predicted: ``var_c = sum_j (g_c,j sd_j)^2`` with
``g_c = dV/dc + dV/dtheta D`` (:mod:`ffad_opt.identify.core.consider`, :mod:`ffad_opt.flutter.consider`;
``D`` as ``envelope`` takes it: for filter error at the noise covariance expected over the
priors, whose per-output factors are printed beside the Monte Carlo mean of the re-estimated
ones; the tangent at the estimate's noise covariance, the former ``D``, is printed for
comparison on the same draws).
Monte Carlo: draw ``c_j`` from the priors (independent normals, seed ``--seed``), identify
again from the same logs with the vehicle at ``c_j`` (start: the nominal estimate), re-solve the
BFF point exactly (Newton, :func:`ffad_opt.flutter.sensitivity.resolve_points`) at
``(theta_hat(c_j), c_j)``; the sample variance of ``V_j`` against ``var_c``.  The ratio's
sampling error is reduced by the linear prediction ``L_j = g_c' (c_j - c0)`` as a control variate
(its variance ``var_c`` is known exactly): ``var(V) = var_c + var_s(V - L) + 2 cov_s(L, V - L)``;
both the plain and the control-variate ratios are printed with their standard errors
(bootstrap, 2000 resamples).  Final line ``considered_variance_ratio: X`` (control variate;
goal 0.9-1.1).

``--mode update`` (the tool's default, :mod:`ffad_opt.identify.core.prior_update`): the
considered parameters are estimated with the free ones, their priors as pseudo-measurements.
The part of the interval the priors make is then ``g' A^-1 P^-1 A^-1 g`` (``A`` the posterior
information, ``g`` the speed sensitivities to every updated name): the spread of the
prediction when the prior *means* (the vehicle file's values) are drawn from the priors, the
logs unchanged.  Monte Carlo: draw the vehicle values ``c_j``, identify again with the vehicle
at ``c_j``, update with priors centred at ``c_j``, re-solve the BFF point at the updated
vehicle; control variate ``L_j = g' A^-1 P^-1 (c_j - c0)`` (variance = the stated part,
exactly).  The sampling of the logs themselves (the noise part) is checked by the coverage
benches (bench/model_form.py).

``--calm``: the same campaign without turbulence, output error (``auto`` updates there).

Usage: python bench/consider_mc.py [--draws 40] [--seed 7] [--scale 1.0] [--mode update|fixed] [--calm]
(``--scale s`` draws from priors s times their size, and the stated figure is made with them:
s < 1 shows the first-order limit.)
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

FREE = ("C_Q1_alpha", "zeta1", "omega1")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=40)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--mode", choices=("update", "fixed"), default="update")
    ap.add_argument("--calm", action="store_true",
                    help="the campaign without turbulence, identified by output error (what --consider-mode auto "
                         "updates)")
    args = ap.parse_args(argv)
    if args.draws < 5 or not args.scale > 0:
        print("consider_mc: error: --draws must be at least 5 and --scale positive", file=sys.stderr)
        return 2
    from ffad_opt.campaign import CampaignSpec, campaign_logs, truth_vehicle
    from ffad_opt.flutter.sensitivity import BoundarySensitivity, ResolveProblem, resolve_points
    from ffad_opt.envelope import predict_flutter, _boundary
    from ffad_opt.identify.core.consider import consider_sensitivity, considered_names
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs
    from ffad_opt.units import FPS_TO_KT
    from ffad_opt.vehicle import load_vehicle

    t0 = time.perf_counter()
    spec = CampaignSpec(seed=1, turbulence_sigma_fps=0.0) if args.calm else CampaignSpec(seed=1)
    logs = campaign_logs(spec, truth_vehicle(spec))
    base = load_vehicle("ffad")
    opts = {"method": "oem" if args.calm else "fem", "jit": "on"}
    sims: dict = {}
    ident = identify_ffad_logs(logs, base, free=FREE, simulators=sims, **opts)
    theta = np.asarray(ident.result.values[:len(FREE)], float)
    cons = considered_names(base, FREE)
    if args.mode == "update":
        return _update_mc(args, spec, logs, base, opts, sims, ident, cons, t0)
    # the priors x scale in the vehicle the consider covariance reads (the expected noise
    # covariance depends on their size)
    pveh = dataclasses.replace(base, priors={k: v * args.scale for k, v in base.priors.items()})
    cs = consider_sensitivity(ident, logs, pveh, FREE, cons, opts, sims)
    tan = consider_sensitivity(ident, logs, pveh, FREE, cons, opts, sims, linearisation="gauss-newton")
    pts, _ = predict_flutter(base, FREE, ident.result, spec.altitude_ft, consider=cs)
    p = pts["eta1"]
    var_c = p["variance"]["speed_ktas2"]["considered"]
    # the exact re-solve over (free, considered) at the identified vehicle
    veh = base.with_params(dict(zip(FREE, map(float, theta))), note="identified")
    solver, res = _boundary(veh, spec.altitude_ft, (30.0, 120.0))
    names = FREE + cons
    bs = BoundarySensitivity(solver.fm, names)
    bff = [q for q in res.points if q.genesis_mode == "eta1"][:1]
    sens = bs.all(bff)
    prob = ResolveProblem.of(bs, sens)
    g = sens[0].dspeed_fps * FPS_TO_KT
    gc = g[len(FREE):] + g[:len(FREE)] @ cs.D
    gt = g[len(FREE):] + g[:len(FREE)] @ tan.D
    var_t = float(np.sum((gt * tan.sd) ** 2))
    c0 = np.array([base.params[c] for c in cons])
    sd = cs.sd
    rng = np.random.default_rng(args.seed)
    V, L, Lt, Rs = [], [], [], []
    start = dict(zip(FREE, map(float, theta)))
    for j in range(args.draws):
        c = c0 + sd * rng.standard_normal(len(cons))
        vj = base.with_params(dict(zip(cons, map(float, c))), note="prior draw")
        rj = identify_ffad_logs(logs, vj, free=FREE, simulators=sims, start=start, **opts)
        th = np.asarray(rj.result.values[:len(FREE)], float)
        v, _ = resolve_points(prob, np.concatenate([th, c])[None, :])
        V.append(float(v[0, 0]) * FPS_TO_KT)
        L.append(float(gc @ (c - c0)))
        Lt.append(float(gt @ (c - c0)))
        Rs.append(_variances(rj.result.R))
        print(f"  draw {j + 1:>3}: V {V[-1]:.3f} kt (linear {p['speed_ktas'] + L[-1]:.3f}), "
              f"{'converged' if rj.result.converged else 'NOT converged'}", flush=True)
    Lt = np.array(Lt)[np.isfinite(V)]
    factor_mc = np.mean(Rs, axis=0) / _variances(ident.result.R)
    V, L = np.array(V), np.array(L)
    ok = np.isfinite(V)
    V, L = V[ok], L[ok]
    dev = V - np.mean(V)

    plain, cv, boot = _variance_ratios(V, L, var_c, rng)
    _, cv_t, boot_t = _variance_ratios(V, Lt, var_t, rng)
    print()
    print(f"campaign seed 1, {len(cons)} considered parameters, priors x {args.scale:g}; BFF {p['speed_ktas']:.3f} KTAS")
    print(f"considered sd {np.sqrt(var_c):.4f} kt ({cs.linearisation}; estimated part sd "
          f"{np.sqrt(p['variance']['speed_ktas2']['estimated']):.4f} kt); largest: "
          + ", ".join(f"{c['name']} {100 * c['fraction_of_total']:.0f} %" for c in p["variance"]["largest_considered"][:3]))
    if cs.noise_factor is not None:
        print("noise variances R*/R_hat expected over the priors: " + " ".join(f"{x:.2f}" for x in cs.noise_factor)
              + "; Monte Carlo mean of the re-estimated: " + " ".join(f"{x:.2f}" for x in factor_mc))
    print(f"Monte Carlo ({len(V)} draws solved of {args.draws}, re-identified): sd {np.std(dev, ddof=1):.4f} kt, "
          f"mean shift {np.mean(V) - p['speed_ktas']:+.4f} kt; rms of (V - linear) {np.sqrt(np.mean((V - p['speed_ktas'] - L) ** 2)):.4f} kt")
    print(f"the tangent at the estimate's noise covariance (gauss-newton): sd {np.sqrt(var_t):.4f} kt, ratio (control "
          f"variate) {cv_t:.3f} +- {boot_t[:, 1].std():.3f}, rms of (V - linear) "
          f"{np.sqrt(np.mean((V - p['speed_ktas'] - Lt) ** 2)):.4f} kt")
    print(f"variance ratio MC / stated: plain {plain:.3f} +- {boot[:, 0].std():.3f}, "
          f"control variate {cv:.3f} +- {boot[:, 1].std():.3f}")
    print(f"elapsed_s: {time.perf_counter() - t0:.0f}")
    print(f"considered_variance_ratio: {cv:.3f}")
    return 0


def _variances(R) -> np.ndarray:
    """The noise variances of an estimate's ``R`` (its diagonal, or the vector itself)."""
    return np.diag(R).copy() if np.ndim(R) == 2 else np.asarray(R, float).ravel().copy()


def _variance_ratios(V, L, var, rng):
    """``(plain, control-variate, bootstrap draws)`` of the ratio of the sample variance of ``V``
    to the stated ``var``; the control variate ``L`` (the linear prediction, variance ``var``
    exactly): ``var(V) = var + var_s(V - L) + 2 cov_s(L, V - L)``; 2000 bootstrap resamples."""
    def ratios(idx):
        v, lin = V[idx], L[idx]
        plain = np.var(v, ddof=1) / var
        r = v - np.mean(v) - (lin - np.mean(lin))
        return plain, (var + np.var(r, ddof=1) + 2 * np.cov(lin, r)[0, 1]) / var

    plain, cv = ratios(np.arange(len(V)))
    return plain, cv, np.array([ratios(rng.integers(0, len(V), len(V))) for _ in range(2000)])


def _update_mc(args, spec, logs, base, opts, sims, ident, cons, t0) -> int:
    from ffad_opt.envelope import _boundary, predict_flutter
    from ffad_opt.flutter.sensitivity import BoundarySensitivity, ResolveProblem, resolve_points
    from ffad_opt.identify.core.prior_update import update_considered
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs
    from ffad_opt.units import FPS_TO_KT

    pu = update_considered(ident, logs, base, FREE, cons, opts, sims)
    pts, _ = predict_flutter(base, FREE, ident.result, spec.altitude_ft, consider=pu)
    p = pts["eta1"]
    var_p = p["variance"]["speed_ktas2"]["considered"] * args.scale ** 2
    veh = base.with_params(dict(zip(pu.names, map(float, pu.values))), note="updated")
    solver, res = _boundary(veh, spec.altitude_ft, (30.0, 120.0))
    bs = BoundarySensitivity(solver.fm, pu.names)
    bff = [q for q in res.points if q.genesis_mode == "eta1"][:1]
    sens = bs.all(bff)
    prob = ResolveProblem.of(bs, sens)
    g = sens[0].dspeed_fps * FPS_TO_KT
    gain = (g @ pu.prior_columns) / pu.sd ** 2      # dV / d(prior mean)
    c0 = np.array([base.params[c] for c in cons])
    sd = pu.sd * args.scale
    rng = np.random.default_rng(args.seed)
    from ffad_opt.errors import IdentificationError

    V, L, iters, failed = [], [], [], []
    for j in range(args.draws):
        c = c0 + sd * rng.standard_normal(len(cons))
        vj = base.with_params(dict(zip(cons, map(float, c))), note="prior draw")
        rj = identify_ffad_logs(logs, vj, free=FREE, simulators=sims,
                                start=dict(zip(FREE, map(float, ident.result.values[:len(FREE)]))), **opts)
        try:
            uj = update_considered(rj, logs, vj, FREE, cons, opts, sims)
        except IdentificationError as e:   # the tool then holds the considered parameters fixed
            failed.append(j + 1)
            print(f"  draw {j + 1:>3}: update failed ({e})", flush=True)
            continue
        if not uj.converged:   # the tool does not use it either: the step falls back to the consider covariance
            failed.append(j + 1)
            print(f"  draw {j + 1:>3}: update not converged ({'; '.join(uj.notes)}): left out", flush=True)
            continue
        v, _ = resolve_points(prob, np.asarray(uj.values, float)[None, :])
        V.append(float(v[0, 0]) * FPS_TO_KT)
        L.append(float(gain @ (c - c0)))
        iters.append(uj.iterations)
        print(f"  draw {j + 1:>3}: V {V[-1]:.4f} kt (linear {p['speed_ktas'] + L[-1]:.4f}), update "
              f"{uj.iterations} it, {'converged' if uj.converged else 'NOT converged'}"
              + "".join(f"; {n}" for n in uj.notes), flush=True)
    V, L = np.array(V), np.array(L)
    ok = np.isfinite(V)
    V, L = V[ok], L[ok]

    plain, cv, boot = _variance_ratios(V, L, var_p, rng)
    tot = p["variance"]["speed_ktas2"]
    print()
    print(f"campaign seed 1{' (calm, output error)' if args.calm else ''}, {len(cons)} considered parameters updated by the data, priors x {args.scale:g}; "
          f"BFF {p['speed_ktas']:.4f} KTAS; update {pu.iterations} iterations")
    print(f"stated sd: total {np.sqrt(tot['total']):.4f} kt = noise part {np.sqrt(tot['estimated']):.4f} (+) prior part "
          f"{np.sqrt(tot['considered']):.4f} kt; estimates alone {p['speed_ktas_stderr_estimated']:.4f} kt; largest prior "
          "terms: " + ", ".join(f"{c['name']} {100 * c['fraction_of_total']:.1f} %"
                                for c in p["variance"]["largest_considered"][:3]))
    if failed:
        print(f"update failed or not converged in {len(failed)} of {args.draws} draws ({', '.join(map(str, failed))}): "
              "left out (the tool holds the considered parameters fixed there, and says so)")
    print(f"Monte Carlo ({len(V)} draws of the vehicle values, re-identified and updated): sd {np.std(V, ddof=1):.5f} kt, "
          f"mean shift {np.mean(V) - p['speed_ktas']:+.5f} kt; rms of (V - linear) "
          f"{np.sqrt(np.mean((V - p['speed_ktas'] - L) ** 2)):.5f} kt")
    print(f"variance ratio MC / stated prior part: plain {plain:.3f} +- {boot[:, 0].std():.3f}, "
          f"control variate {cv:.3f} +- {boot[:, 1].std():.3f}")
    print(f"elapsed_s: {time.perf_counter() - t0:.0f}")
    print(f"considered_variance_ratio: {cv:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
