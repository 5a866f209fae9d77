"""The information matrix of an estimation problem at a given point, every estimated quantity
by name: output error's ``sum S' W R^-1 S`` or filter error's innovation form.  Used by the
consider covariance (:mod:`.consider`), the prior update (:mod:`.prior_update`) and by an FFAD
identification asked for its information at a point
(:func:`ffad_opt.identify.models.aeroelastic.problem.identify_ffad_logs` ``information_at``);
the observed Hessian of the (prior-weighted, concentrated) cost there (:func:`observed_hessian`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

__all__ = ["LinearisationPoint", "linearisation_point", "information_matrix", "concentration_term", "HESSIAN_STEP",
           "observed_hessian", "evaluate_point", "held_at_bounds"]


@dataclass(frozen=True)
class LinearisationPoint:
    """An estimation problem frozen at a point: its quantities ``names`` (the problem's own
    parametrisation: filter-error process-noise entries as variances), their values ``theta``,
    the measured outputs ``Z`` (samples x outputs, records stacked, ``lengths`` samples each),
    the residual weights ``w`` per output (output weight / noise variance, held fixed) and
    ``simulate_sens(theta) -> (Y, dY)`` the predicted outputs (output error: the simulation;
    filter error: the one-step predictions, so ``Z - Y`` are the innovations) with their exact
    sensitivities ``dY`` (samples x outputs x quantities)."""

    names: tuple
    theta: np.ndarray
    Z: np.ndarray
    w: np.ndarray
    lengths: tuple
    simulate_sens: Callable
    method: str
    #: quantities held as variances in ``theta`` (filter-error process noise: named by its
    #: standard deviation)
    variance_names: tuple = ()
    #: the problem's bounds of ``theta`` (None: none)
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    #: the noise weights alone, ``1 / r`` (``w`` includes the problem's output weights)
    noise_w: np.ndarray | None = None
    #: the output weights of the cost ``sum_i weight_i ln r_i`` (None: all 1)
    output_weights: np.ndarray | None = None
    #: filter error: ``relax(theta, r) -> theta'`` adopts the innovation variances ``r`` with
    #: the process noise rescaled for them, ``current_r()`` the variances in use (None: output
    #: error, whose weights are ``1 / r`` directly)
    relax: Callable | None = None
    current_r: Callable | None = None

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` of ``theta`` as arrays (+-inf where the problem has none)."""
        n = len(self.theta)
        return (np.full(n, -np.inf) if self.lower is None else np.asarray(self.lower, float),
                np.full(n, np.inf) if self.upper is None else np.asarray(self.upper, float))

    def information(self, theta=None):
        """``(M, G, E, dY)`` at ``theta`` (default: the point): ``M = sum S' W S``, the
        gradient ``G = sum S' W e`` of minus half the weighted residual sum of squares, the
        residuals ``E = Z - Y`` and their sensitivities."""
        from .statistics import normal_equations

        th = self.theta if theta is None else np.asarray(theta, float)
        Y, dY = self.simulate_sens(th)
        E = self.Z - Y
        M, G = normal_equations(dY, np.nan_to_num(E), self.w)
        return M, G, E, dY


_R_SCALES = (1.5, 2.0, 3.0, 5.0, 10.0, 20.0)
"""Innovation-variance scales tried when no sampled filter has the given ones."""


def concentration_term(E, dY, w) -> np.ndarray:
    """The part of the Hessian of the *concentrated* cost ``(N/2) sum_i w_i ln r_i(theta)``
    (``r_i = mean_k e_ik^2``: the noise variances estimated with the parameters, as output error
    and the filter-error relaxation do) that the Hessian at fixed noise weights lacks:
    ``-(2/N) sum_i w_i a_i a_i' / r_i^2`` with ``a_i = sum_k e_ik S_ik`` (``E`` residuals,
    ``dY`` sensitivities, ``w`` the output weights; non-finite residuals count as 0).  Zero
    where every output's own gradient vanishes; not where only their sum does."""
    E = np.nan_to_num(np.asarray(E, float))
    dY = np.asarray(dY, float)
    n = len(E)
    r = np.einsum("ki,ki->i", E, E) / n
    a = np.einsum("ki,kij->ij", E, dY)                       # (outputs, quantities)
    coef = np.asarray(w, float) / np.where(r > 0, r, np.inf) ** 2
    return -(2.0 / n) * (a.T * coef[None, :]) @ a


