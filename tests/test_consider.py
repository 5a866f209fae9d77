"""Consider covariance (issue 14, item 4): vehicle priors, the estimates' sensitivity to the
parameters held fixed, and the considered share of a flutter interval.

Oracles:
* the tangent ``D = d theta_hat / d c`` (:func:`ffad_opt.identify.core.consider.consider_sensitivity`,
  output error: the observed Hessian; and its Gauss-Newton form) against central differences of
  the estimate made again with ``c`` moved by +-0.02 prior sd (a calm 2-log output-error
  campaign, converged to 1e-9).  Tolerance 1 % of the column (measured: below 0.001 % for a
  damping and a generalized mass, 0.15 % for a wing accelerometer's modal deflection, 0.23 %
  in the Gauss-Newton form).  The earlier oracle, +-0.2 prior sd, needed 20 % for the
  deflection: the re-estimate bends that much over 0.2 sd (asserted: >= 10 %), not ``D``.
* filter error: the considered variance with ``D`` at the noise covariance expected over the
  priors (the default there) against a Monte Carlo that identifies again at every draw (all 25
  priors, 40 draws): within 10 % (the issue's); the expected noise covariance against the
  draws' re-estimated one.
* the considered variance of the flutter speed (:func:`ffad_opt.flutter.consider.consider_point`)
  against a Monte Carlo over the priors of the exactly re-solved BFF point at
  ``(theta_hat + D dc, c0 + dc)`` (4000 draws: the sample variance's relative standard error
  is sqrt(2/4000) = 2.2 %; tolerance 10 %, the issue's).  The full Monte Carlo with the
  estimate made again at every draw is ``bench/consider_mc.py`` (docs/flutter-prediction.md).
"""
from __future__ import annotations

import numpy as np
import pytest

from ffad_opt.errors import VehicleDataError
from ffad_opt.vehicle import load_vehicle

FREE = ("C_Q1_alpha", "zeta1", "omega1")
CONS = ("zeta2", "accel_wing_fwd_deflection1", "M1")


def test_ffad_priors_are_stated_and_the_as_printed_vehicle_has_none():
    v = load_vehicle("ffad")
    assert len(v.priors) == 27
    for n, sd in v.priors.items():
        src = v.prior_sources[n]
        assert sd > 0 and ("assumed" in src or "calibrate" in src), n
    # 20 % of the GVT damping, 1 % of the GVT frequency, 5 % of the FEM generalized mass
    assert v.priors["zeta2"] == pytest.approx(0.2 * 0.0206, rel=1e-3)
    assert v.priors["omega1"] == pytest.approx(0.01 * 34.6, rel=1e-3)
    assert v.priors["M2"] == pytest.approx(0.05 * 0.00772, rel=1e-3)
    assert load_vehicle("ffad-as-printed").priors == {}


@pytest.mark.parametrize("text, pattern", [
    ('[priors]\nzeta2 = { sd = -0.1, source = "assumed" }\n', "must be a positive number"),
    ('[priors]\nzeta2 = { sd = 0.001, source = "" }\n', "no source"),
    ('[priors]\nzeta2 = { sd = 0.001 }\n', r"expected \{ sd = \.\.\., source"),
    ('[priors]\nCL_bogus = { sd = 0.001, source = "assumed" }\n', "unknown parameter name"),
    ('[parameters]\nzeta2 = { value = 0.02, source = "x", prior_sd = 0.002 }\n', "prior_sd and prior_source go together"),
])
def test_bad_priors_are_one_line_errors(tmp_path, text, pattern):
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "problems"
    p = tmp_path / "v.toml"
    p.write_text(f'[vehicle]\nextends = "{root / "ffad.toml"}"\nname = "v"\n\n{text}')
    with pytest.raises(VehicleDataError, match=pattern):
        load_vehicle(p)


