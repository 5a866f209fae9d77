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
:class:`~.information.LinearisationPoint`; the Gauss-Newton itself is :mod:`.map_estimate`'s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

from .map_estimate import PriorFit, gauss_newton_with_priors

__all__ = ["PriorFit", "PriorUpdate", "gauss_newton_with_priors", "update_considered"]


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
    #: what the update noticed (rounds not settled, quantities held at a bound ...)
    notes: tuple = ()
    #: the curvature its covariance is from: ``"observed"`` (Hessian) or ``"gauss-newton"``
    curvature: str = "observed"

    @property
    def names(self) -> tuple:
        return tuple(self.free) + tuple(self.considered)

    def prior_contributions(self, g) -> np.ndarray:
        """The prior part's variance of ``g' x`` (``g`` over :attr:`names`) per considered
        parameter: ``(g' (A^-1)_{:,j})^2 / sd_j^2``; they sum to ``g' prior g``."""
        return (np.asarray(g, float) @ self.prior_columns) ** 2 / self.sd ** 2

    def as_dict(self) -> dict:
        nm = list(self.names)
        nf = len(self.free)
        return {"method": "considered parameters updated by the data: Gauss-Newton on the estimates and the considered "
                          "parameters with their priors as pseudo-measurements (maximum a posteriori), the noise "
                          "covariance re-estimated at the result; covariance from the cost's "
                          + ("observed Hessian" if self.curvature == "observed" else "Gauss-Newton information"),
                "names": nm, "prior_sd": dict(zip(self.considered, map(float, self.sd))),
                "start": dict(zip(nm, map(float, self.start))), "values": dict(zip(nm, map(float, self.values))),
                "covariance_corrected": np.asarray(self.covariance["corrected"]).tolist(),
                "covariance_cramer_rao": np.asarray(self.covariance["cramer-rao"]).tolist(),
                "data_covariance_corrected": np.asarray(self.data["corrected"]).tolist(),
                "data_covariance_cramer_rao": np.asarray(self.data["cramer-rao"]).tolist(),
                "prior_columns": np.asarray(self.prior_columns).tolist(),
                "iterations": int(self.iterations), "converged": bool(self.converged),
                "curvature": self.curvature, "notes": list(self.notes),
                "steps_posterior_sd": [float(s) for s in self.steps],
                "posterior_sd_over_prior_sd": {c: float(np.sqrt(max(self.covariance["cramer-rao"][nf + j, nf + j], 0.0))
                                                        / s)
                                               for j, (c, s) in enumerate(zip(self.considered, self.sd))}}

    @classmethod
    def from_dict(cls, d: Mapping, priors: Mapping[str, float] | None = None) -> "PriorUpdate":
        """The update recorded by :meth:`as_dict` (an ID file).  Raises ``ValueError`` naming
        what is wrong: names not strings, repeated, or not the free names followed by the
        considered ones (``prior_sd``'s keys, in order); a value, prior or matrix entry that is
        not a finite number; matrices of the wrong size; covariances that are not the sum of
        their data and prior parts; ``iterations``/``converged`` of the wrong type.  (The
        priors are compared with the vehicle's by the caller.)"""
        def num(v, what):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{what} is not a finite number ({v!r})")
            return float(v)

        names = d.get("names")
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ValueError("names must be a list of parameter names")
        if len(set(names)) != len(names):
            raise ValueError("names repeat a parameter")
        psd = d.get("prior_sd")
        if not isinstance(psd, dict) or not psd:
            raise ValueError("prior_sd must map the considered parameters to their prior sd")
        cons = tuple(psd)
        nf = len(names) - len(cons)
        if nf < 0 or tuple(names[nf:]) != cons:
            raise ValueError("names must be the free parameters followed by the considered ones (prior_sd's keys, "
                             "in order)")
        free = tuple(names[:nf])
        sd = np.array([num(psd[c], f"prior_sd[{c}]") for c in cons])
        if np.any(sd <= 0):
            raise ValueError("a prior sd is not positive")
        for key in ("start", "values"):
            if not isinstance(d.get(key), dict) or set(d[key]) != set(names):
                raise ValueError(f"{key} must give every name a value")
        start = np.array([num(d["start"][n], f"start[{n}]") for n in names])
        values = np.array([num(d["values"][n], f"values[{n}]") for n in names])
        n, m = len(names), len(cons)

        def mat(key, shape):
            a = d.get(key)
            try:
                A = np.asarray(a, float)
            except (TypeError, ValueError):
                raise ValueError(f"{key} is not a numeric matrix") from None
            if A.shape != shape or not np.all(np.isfinite(A)):
                raise ValueError(f"{key} is not a finite {shape[0]}x{shape[1]} matrix")
            return A

        cov = {"corrected": mat("covariance_corrected", (n, n)), "cramer-rao": mat("covariance_cramer_rao", (n, n))}
        data = {"corrected": mat("data_covariance_corrected", (n, n)),
                "cramer-rao": mat("data_covariance_cramer_rao", (n, n))}
        pc = mat("prior_columns", (n, m))
        prior = (pc / sd[None, :] ** 2) @ pc.T
        prior = 0.5 * (prior + prior.T)
        for k in cov:
            scale = max(float(np.max(np.abs(cov[k]))), 1e-300)
            if float(np.max(np.abs(cov[k] - data[k] - prior))) > 1e-6 * scale:
                raise ValueError(f"covariance ({k}) is not the sum of its data and prior parts")
        it = d.get("iterations", 0)
        if isinstance(it, bool) or not isinstance(it, int) or it < 0:
            raise ValueError("iterations must be a non-negative integer")
        conv = d.get("converged", True)
        if not isinstance(conv, bool):
            raise ValueError("converged must be true or false")
        steps = d.get("steps_posterior_sd", [])
        if not isinstance(steps, list):
            raise ValueError("steps_posterior_sd must be a list")
        notes = d.get("notes", [])
        if not isinstance(notes, list) or not all(isinstance(x, str) for x in notes):
            raise ValueError("notes must be a list of strings")
        curv = d.get("curvature", "gauss-newton")
        if curv not in ("observed", "gauss-newton"):
            raise ValueError("curvature must be observed or gauss-newton")
        return cls(free, cons, sd, start, values, cov, data, prior, pc, it, conv,
                   tuple(num(x, "a step") for x in steps), {}, tuple(notes), curv)


