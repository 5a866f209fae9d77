"""Consider covariance of an identification: how the estimates move with the parameters held
fixed (Schmidt's "consider" parameters).

An estimate ``theta_hat`` of the free parameters (with its nuisance quantities: initial states,
process noise ...) is computed with the other vehicle parameters ``c`` held at their vehicle
values.  When ``c`` is uncertain (a prior standard deviation in the vehicle file,
:mod:`ffad_opt.vehicle` "Prior uncertainty"), the estimate inherits that uncertainty: to first
order the estimate for ``c + dc`` is ``theta_hat + D dc`` with

    ``D = -(J_theta^T W J_theta)^-1 J_theta^T W J_c = -M_tt^-1 M_tc``

(the gradient of the cost in ``theta`` stays zero; ``J`` the output - or, for filter error, the
innovation - sensitivities of the same simulator, ``W = R^-1`` the estimate's noise weights;
Bierman, *Factorization Methods for Discrete Sequential Estimation*, 1977, ch. VIII; Maine &
Iliff, NASA RP-1168, 1986, Sec. 5.4 "sensitivity to fixed parameters").  ``M`` is the
information matrix of the problem with ``theta`` and ``c`` both free, evaluated once at
``(theta_hat, c0)`` (:func:`information_matrix`; exact sensitivities, no iteration), and
partitioned.  The considered covariance of the estimates is ``D P_c D^T`` (``P_c`` the prior
covariance, diagonal); :mod:`ffad_opt.envelope` adds the direct effect of ``c`` on the flutter
speed.  Pure functions; the estimate itself is not changed.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .information import information_matrix  # noqa: F401 (re-exported: the consider module's own entry)

__all__ = ["ConsiderSensitivity", "considered_names", "information_matrix", "joint_point", "consider_sensitivity"]


@dataclass(frozen=True)
class ConsiderSensitivity:
    """``D[i, j] = d theta_hat_i / d c_j`` for the free vehicle parameters ``free`` and the
    considered ``names`` (prior standard deviations ``sd``, their units)."""

    free: tuple
    names: tuple
    sd: np.ndarray
    D: np.ndarray
    sources: Mapping[str, str] = field(default_factory=dict)
    #: what ``D`` is from: ``"observed"`` (the concentrated cost's Hessian) or ``"gauss-newton"``
    curvature: str = "gauss-newton"

    def covariance(self) -> np.ndarray:
        """The considered covariance of the free estimates, ``D P_c D^T``."""
        Dw = self.D * self.sd[None, :]
        return Dw @ Dw.T

    def as_dict(self) -> dict:
        return {"names": list(self.names), "prior_sd": dict(zip(self.names, map(float, self.sd))),
                "dtheta_dc": {f: dict(zip(self.names, map(float, row))) for f, row in zip(self.free, self.D)},
                "method": ("Schmidt consider: D = -H_tt^-1 H_tc of the observed Hessian of the concentrated cost with "
                           "the considered parameters free, at the estimate" if self.curvature == "observed" else
                           "Schmidt consider: D = -M_tt^-1 M_tc of the information matrix with the considered "
                           "parameters free, at the estimate"),
                "curvature": self.curvature}


def considered_names(vehicle, free: Sequence[str]) -> tuple:
    """The vehicle parameters with a prior (vehicle file) that are not estimated, in the
    vehicle's parameter order."""
    pri = dict(getattr(vehicle, "priors", {}) or {})
    free = set(free)
    return tuple(n for n in vehicle.parameter_names if n in pri and n not in free)


def joint_point(ident, vehicle, considered: Sequence[str], identify_options: Mapping | None = None):
    """``(at, options)``: the point of the joint problem (the estimates of ``ident`` and the
    ``considered`` parameters at their ``vehicle`` values, every quantity by name) and the
    identification options without the iteration controls (what the information at a point
    takes)."""
    res = ident.result
    at = {**dict(zip(res.names, map(float, res.values))), **{c: float(vehicle.params[c]) for c in considered}}
    opts = {k: v for k, v in dict(identify_options or {}).items() if k not in ("max_iter", "tol", "optimizer")}
    return at, opts