def test_prior_in_a_parameter_entry(tmp_path):
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "problems"
    p = tmp_path / "v.toml"
    p.write_text(f'[vehicle]\nextends = "{root / "ffad.toml"}"\nname = "v"\n\n[parameters]\n'
                 'zeta2 = { value = 0.02, unit = "-", source = "x", prior_sd = 0.003, prior_source = "assumed: test" }\n'
                 'zeta3 = { value = 0.03, unit = "-", source = "x" }\n')
    v = load_vehicle(p)
    assert v.priors["zeta2"] == 0.003 and v.prior_sources["zeta2"] == "assumed: test"
    assert "zeta3" not in v.priors      # a new value without a prior: none


@pytest.fixture(scope="module")
def ident():
    from ffad_opt.campaign import CampaignSpec, campaign_logs, truth_vehicle
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs

    spec = CampaignSpec(seed=3, speeds_kt=(36.0, 43.0), duration_s=10.0, turbulence_sigma_fps=0.0)
    logs = campaign_logs(spec, truth_vehicle(spec))
    base = load_vehicle("ffad")
    sims: dict = {}
    res = identify_ffad_logs(logs, base, free=FREE, simulators=sims, tol=1e-9, max_iter=100)
    assert res.result.converged
    return logs, base, sims, res


def test_consider_sensitivity_matches_re_estimation(ident):
    from ffad_opt.identify.core.consider import consider_sensitivity
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs

    logs, base, sims, res = ident
    cs = consider_sensitivity(res, logs, base, FREE, CONS, {}, sims)
    assert cs.linearisation == "observed"          # auto: the tangent for output error
    assert cs.free == FREE and cs.names == CONS and cs.D.shape == (3, 3)
    gn = consider_sensitivity(res, logs, base, FREE, CONS, {}, sims, linearisation="gauss-newton")
    theta = np.asarray(res.result.values[:3])
    start = dict(zip(FREE, map(float, theta)))

    def secant(c, frac):
        h = frac * base.priors[c]
        th = [np.asarray(identify_ffad_logs(logs, base.with_params({c: base.params[c] + sgn * h}), free=FREE,
                                            simulators=sims, start=start, tol=1e-9, max_iter=100).result.values[:3])
              for sgn in (1, -1)]
        return (th[0] - th[1]) / (2 * h)

    for j, c in enumerate(CONS):
        fd = secant(c, 0.02)
        err = np.linalg.norm(cs.D[:, j] - fd) / np.linalg.norm(fd)
        assert err <= 0.01, (c, cs.D[:, j], fd)
        assert np.linalg.norm(gn.D[:, j] - fd) <= 0.01 * np.linalg.norm(fd), c
    # the re-estimate bends: over +-0.2 prior sd the wing deflection's secant is 15 % off its
    # tangent (the accelerometer's noise variance is re-estimated, and a deflection error
    # dominates it on a calm log), which is why a 0.2-sd difference is no oracle for D
    j = CONS.index("accel_wing_fwd_deflection1")
    fd = secant(CONS[j], 0.2)
    assert np.linalg.norm(cs.D[:, j] - fd) >= 0.10 * np.linalg.norm(fd)