R_ROUNDS = 8
"""Rounds of (Gauss-Newton with the noise covariance held, noise covariance re-estimated at the
result) of :func:`update_considered`."""

R_TOL = 1e-3
"""The rounds stop when no noise variance changes by more than this fraction."""


def _finished(fit, gp, ic, sd, mean) -> PriorFit:
    """The round's converged ``fit`` of the point ``gp`` with the observed Hessian and the
    colour-corrected information at its result (the rounds before are Gauss-Newton alone: only
    the last one's curvature is used, and each observed Hessian is 2n sensitivity runs).  The
    iteration from there stops at once (its step is the round's last, below the tolerance), so
    the values are the round's; iterations and steps stay the rounds'.  ``gp``'s filter state must
    be the fit's (no relaxation since)."""
    if not fit.converged:
        return fit
    from ffad_opt.errors import IdentificationError

    try:
        done = gauss_newton_with_priors(replace(gp, theta=fit.theta), ic, sd, prior_mean=mean, concentrated=True)
    except IdentificationError:
        return fit
    return replace(done, iterations=fit.iterations, steps=fit.steps, converged=fit.converged, theta=fit.theta)


def _reidentified_point(logs, vehicle, free, considered, values, identify_options, simulators, names):
    """Filter error, when the innovation variances of an updated point give no filter by
    rescaling the process noise (:meth:`~ffad_opt.identify.methods.filter_error.relaxation.Relaxation.compensate`;
    seen when vehicle values drawn 1-2 prior sd off let the update lower some innovation
    variances by half or more): the free parameters identified again (the engine's relaxation
    finds the noise covariance and process noise that belong together) with the considered
    parameters at their updated ``values``, and the joint problem's point there; the update's
    next round starts from it.  None when that identification fails or its point has other
    quantities."""
    from ffad_opt.errors import IdentificationError

    from ..models.aeroelastic.problem import identify_ffad_logs

    veh = vehicle.with_params({c: float(values[c]) for c in considered}, note="updated by the data")
    start = {f: float(values[f]) for f in free if f in values}
    try:
        again = identify_ffad_logs(logs, veh, free=tuple(free), simulators=simulators, start=start,
                                   **dict(identify_options or {}))
        point, _ = _joint_problem_point(again, logs, veh, free, considered, identify_options, simulators)
    except IdentificationError:
        return None
    return point if list(point.names) == list(names) else None


