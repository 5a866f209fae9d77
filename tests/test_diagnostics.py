"""Residual diagnostics and the colour-corrected (sandwich) covariance, on synthetic series
whose statistics are known in closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from ffad_opt.errors import InputError
from ffad_opt.identify.core.diagnostics import (
    autocorrelation, bartlett_bandwidth, correction_warning, cross_correlation, ljung_box,
    residual_diagnostics, sandwich_covariance,
)


def ar1(rng, n, phi, ncol=1):
    """Unit-variance AR(1) series, started in its stationary distribution."""
    w = rng.standard_normal((n, ncol))
    e = np.empty_like(w)
    e[0] = w[0]
    c = np.sqrt(1 - phi ** 2)
    for k in range(1, n):
        e[k] = phi * e[k - 1] + c * w[k]
    return e


def fit(S, z, r):
    """Weighted least squares ``z ~ S theta`` (the Gauss-Newton optimum of a linear model)
    and its residuals, R and Cramer-Rao covariance."""
    n, ny, p = S.shape
    A = (S / np.sqrt(r)[None, :, None]).reshape(-1, p)
    th = np.linalg.lstsq(A, (z / np.sqrt(r)).reshape(-1), rcond=None)[0]
    E = z - np.einsum("kip,p->ki", S, th)
    rh = np.mean(E ** 2, axis=0)
    M = np.einsum("kip,i,kiq->pq", S, 1.0 / rh, S)
    return th, E, rh, np.linalg.inv(M)


def smooth_sensitivities(n, dt=0.02):
    t = np.arange(n) * dt
    S = np.zeros((n, 2, 4))
    S[:, 0, 0] = np.sin(t)
    S[:, 0, 1] = np.cos(0.7 * t)
    S[:, 1, 2] = np.sin(0.3 * t) + 0.5
    S[:, 1, 3] = t / t[-1]
    S[:, 0, 3] = 0.3 * np.sin(2 * t)
    return S


def test_autocorrelation_of_ar1_matches_phi_to_the_lag():
    # AR(1): r_l = phi^l; the sampling sd of r_l is ~ 1/sqrt(N) * sqrt((1+phi^2)/(1-phi^2)) ~ 0.01
    rng = np.random.default_rng(1)
    e = ar1(rng, 20000, 0.6)
    acf = autocorrelation(e, 5)[0]
    np.testing.assert_allclose(acf, 0.6 ** np.arange(1, 6), atol=0.03)


def test_lags_never_cross_segment_boundaries():
    # two constant-free segments whose ends / starts are large and equal: pooled without the
    # boundary they have zero lag-1 correlation from that pair; with it a big positive one
    a = np.array([1.0, -1.0, 1.0, -1.0, 5.0])
    b = np.array([5.0, -1.0, 1.0, -1.0, 1.0])
    e = np.concatenate([a, b])[:, None]
    d = e[:, 0] - e.mean()
    pairs = [(k, k + 1) for k in range(4)] + [(k, k + 1) for k in range(5, 9)]
    expect = sum(d[i] * d[j] for i, j in pairs) / np.sum(d * d)
    got = autocorrelation(e, 1, lengths=(5, 5))[0, 0]
    assert got == pytest.approx(expect, rel=1e-12)
    whole = autocorrelation(e, 1)[0, 0]
    assert whole - got == pytest.approx(d[4] * d[5] / np.sum(d * d), rel=1e-12)


def test_ljung_box_textbook_form_and_chi_square_calibration():
    rng = np.random.default_rng(2)
    e = rng.standard_normal((400, 1))
    acf = autocorrelation(e, 20)
    n = 400
    q_book = n * (n + 2) * sum(acf[0, l - 1] ** 2 / (n - l) for l in range(1, 21))
    assert ljung_box(acf, n)[0] == pytest.approx(q_book, rel=1e-12)
    # on white noise Q(20) ~ chi2(20): mean 20, sd sqrt(40) = 6.3; the mean over 300 series
    # has sd 0.37, so +-1.5 is a 4-sigma band; two segments of 200 use N - 2l pairs per lag
    qs = [residual_diagnostics(rng.standard_normal((400, 1)), ["e"], lengths=(200, 200)).ljung_box[0]
          for _ in range(300)]
    assert np.mean(qs) == pytest.approx(20.0, abs=1.5)
    d = residual_diagnostics(e, ["e"])
    assert d.critical == pytest.approx(stats.chi2.ppf(0.95, 20), rel=1e-12)
    assert d.critical == pytest.approx(31.41, abs=0.01)


def test_diagnostics_summary_values_and_json_form():
    rng = np.random.default_rng(3)
    n = 5000
    w = rng.standard_normal((n, 2))
    e = np.column_stack([0.5 + 2.0 * w[:, 0], 0.6 * w[:, 0] + 0.8 * w[:, 1]])
    d = residual_diagnostics(e, ["a", "b"])
    # mean 0.5 +- 2/sqrt(5000) = 0.028; rms^2 = 0.25 + 4; corr(a, b) = 0.6 (sd of estimate ~ 0.01)
    assert d.mean[0] == pytest.approx(0.5, abs=0.1)
    assert d.rms[0] == pytest.approx(np.sqrt(4.25), rel=0.03)
    assert d.cross[0, 1] == pytest.approx(0.6, abs=0.04)
    np.testing.assert_allclose(cross_correlation(e), np.corrcoef(e.T), atol=1e-12)
    assert d.bound == pytest.approx(1.96 / np.sqrt(n))
    js = d.as_dict()
    assert js["ljung_box_critical"] == pytest.approx(31.41, abs=0.01)
    assert len(js["outputs"]["a"]["autocorrelation"]) == 20
    assert js["cross_correlation"]["matrix"][0][1] == pytest.approx(d.cross[0, 1])
    text = "\n".join(d.report_lines())
    assert "Ljung-Box Q(20) critical 31.4" in text and "(a, b)" in text


def test_bad_segment_lengths_are_input_errors():
    with pytest.raises(InputError, match="sum to the 10 samples"):
        residual_diagnostics(np.zeros((10, 1)), ["e"], lengths=(4, 5))
    with pytest.raises(InputError, match="2 columns for 1 outputs"):
        residual_diagnostics(np.zeros((10, 2)), ["e"])


def test_sandwich_factor_is_one_on_white_noise():
    # white Gaussian noise, 2 outputs, 4 parameters, N = 4000: B = sum s s^T estimates M with
    # relative sd ~ sqrt(2/N) = 2 %; the factor must lie in 0.9-1.1 (the bound)
    rng = np.random.default_rng(4)
    n = 4000
    S = smooth_sensitivities(n)
    z = rng.standard_normal((n, 2)) * [0.1, 0.2]
    _, E, r, C = fit(S, z, np.array([0.01, 0.04]))
    sw = sandwich_covariance(S, E, r, C)
    assert sw.bandwidth <= 3
    assert np.all((sw.factor > 0.9) & (sw.factor < 1.1)), sw.factor
    assert correction_warning(["a", "b", "c", "d"], sw.factor) is None


def test_sandwich_factor_on_ar1_noise_matches_the_long_run_variance():
    # mean of an AR(1) series (constant sensitivity): the exact variance factor of the sample
    # mean is (1 + phi)/(1 - phi) = 19 -> standard-error factor 4.36.  The Bartlett estimate
    # with Andrews' bandwidth is biased low by O(1/L); within 15 % on average over 20 series.
    rng = np.random.default_rng(5)
    n, phi = 6000, 0.9
    f = []
    for _ in range(20):
        S = np.ones((n, 1, 1))
        _, E, r, C = fit(S, ar1(rng, n, phi), np.array([1.0]))
        f.append(sandwich_covariance(S, E, r, C).factor[0])
    assert np.mean(f) == pytest.approx(np.sqrt((1 + phi) / (1 - phi)), rel=0.15)


def test_sandwich_coverage_on_coloured_noise():
    # 95 % intervals from the corrected errors on AR(1) phi = 0.9 noise: Cramer-Rao coverage
    # collapses (~40 %), corrected coverage must stay >= 85 % (issue 7); 150 fits x 4
    # parameters, the binomial sd of a coverage of 0.9 is 0.012
    rng = np.random.default_rng(6)
    n = 3000
    S = smooth_sensitivities(n)
    hit_c, hit_cr, warned = [], [], 0
    for _ in range(150):
        z = ar1(rng, n, 0.9, 2) * [0.1, 0.2]
        th, E, r, C = fit(S, z, np.array([0.01, 0.04]))
        sw = sandwich_covariance(S, E, r, C)
        hit_c.append(np.abs(th) < 1.96 * sw.stderr)
        hit_cr.append(np.abs(th) < 1.96 * np.sqrt(np.diag(C)))
        warned += correction_warning(["a", "b", "c", "d"], sw.factor) is not None
    assert np.mean(hit_c) >= 0.85
    assert np.mean(hit_cr) < 0.6
    assert warned == 150


def test_sandwich_segments_sum_per_segment_and_cap_the_bandwidth():
    rng = np.random.default_rng(7)
    n1, n2 = 300, 500
    n = n1 + n2
    S = np.ones((n, 2, 2))
    S[:, 0, 1] = np.linspace(-1, 1, n)
    S[:, 1, 0] = np.cos(np.linspace(0, 6, n))
    E = ar1(rng, n, 0.95, 2) * [1.0, 2.0]
    r = np.array([1.0, 4.0])
    C = np.linalg.inv(np.einsum("kip,i,kiq->pq", S, 1 / r, S))
    both = sandwich_covariance(S, E, r, C, lengths=(n1, n2), bandwidth=10)
    # Morelli-Klein B written out: lag covariances pooled over the two segments, products of
    # sensitivities inside each segment only
    W = np.diag(1 / r)
    segs = (slice(0, n1), slice(n1, n))
    B = np.zeros((2, 2))
    for lag in range(0, 11):
        Ree = sum(E[s][:len(E[s]) - lag].T @ E[s][lag:] for s in segs) / n
        w = 1 - lag / 11
        for s in segs:
            Sa, Sb = S[s][:len(S[s]) - lag], S[s][lag:]
            G = sum(Sa[k].T @ W @ Ree @ W @ Sb[k] for k in range(len(Sa)))
            B += w * (G + G.T) if lag else G
    np.testing.assert_allclose(both.covariance, C @ B @ C, rtol=1e-10)
    # Andrews' rule asks for many lags at rho = 0.95; a segment of 300 caps them at 75
    assert bartlett_bandwidth(E, (n1, n2)) == n1 // 4
    assert "Bartlett window, 10 lags" in both.window


def test_sandwich_keeps_singular_directions_infinite():
    rng = np.random.default_rng(8)
    S = smooth_sensitivities(500)
    _, E, r, C = fit(S, rng.standard_normal((500, 2)), np.ones(2))
    C[3, 3] = np.inf
    sw = sandwich_covariance(S, E, r, C)
    assert np.isinf(sw.stderr[3]) and np.isnan(sw.factor[3])
    assert np.all(np.isfinite(sw.stderr[:3]))


def test_correction_warning_is_one_line_naming_the_worst():
    msg = correction_warning(["Cm_q", "CL_alpha", "x0_q"], np.array([1.2, 3.4, 1.6]))
    assert msg is not None and "\n" not in msg
    assert "2 quantities" in msg and msg.index("CL_alpha x3.40") < msg.index("x0_q x1.60")
    assert "Cm_q" not in msg


def _direct_sandwich_B(dY, E, r, L, lengths):
    """Reference: the lag-by-lag sum of the module docstring's B (pairs inside segments)."""
    n, ny, p = dY.shape
    wi = 1.0 / r
    B = np.zeros((p, p))
    for lag in range(0, L + 1):
        start = 0
        Ree = np.zeros((ny, ny))
        for m in lengths:
            if m > lag:
                Ree += E[start:start + m - lag].T @ E[start + lag:start + m]
            start += m
        A = wi[:, None] * (Ree / n) * wi[None, :]
        G = np.zeros((p, p))
        start = 0
        for m in lengths:
            for k in range(start, start + m - lag):
                G += dY[k].T @ A @ dY[k + lag]
            start += m
        w = 1.0 - lag / (L + 1.0)
        B += G if lag == 0 else w * (G + G.T)
    return B


