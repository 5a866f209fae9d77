"""The maximum a posteriori estimate of a frozen estimation problem with normal priors on some
of its quantities: Gauss-Newton on

    ``J(theta) = 1/2 sum_k e_k' W e_k + 1/2 sum_j (theta_j - mu_j)^2 / sd_j^2``

(``e`` the output errors or innovations of a :class:`~.information.LinearisationPoint`, ``W``
its noise weights, held fixed; Maine & Iliff, NASA RP-1168, 1986, Sec. 4.4 "a priori
weighting"; Jategaonkar, *Flight Vehicle System Identification*, 2015, Sec. 4.15) within the
problem's bounds, with the exact sensitivities, halving steps and the Aitken extrapolation of a
steadily overshooting step series; at the minimum the observed Hessian (or the Gauss-Newton
information ``M + P^-1``) and the colour-corrected data information.  What the update of the
considered parameters (:mod:`.prior_update`) iterates; pure functions of numbers and of a
point.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from .information import HESSIAN_STEP, evaluate_point, held_at_bounds, observed_hessian

__all__ = ["PriorFit", "gauss_newton_with_priors", "MAX_ITER", "TOL"]


MAX_ITER = 40
"""Gauss-Newton iterations of one round of the update (filter error converges linearly, a
factor ~4 per iteration: 7-9 from the estimate, up to ~20 when a vehicle value is several
posterior sd off)."""

TOL = 1e-4
"""Convergence: every step below this many posterior standard deviations."""


@dataclass(frozen=True)
class PriorFit:
    """The minimum of the prior-weighted cost (:func:`gauss_newton_with_priors`): ``theta``
    (the problem's quantities ``names``), the curvature ``A`` of the cost there (the observed
    Hessian, or the Gauss-Newton information ``M + P^-1``), the data part ``B`` of the
    covariance's middle term (colour-corrected when asked), the prior precisions ``pinv`` (0
    for quantities without a prior), ``held`` (quantities at a bound the cost pushes beyond:
    held there, no variance), iterations, convergence, the largest step of each iteration in
    posterior standard deviations, what ``A`` is."""

    names: tuple
    theta: np.ndarray
    A: np.ndarray
    B: np.ndarray
    pinv: np.ndarray
    iterations: int
    converged: bool
    steps: tuple
    cost: float
    held: np.ndarray = None
    curvature: str = "gauss-newton"
    #: the Gauss-Newton information of the data at ``theta`` (the white-noise middle term)
    M: np.ndarray = None

    def covariances(self) -> tuple[np.ndarray, np.ndarray]:
        """``(data part, prior part)`` of the posterior covariance (module doc); quantities
        held at a bound have zero rows and columns."""
        Ai = self.inverse()
        data = Ai @ self.B @ Ai
        prior = (Ai * self.pinv[None, :]) @ Ai
        return 0.5 * (data + data.T), 0.5 * (prior + prior.T)

    def inverse(self) -> np.ndarray:
        """``A^-1`` (held quantities: zero rows and columns)."""
        n = len(self.theta)
        keep = np.ones(n, bool) if self.held is None else ~np.asarray(self.held, bool)
        Ai = np.zeros((n, n))
        sub = np.linalg.inv(self.A[np.ix_(keep, keep)])
        Ai[np.ix_(keep, keep)] = 0.5 * (sub + sub.T)
        return Ai


def _cost(E, w, theta, prior_index, prior_mean, prior_sd) -> float:
    if not np.all(np.isfinite(E)):
        return np.inf
    d = (theta[prior_index] - prior_mean) / prior_sd
    return 0.5 * float(np.sum(E * E * w[None, :])) + 0.5 * float(d @ d)


def _singular():
    from ffad_opt.errors import IdentificationError

    return IdentificationError("update of the considered parameters: the joint information matrix is singular (a "
                               "free quantity the data do not determine); --no-consider or --consider-mode fixed")


def _extrapolation(u, prev) -> float:
    """The multiple of the Gauss-Newton step ``u`` (scaled by the posterior sd) tried first:
    ``1 / (1 - c)`` when ``u`` is the step before, ``prev``, along nearly the same line
    (|cosine| above 0.95) times a ratio ``c`` with 0.3 < |c| < 0.95, else 1.  Gauss-Newton on a
    filter-error cost converges linearly along the direction its left-out residual curvature
    spoils: seen, c = -0.81 (each step overshoots, the curvature there 1.8 times the
    Gauss-Newton one) when vehicle values are drawn 1-2 prior sd off, 40 iterations without
    converging; the steps then form a geometric series whose sum ``u / (1 - c)`` is the Aitken
    extrapolation (the same device as the relaxation's of the
    noise covariance, :meth:`~ffad_opt.identify.methods.filter_error.relaxation.Relaxation._accelerated`).
    The trial is kept only when it lowers the cost."""
    if prev is None:
        return 1.0
    pp = float(prev @ prev)
    if pp <= 0.0:
        return 1.0
    c = float(u @ prev) / pp
    cos = float(u @ prev) / max(math.sqrt(pp * float(u @ u)), 1e-300)
    return 1.0 / (1.0 - c) if abs(cos) > 0.95 and 0.3 < abs(c) < 0.95 else 1.0


def gauss_newton_with_priors(point, prior_index: Sequence[int], prior_sd: Sequence[float],
                             prior_mean: Sequence[float] | None = None, max_iter: int = MAX_ITER,
                             tol: float = TOL, colour_corrected: bool = True,
                             curvature: str = "observed", concentrated: bool = False) -> PriorFit:
    """Minimise the prior-weighted cost of ``point`` (a
    :class:`~.information.LinearisationPoint`) over all its quantities within their bounds,
    the ones at ``prior_index`` with independent normal priors ``N(prior_mean, prior_sd^2)``
    (mean: their values at the point).  Gauss-Newton from the point with the engine's
    active-set step (a quantity at a bound the step pushes beyond is held there,
    :func:`~.engine.bounded_step`), each step halved up to 8 times until the cost falls (a point the
    model cannot be run at counts as a rise).  At the minimum: ``curvature="observed"`` the
    Hessian by central differences of the exact gradient (the Gauss-Newton information leaves
    out the residual curvature, a few per cent on a 60 s record; falls back to it when a
    perturbed point cannot be run; ``concentrated``: of the cost with the noise variances
    estimated too), else ``M + P^-1``; ``colour_corrected``: ``B`` the
    Bartlett-windowed sandwich information of the final residuals (else ``M``).  Raises an
    :class:`~ffad_opt.errors.IdentificationError` when the model cannot be run at the start or
    the information is singular; a cost no step lowers ends the iteration unconverged."""
    from .diagnostics import sandwich_covariance
    from .engine import bounded_step

    idx = np.asarray(prior_index, int)
    sd = np.asarray(prior_sd, float)
    n = len(point.theta)
    lower, upper = point.bounds()
    theta = np.clip(np.array(point.theta, float), lower, upper)
    mean = theta[idx].copy() if prior_mean is None else np.asarray(prior_mean, float)
    pinv = np.zeros(n)
    pinv[idx] = 1.0 / sd ** 2
    ev = evaluate_point(point, theta)
    J = np.inf if ev is None else _cost(ev[2], point.w, theta, idx, mean, sd)
    if not np.isfinite(J):
        from ffad_opt.errors import IdentificationError

        raise IdentificationError("update of the considered parameters: the model cannot be simulated at the "
                                  "estimate (non-finite outputs); --no-consider or --consider-mode fixed")
    M, G, E, dY = ev
    steps, converged, it = [], False, 0

    def gradient(th, G):
        g = G.copy()
        g[idx] -= (th[idx] - mean) / sd ** 2
        return g

    post_sd = np.ones(n)
    prev = None   # the step before (scaled by the posterior sd), for the extrapolation
    for it in range(1, max_iter + 1):
        A = M + np.diag(pinv)
        try:
            d = bounded_step(A, gradient(theta, G), 0.0, theta, lower, upper)
            post_sd = np.sqrt(np.clip(np.diag(np.linalg.inv(A)), 1e-300, None))
        except np.linalg.LinAlgError:
            raise _singular() from None
        big = float(np.max(np.abs(d) / post_sd))
        steps.append(big)
        if big < tol:
            converged = True
            break
        jump, prev = _extrapolation(d / post_sd, prev), d / post_sd
        accepted = False
        for lam in ((jump,) if jump != 1.0 else ()) + tuple(0.5 ** k for k in range(9)):
            trial = np.clip(theta + lam * d, lower, upper)
            ev = evaluate_point(point, trial)
            Jt = np.inf if ev is None else _cost(ev[2], point.w, trial, idx, mean, sd)
            if Jt <= J + 1e-12 * abs(J):
                theta, (M, G, E, dY), J, accepted = trial, ev, Jt, True
                break
        if not accepted:
            break   # no step lowers the cost: unconverged (said by the caller)
    g = gradient(theta, G)
    held = held_at_bounds(theta, g, lower, upper)
    A = M + np.diag(pinv)
    kind = "gauss-newton"
    if curvature == "observed":
        H = observed_hessian(point, theta, G, pinv, HESSIAN_STEP * post_sd, held, lower, upper, concentrated)
        if H is not None and np.all(np.linalg.eigvalsh(H[np.ix_(~held, ~held)]) > 0):
            A, kind = H, "observed"
    B = M
    fit = PriorFit(tuple(point.names), theta, A, B, pinv, it, converged, tuple(steps), J, held, kind, M)
    try:
        Ai = fit.inverse()
    except np.linalg.LinAlgError:
        raise _singular() from None
    if colour_corrected:
        sw = sandwich_covariance(dY, np.nan_to_num(E), 1.0 / point.w, Ai, point.lengths)
        # sandwich_covariance returns Ai B Ai; recover B on the quantities not held
        keep = ~held
        B = np.zeros_like(M)
        A_k = A[np.ix_(keep, keep)]
        B[np.ix_(keep, keep)] = A_k @ sw.covariance[np.ix_(keep, keep)] @ A_k
        B = 0.5 * (B + B.T)
        fit = replace(fit, B=B)
    return fit