def test_filter_error_consider_variance_matches_monte_carlo_with_re_estimation():
    """The considered variance of the BFF speed with every prior of the FFAD drawn (25 considered
    parameters) against a Monte Carlo that identifies again at each draw (a 2-log 10 s turbulent
    campaign, filter error, 40 draws; control variate: the linear prediction, whose variance is
    the stated one).  Tolerance 10 % (the issue's); measured 1.009 with ``D`` at the expected
    noise covariance (the default for filter error), 0.887 with the tangent at the estimate's
    (whose linear prediction also leaves a 30 % larger remainder).  Also: the expected noise
    covariance against the mean of the re-estimated innovation variances over the draws."""
    from ffad_opt.campaign import CampaignSpec, campaign_logs, truth_vehicle
    from ffad_opt.envelope import _boundary
    from ffad_opt.flutter.sensitivity import BoundarySensitivity, ResolveProblem, resolve_points
    from ffad_opt.identify.core.consider import consider_sensitivity, considered_names
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs
    from ffad_opt.units import FPS_TO_KT

    spec = CampaignSpec(seed=3, speeds_kt=(36.0, 43.0), duration_s=10.0)
    logs = campaign_logs(spec, truth_vehicle(spec))
    base = load_vehicle("ffad")
    opts = {"method": "fem", "jit": "on"}
    sims: dict = {}
    res = identify_ffad_logs(logs, base, free=FREE, simulators=sims, **opts)
    cons = considered_names(base, FREE)
    cs = consider_sensitivity(res, logs, base, FREE, cons, opts, sims)
    tan = consider_sensitivity(res, logs, base, FREE, cons, opts, sims, linearisation="gauss-newton")
    assert cs.linearisation == "expected-noise" and len(cs.noise_factor) == 10
    theta = np.asarray(res.result.values[:3])
    solver, bres = _boundary(base.with_params(dict(zip(FREE, map(float, theta)))), 3000.0, (30.0, 120.0))
    bs = BoundarySensitivity(solver.fm, FREE + cons)
    sens = bs.all([q for q in bres.points if q.genesis_mode == "eta1"][:1])
    prob = ResolveProblem.of(bs, sens)
    g = sens[0].dspeed_fps * FPS_TO_KT
    c0 = np.array([base.params[c] for c in cons])
    rng = np.random.default_rng(7)
    start = dict(zip(FREE, map(float, theta)))
    V, DC, Rs = [], [], []
    for _ in range(40):
        dc = cs.sd * rng.standard_normal(len(cons))
        r = identify_ffad_logs(logs, base.with_params(dict(zip(cons, map(float, c0 + dc)))), free=FREE,
                               simulators=sims, start=start, **opts)
        v, _ = resolve_points(prob, np.concatenate([np.asarray(r.result.values[:3]), c0 + dc])[None, :])
        V.append(float(v[0, 0]) * FPS_TO_KT)
        DC.append(dc)
        Rs.append(np.diag(r.result.R) if np.ndim(r.result.R) == 2 else np.asarray(r.result.R))
    V, DC = np.array(V), np.array(DC)
    assert np.isfinite(V).all()

    def ratio(s):
        gc = g[3:] + g[:3] @ s.D
        var = float(np.sum((gc * s.sd) ** 2))
        L = DC @ gc
        rem = V - V.mean() - (L - L.mean())
        return (var + np.var(rem, ddof=1) + 2 * np.cov(L, rem)[0, 1]) / var, float(np.sqrt(np.mean(rem ** 2)))

    (r_cs, rem_cs), (r_tan, rem_tan) = ratio(cs), ratio(tan)
    assert abs(r_cs - 1.0) <= 0.10, (r_cs, r_tan)
    assert rem_cs < 0.9 * rem_tan, (rem_cs, rem_tan)
    r_hat = np.diag(res.result.R) if np.ndim(res.result.R) == 2 else np.asarray(res.result.R)
    mean_factor = np.mean(Rs, axis=0) / r_hat
    assert np.allclose(cs.noise_factor, mean_factor, rtol=0.10), (cs.noise_factor, mean_factor)