@pytest.mark.parametrize("lengths", [(400,), (150, 250), (7, 393)])
def test_fft_sandwich_equals_the_lag_by_lag_sum(lengths):
    """The FFT form of B (matrix-valued correlation per segment) is the docstring's lag sum
    to round-off (1e-10 relative: FFT rounding on ~400-term sums), segments included: no lag
    spans a boundary; a segment shorter than L uses only the lags it has."""
    rng = np.random.default_rng(5)
    n, ny, p, L = sum(lengths), 3, 4, 12
    dY = rng.standard_normal((n, ny, p))
    E = rng.standard_normal((n, ny))
    E[1:] += 0.8 * E[:-1]   # coloured, cross-correlated residuals
    E[:, 1] += 0.5 * E[:, 0]
    r = np.mean(E ** 2, axis=0)
    M = np.einsum("kia,i,kib->ab", dY, 1.0 / r, dY)
    C = np.linalg.inv(M)
    sw = sandwich_covariance(dY, E, r, C, lengths=lengths, bandwidth=L)
    B = _direct_sandwich_B(dY, E, r, L, lengths)
    np.testing.assert_allclose(sw.covariance, C @ B @ C, rtol=1e-10, atol=1e-12 * np.abs(C @ B @ C).max())


def test_weighted_estimator_covariance_exceeds_the_cramer_rao_bound():
    """With unequal output weights the estimator is weighted least squares, not ML: its
    covariance is M_w^-1 (sum S' W R W S) M_w^-1 (W = diag(w/r)), larger than the unweighted
    Cramer-Rao M^-1 even for white residuals.  Two outputs measuring one parameter with the
    same sensitivity and noise, weights 1 and 10: var = (1 + 100)/(1 + 10)^2 / (N s^2/r) per
    the closed form, i.e. a standard error sqrt(2 * 101/121) = 1.292x the Cramer-Rao one
    (to the sampling error of R on 20000 white samples, 2 %)."""
    from ffad_opt.identify.core.diagnostics import weighted_sandwich

    rng = np.random.default_rng(3)
    n = 20000
    dY = np.ones((n, 2, 1))
    E = rng.standard_normal((n, 2)) * 0.1
    r = np.mean(E ** 2, axis=0)
    M = np.einsum("kia,i,kib->ab", dY, 1.0 / r, dY)
    C = np.linalg.inv(M)
    plain = sandwich_covariance(dY, E, r, C, bandwidth=0)
    assert plain.factor[0] == pytest.approx(1.0, rel=0.02)
    sw = weighted_sandwich(dY, E, r, np.array([1.0, 10.0]), C, bandwidth=0)
    assert sw.factor[0] == pytest.approx(math.sqrt(2 * 101 / 121), rel=0.02)
    equal = weighted_sandwich(dY, E, r, np.array([1.0, 1.0]), C, bandwidth=0)
    np.testing.assert_allclose(equal.covariance, plain.covariance, rtol=1e-12)
