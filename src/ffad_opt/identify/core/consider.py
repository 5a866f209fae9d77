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

``D`` of a joint identification of the aeroelastic vehicle family (logs, vehicle priors) is
:func:`ffad_opt.identify.models.aeroelastic.consider.consider_sensitivity`; this module is the
model-generic part (the information matrix of any estimation problem).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

__all__ = ["ConsiderSensitivity", "considered_names", "information_matrix"]


@dataclass(frozen=True)
class ConsiderSensitivity:
    """``D[i, j] = d theta_hat_i / d c_j`` for the free vehicle parameters ``free`` and the
    considered ``names`` (prior standard deviations ``sd``, their units)."""

    free: tuple
    names: tuple
    sd: np.ndarray
    D: np.ndarray
    sources: Mapping[str, str] = field(default_factory=dict)

    def covariance(self) -> np.ndarray:
        """The considered covariance of the free estimates, ``D P_c D^T``."""
        Dw = self.D * self.sd[None, :]
        return Dw @ Dw.T

    def as_dict(self) -> dict:
        return {"names": list(self.names), "prior_sd": dict(zip(self.names, map(float, self.sd))),
                "dtheta_dc": {f: dict(zip(self.names, map(float, row))) for f, row in zip(self.free, self.D)},
                "method": "Schmidt consider: D = -M_tt^-1 M_tc of the information matrix with the considered "
                          "parameters free, at the estimate"}


def considered_names(vehicle, free: Sequence[str]) -> tuple:
    """The vehicle parameters with a prior (vehicle file) that are not estimated, in the
    vehicle's parameter order."""
    pri = dict(getattr(vehicle, "priors", {}) or {})
    free = set(free)
    return tuple(n for n in vehicle.parameter_names if n in pri and n not in free)


def information_matrix(prob, method: str, at: Mapping[str, float], R=None, fem_options: Mapping | None = None):
    """``(names, M)``: the information matrix of ``prob`` (an output-error problem,
    :mod:`.segments`; with ``method == "fem"`` its filter-error problem with the ``[fem]`` table
    ``fem_options``, :func:`ffad_opt.identify.methods.filter_error.estimate.fem_problem`) at the point ``at`` (every estimated
    quantity by name; ``F`` entries as standard deviations) with the noise covariance ``R``
    (variances per output, or its diagonal matrix; None: the residual variances at ``at``).
    Output error: ``sum S' W R^-1 S`` with the problem's output weights ``W``; filter error: the
    innovations' (:meth:`FilterProblem.information`).  This is the Gauss-Newton (Fisher) form:
    it leaves out the residual curvature ``sum e' W d2y/dtheta dc``, which vanishes with white
    residuals as N grows but is not nothing on a short record (tests/test_consider.py: the
    estimate's shift with a wing accelerometer's modal deflection 15 % off on two calm 10 s
    logs, with a damping or a generalized mass within 3 %)."""
    from .statistics import normal_equations, residual_stats

    r = None if R is None else np.asarray(R, float)
    if r is not None and r.ndim == 2:
        r = np.diag(r).copy()
    if method == "fem":
        from ..methods.filter_error.estimate import fem_problem

        fp = fem_problem(prob, fem_options)
        fp.reset(r)
        theta = fp.start_vector(dict(at))
        _missing(theta, fp.names)
        if r is None:
            fp.ensure_R(theta) if hasattr(fp, "ensure_R") else None
        return tuple(fp.names), fp.relaxation.information(theta)
    theta = np.asarray(prob.start_vector(dict(at)), float)
    _missing(theta, prob.names)
    Y, dY = prob.simulate_sens(theta)
    E, r_res, _ = residual_stats(prob.Z, Y, prob.cost_weights)
    rr = r_res if r is None else r
    M, _ = normal_equations(dY, E, np.asarray(prob.weights, float) / rr)
    return tuple(prob.names), M


def _missing(theta, names):
    from ffad_opt.errors import IdentificationError

    bad = [n for n, v in zip(names, theta) if not np.isfinite(v)]
    if bad:
        raise IdentificationError(f"information matrix: no value for {', '.join(bad)}")