def test_considered_variance_matches_monte_carlo_over_the_priors(ident):
    from ffad_opt.envelope import predict_flutter
    from ffad_opt.flutter import FlutterSolver
    from ffad_opt.eom import build_model
    from ffad_opt.flutter.sensitivity import BoundarySensitivity, ResolveProblem, resolve_points
    from ffad_opt.identify.core.consider import consider_sensitivity
    from ffad_opt.units import FPS_TO_KT

    logs, base, sims, res = ident
    cs = consider_sensitivity(res, logs, base, FREE, CONS, {}, sims)
    pts, _ = predict_flutter(base, FREE, res.result, 3000.0, consider=cs)
    p = pts["eta1"]
    v = p["variance"]["speed_ktas2"]
    assert v["total"] == pytest.approx(v["estimated"] + v["considered"], rel=1e-12)
    assert p["speed_ktas_stderr"] ** 2 == pytest.approx(v["total"], rel=1e-12)
    assert p["speed_ktas_stderr_estimated"] ** 2 == pytest.approx(v["estimated"], rel=1e-12)
    top = p["variance"]["largest_considered"]
    assert [t["variance_ktas2"] for t in top] == sorted((t["variance_ktas2"] for t in top), reverse=True)
    assert sum(t["variance_ktas2"] for t in top) == pytest.approx(v["considered"], rel=1e-12)
    # Monte Carlo over the priors: the BFF point re-solved exactly at (theta_hat + D dc, c0 + dc)
    theta = np.asarray(res.result.values[:3])
    veh = base.with_params(dict(zip(FREE, map(float, theta))))
    solver = FlutterSolver(build_model(veh))
    bres = solver.boundary([3000.0], (30.0, 120.0))
    bff = [q for q in bres.points if q.genesis_mode == "eta1"][:1]
    bs = BoundarySensitivity(solver.fm, FREE + CONS)
    prob = ResolveProblem.of(bs, bs.all(bff))
    rng = np.random.default_rng(11)
    dc = cs.sd[None, :] * rng.standard_normal((4000, len(CONS)))
    c0 = np.array([base.params[c] for c in CONS])
    thetas = np.hstack([theta[None, :] + dc @ cs.D.T, c0[None, :] + dc])
    V, _ = resolve_points(prob, thetas)
    V = V[:, 0] * FPS_TO_KT
    assert np.isfinite(V).all()
    assert np.var(V, ddof=1) == pytest.approx(v["considered"], rel=0.10)


def test_identify_consider_then_flutter_boundary_identified(tmp_path, capsys):
    """``identify --consider`` writes D; ``flutter-boundary --identified`` uses it: the considered
    variance of each point is sum_j ((dV/dc_j + g_theta' D_j) sd_j)^2 with the file's D, the
    adequacy verdict of the file is on every point, and a malformed block is one line, exit 2."""
    import json

    from ffad_opt.campaign import CampaignSpec, write_campaign
    from ffad_opt.cli import main

    m = write_campaign(CampaignSpec(seed=3, speeds_kt=(36.0, 43.0), duration_s=10.0, turbulence_sigma_fps=0.0),
                       tmp_path / "c")
    logs = [str(tmp_path / "c" / x["log"]) for x in m["logs"]]
    assert main(["identify", *logs, "--free", ",".join(FREE), "--consider", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    cons = doc["consider"]
    assert len(cons["names"]) == 25 and set(cons["dtheta_dc"]) == set(FREE)
    idf = tmp_path / "id.json"
    idf.write_text(json.dumps(doc))
    assert main(["flutter-boundary", "--identified", str(idf), "--altitudes-ft", "3000", "--json",
                 "--consider-mode", "fixed"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["identified"]["considered"]["estimate_sensitivity"] == "from the ID file (identify --consider)"
    assert not any("direct effect only" in w for w in out["warnings"])
    assert out["identified"]["adequacy"] == doc["adequacy"]
    for p in out["points"]:
        assert p["adequacy"] == doc["adequacy"]
        top = p["variance"]["largest_considered"][0]
        g = sum(p["speed_ktas_sensitivity"][f] * cons["dtheta_dc"][f][top["name"]] for f in FREE)
        assert top["dspeed_ktas_total"] == pytest.approx(top["dspeed_ktas_direct"] + g, rel=1e-9, abs=1e-12)
        assert top["variance_ktas2"] == pytest.approx((top["dspeed_ktas_total"] * top["prior_sd"]) ** 2, rel=1e-9)
    doc["consider"] = [1, 2]
    idf.write_text(json.dumps(doc))
    assert main(["flutter-boundary", "--identified", str(idf), "--altitudes-ft", "3000"]) == 2
    err = capsys.readouterr().err
    assert "'consider' must be an object" in err and len(err.strip().splitlines()) == 1