def consider_sensitivity(ident, logs, vehicle, free: Sequence[str], considered: Sequence[str],
                         identify_options: Mapping | None = None, simulators: dict | None = None,
                         curvature: str = "observed") -> ConsiderSensitivity | None:
    """:class:`ConsiderSensitivity` of the joint FFAD identification ``ident``
    (:class:`~ffad_opt.identify.models.aeroelastic.problem.FFADLogsIdentification` from ``logs`` with ``free`` and the
    ``identify_options`` it was made with) for the ``considered`` parameters (at their
    ``vehicle`` values, priors ``vehicle.priors``); None when there are none.

    ``curvature="observed"`` (default): ``D = -H_tt^-1 H_tc`` with ``H`` the observed Hessian of
    the concentrated cost (:func:`observed_d`), what the estimate made again with ``c`` moved
    follows; ``"gauss-newton"``: ``D = -M_tt^-1 M_tc`` of the information matrix (also the
    fallback when a perturbed point cannot be run)."""
    from ..models.aeroelastic.problem import identify_ffad_logs

    if curvature not in ("observed", "gauss-newton"):
        raise ValueError(f"curvature must be observed or gauss-newton, not {curvature!r}")
    considered = tuple(considered)
    if not considered:
        return None
    free = tuple(free)
    res = ident.result
    at, opts = joint_point(ident, vehicle, considered, identify_options)
    pri = dict(vehicle.priors)
    sd = np.array([float(pri[c]) for c in considered])
    point = identify_ffad_logs(logs, vehicle, free=free + considered, simulators=simulators,
                               information_at=at, information_R=res.R, information_point=True, **opts)
    names = list(point.names)
    ic = [names.index(c) for c in considered]
    D, it, kind = None, None, "gauss-newton"
    if curvature == "observed":
        out = observed_d(point, ic, sd)
        if out is not None:
            (D, it), kind = out, "observed"
    if D is None:
        M = point.information()[0]
        it = [i for i in range(len(names)) if i not in set(ic)]
        D = _solve(M[np.ix_(it, it)], M[np.ix_(it, ic)])
    vfree = tuple(f for f in free if f in vehicle.params)   # timing elements are not flutter parameters
    rows = [it.index(names.index(f)) for f in vfree]
    return ConsiderSensitivity(vfree, considered, sd, D[rows, :],
                               {c: dict(vehicle.prior_sources).get(c, "") for c in considered}, kind)


def _solve(Htt, Htc) -> np.ndarray:
    """``-Htt^-1 Htc`` (least squares when ``Htt`` is singular)."""
    try:
        return -np.linalg.solve(Htt, Htc)
    except np.linalg.LinAlgError:
        return -np.linalg.lstsq(Htt, Htc, rcond=None)[0]


def observed_d(point, ic: Sequence[int], sd) -> tuple[np.ndarray, list] | None:
    """``(D, rows)``: ``D = -H_tt^-1 H_tc`` at the point ``point`` (a
    :class:`~.information.LinearisationPoint` of the problem with the considered quantities
    ``ic`` free too, at the estimate) with ``H`` the observed Hessian of the concentrated cost
    (:func:`~.prior_update.observed_hessian`: central differences of the exact gradient, steps
    :data:`~.prior_update.HESSIAN_STEP` standard deviations of ``M + P^-1``, ``P`` the priors
    ``sd``; plus :func:`~.information.concentration_term`, since the estimate made again
    re-estimates the noise variances: output error directly, filter error by its relaxation to
    ``R = cov(innovations)``); ``rows`` the quantities of ``D``'s rows (the estimated ones but
    those held at a bound the cost pushes beyond: held there by the estimate made again too).
    None when a perturbed point cannot be run or ``H_tt`` is not positive definite."""
    from .prior_update import HESSIAN_STEP, observed_hessian

    n = len(point.theta)
    ic = list(ic)
    theta = np.asarray(point.theta, float)
    lower = np.full(n, -np.inf) if point.lower is None else np.asarray(point.lower, float)
    upper = np.full(n, np.inf) if point.upper is None else np.asarray(point.upper, float)
    M, G, _, _ = point.information(theta)
    pinv = np.zeros(n)
    pinv[ic] = 1.0 / np.asarray(sd, float) ** 2
    try:
        step_sd = np.sqrt(np.clip(np.diag(np.linalg.inv(M + np.diag(pinv))), 1e-300, None))
    except np.linalg.LinAlgError:
        return None
    cons = np.zeros(n, bool)
    cons[ic] = True
    held = ~cons & (((theta <= lower) & (G < 0)) | ((theta >= upper) & (G > 0)))
    rows = [i for i in range(n) if not cons[i]]
    # only the estimated quantities' columns are differenced: H_tc is their rows of c (symmetry)
    H = observed_hessian(point, theta, G, np.zeros(n), HESSIAN_STEP * step_sd, held, lower, upper,
                         concentrated=True, columns=rows, output_weights=point.output_weights)
    if H is None:
        return None
    it = [i for i in range(n) if not cons[i] and not held[i]]
    Htt = H[np.ix_(it, it)]
    if not np.all(np.linalg.eigvalsh(Htt) > 0):
        return None
    D = np.zeros((n - len(ic), len(ic)))
    Dk = _solve(Htt, H[np.ix_(it, ic)])
    D[[rows.index(i) for i in it], :] = Dk
    return D, rows
