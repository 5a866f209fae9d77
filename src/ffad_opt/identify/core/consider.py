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
partitioned.  That is the tangent; over priors as wide as the FFAD's the estimate made again
does not follow it, because it re-estimates the noise covariance, which the considered errors
raise, and the filter-error gain depends on it: :func:`consider_sensitivity` therefore takes
``D`` (filter error) at the noise covariance expected over the priors, ``R*`` (its docstring;
the tangent itself agrees with the estimate made again at 0.02 prior sd to 0.2 %, its observed
Hessian form to 0.15 %).  The considered covariance of the estimates is ``D P_c D^T`` (``P_c`` the prior
covariance, diagonal); :mod:`ffad_opt.envelope` adds the direct effect of ``c`` on the flutter
speed.  Pure functions; the estimate itself is not changed.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .information import information_matrix  # noqa: F401 (re-exported: the consider module's own entry)

__all__ = ["ConsiderSensitivity", "LINEARISATIONS", "considered_names", "information_matrix", "joint_point",
           "consider_sensitivity", "observed_d"]


@dataclass(frozen=True)
class ConsiderSensitivity:
    """``D[i, j] = d theta_hat_i / d c_j`` for the free vehicle parameters ``free`` and the
    considered ``names`` (prior standard deviations ``sd``, their units)."""

    free: tuple
    names: tuple
    sd: np.ndarray
    D: np.ndarray
    sources: Mapping[str, str] = field(default_factory=dict)
    #: what ``D`` is (:data:`LINEARISATIONS`): ``"expected-noise"`` (at the noise covariance
    #: expected over the priors), ``"observed"`` or ``"gauss-newton"`` (the tangent at the estimate)
    linearisation: str = "gauss-newton"
    #: ``"expected-noise"``: ``R* / R_hat`` per output (the problem's output order)
    noise_factor: tuple | None = None

    def covariance(self) -> np.ndarray:
        """The considered covariance of the free estimates, ``D P_c D^T``."""
        Dw = self.D * self.sd[None, :]
        return Dw @ Dw.T

    def as_dict(self) -> dict:
        return {"names": list(self.names), "prior_sd": dict(zip(self.names, map(float, self.sd))),
                "dtheta_dc": {f: dict(zip(self.names, map(float, row))) for f, row in zip(self.free, self.D)},
                "method": _METHODS.get(self.linearisation, _METHODS["gauss-newton"]),
                "linearisation": self.linearisation,
                **({"noise_variance_factor": list(self.noise_factor)} if self.noise_factor is not None else {})}


_METHODS = {
    "expected-noise": "Schmidt consider: D = -M_tt^-1 M_tc of the information matrix with the considered parameters "
                      "free, at the estimate with the noise covariance expected over the priors (R* = R_hat + the "
                      "residual rise the considered errors leave)",
    "observed": "Schmidt consider: D = -H_tt^-1 H_tc of the observed Hessian of the concentrated cost with the "
                "considered parameters free, at the estimate",
    "gauss-newton": "Schmidt consider: D = -M_tt^-1 M_tc of the information matrix with the considered parameters "
                    "free, at the estimate"}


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


LINEARISATIONS = ("auto", "expected-noise", "observed", "gauss-newton")
"""What ``D`` is (:func:`consider_sensitivity`): at the noise covariance the estimate made again
has on average over the priors, or the tangent at the estimate (its observed Hessian, or its
Gauss-Newton information); ``auto`` (the default): the first for filter error, the observed
tangent for output error."""

NOISE_ROUNDS = 3
"""Rounds of the expected-noise fixed point ``R* = R_hat + E_c[dr(R*)]`` (seed-1 campaign: the
considered variance changes by 4 % from round 1 to 2, by 0.03 % from 2 to 3)."""