def linearisation_point(prob, method: str, at: Mapping[str, float], R=None,
                        fem_options: Mapping | None = None) -> LinearisationPoint:
    """:class:`LinearisationPoint` of ``prob`` (an output-error problem, :mod:`.segments`; with
    ``method == "fem"`` its filter-error problem with the ``[fem]`` table ``fem_options``,
    :func:`ffad_opt.identify.methods.filter_error.estimate.fem_problem`) at the point ``at``
    (every estimated quantity by name; ``F`` entries as standard deviations) with the noise
    covariance ``R`` (variances per output, or its diagonal matrix; None: the residual
    variances at ``at``)."""
    from .statistics import residual_stats

    r = None if R is None else np.asarray(R, float)
    if r is not None and r.ndim == 2:
        r = np.diag(r).copy()
    if method == "fem":
        from ..methods.filter_error.estimate import fem_problem

        fp = fem_problem(prob, fem_options)
        fp.reset(r)
        theta = np.asarray(fp.start_vector(dict(at)), float)
        _missing(theta, fp.names)
        if r is None:
            fp.ensure_R(theta) if hasattr(fp, "ensure_R") else None
        Y, dY = fp.simulate_sens(theta)         # fixes the filter's R at this point
        if r is not None and not (np.all(np.isfinite(Y)) and np.all(np.isfinite(dY))):
            # no filter has these innovation variances (the sampled gain, riccati = "discrete",
            # needs R above what F alone gives: an unconverged fit's innovation variances can be
            # below its filter's R): the smallest of R x 1.5, 2, 3, 5, 10, 20 that has one
            for scale in _R_SCALES:
                fp.reset(r * scale)
                Y, dY = fp.simulate_sens(theta)
                if np.all(np.isfinite(Y)) and np.all(np.isfinite(dY)):
                    break
        w = 1.0 / np.asarray(fp.relaxation.current_R(), float).ravel()
        lengths = tuple(getattr(fp, "lengths", (len(fp.Z),)))
        from ..methods.filter_error.problem import all_noise_names

        noise = set(all_noise_names(fp.model))
        return LinearisationPoint(tuple(fp.names), theta, np.asarray(fp.Z, float), w, lengths,
                                  fp.simulate_sens, "fem", tuple(n for n in fp.names if n in noise),
                                  _bound(fp, "lower"), _bound(fp, "upper"), w, None, fp.relaxation.compensate,
                                  lambda: np.array(fp.relaxation.current_R(), float).ravel())
    theta = np.asarray(prob.start_vector(dict(at)), float)
    _missing(theta, prob.names)
    if r is None:
        Y = prob.simulate_sens(theta)[0]
        _, r, _ = residual_stats(prob.Z, Y, prob.cost_weights)
    lengths = tuple(getattr(prob, "lengths", (len(prob.Z),)))
    return LinearisationPoint(tuple(prob.names), theta, np.asarray(prob.Z, float),
                              np.asarray(prob.weights, float) / np.asarray(r, float), lengths,
                              prob.simulate_sens, "oem", (), _bound(prob, "lower"), _bound(prob, "upper"),
                              1.0 / np.asarray(r, float), np.asarray(prob.weights, float).copy())


def _bound(prob, which: str):
    b = getattr(prob, which, None)
    return None if b is None else np.asarray(b, float).copy()


