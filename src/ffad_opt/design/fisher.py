"""The Fisher information of an orthogonal multisine, harmonic by harmonic, and the design criteria.

A multisine whose harmonic ``i`` (frequency ``w_i = 2 pi k_i / T``, one surface ``s_i``) has
amplitude ``a_i`` (rad) drives, in the periodic steady state of the linear model, the outputs
``y(t) = sum_i a_i Im(H_{:,s_i}(j w_i) e^{j(w_i t + phi_i)})``.  Over a window of ``N`` samples
holding an integer number of periods of every harmonic, distinct harmonics are orthogonal, so
with output noise of spectral matrix ``Phi(w)`` (per sample) the Fisher information of the
parameters is a sum over the harmonics (the Whittle form of the output-error information)

    M(p) = sum_i p_i M_i,   M_i = (N / 2) Re(G_i^H Phi(w_i)^-1 G_i),   p_i = a_i^2,

``G_i = dH_{:,s_i}(j w_i)/dtheta`` (outputs x parameters, :mod:`.response`): linear in the
harmonic powers ``p``.  The noise is the sensor noise ``R`` (the identification's innovation
rms per output, white) plus the response to the vertical gust (Dryden spectrum of the
identified ``sigma_w`` at the test condition): ``Phi = R + fs pi PSD_w(w) h_w h_w^H`` (``h_w``
the gust column of ``H``, ``fs pi PSD_w`` the per-sample variance density of the one-sided
PSD at the sample rate ``fs``); inverted by the Sherman-Morrison formula.

Criteria of the information ``M0 + M(p)`` (``M0`` the prior logs' information, the inverse of
their covariance):

* ``flutter-speed``: ``g^T (M0 + M)^-1 g``, ``g = dV_f/dtheta`` (the predicted variance of the
  flutter speed after the next log; c-optimality);
* ``d-optimal``: ``-log det(S (M0 + M) S)``;
* ``a-optimal``: ``trace(S^-1 (M0 + M)^-1 S^-1)``,

``S = diag(|theta|)`` (relative parameter errors, so that the criteria do not depend on units).
All three are convex in ``p``; :func:`criterion` returns the value and its gradient
``d/dp_i``.
"""
from __future__ import annotations

import math

import numpy as np

from ffad_opt.errors import InputError

__all__ = ["OBJECTIVES", "harmonic_information", "noise_spectrum_inverse", "criterion"]

OBJECTIVES = ("flutter-speed", "d-optimal", "a-optimal")


def noise_spectrum_inverse(R_diag, h_w, omega_radps, sigma_w_fps: float, length_ft: float, airspeed_fps: float,
                           rate_hz: float):
    """``Phi(w)^-1`` (nf, p, p) for white sensor noise ``R = diag(R_diag)`` plus the gust response
    ``h_w`` (nf, p) of a Dryden gust of ``sigma_w_fps`` (module doc)."""
    from ffad_opt.turbulence import psd_w

    Ri = 1.0 / np.asarray(R_diag, float)
    nf = np.size(omega_radps)
    base = np.broadcast_to(np.diag(Ri), (nf, Ri.size, Ri.size)).copy()
    if sigma_w_fps <= 0:
        return base
    c = rate_hz * math.pi * psd_w(omega_radps, sigma_w_fps, length_ft, airspeed_fps)   # (nf,)
    u = Ri[None, :] * h_w                                                           # R^-1 h
    den = 1.0 + c * np.einsum("fp,fp->f", h_w.conj(), u).real
    return base - (c / den)[:, None, None] * np.einsum("fp,fq->fpq", u, u.conj())


def harmonic_information(dH_col, Phi_inv, n_samples: int) -> np.ndarray:
    """``M_i = (N/2) Re(G_i^H Phi_i^-1 G_i)`` for the sensitivity columns ``dH_col`` (nf, k, p)
    (``G_i^T``) of the harmonics: (nf, k, k) per unit power (rad^2)."""
    G = dH_col.transpose(0, 2, 1)                                    # (nf, p, k)
    return 0.5 * n_samples * np.einsum("fpk,fpq,fql->fkl", G.conj(), Phi_inv, G).real


def criterion(objective: str, M0, Mi, p, g=None, scale=None):
    """(value, gradient over ``p``) of ``objective`` at ``M = M0 + sum p_i Mi[i]`` (module doc)."""
    if objective not in OBJECTIVES:
        raise InputError(f"--objective {objective!r}: choose one of {', '.join(OBJECTIVES)}")
    M = M0 + np.einsum("i,ikl->kl", p, Mi)
    Minv = np.linalg.inv(M)
    if objective == "flutter-speed":
        w = Minv @ g
        return float(g @ w), -np.einsum("k,ikl,l->i", w, Mi, w)
    S = np.diag(np.abs(scale))
    if objective == "d-optimal":
        _, logdet = np.linalg.slogdet(S @ M @ S)
        return -float(logdet), -np.einsum("kl,ilk->i", Minv, Mi)
    Si = np.diag(1.0 / np.abs(scale))
    W = Minv @ Si @ Si @ Minv
    return float(np.trace(Si @ Minv @ Si)), -np.einsum("kl,ilk->i", W, Mi)
