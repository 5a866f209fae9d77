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
                         identify_options: Mapping | None = None, simulators: dict | None = None
                         ) -> ConsiderSensitivity | None:
    """:class:`ConsiderSensitivity` of the joint FFAD identification ``ident``
    (:class:`~ffad_opt.identify.models.aeroelastic.problem.FFADLogsIdentification` from ``logs`` with ``free`` and the
    ``identify_options`` it was made with) for the ``considered`` parameters (at their
    ``vehicle`` values, priors ``vehicle.priors``); None when there are none."""
    from ..models.aeroelastic.problem import identify_ffad_logs

    considered = tuple(considered)
    if not considered:
        return None
    free = tuple(free)
    res = ident.result
    at, opts = joint_point(ident, vehicle, considered, identify_options)
    names, M = identify_ffad_logs(logs, vehicle, free=free + considered, simulators=simulators,
                                  information_at=at, information_R=res.R, **opts)
    names = list(names)
    ic = [names.index(c) for c in considered]
    it = [i for i in range(len(names)) if i not in set(ic)]
    Mtt, Mtc = M[np.ix_(it, it)], M[np.ix_(it, ic)]
    try:
        D = -np.linalg.solve(Mtt, Mtc)
    except np.linalg.LinAlgError:
        D = -np.linalg.lstsq(Mtt, Mtc, rcond=None)[0]
    vfree = tuple(f for f in free if f in vehicle.params)   # timing elements are not flutter parameters
    rows = [it.index(names.index(f)) for f in vfree]
    pri = dict(vehicle.priors)
    return ConsiderSensitivity(vfree, considered, np.array([float(pri[c]) for c in considered]), D[rows, :],
                               {c: dict(vehicle.prior_sources).get(c, "") for c in considered})