def information_matrix(prob, method: str, at: Mapping[str, float], R=None, fem_options: Mapping | None = None):
    """``(names, M)``: the information matrix of ``prob`` at the point ``at``
    (:func:`linearisation_point`).  Output error: ``sum S' W R^-1 S`` with the problem's output
    weights ``W``; filter error: the innovations' (:meth:`~ffad_opt.identify.methods.filter_error.relaxation.Relaxation.information`).  This is the Gauss-Newton (Fisher) form:
    it leaves out the residual curvature ``sum e' W d2y/dtheta dc``, which vanishes with white
    residuals as N grows (tests/test_consider.py: the estimate's shift with a wing
    accelerometer's modal deflection on two calm 10 s logs within 0.23 % of the estimate made
    again at +-0.02 prior sd; the observed Hessian 0.15 %)."""
    pt = linearisation_point(prob, method, at, R, fem_options)
    M = pt.information()[0]
    return pt.names, M


def _missing(theta, names):
    from ffad_opt.errors import IdentificationError

    bad = [n for n, v in zip(names, theta) if not np.isfinite(v)]
    if bad:
        raise IdentificationError(f"information matrix: no value for {', '.join(bad)}")


HESSIAN_STEP = 1e-3
"""Central-difference step of the observed Hessian, in posterior standard deviations: the
gradient is far from linear over a tenth of one (calm seed-1 campaign: the omega2 column of the
prior response 15 % off at 0.1, 0.2 % at 0.01, 0.002 % at 0.001 against re-solved estimates)."""


def held_at_bounds(theta, g, lower, upper) -> np.ndarray:
    """The quantities at a bound that the cost's descent direction ``g`` (minus its gradient)
    pushes beyond: held there by an active-set step."""
    return ((theta <= lower) & (g < 0)) | ((theta >= upper) & (g > 0))


def evaluate_point(point, theta):
    """``point.information(theta)`` or None when the model cannot be run there (no stabilising
    filter gain, non-finite outputs)."""
    from ffad_opt.errors import IdentificationError

    try:
        with np.errstate(all="ignore"):
            out = point.information(theta)
    except IdentificationError:
        return None
    return out if np.all(np.isfinite(out[0])) and np.all(np.isfinite(out[1])) else None


def observed_hessian(point, theta, G, pinv, step, held, lower, upper, concentrated: bool = False,
                     columns: Sequence[int] | None = None, output_weights=None) -> np.ndarray | None:
    """The Hessian of the prior-weighted concentrated cost at ``theta``: central differences of
    the exact gradient ``G`` (``-dG/dtheta``; one-sided next to a bound; steps ``step``,
    :data:`HESSIAN_STEP` posterior sd), symmetrised, plus (``concentrated``: the noise variances estimated
    with the parameters) the outer-product term (:func:`concentration_term` with
    the ``output_weights``, default 1: the update weighs the data by their noise alone) and
    ``diag(pinv)``; None when a perturbed point cannot be run.  ``columns``: difference only
    these quantities (2 runs each); the other columns are the differenced ones' rows (the
    Hessian is symmetric), zero where neither is differenced."""
    n = len(theta)
    H = np.zeros((n, n))
    done = np.zeros(n, bool)
    for j in (range(n) if columns is None else columns):
        done[j] = True
        if held[j]:
            H[j, j] = 1.0
            continue
        h = float(step[j])
        up, dn = theta.copy(), theta.copy()
        up[j] = min(theta[j] + h, upper[j])
        dn[j] = max(theta[j] - h, lower[j])
        if up[j] - dn[j] <= 0:
            return None
        a, b = evaluate_point(point, up), evaluate_point(point, dn)
        if a is None or b is None:
            return None
        H[:, j] = -(a[1] - b[1]) / (up[j] - dn[j])
    # the noise variances are re-estimated at the result (the rounds of update_considered): the
    # cost is the concentrated one, whose Hessian has the outer-product term too
    _, _, E, dY = point.information(theta)
    ow = np.ones(E.shape[1]) if output_weights is None else np.asarray(output_weights, float)
    C = concentration_term(E, dY, ow) if concentrated else np.zeros((n, n))
    keep = ~np.asarray(held, bool)
    C[~keep, :] = 0.0
    C[:, ~keep] = 0.0
    if columns is None:
        H = 0.5 * (H + H.T) + C + np.diag(pinv)
    else:   # both differenced: the mean; one: its value (the other entry is 0)
        H = np.where(np.outer(done, done), 0.5 * (H + H.T), H + H.T) + C + np.diag(pinv)
    return H