def consider_sensitivity(ident, logs, vehicle, free: Sequence[str], considered: Sequence[str],
                         identify_options: Mapping | None = None, simulators: dict | None = None,
                         linearisation: str = "auto") -> ConsiderSensitivity | None:
    """:class:`ConsiderSensitivity` of the joint FFAD identification ``ident``
    (:class:`~ffad_opt.identify.models.aeroelastic.problem.FFADLogsIdentification` from ``logs`` with ``free`` and the
    ``identify_options`` it was made with) for the ``considered`` parameters (at their
    ``vehicle`` values, priors ``vehicle.priors``); None when there are none.

    ``linearisation`` (:data:`LINEARISATIONS`; ``"auto"``, the default: ``"expected-noise"`` for
    filter error, ``"observed"`` for output error):

    * ``"expected-noise"``: ``D = -M_tt^-1 M_tc`` of the information matrix with the
      noise covariance ``R*`` the estimate made again has *on average over the priors*.  The
      estimate made again re-estimates the noise covariance (output error directly, filter
      error by its relaxation to the innovation covariance), and every considered error that
      the free parameters cannot absorb raises it: ``dr_i = E_c[mean_k ((S_c + S_theta D) dc)_ki^2]
      = mean_k sum_j ((S_c + S_theta D)_kij sd_j)^2`` (the residual change after re-estimation,
      over the independent priors).  With many considered parameters that rise is nearly the
      same in every draw (on the seed-1 campaign the wing accelerometers' innovation variances
      x1.3-1.9), so the estimate follows ``c`` with the weights (and, filter error, the gain) of
      ``R* = R_hat + dr(R*)`` (:data:`NOISE_ROUNDS` rounds from ``R_hat``), not with those of
      ``R_hat``, where the model fits best.  (A statistical linearisation over the prior; Gelb,
      *Applied Optimal Estimation*, 1974, Sec. 6.2.)  ``noise_factor`` records ``R* / R_hat``.
      Measured (bench/consider_mc.py, seed-1 campaign, filter error, 25 considered): the
      filter's gain at ``R*`` is what matters (the weights alone at ``R*`` change nothing), the
      Monte Carlo with the estimate made again then has 0.99 times the stated variance, against
      0.88 with the tangent.  Output error has no gain: ``auto`` keeps the tangent for it (calm
      seed-1 campaign, 200 draws: 0.97 +- 0.05; on a short calm 2-log campaign the weights at
      ``R*`` moved the figure away from its Monte Carlo, 1.41 against the tangent's 1.24).
    * ``"observed"``: the tangent at the estimate, ``D = -H_tt^-1 H_tc`` with ``H`` the observed
      Hessian of the concentrated cost (:func:`observed_d`; falls back to ``"gauss-newton"``
      when a perturbed point cannot be run): what the estimate made again follows for small
      ``dc``.
    * ``"gauss-newton"``: the tangent from the information matrix at the estimate's noise
      covariance (without the residual curvature)."""
    from ..models.aeroelastic.problem import identify_ffad_logs

    if linearisation not in LINEARISATIONS:
        raise ValueError(f"linearisation must be one of {', '.join(LINEARISATIONS)}, not {linearisation!r}")
    if linearisation == "auto":
        fem = dict(identify_options or {}).get("method", "oem") == "fem"
        linearisation = "expected-noise" if fem else "observed"
    considered = tuple(considered)
    if not considered:
        return None
    free = tuple(free)
    res = ident.result
    at, opts = joint_point(ident, vehicle, considered, identify_options)
    pri = dict(vehicle.priors)
    sd = np.array([float(pri[c]) for c in considered])

    def point_at(R):
        return identify_ffad_logs(logs, vehicle, free=free + considered, simulators=simulators,
                                  information_at=at, information_R=R, information_point=True, **opts)

    point = point_at(res.R)
    names = list(point.names)
    ic = [names.index(c) for c in considered]
    D, it, kind, factor = None, None, linearisation, None
    if linearisation == "observed":
        out = observed_d(point, ic, sd)
        if out is None:
            kind = "gauss-newton"
        else:
            D, it = out
    if D is None:
        D, it, dr = _information_d(point, ic, sd)
        if linearisation == "expected-noise":
            from ffad_opt.errors import IdentificationError

            r_hat = np.diag(res.R).copy() if np.ndim(res.R) == 2 else np.asarray(res.R, float).ravel().copy()
            D0, it0 = D, it
            try:
                for _ in range(NOISE_ROUNDS):
                    D, it, dr = _information_d(point_at(r_hat + dr), ic, sd)
                factor = tuple(float(x) for x in (r_hat + dr) / r_hat)
            except IdentificationError:   # no filter at R* (not met on the FFAD campaigns): the tangent
                factor = None
            if factor is None or not np.all(np.isfinite(D)):
                D, it, kind, factor = D0, it0, "gauss-newton", None
    vfree = tuple(f for f in free if f in vehicle.params)   # timing elements are not flutter parameters
    rows = [it.index(names.index(f)) for f in vfree]
    return ConsiderSensitivity(vfree, considered, sd, D[rows, :],
                               {c: dict(vehicle.prior_sources).get(c, "") for c in considered}, kind, factor)


def _information_d(point, ic, sd) -> tuple[np.ndarray, list, np.ndarray]:
    """``(D, rows, dr)``: ``D = -M_tt^-1 M_tc`` of the information at ``point`` (rows: the
    quantities that are not ``ic``) and ``dr`` the expected rise of each output's noise
    variance over the priors ``sd`` of ``ic`` after re-estimation (:func:`consider_sensitivity`)."""
    M, _, E, dY = point.information()
    n = len(point.theta)
    ic = list(ic)
    it = [i for i in range(n) if i not in set(ic)]
    D = _solve(M[np.ix_(it, it)], M[np.ix_(it, ic)])
    # the output change per unit dc once the estimate has followed: S_c + S_theta D
    Sc = dY[:, :, ic] + np.einsum("kit,tj->kij", dY[:, :, it], D)
    dr = np.einsum("kij,j->i", np.nan_to_num(Sc) ** 2, np.asarray(sd, float) ** 2) / len(E)
    return D, it, dr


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
    (:func:`~.information.observed_hessian`: central differences of the exact gradient, steps
    :data:`~.information.HESSIAN_STEP` standard deviations of ``M + P^-1``, ``P`` the priors
    ``sd``; plus :func:`~.information.concentration_term`, since the estimate made again
    re-estimates the noise variances: output error directly, filter error by its relaxation to
    ``R = cov(innovations)``); ``rows`` the quantities of ``D``'s rows (the estimated ones but
    those held at a bound the cost pushes beyond: held there by the estimate made again too).
    None when a perturbed point cannot be run or ``H_tt`` is not positive definite."""
    from .information import HESSIAN_STEP, held_at_bounds, observed_hessian

    n = len(point.theta)
    ic = list(ic)
    theta = np.asarray(point.theta, float)
    lower, upper = point.bounds()
    M, G, _, _ = point.information(theta)
    pinv = np.zeros(n)
    pinv[ic] = 1.0 / np.asarray(sd, float) ** 2
    try:
        step_sd = np.sqrt(np.clip(np.diag(np.linalg.inv(M + np.diag(pinv))), 1e-300, None))
    except np.linalg.LinAlgError:
        return None
    cons = np.zeros(n, bool)
    cons[ic] = True
    held = ~cons & held_at_bounds(theta, G, lower, upper)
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
