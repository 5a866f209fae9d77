"""The considered parameters updated by the data: the estimate made again with every uncertain
vehicle parameter free and its prior as a pseudo-measurement (maximum a posteriori, Gauss-Newton).

An identification estimates ``theta`` (with its nuisance quantities) with the other vehicle
parameters ``c`` at their vehicle values ``c0``.  When ``c`` carries a prior ``N(c0, P)``
(:mod:`ffad_opt.vehicle` "Prior uncertainty"), the data say something about ``c`` too, and the
best estimate of both is the minimum of

    ``J(theta, c) = 1/2 sum_k e_k' W e_k + 1/2 (c - c0)' P^-1 (c - c0)``

(``e`` the output errors or innovations, ``W`` the estimate's noise weights, held fixed;
Maine & Iliff, NASA RP-1168, 1986, Sec. 4.4 "a priori weighting"; Jategaonkar, *Flight
Vehicle System Identification*, 2015, Sec. 4.15).  :func:`gauss_newton_with_priors` minimises
it from ``(theta_hat, c0)`` with the exact sensitivities (Gauss-Newton, halving steps) and
returns the posterior information ``A = M + P^-1`` (``M`` the joint information matrix).
Its covariance splits exactly into a data part and a prior part,

    ``cov = A^-1 B A^-1  +  A^-1 P^-1 A^-1``

(``B = M`` for white residuals, then ``cov = A^-1``; ``B`` the colour-corrected
information, :func:`~.diagnostics.sandwich_covariance`, otherwise), and the prior part into
one term per considered parameter, ``(A^-1)_{:,j} (A^-1)_{j,:} / sd_j^2`` (the priors are
independent): what the estimate inherits from the uncertainty of ``c_j`` *after* the data have
spoken.  Schmidt's consider covariance (:mod:`.consider`) is the limit in which the data say
nothing about ``c``; with informative data the update is narrower and, unlike it, moves the
estimate when a fixed parameter is wrong.  Pure functions of numbers and of a
:class:`~.information.LinearisationPoint`.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

__all__ = ["PriorFit", "PriorUpdate", "gauss_newton_with_priors", "update_considered"]

MAX_ITER = 10
"""Gauss-Newton iterations of the update (it starts next to the optimum: 2-4 are usual)."""

TOL = 1e-4
"""Convergence: every step below this many posterior standard deviations."""


@dataclass(frozen=True)
class PriorFit:
    """The minimum of the prior-weighted cost (:func:`gauss_newton_with_priors`): ``theta``
    (the problem's quantities ``names``), the posterior information ``A``, the data part
    ``B`` of the covariance's middle term (colour-corrected when asked), the prior precisions
    ``pinv`` (0 for quantities without a prior), iterations, convergence, the largest step of
    each iteration in posterior standard deviations."""

    names: tuple
    theta: np.ndarray
    A: np.ndarray
    B: np.ndarray
    pinv: np.ndarray
    iterations: int
    converged: bool
    steps: tuple
    cost: float

    def covariances(self) -> tuple[np.ndarray, np.ndarray]:
        """``(data part, prior part)`` of the posterior covariance (module doc)."""
        Ai = np.linalg.inv(self.A)
        Ai = 0.5 * (Ai + Ai.T)
        data = Ai @ self.B @ Ai
        prior = (Ai * self.pinv[None, :]) @ Ai
        return 0.5 * (data + data.T), 0.5 * (prior + prior.T)


def _cost(E, w, theta, prior_index, prior_mean, prior_sd) -> float:
    if not np.all(np.isfinite(E)):
        return np.inf
    d = (theta[prior_index] - prior_mean) / prior_sd
    return 0.5 * float(np.sum(E * E * w[None, :])) + 0.5 * float(d @ d)


def gauss_newton_with_priors(point, prior_index: Sequence[int], prior_sd: Sequence[float],
                             prior_mean: Sequence[float] | None = None, max_iter: int = MAX_ITER,
                             tol: float = TOL, colour_corrected: bool = True) -> PriorFit:
    """Minimise the prior-weighted cost of ``point`` (a
    :class:`~.information.LinearisationPoint`) over all its quantities, the ones at
    ``prior_index`` with independent normal priors ``N(prior_mean, prior_sd^2)`` (mean: their
    values at the point).  Gauss-Newton from the point, each step halved up to 8 times until
    the cost falls; ``colour_corrected``: ``B`` is the Bartlett-windowed sandwich information
    of the final residuals (else ``M``)."""
    from .diagnostics import sandwich_covariance

    idx = np.asarray(prior_index, int)
    sd = np.asarray(prior_sd, float)
    theta = np.array(point.theta, float)
    mean = theta[idx].copy() if prior_mean is None else np.asarray(prior_mean, float)
    n = len(theta)
    pinv = np.zeros(n)
    pinv[idx] = 1.0 / sd ** 2
    positive = np.array([i for i, nm in enumerate(point.names) if nm in set(point.variance_names)], int)
    M, G, E, dY = point.information(theta)
    J = _cost(E, point.w, theta, idx, mean, sd)
    if not np.isfinite(J):
        from ffad_opt.errors import IdentificationError

        raise IdentificationError("update of the considered parameters: the model cannot be simulated at the "
                                  "estimate (non-finite outputs); --no-consider or --consider-mode fixed")
    steps, converged, it = [], False, 0
    for it in range(1, max_iter + 1):
        A = M + np.diag(pinv)
        g = G.copy()
        g[idx] -= (theta[idx] - mean) / sd ** 2
        try:
            d = np.linalg.solve(A, g)
            post_sd = np.sqrt(np.clip(np.diag(np.linalg.inv(A)), 1e-300, None))
        except np.linalg.LinAlgError:
            from ffad_opt.errors import IdentificationError

            raise IdentificationError("update of the considered parameters: the joint information matrix is "
                                      "singular (a free quantity the data do not determine); --no-consider or "
                                      "--consider-mode fixed") from None
        big = float(np.max(np.abs(d) / post_sd))
        steps.append(big)
        lam, accepted = 1.0, False
        for _ in range(9):
            trial = theta + lam * d
            if positive.size and np.any(trial[positive] <= 0):   # a process-noise variance must stay positive
                lam *= 0.5
                continue
            Mt, Gt, Et, dYt = point.information(trial)
            Jt = _cost(Et, point.w, trial, idx, mean, sd)
            if Jt <= J + 1e-12 * abs(J):
                theta, M, G, E, dY, J, accepted = trial, Mt, Gt, Et, dYt, Jt, True
                break
            lam *= 0.5
        if big < tol or not accepted:
            converged = big < tol or big * lam < tol
            break
    A = M + np.diag(pinv)
    B = M
    if colour_corrected:
        Ai = np.linalg.inv(A)
        sw = sandwich_covariance(dY, np.nan_to_num(E), 1.0 / point.w, Ai, point.lengths)
        # sandwich_covariance returns Ai B Ai; recover B
        B = A @ sw.covariance @ A
        B = 0.5 * (B + B.T)
    return PriorFit(tuple(point.names), theta, A, B, pinv, it, converged, tuple(steps), J)


@dataclass(frozen=True)
class PriorUpdate:
    """The joint estimate of the free vehicle parameters ``free`` and the ``considered`` ones
    (priors ``sd``) of an identification, updated by the data (module doc).  ``values``: the
    updated values of ``free + considered`` (``start``: before the update: the estimate and the
    vehicle values); ``covariance[kind]`` (``"corrected"``, ``"cramer-rao"``) their joint
    posterior covariance (nuisance quantities marginalised), ``data[kind]`` and ``prior`` its
    two parts; ``prior_terms[:, :, j]`` the prior part's term of ``considered[j]`` (they sum to
    ``prior``)."""

    free: tuple
    considered: tuple
    sd: np.ndarray
    start: np.ndarray
    values: np.ndarray
    covariance: Mapping[str, np.ndarray]
    data: Mapping[str, np.ndarray]
    prior: np.ndarray
    prior_columns: np.ndarray
    iterations: int
    converged: bool
    steps: tuple
    sources: Mapping[str, str] = field(default_factory=dict)

    @property
    def names(self) -> tuple:
        return tuple(self.free) + tuple(self.considered)

    def prior_contributions(self, g) -> np.ndarray:
        """The prior part's variance of ``g' x`` (``g`` over :attr:`names`) per considered
        parameter: ``(g' (A^-1)_{:,j})^2 / sd_j^2``; they sum to ``g' prior g``."""
        return (np.asarray(g, float) @ self.prior_columns) ** 2 / self.sd ** 2

    def as_dict(self) -> dict:
        nm = list(self.names)
        return {"method": "considered parameters updated by the data: Gauss-Newton on the estimates and the considered "
                          "parameters with their priors as pseudo-measurements (maximum a posteriori), noise weights of "
                          "the estimate held fixed",
                "names": nm, "prior_sd": dict(zip(self.considered, map(float, self.sd))),
                "start": dict(zip(nm, map(float, self.start))), "values": dict(zip(nm, map(float, self.values))),
                "covariance_corrected": np.asarray(self.covariance["corrected"]).tolist(),
                "covariance_cramer_rao": np.asarray(self.covariance["cramer-rao"]).tolist(),
                "data_covariance_corrected": np.asarray(self.data["corrected"]).tolist(),
                "data_covariance_cramer_rao": np.asarray(self.data["cramer-rao"]).tolist(),
                "prior_columns": np.asarray(self.prior_columns).tolist(),
                "iterations": int(self.iterations), "converged": bool(self.converged),
                "steps_posterior_sd": [float(s) for s in self.steps],
                "posterior_sd_over_prior_sd": {c: float(np.sqrt(self.covariance["cramer-rao"][len(self.free) + j,
                                                                                          len(self.free) + j]) / s)
                                               for j, (c, s) in enumerate(zip(self.considered, self.sd))}}

    @classmethod
    def from_dict(cls, d: Mapping, priors: Mapping[str, float]) -> "PriorUpdate":
        """The update recorded by :meth:`as_dict` (an ID file), its considered parameters'
        priors checked against ``priors`` (the vehicle's) by the caller."""
        names = list(d["names"])
        cons = tuple(d["prior_sd"].keys())
        free = tuple(n for n in names if n not in cons)
        sd = np.array([float(d["prior_sd"][c]) for c in cons])
        cov = {"corrected": np.asarray(d["covariance_corrected"], float),
               "cramer-rao": np.asarray(d["covariance_cramer_rao"], float)}
        data = {"corrected": np.asarray(d["data_covariance_corrected"], float),
                "cramer-rao": np.asarray(d["data_covariance_cramer_rao"], float)}
        pc = np.asarray(d["prior_columns"], float)
        prior = (pc / sd[None, :] ** 2) @ pc.T
        return cls(free, cons, sd, np.array([float(d["start"][n]) for n in names]),
                   np.array([float(d["values"][n]) for n in names]), cov, data, 0.5 * (prior + prior.T), pc,
                   int(d.get("iterations", 0)), bool(d.get("converged", True)),
                   tuple(float(s) for s in d.get("steps_posterior_sd", ())))


R_ROUNDS = 4
"""Rounds of (Gauss-Newton with the noise covariance held, noise covariance re-estimated at the
result) of :func:`update_considered`."""

R_TOL = 1e-3
"""The rounds stop when no noise variance changes by more than this fraction."""


def _named_values(point, theta) -> dict:
    """The point's quantities by name at ``theta`` (filter-error process noise back to its
    standard deviation, the form ``information_at`` takes)."""
    out = {}
    for n, v in zip(point.names, np.asarray(theta, float)):
        out[n] = float(np.sqrt(max(v, 0.0))) if n in point.variance_names else float(v)
    return out


def update_considered(ident, logs, vehicle, free: Sequence[str], considered: Sequence[str],
                      identify_options: Mapping | None = None, simulators: dict | None = None
                      ) -> PriorUpdate | None:
    """:class:`PriorUpdate` of the joint FFAD identification ``ident``
    (:class:`~ffad_opt.identify.models.aeroelastic.problem.FFADLogsIdentification` from
    ``logs`` with ``free`` and the ``identify_options`` it was made with) for the
    ``considered`` parameters (priors ``vehicle.priors``, means their ``vehicle`` values); None
    when there are none."""
    from ..models.aeroelastic.problem import identify_ffad_logs

    considered = tuple(considered)
    if not considered:
        return None
    free = tuple(free)
    res = ident.result
    at = {**dict(zip(res.names, map(float, res.values))), **{c: float(vehicle.params[c]) for c in considered}}
    opts = {k: v for k, v in dict(identify_options or {}).items() if k not in ("max_iter", "tol", "optimizer")}
    at0 = dict(at)
    pri = dict(vehicle.priors)
    sd = np.array([float(pri[c]) for c in considered])
    mean = np.array([float(vehicle.params[c]) for c in considered])
    R = np.diag(np.asarray(res.R, float)).copy() if np.ndim(res.R) == 2 else np.asarray(res.R, float).copy()
    from ffad_opt.errors import IdentificationError

    iterations, steps, fit = 0, (), None
    for _ in range(R_ROUNDS):
        try:
            point = identify_ffad_logs(logs, vehicle, free=free + considered, simulators=simulators,
                                       information_at=at, information_R=R, information_point=True, **opts)
            names = list(point.names)
            ic = [names.index(c) for c in considered]
            new = gauss_newton_with_priors(point, ic, sd, prior_mean=mean)
        except IdentificationError:
            if fit is None:
                raise
            break   # the re-estimated noise covariance gives no filter at that point: keep the last round
        fit = new
        iterations, steps = iterations + fit.iterations, steps + fit.steps
        # the noise covariance at the updated point (the residual or innovation variances): the
        # answer then does not depend on the fit with the considered parameters at their means
        E = point.information(fit.theta)[2]
        r_new = np.nanmean(np.asarray(E, float) ** 2, axis=0)
        at = _named_values(point, fit.theta)
        change = float(np.max(np.abs(np.log(r_new / R))))
        R = r_new
        if change < R_TOL:
            break
    fit = replace(fit, iterations=iterations, steps=steps)
    vfree = tuple(f for f in free if f in vehicle.params)   # timing elements are not flutter parameters
    iv = [names.index(n) for n in vfree + considered]
    Ai = np.linalg.inv(fit.A)
    Ai = 0.5 * (Ai + Ai.T)
    data_c, prior = fit.covariances()
    data_r, _ = replace(fit, B=fit.A - np.diag(fit.pinv)).covariances()   # white residuals: B = M
    sub = np.ix_(iv, iv)
    cov = {"corrected": (data_c + prior)[sub], "cramer-rao": (data_r + prior)[sub]}
    start = np.array([float(at0[n]) for n in vfree + considered])
    return PriorUpdate(vfree, considered, sd, start, fit.theta[iv], cov,
                       {"corrected": data_c[sub], "cramer-rao": data_r[sub]}, prior[sub], Ai[np.ix_(iv, ic)],
                       fit.iterations, fit.converged, fit.steps,
                       {c: dict(vehicle.prior_sources).get(c, "") for c in considered})
