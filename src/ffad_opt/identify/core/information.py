"""The information matrix of an estimation problem at a given point, every estimated quantity
by name: output error's ``sum S' W R^-1 S`` or filter error's innovation form.  Used by the
consider covariance (:mod:`.consider`) and by an FFAD identification asked for its
information at a point (:func:`ffad_opt.identify.models.aeroelastic.problem.identify_ffad_logs` ``information_at``)."""
from __future__ import annotations

from typing import Mapping

import numpy as np

__all__ = ["information_matrix"]


_R_SCALES = (1.5, 2.0, 3.0, 5.0, 10.0, 20.0)


def information_matrix(prob, method: str, at: Mapping[str, float], R=None, fem_options: Mapping | None = None):
    """``(names, M)``: the information matrix of ``prob`` (an output-error problem,
    :mod:`.segments`; with ``method == "fem"`` its filter-error problem with the ``[fem]`` table
    ``fem_options``, :func:`ffad_opt.identify.methods.filter_error.estimate.fem_problem`) at the point ``at`` (every estimated
    quantity by name; ``F`` entries as standard deviations) with the noise covariance ``R``
    (variances per output, or its diagonal matrix; None: the residual variances at ``at``).
    Output error: ``sum S' W R^-1 S`` with the problem's output weights ``W``; filter error: the
    innovations' (:meth:`~ffad_opt.identify.methods.filter_error.relaxation.Relaxation.information`).  This is the Gauss-Newton (Fisher) form:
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
        M = fp.relaxation.information(theta)
        if r is not None and not np.all(np.isfinite(M)):
            # no filter has these innovation variances (the sampled gain, riccati = "discrete",
            # needs R above what F alone gives: an unconverged fit's innovation variances can be
            # below its filter's R): the smallest of R x 1.5, 2, 3, 5, 10, 20 that has one
            for scale in _R_SCALES:
                fp.reset(r * scale)
                M = fp.relaxation.information(theta)
                if np.all(np.isfinite(M)):
                    break
        return tuple(fp.names), M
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
