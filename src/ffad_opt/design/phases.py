"""Phases of a multisine at given amplitudes: the smallest peak relative to each limit.

Channels ``j`` (each surface's deflection, each limited accelerometer's predicted response)
are sums of the harmonics, ``y_j(t) = sum_i c_ji sin(w_i t + phi_i + psi_ji)`` (``c_ji``,
``psi_ji``: amplitude and phase of the linear model's response of channel ``j`` to harmonic
``i``; for a surface its own amplitudes, zero phase).  The phases minimise
``max_j max_t |y_j(t)| / limit_j`` (the factor by which the whole excitation can then be
scaled): a smooth surrogate, the ``L_q`` norm over the samples and channels with ``q`` raised
8 -> 32 -> 128 (Guillaume et al., "Crest-factor minimization using nonlinear Chebyshev
approximation methods", IEEE Trans. Instrum. Meas. 1991), by L-BFGS from Schroeder's phases
and from seeded random phases; the best by the true maximum is kept.  A common time shift
(which keeps every peak) then puts the start of the window where the surfaces' deflections are
smallest, so the excitation begins with (almost) no jump.
"""
from __future__ import annotations

import numpy as np

__all__ = ["optimise_phases", "peak_ratio"]


def _signals(E, C, Psi, phi):
    """(channels, samples) ``sum_i C_ji sin(w_i t + phi_i + Psi_ji)`` with ``E = exp(j w t)``."""
    Z = C * np.exp(1j * (phi[None, :] + Psi))          # (nc, nh)
    return (E @ Z.T).imag.T                             # (nc, nt)


def peak_ratio(E, C, Psi, limits, phi) -> np.ndarray:
    """Peak of each channel over its limit."""
    return np.abs(_signals(E, C, Psi, phi)).max(axis=1) / limits


def optimise_phases(omega, t, C, Psi, limits, seed: int = 0, starts: int = 4):
    """(phases, peak ratios) minimising the largest peak ratio (module doc)."""
    from scipy.optimize import minimize

    omega = np.asarray(omega, float)
    nh = omega.size
    E = np.exp(1j * np.outer(t, omega))                # (nt, nh)
    Cn = C / limits[:, None]
    if nh == 0:
        return np.zeros(0), np.zeros(len(limits))
    rng = np.random.default_rng(seed)
    k = np.arange(1, nh + 1)
    inits = [-np.pi * k * (k - 1) / nh] + [rng.uniform(-np.pi, np.pi, nh) for _ in range(starts - 1)]
    best, best_r = None, np.inf

    def fun(phi, q):
        Z = Cn * np.exp(1j * (phi[None, :] + Psi))
        Y = (E @ Z.T)                                   # complex (nt, nc); signal = imag
        y = Y.imag
        m = np.abs(y).max()
        r = (y / m)
        s = np.sum(np.abs(r) ** q)
        val = m * s ** (1.0 / q)
        # d y_j(t)/d phi_i = Re(E_ti Z_ji)
        w = (np.abs(r) ** (q - 1) * np.sign(r))       # (nt, nc)
        dval = m * s ** (1.0 / q - 1.0) * np.einsum("tc,ti,ci->i", w, E, Z).real
        return val, dval

    for phi in inits:
        for q in (8, 32, 128):
            res = minimize(fun, phi, args=(q,), jac=True, method="L-BFGS-B", options={"maxiter": 200})
            phi = res.x
        r = peak_ratio(E, Cn, Psi, np.ones(len(limits)), phi).max()
        if r < best_r:
            best, best_r = np.mod(phi, 2 * np.pi), r
    return best, peak_ratio(E, C, Psi, limits, best)
