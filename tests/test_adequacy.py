"""Model adequacy verdict (``identify/core/adequacy.py``).

Oracles: the independence statistic N R^2 of a white residual on a coloured input is
chi-square(2L + 1) (its mean over seeded draws); a residual made of the input 3 samples late
is flagged at lag +3 with the delay advice; physically impossible estimates are named; an
FFAD output-error fit of a calm simulated log is adequate, and the same log with its
response columns shifted by one sample (20 ms late, a delay the model lacks) is not.
"""
from __future__ import annotations

import types

import numpy as np
import pytest

from ffad_opt.identify.core.adequacy import (CROSS_LAGS, Adequacy, AdequacyTest, adequacy, input_cross_correlation,
                                        stated_noise)
from ffad_opt.identify.core.diagnostics import residual_diagnostics


def _coloured(rng, n):
    from scipy.signal import lfilter

    return lfilter([1.0], [1.0, -0.9], rng.standard_normal(n))


def test_independence_statistic_is_chi_square_for_a_white_residual():
    """Mean of N R^2 over 300 draws (N = 1500, two segments): 2L + 1 = 21 within 3 standard
    errors of the mean (sd of chi-square(21) is sqrt(42); 3 sqrt(42/300) = 1.1)."""
    rng = np.random.default_rng(5)
    qs = []
    for _ in range(300):
        u = _coloured(rng, 1500)[:, None]
        e = rng.standard_normal((1500, 1))
        Q, r, moving = input_cross_correlation(e, u, (700, 800))
        qs.append(Q[0, 0])
    assert moving.tolist() == [True]
    assert np.mean(qs) == pytest.approx(2 * CROSS_LAGS + 1, abs=1.1)


def _result(E, outputs, **kw):
    E = np.asarray(E, float)
    base = dict(residuals=E, lengths=(len(E),), outputs=tuple(outputs),
                diagnostics=residual_diagnostics(E, outputs), rms=dict(zip(outputs, np.sqrt(np.mean(E**2, axis=0)))),
                method="oem", params={}, model_params={}, converged=True, message="ok")
    base.update(kw)
    return types.SimpleNamespace(**base)


def test_a_residual_that_lags_the_input_is_flagged_with_the_delay_advice():
    rng = np.random.default_rng(1)
    n = 2000
    u = _coloured(rng, n)
    e = 0.2 * np.roll(u, 3) + rng.standard_normal(n)   # e(k) contains u(k - 3)
    e[:3] = rng.standard_normal(3)
    res = _result(np.column_stack([e, rng.standard_normal(n)]), ("q", "az"))
    a = adequacy(res, u[:, None], ("delta3",))
    t = a.tests[0]
    assert t.name == "input_cross_correlation" and not t.passed and not a.adequate
    assert "at lag +3 samples" in t.detail and "q vs delta3" in t.detail
    assert "input_delay_s" in t.advice and "servo_tau_s" in t.advice
    assert a.warning().startswith("model inadequate: input_cross_correlation")
    # the same without the lagged input: passes (statistic below its Bonferroni point)
    ok = adequacy(_result(rng.standard_normal((n, 2)), ("q", "az")), u[:, None], ("delta3",))
    assert ok.adequate and ok.warning() is None and ok.tests[0].statistic < 1.0


def test_physical_estimates_and_convergence():
    p = {n: types.SimpleNamespace(value=v) for n, v in (("zeta1", -0.002), ("omega1", 40.0), ("servo_tau_s", -0.01))}
    res = _result(np.random.default_rng(0).standard_normal((500, 1)), ("q",), params=p, converged=False,
                  model_params={"omega1": 120.0, "omega2": 104.0, "omega3": 146.0}, message="max_iter")
    a = adequacy(res)
    phys = {t.name: t for t in a.tests}["physical_estimates"]
    assert phys.statistic == 3.0 and not phys.passed
    assert "zeta1 = -0.002 < 0 (negative structural damping)" in phys.detail
    assert "servo_tau_s = -0.01 s < 0" in phys.detail
    assert "out of order: omega2 104 < omega1 120 < omega3 146" in phys.detail
    conv = {t.name: t for t in a.tests}["convergence"]
    assert not conv.passed and "not converged" in conv.advice
    assert set(a.as_dict()) == {"adequate", "tests"} and a.as_dict()["adequate"] is False


