"""Residual and information-matrix statistics of output-error estimation: residual
variances and the cost, the normal equations ``M = sum S^T W S``, ``G = sum S^T W e``, the
Cramer-Rao covariance ``M^-1`` (pseudo-inverse along singular directions), correlations and
the correlation warnings."""
from __future__ import annotations

import math

import numpy as np

from ffad_opt.errors import IdentificationError

__all__ = [
    "CORRELATION_LIMIT",
    "CONDITION_LIMIT",
    "MAX_CORRELATION_WARNINGS",
    "residual_stats",
    "normal_equations",
    "scaled",
    "covariance",
    "correlation",
    "correlation_warnings",
    "null_directions",
]

CORRELATION_LIMIT = 0.95
CONDITION_LIMIT = 1e10
MAX_CORRELATION_WARNINGS = 10


def residual_stats(Z, Y, w=None):
    """Residuals ``E``, their variances ``r`` and the cost ``sum_i w_i ln r_i`` (``w``: the
    output weights, None for unit weights, when the cost is ``ln det R``)."""
    E = Z - Y
    # the sums of squares are not finite exactly when a residual is not (or overflows)
    r = np.einsum("ki,ki->i", E, E) / len(E)
    if not math.isfinite(float(r.sum())):  # some r_i is inf or nan
        return E, None, math.inf
    if r.min() <= 0:
        return E, r, -math.inf
    lr = np.log(r)
    return E, r, float(lr.sum() if w is None else lr @ w)


def normal_equations(dY, E, W):
    """``M = sum_k S_k^T W S_k`` and ``G = sum_k S_k^T W e_k`` with ``S_k = dY[k]`` (ny x m).

    ``dY`` as the simulator writes it, C-contiguous ``(N, ny, m)``, is read as the
    ``(N ny) x m`` matrix ``A`` without a copy: one weighted copy and one ``A^T A`` product.
    """
    sw = np.sqrt(W)
    n, ny, m = dY.shape
    Aw = (dY.reshape(n, ny * m) * np.repeat(sw, m)).reshape(n * ny, m)
    Ew = (E * sw).reshape(n * ny)
    return Aw.T @ Aw, Aw.T @ Ew


def scaled(M):
    d = np.sqrt(np.maximum(M.diagonal(), 0.0))
    d[d == 0] = 1.0
    return M / d[:, None] / d[None, :], d


def covariance(M, names, warnings):
    """Cramer-Rao covariance ``M^-1`` (pseudo-inverse along singular directions).

    Returns ``(cov, singular, cond)``: ``singular`` flags parameters that take part in a
    null direction of ``M`` (their standard error is infinite); ``cond`` is the condition
    number of ``M`` scaled to unit diagonal.
    """
    Ms, s = scaled(M)
    zero = np.diag(M) <= 0
    if np.any(zero):
        bad = [names[i] for i in np.flatnonzero(zero)]
        raise IdentificationError(f"information matrix is singular: {', '.join(bad)} "
                                  "have no influence on the fitted outputs (zero sensitivity)")
    w, V = np.linalg.eigh(Ms)
    wmax = max(w.max(), 1e-300)
    cond = wmax / w.min() if w.min() > 0 else math.inf
    if cond > CONDITION_LIMIT:
        v = np.abs(V[:, 0])
        worst = [names[i] for i in np.argsort(-v)[:3] if v[i] > 0.2]
        warnings.append(f"ill-conditioned information matrix (condition number {cond:.2e} > "
                        f"{CONDITION_LIMIT:.0e} after scaling); worst-determined: {', '.join(worst)}")
    null = w <= wmax * 1e-14
    wi = np.where(null, 0.0, 1.0 / np.where(null, 1.0, w))
    cov = ((V * wi) @ V.T) / np.outer(s, s)
    singular = np.any(np.abs(V[:, null]) > 1e-6, axis=1) if np.any(null) else np.zeros(len(w), bool)
    if np.any(singular):
        warnings.append("information matrix is singular; infinite standard error for: "
                        + ", ".join(n for n, i in zip(names, singular) if i)
                        + " (not identifiable from this record: " + "; ".join(null_directions(M, names)) + ")")
    return cov, singular, cond


def null_directions(M, names, rel: float = 1e-14) -> list[str]:
    """The null directions of the information matrix ``M`` (scaled to unit diagonal), each as
    text: the parameter combination that leaves the fitted outputs unchanged to first order,
    e.g. ``"+0.71 weight_lbf -0.71 mass_scale"`` (coefficients of the scaled parameters
    ``theta_i sqrt(M_ii)``; terms below 0.05 left out).  Empty when ``M`` is regular."""
    Ms, _ = scaled(M)
    w, V = np.linalg.eigh(Ms)
    wmax = max(float(w.max()), 1e-300)
    out = []
    for k in np.flatnonzero(w <= wmax * rel):
        v = V[:, k] * np.sign(V[np.argmax(np.abs(V[:, k])), k])
        terms = [f"{v[i]:+.2f} {names[i]}" for i in np.argsort(-np.abs(v)) if abs(v[i]) >= 0.05]
        out.append(" ".join(terms))
    return out


def correlation(cov, singular):
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    corr[~np.isfinite(corr)] = 0.0
    np.fill_diagonal(corr, 1.0)
    sd = np.where(singular, np.inf, sd)
    return sd, corr


def correlation_warnings(corr, names, warnings) -> None:
    """Append a warning per parameter pair with ``|correlation| > CORRELATION_LIMIT`` (the
    strongest :data:`MAX_CORRELATION_WARNINGS`, then a count of the rest) to ``warnings``."""
    m = len(names)
    pairs = [(abs(corr[i, j]), i, j) for i in range(m) for j in range(i + 1, m)
             if abs(corr[i, j]) > CORRELATION_LIMIT]
    pairs.sort(key=lambda x: (-round(x[0], 3), x[1], x[2]))
    for _, i, j in pairs[:MAX_CORRELATION_WARNINGS]:
        warnings.append(f"high correlation {corr[i, j]:+.3f} between {names[i]} and {names[j]}")
    if len(pairs) > MAX_CORRELATION_WARNINGS:
        warnings.append(f"... and {len(pairs) - MAX_CORRELATION_WARNINGS} more parameter pairs with "
                        f"|correlation| > {CORRELATION_LIMIT}")
