"""Multiple-shooting output-error estimation (``--method multiple-shooting``): a CasADi NLP
solved with IPOPT, for models that are unstable on the record's time scale.

Plain output error integrates the model from ``x0`` over the whole record; for an unstable
model the response and its sensitivities grow exponentially (:mod:`ffad_opt.identify.core.stability`).  Multiple
shooting cuts every segment into intervals of ``node_interval`` samples and makes the state
at each interval start (a *shooting node*) an unknown of the optimisation, with

* the book's discretisation inside each interval: one RK4 step per sample, input ``u_k`` at
  the start, ``(u_k + u_{k+1})/2`` at the half steps, ``u_{k+1}`` at the end
  (:func:`~ffad_opt.identify.core.sensitivity.rk4_step`; the problem simulator's substeps with linearly
  interpolated inputs where it has them, e.g. the FFAD), ``y_k = g(x_k, u_k, theta)``;
* continuity as equality constraints: the state integrated to the end of interval ``j``
  equals node ``j+1``; node 0 of each segment is that segment's ``x0`` (fixed, or entries
  estimated as parameters ``x0_<state>``); never integrated across a segment boundary;
* cost ``1/2 sum_k sum_i w_i (z_ki - y_ki)^2 / r_i``, ``R = diag(r)`` an NLP parameter,
  relaxed in an outer loop: solve, set ``r_i`` to the mean squared residual, solve again
  (warm started), until the relative change of ``det R`` (``prod r_i^w_i``) is below ``tol``.
  The fixed point is a stationary point of ``ln det R`` on the continuity manifold, i.e. the
  output-error maximum-likelihood optimum (the same one as :func:`~ffad_opt.identify.core.engine.estimate` where
  that converges), but each interval is short, so the optimisation never sees the
  exponential growth of the open-loop response.

Node states start at the measured values of the states that are measured outputs, the other
states from integrating each interval from the previous node guess.  The NLP, with exact
derivatives assembled from per-interval blocks, is built in :mod:`.nlp`.

**Standard errors** (the choice): the Gauss-Newton (Cramer-Rao) information of the
*condensed* problem at the optimum.  The continuity constraints define the nodes as
functions of ``theta``; ``dnodes/dtheta = -C_s^-1 C_theta`` (``C_s`` block lower-bidiagonal
with ``-I`` on the diagonal: a sparse forward substitution) gives the output sensitivities
``S_k = dy_k/dtheta`` of the continuous trajectory, and ``M = sum S_k^T R^-1 S_k``: the same
information matrix as output error at the same estimate, computed without integrating the
sensitivities over the whole record.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Mapping

import numpy as np

from ffad_opt.errors import IdentificationError, InputError

from ...core.results import EstimationResult, IterationRecord
from ...core.stability import curvature_warning, problem_root_check
from .nlp import (ShootingProblem, ShootingSegment, build_nlp, condensed_sensitivities,
                           initial_nodes)

__all__ = ["DEFAULT_NODE_INTERVAL", "OPTION_KEYS", "ShootingSegment", "ShootingProblem", "shooting_problem",
           "estimate_multiple_shooting", "run_multiple_shooting", "IPOPT_DEFAULTS"]

#: samples per shooting interval unless the problem says otherwise
DEFAULT_NODE_INTERVAL = 10
#: IPOPT settings of every inner solve (overridable through ``ipopt=``)
IPOPT_DEFAULTS = {"tol": 1e-10, "acceptable_tol": 1e-8, "max_iter": 500, "print_level": 0,
                  "sb": "yes"}


#: IPOPT return states taken as a solved inner problem ("search direction too small": the
#: point is optimal to round-off, typically on a warm start at the optimum)
_ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small")


def _segment_of(prob, name: str, columns) -> ShootingSegment:
    """One :class:`~ffad_opt.identify.core.oeproblem.OEProblem` as a segment; ``columns[j]`` = global ``theta``
    index of its local entry ``j``."""
    nf, nx0 = len(prob.p_idx), len(prob.x0_idx)
    x0_theta = [-1] * prob.model.nx
    for j, i in enumerate(prob.x0_idx):
        x0_theta[int(i)] = int(columns[nf + j])
    bias_theta = [-1] * len(prob.outputs)
    for j, i in enumerate(prob.bias_idx):
        bias_theta[int(i)] = int(columns[nf + nx0 + j])
    return ShootingSegment(name, np.asarray(prob.U, float), np.asarray(prob.Z, float),
                           np.asarray(prob.x0_base, float), tuple(x0_theta), tuple(bias_theta))


def shooting_problem(prob) -> ShootingProblem:
    """The :class:`ShootingProblem` of an :class:`~ffad_opt.identify.core.oeproblem.OEProblem` (one segment) or a
    :class:`~ffad_opt.identify.core.segments.SegmentedProblem` (its segments, common parameters first)."""
    parts = getattr(prob, "segments", None)
    if parts is None:
        first, segs = prob, (_segment_of(prob, "record", np.arange(prob.n_theta)),)
    else:
        first = parts[0]
        segs = tuple(_segment_of(pp, nm, cols)
                     for pp, nm, cols in zip(parts, prob.segment_names, prob.columns))
    records = parts or (prob,)
    dts = {round(float(pp.dt), 12) for pp in records}
    if len(dts) != 1:
        raise IdentificationError(f"multiple shooting needs one time step for all segments, got {sorted(dts)}")
    sims = [getattr(pp, "simulator", None) for pp in records]
    if any(getattr(sm, "x0_fn", None) is not None for sm in sims):
        raise IdentificationError("multiple shooting needs x0 fixed or estimated; this problem computes it "
                                  "from the parameters (FFAD x0 mode 'equilibrium'): use --x0-mode trim "
                                  "or --method oem")
    subs = {int(getattr(sm, "substeps", 1) or 1) for sm in sims}
    if len(subs) != 1:
        raise IdentificationError(f"multiple shooting needs one substep count for all segments, got {sorted(subs)}")
    return ShootingProblem(first.model, float(first.dt), np.asarray(first.out_idx), tuple(prob.outputs),
                           np.asarray(prob.weights, float), tuple(prob.names), tuple(prob.kinds),
                           np.asarray(first.p_base, float), np.asarray(first.p_idx), np.asarray(prob.lower),
                           np.asarray(prob.upper), segs, subs.pop())


def _cost(r: np.ndarray, weights: np.ndarray) -> float:
    return float(np.log(r) @ weights)


def estimate_multiple_shooting(prob, start: Mapping[str, float] | None = None, *,
                               node_interval: int = DEFAULT_NODE_INTERVAL, tol: float = 1e-4,
                               max_iter: int = 50, ipopt: Mapping | None = None) -> EstimationResult:
    """Multiple-shooting ML estimate on the output-error problem ``prob`` (an
    :class:`~ffad_opt.identify.core.oeproblem.OEProblem` or :class:`~ffad_opt.identify.core.segments.SegmentedProblem`) from ``start``
    (values by name; the problem's defaults for the rest); see the module docstring.

    ``max_iter`` bounds the outer (R-relaxation) iterations; the result's ``iterations``
    counts them, ``n_evaluations`` the IPOPT iterations summed over all inner solves.
    Statistics, warnings and residual diagnostics come from :func:`~ffad_opt.identify.core.engine.finish` with the
    condensed sensitivities.
    """
    from ...core.engine import finish

    t_start = time.perf_counter()
    k = int(node_interval) if not isinstance(node_interval, bool) else 0
    if k < 1:
        raise InputError(f"node_interval must be an integer >= 1 (samples), got {node_interval!r}")
    if not tol > 0:
        raise InputError(f"tol must be positive, got {tol}")
    sp = shooting_problem(prob)
    theta0 = np.asarray(prob.start_vector(start), float)
    if not np.all(np.isfinite(theta0)):
        raise InputError(f"start values must be finite, got {dict(zip(sp.names, theta0))}")
    longest = max(seg.n for seg in sp.segments)
    if k > longest:
        raise InputError(f"node_interval {k} exceeds the longest segment ({longest} samples)")
    opts = dict(IPOPT_DEFAULTS)
    opts.update(ipopt or {})
    nlp = build_nlp(sp, k, opts)
    w = initial_nodes(sp, nlp, np.clip(theta0, sp.lower, sp.upper))
    lbx = np.full(nlp.n_w, -np.inf)
    ubx = np.full(nlp.n_w, np.inf)
    lbx[:sp.n_theta], ubx[:sp.n_theta] = sp.lower, sp.upper
    Z = sp.Z
    wts = sp.weights

    def residuals(wv):
        Y = np.array(nlp.outputs_fn(wv)).T
        E = Z - Y
        return Y, E, np.einsum("ki,ki->i", E, E) / len(E)

    Y, E, r = residuals(w)
    if not np.all(np.isfinite(r)) or r.min() <= 0:
        raise IdentificationError("multiple shooting: the initial node trajectory is not finite; "
                                  "try other start values")
    ld = _cost(r, wts)
    history = [IterationRecord(0, math.exp(ld), 0.0, 0, 0.0)]
    converged, message, n_ipopt, it = False, "maximum number of R updates reached", 0, 0
    lam_g = None
    for it in range(1, max_iter + 1):
        args = dict(x0=w, p=wts / r, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
        if lam_g is not None:
            args["lam_g0"] = lam_g
        sol = nlp.solver(**args)
        stats = nlp.solver.stats()
        n_ipopt += int(stats.get("iter_count", 0))
        if not stats.get("success", False) and stats.get("return_status") not in _ACCEPTED:
            message = f"IPOPT failed in R update {it}: {stats.get('return_status')}"
            it -= 1
            break
        w_new = np.array(sol["x"]).ravel()
        lam_g = sol["lam_g"]
        Yn, En, rn = residuals(w_new)
        ldn = _cost(rn, wts)
        rel = abs(math.expm1(ldn - ld))
        history.append(IterationRecord(it, math.exp(ldn),
                                       float(np.linalg.norm(w_new[:sp.n_theta] - w[:sp.n_theta])), 0, 0.0))
        w, Y, E, r, ld = w_new, Yn, En, rn, ldn
        if rel < tol:
            converged = True
            message = f"relative change of det(R) {rel:.2e} < tol {tol:.1e}"
            break
    theta = w[:sp.n_theta].copy()
    defect = float(np.max(np.abs(np.array(nlp.g_fn(w))))) if nlp.n_c else 0.0
    message += (f" ({n_ipopt} IPOPT iterations, node every {k} samples, largest continuity "
                f"defect {defect:.1e})")
    dY = condensed_sensitivities(nlp, w, len(Z), len(sp.outputs))
    res = finish(prob, theta, theta0, Y, dY, E, r, ld, history=tuple(history), iterations=it,
                 converged=converged, message=message, n_evaluations=n_ipopt,
                 elapsed=time.perf_counter() - t_start, optimizer="ipopt", method="multiple-shooting")
    note = curvature_warning(problem_root_check(prob, theta)[0])
    return dataclasses.replace(res, warnings=res.warnings + (note,)) if note else res


#: keys of the problem file's ``[multiple-shooting]`` table
OPTION_KEYS = ("node_interval", "ipopt")


def run_multiple_shooting(base, start: Mapping[str, float] | None = None, options: Mapping | None = None,
                          *, max_iter: int = 50, tol: float = 1e-4, optimizer: str = "gauss-newton"):
    """Runner of ``--method multiple-shooting`` (:mod:`.methods`): ``options`` is the problem
    file's ``[multiple-shooting]`` table (``node_interval`` samples per shooting interval,
    default :data:`DEFAULT_NODE_INTERVAL`; ``ipopt`` a table of IPOPT options).  The
    optimizer is IPOPT whatever ``optimizer`` says (the result's ``optimizer`` is "ipopt")."""
    opts = dict(options or {})
    unknown = [k for k in opts if k not in OPTION_KEYS]
    if unknown:
        raise InputError(f"[multiple-shooting]: unknown key(s) {', '.join(unknown)}; valid: "
                         f"{', '.join(OPTION_KEYS)}")
    ipopt = opts.get("ipopt", {})
    if not isinstance(ipopt, Mapping):
        raise InputError(f"[multiple-shooting] ipopt must be a table of IPOPT options, got {ipopt!r}")
    return estimate_multiple_shooting(base, start, node_interval=opts.get("node_interval", DEFAULT_NODE_INTERVAL),
                                      tol=tol, max_iter=max_iter, ipopt=ipopt)
