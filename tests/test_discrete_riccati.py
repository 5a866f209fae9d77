"""The exactly sampled steady-state filter of the filter error (``riccati = "discrete"``,
``identify/methods/filter_error/discrete_riccati.py``).

Oracles: scipy's discrete algebraic Riccati solver (the innovation variances of its solution
give back its measurement noise and covariance); Kalman's theorem (the optimal gain's
innovations are white and have the predicted variance) on a seeded simulation of a sampled
linear system with a mode as fast against the sample rate as the FFAD's third elastic mode;
the book's first-order equation as the small-step limit; central differences for the
derivatives; the filter-error problem's sensitivities against central differences of its runs.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from ffad_opt.errors import IdentificationError, InputError
from ffad_opt.identify.methods.filter_error.discrete_riccati import (NoDiscreteGainError, discrete_gain,
                                                                     discrete_gain_derivatives, van_loan)
from ffad_opt.identify.methods.filter_error.riccati import steady_state_gain


def _random_system(seed=0, n=5, ny=3):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A = 20.0 * (A - (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(n))
    C = rng.standard_normal((ny, n))
    Q = np.diag(rng.random(n))
    Rv = np.diag(0.1 * rng.random(ny))
    return A, C, Q, Rv


def _gust_oscillator(omega, zeta=0.02, T=25.0, sigma=1.0):
    """A mode ``omega`` (rad/s) driven by a first-order gust (time constant ``T`` s, rms
    ``sigma``); outputs: the acceleration (with the gust's feed-through) and the displacement."""
    A = np.array([[-1.0 / T, 0.0, 0.0], [0.0, 0.0, 1.0], [0.01 * omega**2, -omega**2, -2 * zeta * omega]])
    Q = np.diag([2 * sigma**2 / T, 0.0, 0.0])
    C = np.array([A[2], [0.0, 1.0, 0.0]])
    return A, C, Q, np.diag([0.4, 1e-6])


def test_gives_back_the_kalman_filter_of_its_innovation_variances():
    A, C, Q, Rv = _random_system()
    dt = 0.02
    Phi, Qd, _, _ = van_loan(A, Q, dt)
    np.testing.assert_allclose(Phi, sla.expm(A * dt), rtol=1e-12, atol=1e-14)
    P = sla.solve_discrete_are(Phi.T, C.T, Qd, Rv)
    S = C @ P @ C.T + Rv
    g = discrete_gain(A, C, Q, np.diag(S), dt)
    # rounding-level agreement: the same equation solved two ways
    np.testing.assert_allclose(g.rv, np.diag(Rv), rtol=1e-9)
    np.testing.assert_allclose(g.P, P, rtol=1e-9, atol=1e-12 * np.max(np.abs(P)))
    np.testing.assert_allclose(g.K, P @ C.T @ np.linalg.inv(S), rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(np.linalg.eigvals(g.Acl))) < 1.0


def _innovations(Phi, Qd, C, Rv, K, n=20000, seed=1):
    rng = np.random.default_rng(seed)
    w, V = np.linalg.eigh(Qd)
    Lq = V * np.sqrt(np.clip(w, 0.0, None))
    x = np.linalg.cholesky(sla.solve_discrete_lyapunov(Phi, Qd) + 1e-20 * np.eye(len(Phi))) @ rng.standard_normal(len(Phi))
    Z = np.empty((n, len(C)))
    for k in range(n):
        Z[k] = C @ x + np.sqrt(np.diag(Rv)) * rng.standard_normal(len(C))
        x = Phi @ x + Lq @ rng.standard_normal(len(Phi))
    xh = np.zeros(len(Phi))
    E = np.empty_like(Z)
    for k in range(n):                       # x^ = x~ + K nu, x~_(k+1) = Phi x^ (the recursion)
        E[k] = Z[k] - C @ xh
        xh = Phi @ (xh + K @ E[k])
    E = E[100:]
    r1 = np.array([np.sum(E[1:, i] * E[:-1, i]) / np.sum(E[:, i] ** 2) for i in range(E.shape[1])])
    return r1, np.mean(E**2, axis=0), len(E)


def test_a_fast_mode_white_with_the_sampled_gain_coloured_with_the_books():
    """omega dt = 2.9 (146 rad/s at 50 Hz, the FFAD's third elastic mode): the sampled filter's
    innovations are white (|r1| within 3/sqrt(N), 0.021) with the predicted variance (within 4 %:
    the variance of a 20 000-sample variance estimate is ~1 %); the book's first-order gain for
    the same innovation variances over-corrects, its acceleration innovations have r1 = +0.08."""
    A, C, Q, Rv = _gust_oscillator(146.0)
    dt = 0.02
    Phi, Qd, _, _ = van_loan(A, Q, dt)
    P = sla.solve_discrete_are(Phi.T, C.T, Qd, Rv)
    r = np.diag(C @ P @ C.T + Rv)
    g = discrete_gain(A, C, Q, r, dt)
    r1, var, n = _innovations(Phi, Qd, C, Rv, g.K)
    assert np.all(np.abs(r1) < 3.0 / np.sqrt(n)), r1
    np.testing.assert_allclose(var, r, rtol=0.04)
    book = steady_state_gain(A, C, Q, np.diag(r), dt)
    r1b, varb, _ = _innovations(Phi, Qd, C, Rv, book.K)
    assert r1b[0] > 0.05 and varb[0] > 1.1 * r[0], (r1b, varb / r)


def test_slow_modes_the_books_equation_is_the_small_step_limit():
    """A 5 rad/s mode: the two gains differ by O(omega dt) (measured 6e-4 at 50 Hz, 1.8e-4 at
    500 Hz), so for slow aircraft dynamics the book's equation stays a good approximation."""
    diffs = []
    for dt in (0.02, 0.002):
        A, C, Q, Rv = _gust_oscillator(5.0)
        Phi, Qd, _, _ = van_loan(A, Q, dt)
        P = sla.solve_discrete_are(Phi.T, C.T, Qd, Rv)
        r = np.diag(C @ P @ C.T + Rv)
        Kd = discrete_gain(A, C, Q, r, dt).K
        Kc = steady_state_gain(A, C, Q, np.diag(r), dt).K
        diffs.append(np.max(np.abs(Kd - Kc)) / np.max(np.abs(Kd)))
    assert diffs[0] < 2e-3 and diffs[1] < 0.5 * diffs[0], diffs


def test_derivatives_match_central_differences():
    A, C, Q, Rv = _random_system(seed=2)
    dt = 0.02
    Phi, Qd, _, _ = van_loan(A, Q, dt)
    P = sla.solve_discrete_are(Phi.T, C.T, Qd, Rv)
    r = np.diag(C @ P @ C.T + Rv)
    rng = np.random.default_rng(3)
    m = 4
    dA, dC = rng.standard_normal((m,) + A.shape), rng.standard_normal((m,) + C.shape)
    dQ = np.zeros((m,) + Q.shape)
    dQ[1] = np.diag(rng.random(len(Q)))
    dA[2] = 0.0                                   # a direction through C only
    g = discrete_gain(A, C, Q, r, dt)
    D = discrete_gain_derivatives(g, C, dA, dC, dQ, dt)
    h = 1e-6
    for j in range(m):
        kp = discrete_gain(A + h * dA[j], C + h * dC[j], Q + h * dQ[j], r, dt).K
        km = discrete_gain(A - h * dA[j], C - h * dC[j], Q - h * dQ[j], r, dt).K
        fd = (kp - km) / (2 * h)
        # central differences: h^2 truncation and rounding/h, ~1e-9 relative here
        assert np.max(np.abs(D[j] - fd)) < 1e-6 * np.max(np.abs(fd)), j


def test_innovation_variances_below_the_process_noise_have_no_filter():
    A, C, Q, Rv = _random_system()
    dt = 0.02
    Phi, Qd, _, _ = van_loan(A, Q, dt)
    P = sla.solve_discrete_are(Phi.T, C.T, Qd, Rv)
    r = 0.5 * np.diag(C @ P @ C.T)            # less than the state uncertainty alone explains
    with pytest.raises(NoDiscreteGainError, match="below what the process noise"):
        discrete_gain(A, C, Q, r, dt)
    assert issubclass(NoDiscreteGainError, IdentificationError)


def test_fem_riccati_option_is_checked():
    from ffad_opt.identify.methods.filter_error.estimate import _parse_options
    from ffad_opt.identify.methods.filter_error.setup import fem_setup  # noqa: F401 (the option's user)

    class _M:
        nx = 2
        states = ("a", "b")

    with pytest.raises(InputError, match="riccati one of continuous-discrete, discrete"):
        _parse_options(_M(), {"riccati": "exact"})
    assert _parse_options(_M(), {"riccati": "discrete"})[2] == {"riccati": "discrete"}
