"""The considered parameters updated by the data (issue 14, item 4;
:mod:`ffad_opt.identify.core.prior_update`): the joint estimate with the priors as
pseudo-measurements, its posterior covariance and the exact split of a flutter point's variance.

Oracles:
* a linear-Gaussian problem, where the maximum a posteriori estimate and its covariance are
  closed-form: ``A = X'WX + P^-1``, ``x = A^-1 (X'WZ + P^-1 mu)``, ``cov = A^-1``.  Gauss-Newton
  on a linear model is exact after one step (tolerance 1e-9 relative: rounding of a 6x6 solve).
* an FFAD campaign (calm, output error, two 10 s logs) whose truth has the wing accelerometers'
  first-mode deflections 10 % (one prior sd) larger than the vehicle file's: the update moves
  them to within 3 posterior standard deviations of the truth (a 99.7 % band of a correct
  posterior; the posterior sd is ~3 % of the prior sd, so a no-op update would fail by ~30 sd),
  and the BFF prediction made from it lands closer to the truth's than the fixed-parameter one.
* the split of a point's variance into noise and priors sums to the interval's variance (1e-9:
  the same matrices), the per-parameter terms sum to the priors' part (1e-9).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from ffad_opt.vehicle import load_vehicle

FREE = ("C_Q1_alpha", "zeta1", "omega1")
WING1 = ("accel_wing_fwd_deflection1", "accel_wing_aft_deflection1")


def _linear_point(seed=0):
    from ffad_opt.identify.core.information import LinearisationPoint

    rng = np.random.default_rng(seed)
    n, ny, m = 200, 2, 6
    X = rng.standard_normal((n, ny, m))
    truth = rng.standard_normal(m)
    Z = np.einsum("kij,j->ki", X, truth) + 0.3 * rng.standard_normal((n, ny))
    w = np.array([1 / 0.09, 1 / 0.09])

    def sens(theta):
        return np.einsum("kij,j->ki", X, theta), X.copy()

    return LinearisationPoint(tuple(f"p{i}" for i in range(m)), np.zeros(m), Z, w, (n,), sens, "oem"), X, Z, w


def test_gauss_newton_with_priors_is_the_closed_form_posterior_of_a_linear_problem():
    from ffad_opt.identify.core.prior_update import gauss_newton_with_priors

    pt, X, Z, w = _linear_point()
    idx, sd = [3, 4, 5], np.array([0.05, 0.5, 5.0])
    fit = gauss_newton_with_priors(pt, idx, sd, colour_corrected=False)
    A = np.einsum("kij,i,kil->jl", X, w, X)
    P = np.zeros(6)
    P[idx] = 1 / sd ** 2
    A = A + np.diag(P)
    x = np.linalg.solve(A, np.einsum("kij,i,ki->j", X, w, Z))   # prior means 0 (the start)
    assert fit.converged and fit.iterations <= 2
    np.testing.assert_allclose(fit.theta, x, rtol=1e-9, atol=1e-12)
    data, prior = fit.covariances()
    np.testing.assert_allclose(data + prior, np.linalg.inv(A), rtol=1e-9, atol=1e-14)
    # a loose prior leaves the data's own standard deviation (within 1 %)
    Md = A - np.diag(P)
    assert np.sqrt(np.linalg.inv(A)[5, 5]) == pytest.approx(np.sqrt(np.linalg.inv(Md)[5, 5]), rel=0.01)
    assert np.sqrt(np.linalg.inv(A)[3, 3]) < min(sd[0], np.sqrt(np.linalg.inv(Md)[3, 3]))


@pytest.fixture(scope="module")
def wing_case():
    from ffad_opt.campaign import CampaignSpec, campaign_logs, truth_vehicle
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs

    spec = CampaignSpec(seed=3, speeds_kt=(36.0, 43.0), duration_s=10.0, turbulence_sigma_fps=0.0)
    truth = truth_vehicle(spec)
    truth = truth.with_params({c: 1.1 * truth.params[c] for c in WING1}, note="wing deflections 10 % larger")
    logs = campaign_logs(spec, truth)
    base = load_vehicle("ffad")
    sims: dict = {}
    res = identify_ffad_logs(logs, base, free=FREE, simulators=sims, tol=1e-9, max_iter=100)
    assert res.result.converged
    return spec, truth, logs, base, sims, res


def test_update_moves_a_wrong_fixed_parameter_to_the_truth(wing_case):
    from ffad_opt.identify.core.consider import considered_names
    from ffad_opt.identify.core.prior_update import update_considered

    spec, truth, logs, base, sims, res = wing_case
    cons = considered_names(base, FREE)
    pu = update_considered(res, logs, base, FREE, cons, {}, sims)
    assert pu.converged and pu.names == FREE + cons
    for c in WING1:
        j = pu.names.index(c)
        post = np.sqrt(pu.covariance["cramer-rao"][j, j])
        assert post < 0.2 * base.priors[c]
        assert abs(pu.values[j] - truth.params[c]) < 3 * post, (c, pu.values[j], truth.params[c], post)
        assert abs(pu.start[j] - truth.params[c]) > 10 * post      # the vehicle value is far off
    # the prior part is the sum of its per-parameter terms; both parts positive semi-definite
    terms = sum(np.outer(pu.prior_columns[:, j], pu.prior_columns[:, j]) / pu.sd[j] ** 2 for j in range(len(cons)))
    np.testing.assert_allclose(terms, pu.prior, rtol=1e-9, atol=1e-18)
    for C in (pu.prior, pu.data["corrected"], pu.data["cramer-rao"]):
        assert np.linalg.eigvalsh(0.5 * (C + C.T)).min() > -1e-12 * np.abs(C).max()
    # round trip through the ID-file form
    from ffad_opt.identify.core.prior_update import PriorUpdate

    back = PriorUpdate.from_dict(json.loads(json.dumps(pu.as_dict())), base.priors)
    np.testing.assert_allclose(back.prior, pu.prior, rtol=1e-12, atol=1e-30)
    np.testing.assert_allclose(back.values, pu.values, rtol=0, atol=0)


def test_prediction_from_the_update_splits_its_variance_and_beats_the_fixed_one(wing_case):
    from ffad_opt.campaign import truth_flutter
    from ffad_opt.envelope import considered_effect, predict_flutter
    from ffad_opt.identify.core.consider import considered_names

    spec, truth, logs, base, sims, res = wing_case
    cons = considered_names(base, FREE)
    pu = considered_effect(res, logs, base, FREE, cons, {}, sims, "update")
    cs = considered_effect(res, logs, base, FREE, cons, {}, sims, "fixed")
    up, _ = predict_flutter(base, FREE, res.result, spec.altitude_ft, consider=pu)
    fx, _ = predict_flutter(base, FREE, res.result, spec.altitude_ft, consider=cs)
    tv = truth_flutter(truth, spec.altitude_ft)["eta1"]["speed_ktas"]
    p = up["eta1"]
    v = p["variance"]["speed_ktas2"]
    assert v["estimated"] + v["considered"] == pytest.approx(v["total"], rel=1e-12)
    assert v["total"] == pytest.approx(p["speed_ktas_stderr"] ** 2, rel=1e-9)
    lo, hi = p["speed_ktas_interval"]
    assert lo <= tv <= hi
    assert abs(p["speed_ktas"] - tv) < abs(fx["eta1"]["speed_ktas"] - tv)
    assert sum(c["variance_ktas2"] for c in p["variance"]["largest_considered"]) <= v["considered"] * (1 + 1e-9)
    # what would narrow it (flutter.narrowing): every group known leaves at most the total, all of
    # them known the least; here (wing deflections 10 % off in the vehicle, calm) the mass and
    # inertia scales narrow most (0.0092 of 0.0100 kt), all known 0.0062 kt
    rows = {r["group"]: r["speed_ktas_stderr"] for r in p["variance"]["if_known"]}
    assert len(rows) == 7 and max(rows.values()) <= p["speed_ktas_stderr"] * (1 + 1e-12)
    assert rows["all considered parameters"] == min(rows.values()) < 0.8 * p["speed_ktas_stderr"]
    # far narrower than holding the priors fixed, never narrower than the estimates alone
    assert p["speed_ktas_stderr"] < 0.5 * fx["eta1"]["speed_ktas_stderr"]
    assert p["speed_ktas_stderr"] >= p["speed_ktas_stderr_estimated"]
    # the estimated part is the fixed-parameter prediction's own interval, at its own point
    assert p["speed_ktas_estimated"] == pytest.approx(fx["eta1"]["speed_ktas"], rel=1e-12)
    assert p["speed_ktas_interval_estimated"] == pytest.approx(fx["eta1"]["speed_ktas_interval_estimated"], rel=1e-12)


def test_identify_consider_then_flutter_boundary_uses_the_update(tmp_path, capsys):
    """``identify --consider`` writes ``prior_update``; ``flutter-boundary --identified`` predicts
    at its values with its joint covariance (the same point as a direct solve of the updated
    vehicle), splits the variance, and refuses a malformed block or other priors in one line."""
    from ffad_opt.campaign import CampaignSpec, write_campaign
    from ffad_opt.cli import main
    from ffad_opt.envelope import _boundary

    m = write_campaign(CampaignSpec(seed=3, speeds_kt=(36.0, 43.0), duration_s=10.0, turbulence_sigma_fps=0.0),
                       tmp_path / "c")
    logs = [str(tmp_path / "c" / x["log"]) for x in m["logs"]]
    assert main(["identify", *logs, "--free", ",".join(FREE), "--consider", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    pu = doc["prior_update"]
    assert pu["converged"] and list(pu["names"][:3]) == list(FREE) and len(pu["prior_sd"]) == 25
    idf = tmp_path / "id.json"
    idf.write_text(json.dumps(doc))
    assert main(["flutter-boundary", "--identified", str(idf), "--altitudes-ft", "3000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["identified"]["considered"]["mode"] == "update"
    veh = load_vehicle("ffad").with_params(pu["values"])
    _, direct = _boundary(veh, 3000.0, (30.0, 120.0))
    bff = [q for q in direct.points if q.genesis_mode == "eta1"][0]
    p = [q for q in out["points"] if q["genesis_mode"] == "eta1"][0]
    assert p["speed_ktas"] == pytest.approx(bff.speed_ktas, rel=1e-9)
    v = p["variance"]["speed_ktas2"]
    assert v["total"] == pytest.approx(p["speed_ktas_stderr"] ** 2, rel=1e-9)
    assert main(["flutter-boundary", "--identified", str(idf), "--altitudes-ft", "3000", "--json",
                 "--consider-mode", "fixed"]) == 0
    fixed = json.loads(capsys.readouterr().out)
    # the estimated part is the prediction of the estimates alone (the file without the update)
    pf = [q for q in fixed["points"] if q["genesis_mode"] == "eta1"][0]
    assert p["speed_ktas_estimated"] == pytest.approx(pf["speed_ktas"], rel=1e-12)
    assert p["speed_ktas_interval_estimated"] == pytest.approx(pf["speed_ktas_interval_estimated"], rel=1e-12)
    assert fixed["identified"]["considered"]["estimate_sensitivity"] == "from the ID file (identify --consider)"
    names = list(pu["names"])
    swapped = names[:3] + [names[4], names[3]] + names[5:]
    c0 = names[3]
    for bad, msg in (([1, 2], "'prior_update' must be an object"),
                     ({**pu, "prior_sd": {**pu["prior_sd"], "zeta2": 0.5}}, "not the sum of its data and prior"),
                     ({**pu, "names": swapped}, "followed by the considered ones"),
                     ({**pu, "names": names[:-1]}, "followed by the considered ones"),
                     ({**pu, "names": names + [names[0]]}, "repeat"),
                     ({**pu, "iterations": float("inf")}, "iterations must be"),
                     ({**pu, "converged": "false"}, "converged must be"),
                     ({**pu, "values": {**pu["values"], c0: float("nan")}}, "not a finite number"),
                     ({**pu, "start": {**pu["start"], c0: 1.5 * pu["start"][c0]}}, "prior means are not")):
        doc["prior_update"] = bad
        idf.write_text(json.dumps(doc))
        assert main(["flutter-boundary", "--identified", str(idf), "--altitudes-ft", "3000"]) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1


def test_update_responds_to_the_prior_means_as_its_covariance_says(wing_case):
    """The prior part of the covariance is the estimate's response to the prior means:
    ``d x / d mu_j = A^-1 e_j / sd_j^2`` with ``A`` the observed Hessian.  Oracle: the update made
    again with the vehicle value of M3 and of a wing deflection moved by +-0.3 prior sd (central
    differences of converged estimates); tolerance 3 % of the column (with the Gauss-Newton
    information in place of the Hessian the M3 column is 7.6 % off and the test fails: the
    reason the Hessian is used)."""
    from ffad_opt.identify.core.consider import considered_names
    from ffad_opt.identify.core.prior_update import update_considered

    spec, truth, logs, base, sims, res = wing_case
    cons = considered_names(base, FREE)
    pu = update_considered(res, logs, base, FREE, cons, {}, sims)
    assert pu.curvature == "observed"
    for c in ("M3", "accel_wing_fwd_deflection1"):
        j = cons.index(c)
        h = 0.3 * pu.sd[j]
        vals = []
        for sgn in (1, -1):
            v = base.with_params({c: base.params[c] + sgn * h})
            vals.append(update_considered(res, logs, v, FREE, cons, {}, sims).values)
        fd = (vals[0] - vals[1]) / (2 * h)
        pred = pu.prior_columns[:, j] / pu.sd[j] ** 2
        assert np.linalg.norm(fd - pred) <= 0.03 * np.linalg.norm(fd), (c, np.linalg.norm(fd - pred) / np.linalg.norm(fd))


def test_update_of_a_calm_filter_error_fit_holds_the_gust_at_its_bound(wing_case):
    """Filter error on calm logs puts the gust's process noise at its bound 0; the update holds
    it there (active set) and still moves the wrong wing deflections to the truth (3 posterior
    sd), instead of returning the vehicle values unconverged."""
    from ffad_opt.identify.core.consider import considered_names
    from ffad_opt.identify.core.prior_update import update_considered
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs

    spec, truth, logs, base, sims, _ = wing_case
    res = identify_ffad_logs(logs, base, free=FREE, simulators=sims, method="fem")
    assert res.result["F12_12"].value == pytest.approx(0.0, abs=1e-9)
    cons = considered_names(base, FREE)
    pu = update_considered(res, logs, base, FREE, cons, {"method": "fem"}, sims)
    assert pu.converged, pu.notes
    assert any("held at a bound" in n and "F12_12" in n for n in pu.notes)
    for c in WING1:
        j = pu.names.index(c)
        post = np.sqrt(pu.covariance["cramer-rao"][j, j])
        assert abs(pu.values[j] - truth.params[c]) < 3 * post and abs(pu.start[j] - truth.params[c]) > 10 * post


def test_auto_mode_updates_and_holds_the_considered_parameters_fixed_when_a_delay_is_free(wing_case):
    """``auto`` (the default) updates, for output error and for filter error (the prior part
    checked by its Monte Carlo over the prior means, docs/flutter-prediction.md "Which mode
    when"), and holds the considered parameters fixed when a delay is free (the update's joint
    problem with the delays' Pade states takes tens of minutes per step); the explicit modes
    are what they say."""
    from ffad_opt.envelope import considered_effect, resolve_consider_mode
    from ffad_opt.identify.core.consider import ConsiderSensitivity, considered_names
    from ffad_opt.identify.core.prior_update import PriorUpdate

    assert [resolve_consider_mode("auto", m) for m in ("oem", None, "fem")] == ["update"] * 3
    assert resolve_consider_mode("auto", "fem", ("zeta1", "output_delay_s")) == "fixed"
    assert resolve_consider_mode("auto", "oem", ("input_delay_delta_mid_s",)) == "fixed"
    assert resolve_consider_mode("auto", "fem", ("zeta1", "servo_tau_s", "sensor_filter_hz")) == "update"
    assert resolve_consider_mode("update", "fem", ("output_delay_s",)) == "update"
    assert resolve_consider_mode("fixed", "oem") == "fixed"
    spec, truth, logs, base, sims, res = wing_case
    cons = considered_names(base, FREE)
    assert isinstance(considered_effect(res, logs, base, FREE, cons, {}, sims), PriorUpdate)
    assert isinstance(considered_effect(res, logs, base, FREE, cons, {}, sims, "fixed"), ConsiderSensitivity)


def _overshooting_point():
    """Two residuals ``e = (2.6 - a, -1.1 - a^2/2)``: the minimum of ``|e|^2 / 2`` is at
    ``a = 1`` exactly (gradient ``(2.6 - a) + a (-1.1 - a^2/2) = 0`` there), where the
    Gauss-Newton information ``1 + a^2 = 2`` is smaller than the curvature ``2 + 1.6 = 3.6``
    (the residual term ``-e_2 d2f_2/da2 = 1.6``): Gauss-Newton's error shrinks by
    ``1 - 3.6 / 2 = -0.8`` per iteration, the rate seen on filter-error updates from vehicle
    values drawn 1-2 prior sd off."""
    from ffad_opt.identify.core.information import LinearisationPoint

    Z = np.array([[2.6], [-1.1]])

    def sens(theta):
        a = float(theta[0])
        return np.array([[a], [0.5 * a * a]]), np.array([[[1.0]], [[a]]])

    return LinearisationPoint(("a",), np.array([0.5]), Z, np.array([1.0]), (2,), sens, "oem")


def test_gauss_newton_extrapolates_a_steadily_overshooting_iteration(monkeypatch):
    """Oracle: the analytic minimum ``a = 1`` (:func:`_overshooting_point`).  With the Aitken
    extrapolation of the step series the update converges in at most 10 iterations and lands
    within 5e-4 of it (the stop rule, 1e-4 posterior sd = 4.5e-5, times the 1 / (1 - 0.8) a
    linear iteration's error exceeds its last step by); plain Gauss-Newton (the extrapolation
    switched off) needs more than 30 iterations at -0.8 per iteration."""
    from ffad_opt.identify.core import map_estimate

    fit = map_estimate.gauss_newton_with_priors(_overshooting_point(), [], [], curvature="gauss-newton",
                                                colour_corrected=False)
    assert fit.converged and fit.iterations <= 10 and abs(fit.theta[0] - 1.0) < 5e-4, (fit.iterations, fit.theta)
    monkeypatch.setattr(map_estimate, "_extrapolation", lambda u, prev: 1.0)
    plain = map_estimate.gauss_newton_with_priors(_overshooting_point(), [], [], curvature="gauss-newton",
                                                  colour_corrected=False)
    assert plain.iterations > 30 and abs(plain.theta[0] - 1.0) < 5e-4, plain.iterations


def test_filter_error_update_reidentifies_when_the_noise_cannot_be_adopted(wing_case, monkeypatch):
    """When the re-estimated innovation variances give no filter by rescaling the process noise
    (seen from vehicle values drawn 1-2 prior sd off), the update identifies the free
    parameters again at the updated vehicle values and goes on from there, and says so.  Oracle:
    the same fixed point as the usual rounds (the maximum a posteriori with the noise
    covariance concentrated does not depend on how the rounds reach it): every updated value
    within 0.05 posterior sd of the rounds' (their stop rule: noise variances settled to 0.1 %),
    where the vehicle values are up to 30 posterior sd away.  The adoption is forced to fail by
    making ``Relaxation.compensate`` keep the old noise covariance, what it does when the new
    one has no sampled filter."""
    from ffad_opt.identify.core.consider import considered_names
    from ffad_opt.identify.core.prior_update import update_considered
    from ffad_opt.identify.methods.filter_error.relaxation import Relaxation
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs

    spec, truth, logs, base, sims, _ = wing_case
    res = identify_ffad_logs(logs, base, free=FREE, simulators=sims, method="fem")
    cons = considered_names(base, FREE)
    usual = update_considered(res, logs, base, FREE, cons, {"method": "fem"}, sims)
    assert usual.converged and not any("identified again at the updated vehicle values" in n for n in usual.notes)

    def refuse(self, theta, r):
        return np.asarray(theta, float)   # R kept: "no finite filter run for the new R"

    monkeypatch.setattr(Relaxation, "compensate", refuse)
    again = update_considered(res, logs, base, FREE, cons, {"method": "fem"}, sims)
    assert again.converged, again.notes
    assert any("identified again at the updated vehicle values" in n for n in again.notes), again.notes
    post = np.sqrt(np.diag(usual.covariance["cramer-rao"]))
    z = np.abs(again.values - usual.values) / post
    assert np.max(z) < 0.05, dict(zip(usual.names, np.round(z, 3)))
    assert np.max(np.abs(usual.values - usual.start) / post) > 5.0