def _joint_problem_point(ident, logs, vehicle, free, considered, identify_options, simulators):
    """``(point, at)``: the joint problem (``free`` and ``considered`` estimated) frozen at the
    estimates of ``ident`` with the considered parameters at their ``vehicle`` values (``at``,
    every quantity by name) and ``ident``'s noise covariance."""
    from ..models.aeroelastic.problem import identify_ffad_logs
    from .consider import joint_point

    at, opts = joint_point(ident, vehicle, considered, identify_options)
    res = ident.result
    R = np.diag(np.asarray(res.R, float)).copy() if np.ndim(res.R) == 2 else np.asarray(res.R, float).copy()
    point = identify_ffad_logs(logs, vehicle, free=tuple(free) + tuple(considered), simulators=simulators,
                               information_at=at, information_R=R, information_point=True, **opts)
    return point, at


def update_considered(ident, logs, vehicle, free: Sequence[str], considered: Sequence[str],
                      identify_options: Mapping | None = None, simulators: dict | None = None
                      ) -> PriorUpdate | None:
    """:class:`PriorUpdate` of the joint FFAD identification ``ident``
    (:class:`~ffad_opt.identify.models.aeroelastic.problem.FFADLogsIdentification` from
    ``logs`` with ``free`` and the ``identify_options`` it was made with) for the
    ``considered`` parameters (priors ``vehicle.priors``, means their ``vehicle`` values); None
    when there are none."""
    considered = tuple(considered)
    if not considered:
        return None
    free = tuple(free)
    pri = dict(vehicle.priors)
    sd = np.array([float(pri[c]) for c in considered])
    mean = np.array([float(vehicle.params[c]) for c in considered])
    from ffad_opt.errors import IdentificationError

    iterations, steps, fit, reidentified = 0, (), None, 0
    notes: list = []
    change = np.inf
    point, at = _joint_problem_point(ident, logs, vehicle, free, considered, identify_options, simulators)
    names = list(point.names)
    ic = [names.index(c) for c in considered]
    ow = np.ones(point.Z.shape[1]) if point.output_weights is None else np.asarray(point.output_weights, float)
    for _ in range(R_ROUNDS):
        # the maximum a posteriori weighs the data by their noise (not by output weights)
        gp = replace(point, w=point.noise_w) if point.noise_w is not None else point
        try:   # the observed Hessian only in the last round (:func:`_finished`)
            new = gauss_newton_with_priors(gp, ic, sd, prior_mean=mean, curvature="gauss-newton",
                                           colour_corrected=False)
        except IdentificationError:
            if fit is None:
                raise
            notes.append("the re-estimated noise covariance gives no filter at the updated point: the update of "
                         "the previous round (its noise covariance) is kept, its covariance from the Gauss-Newton "
                         "information without colour correction")
            break
        fit = new
        iterations, steps = iterations + fit.iterations, steps + fit.steps
        if not fit.converged and point.relax is not None and reidentified < R_ROUNDS:
            # filter error stalled (no step lowers the cost: the filter runs out next to the
            # point, seen from vehicle values drawn 2 prior sd off): go on from the free
            # parameters identified again at the values reached
            again = _reidentified_point(logs, vehicle, free, considered, dict(zip(names, fit.theta)),
                                        identify_options, simulators, names)
            if again is not None:
                point, reidentified = again, reidentified + 1
                continue
        if not fit.converged:
            break   # said after the rounds
        # the noise covariance at the updated point (the residual or innovation variances): the
        # answer then does not depend on the fit with the considered parameters at their means
        E = gp.information(fit.theta)[2]
        r_new = np.nanmean(np.asarray(E, float) ** 2, axis=0)
        r_old = 1.0 / np.asarray(gp.w, float)
        change = float(np.max(np.abs(np.log(r_new / r_old))))
        if change < R_TOL or _ == R_ROUNDS - 1:
            fit = _finished(fit, gp, ic, sd, mean)
            break
        if point.relax is not None:   # filter error: R adopted with the process noise rescaled for it
            for frac in (1.0, 0.5, 0.25, 0.125):   # part of the way when the whole gives no filter
                theta2 = point.relax(fit.theta, r_old * (r_new / r_old) ** frac)
                r_set = point.current_r()
                if not np.allclose(r_set, r_old, rtol=1e-12, atol=0.0):
                    break
            if np.allclose(r_set, r_old, rtol=1e-12, atol=0.0):
                again = _reidentified_point(logs, vehicle, free, considered, dict(zip(names, fit.theta)),
                                            identify_options, simulators, names) if reidentified < R_ROUNDS else None
                if again is None:
                    notes.append("the re-estimated noise covariance gives no filter at the updated point: the update "
                                 "with the previous noise covariance is kept")
                    fit = _finished(fit, gp, ic, sd, mean)   # the filter's R was kept: gp's
                    break
                point, reidentified = again, reidentified + 1
                continue
            point = replace(point, theta=np.asarray(theta2, float), w=1.0 / r_set, noise_w=1.0 / r_set)
        else:
            point = replace(point, theta=fit.theta, w=ow / r_new, noise_w=1.0 / r_new)
    if not fit.converged:   # a round that stalled, or the last one re-identified after a stall
        notes.append(f"Gauss-Newton did not converge in {fit.iterations} iterations (last step "
                     f"{fit.steps[-1] if fit.steps else float('nan'):.2g} posterior sd)")
    if fit.converged and change >= R_TOL and not notes:
        notes.append(f"the noise covariance still changed by {100 * change:.2g} % in the last of {R_ROUNDS} rounds")
    if reidentified:
        notes.append(f"the free parameters identified again at the updated vehicle values ({reidentified} "
                     f"time{'s' if reidentified > 1 else ''}: adopting the re-estimated noise covariance by rescaling "
                     "the process noise gave no filter, or no step lowered the cost)")
    fit = replace(fit, iterations=iterations, steps=steps, converged=bool(fit.converged))
    if fit.held is not None and np.any(fit.held):
        notes.append("held at a bound: " + ", ".join(n for n, h in zip(names, fit.held) if h))
    vfree = tuple(f for f in free if f in vehicle.params)   # timing elements are not flutter parameters
    iv = [names.index(n) for n in vfree + considered]
    Ai = fit.inverse()
    data_c, prior = fit.covariances()
    data_r, _ = replace(fit, B=fit.M).covariances()   # white residuals: B = M
    sub = np.ix_(iv, iv)
    cov = {"corrected": (data_c + prior)[sub], "cramer-rao": (data_r + prior)[sub]}
    start = np.array([float(at[n]) for n in vfree + considered])
    return PriorUpdate(vfree, considered, sd, start, fit.theta[iv], cov,
                       {"corrected": data_c[sub], "cramer-rao": data_r[sub]}, prior[sub], Ai[np.ix_(iv, ic)],
                       fit.iterations, fit.converged, fit.steps,
                       {c: dict(vehicle.prior_sources).get(c, "") for c in considered}, tuple(notes), fit.curvature)
