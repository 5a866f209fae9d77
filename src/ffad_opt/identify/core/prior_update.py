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

import math
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

from .information import HESSIAN_STEP, evaluate_point, held_at_bounds, observed_hessian

__all__ = ["PriorFit", "PriorUpdate", "gauss_newton_with_priors", "update_considered"]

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
    from .consider import joint_point

    veh = vehicle.with_params({c: float(values[c]) for c in considered}, note="updated by the data")
    start = {f: float(values[f]) for f in free if f in values}
    try:
        again = identify_ffad_logs(logs, veh, free=tuple(free), simulators=simulators, start=start,
                                   **dict(identify_options or {}))
        at, opts = joint_point(again, veh, considered, identify_options)
        res = again.result
        R = np.diag(np.asarray(res.R, float)).copy() if np.ndim(res.R) == 2 else np.asarray(res.R, float).copy()
        point = identify_ffad_logs(logs, veh, free=tuple(free) + tuple(considered), simulators=simulators,
                                   information_at=at, information_R=R, information_point=True, **opts)
    except IdentificationError:
        return None
    return point if list(point.names) == list(names) else None


def update_considered(ident, logs, vehicle, free: Sequence[str], considered: Sequence[str],
                      identify_options: Mapping | None = None, simulators: dict | None = None
                      ) -> PriorUpdate | None:
    """:class:`PriorUpdate` of the joint FFAD identification ``ident``
    (:class:`~ffad_opt.identify.models.aeroelastic.problem.FFADLogsIdentification` from
    ``logs`` with ``free`` and the ``identify_options`` it was made with) for the
    ``considered`` parameters (priors ``vehicle.priors``, means their ``vehicle`` values); None
    when there are none."""
    from ..models.aeroelastic.problem import identify_ffad_logs
    from .consider import joint_point

    considered = tuple(considered)
    if not considered:
        return None
    free = tuple(free)
    res = ident.result
    at, opts = joint_point(ident, vehicle, considered, identify_options)
    pri = dict(vehicle.priors)
    sd = np.array([float(pri[c]) for c in considered])
    mean = np.array([float(vehicle.params[c]) for c in considered])
    R = np.diag(np.asarray(res.R, float)).copy() if np.ndim(res.R) == 2 else np.asarray(res.R, float).copy()
    from ffad_opt.errors import IdentificationError

    iterations, steps, fit, reidentified = 0, (), None, 0
    notes: list = []
    rounds_ok, change = True, np.inf
    point = identify_ffad_logs(logs, vehicle, free=free + considered, simulators=simulators,
                               information_at=at, information_R=R, information_point=True, **opts)
    names = list(point.names)
    ic = [names.index(c) for c in considered]
    ow = np.ones(point.Z.shape[1]) if point.output_weights is None else np.asarray(point.output_weights, float)
    for _ in range(R_ROUNDS):
        # the maximum a posteriori weighs the data by their noise (not by output weights)
        gp = replace(point, w=point.noise_w) if point.noise_w is not None else point
        try:
            new = gauss_newton_with_priors(gp, ic, sd, prior_mean=mean, concentrated=True)
        except IdentificationError:
            if fit is None:
                raise
            notes.append("the re-estimated noise covariance gives no filter at the updated point: the update of "
                         "the previous round (its noise covariance) is kept")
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
            rounds_ok = False
            notes.append(f"Gauss-Newton did not converge in {fit.iterations} iterations (last step "
                         f"{fit.steps[-1] if fit.steps else float('nan'):.2g} posterior sd)")
            break
        # the noise covariance at the updated point (the residual or innovation variances): the
        # answer then does not depend on the fit with the considered parameters at their means
        E = gp.information(fit.theta)[2]
        r_new = np.nanmean(np.asarray(E, float) ** 2, axis=0)
        r_old = 1.0 / np.asarray(gp.w, float)
        change = float(np.max(np.abs(np.log(r_new / r_old))))
        if change < R_TOL:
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
                    break
                point, reidentified = again, reidentified + 1
                continue
            point = replace(point, theta=np.asarray(theta2, float), w=1.0 / r_set, noise_w=1.0 / r_set)
        else:
            point = replace(point, theta=fit.theta, w=ow / r_new, noise_w=1.0 / r_new)
    if not fit.converged and rounds_ok:   # the last round was a stalled one, re-identified
        rounds_ok = False
        notes.append(f"Gauss-Newton did not converge in {fit.iterations} iterations (last step "
                     f"{fit.steps[-1] if fit.steps else float('nan'):.2g} posterior sd)")
    if rounds_ok and change >= R_TOL and not notes:
        notes.append(f"the noise covariance still changed by {100 * change:.2g} % in the last of {R_ROUNDS} rounds")
    if reidentified:
        notes.append(f"the free parameters identified again at the updated vehicle values ({reidentified} "
                     f"time{'s' if reidentified > 1 else ''}: adopting the re-estimated noise covariance by rescaling "
                     "the process noise gave no filter, or no step lowered the cost)")
    fit = replace(fit, iterations=iterations, steps=steps, converged=bool(fit.converged and rounds_ok))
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