def test_rms_against_stated_noise_and_the_sidecar_units():
    noise = stated_noise({"alpha_deg": 0.2, "q_degps": 0.3, "nz_g": 0.02, "accel_cb_fwd_fps2": 0.644})
    assert noise["alpha"] == pytest.approx(np.radians(0.2), rel=1e-12)
    assert noise["q"] == pytest.approx(np.radians(0.3), rel=1e-12)
    assert noise["az"] == pytest.approx(0.02 * 32.174049, rel=1e-6)
    assert noise["accel_cb_fwd"] == 0.644
    rng = np.random.default_rng(2)
    E = np.column_stack([np.radians(0.2) * rng.standard_normal(3000), 4 * np.radians(0.3) * rng.standard_normal(3000)])
    a = adequacy(_result(E, ("alpha", "q")), noise=noise)
    t = {t.name: t for t in a.tests}["residual_rms"]
    assert t.statistic == pytest.approx(4.0, rel=0.05) and not t.passed and "on q" in t.advice
    # filter error allows 3x (its innovations carry the gust's unpredictable response)
    t = {t.name: t for t in adequacy(_result(E, ("alpha", "q"), method="fem"), noise=noise).tests}["innovation_rms"]
    assert t.threshold == 3.0 and not t.passed


def test_verdict_dataclasses():
    a = Adequacy((AdequacyTest("x", 1.0, 2.0, True), AdequacyTest("y", 3.0, 2.0, False, "why", "what")))
    assert not a.adequate
    assert a.warning() == "model inadequate: y (what): why"


@pytest.fixture(scope="module")
def calm_log():
    from ffad_opt.simulate import simulate

    return simulate(3000, 60, "multisine", ("delta2", "delta3", "delta4"), 1.5, 10.0, 50.0, noise=True, seed=7)


def _flight_log(res, shift=0):
    from ffad_opt.flightlog import FlightLog, parse_column

    ch = {}
    for col, vals in res.log.items():
        if col == "time_s":
            continue
        name, _, f = parse_column(col)
        v = np.asarray(vals, float) * f
        if shift and not name.startswith("delta") and name != "thrust":
            v = np.concatenate([np.full(shift, v[0]), v[:-shift]])
        ch[name] = v
    return FlightLog(res.log["time_s"], ch, metadata=dict(res.metadata))


@pytest.mark.parametrize("shift", [0, 1])
def test_ffad_fit_of_a_late_response_is_inadequate(calm_log, shift):
    """Truth = the fitted model (default vehicle): adequate; the responses 20 ms late: the
    cross-correlation test fails at a positive lag and names the timing elements."""
    from ffad_opt.identify.models.aeroelastic.family import identify_log
    from ffad_opt.vehicle import load_vehicle

    veh = load_vehicle("ffad")
    ident = identify_log(_flight_log(calm_log, shift), veh, ("CL_alpha", "Cm_alpha", "Cm_q", "Cm_delta3"))
    names = ident.problem.model.inputs
    surf = [j for j, n in enumerate(names) if n.startswith("delta")]
    a = adequacy(ident.result, ident.data.U[:, surf], [names[j] for j in surf],
                 stated_noise(calm_log.provenance()["noise"]["std"]), reference=veh.params)
    cc = a.tests[0]
    if shift == 0:
        assert a.adequate, a.warning()
    else:
        assert not a.adequate and not cc.passed, a.as_dict()
        assert "residuals lag the inputs" in cc.advice
