"""Filter-error method (``--method fem``): :func:`estimate_fem`, :func:`estimate_filter_problem`
and the runner :func:`run_fem` (problem-file table ``[fem]``).

The problem (process-noise model, steady-state Kalman filter in the loop, exact
sensitivities, the relaxation hooks and the ``diag(K C) <= 1`` safeguard) is
:class:`~.problem.FilterProblem`; the loop is the engine's
(:func:`~ffad_opt.identify.core.engine.estimate_problem`).  This module adds what the method needs around it: the
start (initial ``R`` from an output-error run, ``F`` reduced until ``diag(K C) <= 1``), the
repetition until the filter ``R`` equals the innovation covariance, the final restoration onto
``diag(K C) <= 1``, ``F`` reported as standard deviations.  The construction of a problem
(:func:`fem_setup`, :func:`filter_problem_from`, :func:`default_noise`) is :mod:`.setup`
(re-exported here); several records are :mod:`.segments`.
"""
from __future__ import annotations

import math
import types
from typing import Mapping, Sequence

import numpy as np

from ffad_opt.errors import InputError

from .problem import (DERIVATIVES, NOISE_KIND, RICCATI_FORMS, FilterGain, FilterProblem,  # noqa: F401
                             all_noise_names, noise_name)
from .segments import SEGMENT_NOISE, segmented_filter_problem
from .setup import default_noise, fem_setup, filter_problem_from
from ...core.model import OutputErrorModel

__all__ = ["NOISE_KIND", "DERIVATIVES", "noise_name", "FilterGain", "FilterProblem", "fem_setup",
           "estimate_fem", "estimate_filter_problem", "r_mismatch", "final_restoration", "noise_as_std",
           "OPTION_KEYS", "default_noise", "filter_problem_from", "fem_problem", "run_fem"]


def estimate_fem(model: OutputErrorModel, t, u, y_meas, free: Sequence[str], noise: Mapping[str, float],
                 start: Mapping[str, float] | None = None, *, max_iter: int = 50, tol: float = 1e-4,
                 max_halvings: int = 10, optimizer: str = "gauss-newton", R0: Sequence[float] | None = None,
                 problem: FilterProblem | None = None, **setup_kwargs):
    """Filter-error estimate of ``free`` model parameters and the process noise ``noise``
    (see :func:`fem_setup` for the names and settings, :class:`FilterProblem` for the
    method).  ``R0``: the initial filter covariance (default: an output-error run at the
    start values).  Returns an :class:`~ffad_opt.identify.core.results.EstimationResult` (``method="fem"``;
    ``R``/``rms``/``residuals``: the innovations; kinds ``"noise"`` for the ``F`` entries)."""
    prob = problem or fem_setup(model, t, u, y_meas, free, noise, **setup_kwargs)
    return estimate_filter_problem(prob, {**dict(noise), **dict(start or {})}, max_iter=max_iter, tol=tol,
                                   max_halvings=max_halvings, optimizer=optimizer, R0=R0)


def estimate_filter_problem(prob: FilterProblem, start: Mapping[str, float] | None = None, *,
                            max_iter: int = 50, tol: float = 1e-4, max_halvings: int = 10,
                            optimizer: str = "gauss-newton", R0: Sequence[float] | None = None):
    """:func:`~ffad_opt.identify.core.engine.estimate_problem` on ``prob`` (reset first), repeated from its
    estimate while the filter ``R`` still differs from the innovation covariance by more
    than ``10 tol`` (relative): the relaxation converges only linearly, and a step can change
    ``det R`` by less than ``tol`` while ``R`` is still moving.  The final ``theta`` is put
    back on ``diag(K C) <= 1`` (:func:`final_restoration`) and the ``F`` entries are
    reported as standard deviations (:func:`noise_as_std`)."""
    import dataclasses

    from ...core.engine import estimate_problem

    prob.reset(R0)
    theta = prob.relaxation.feasible_start(prob.start_vector(start))
    theta_start = theta.copy()
    history, iterations, n_eval, elapsed, stalls = [], 0, 0, 0.0, 0
    frozen_after = None   # the iteration (continuous numbering) after which R was frozen
    r_tol = 10.0 * tol
    for _ in range(max(1, max_iter)):
        calls = prob.relaxation.relax_calls
        res = estimate_problem(prob, prob.start_values(theta), max_iter=max(1, max_iter - iterations),
                               tol=tol, optimizer=optimizer, max_halvings=max_halvings)
        rows = list(res.history)
        if history:
            # a repetition starts where the last one ended, with the R update (relax call) that
            # the engine makes after every non-final step: its row 0 is the previous last row's
            # theta after that update, so it takes that row's place (det R after the step and
            # the R update, like every engine row but the last) and the numbering continues
            history[-1] = dataclasses.replace(history[-1], cost=rows[0].cost)
        history.extend(dataclasses.replace(h, iteration=h.iteration + iterations)
                       for h in (rows[1:] if history else rows))
        if prob.relaxation.frozen and frozen_after is None:
            # relax call 1 of this run follows its row 0 (table iteration `iterations`), call
            # k + 1 follows its step k
            frozen_after = iterations + max(0, prob.relaxation.frozen - calls - 1)
        iterations += res.iterations
        n_eval += res.n_evaluations
        elapsed += res.elapsed
        mismatch = r_mismatch(prob, res)
        stalls = stalls + 1 if res.iterations == 0 else 0
        if (not res.converged or mismatch < r_tol or iterations >= max_iter or stalls > 3
                or prob.relaxation.frozen):
            break
        theta = res.values
    frozen = prob.relaxation.frozen
    converged = res.converged and (mismatch < r_tol or bool(frozen))
    message = res.message if converged or not res.converged else (
        f"{res.message}, but the filter R differs from the innovation covariance by "
        f"{mismatch:.1e} (relative) after {iterations} iterations")
    if frozen:
        message = (f"R relaxation diverged: R frozen after iteration {frozen_after}, mismatch {mismatch:.1e}; "
                   + message)
    warnings = tuple(w for w in res.warnings if not w.startswith("not converged"))
    if not converged:
        warnings += (f"not converged: {message}",)
    # added after the final restoration: when it moves theta, engine.finish rebuilds the
    # statistical warnings there and would drop this one
    frozen_note = ()
    if frozen:
        frozen_note = (f"the R relaxation diverged (R and the innovation covariance drifted apart "
                       f"three iterations in a row): R frozen after iteration {frozen_after}, so the "
                       f"estimate is optimal for that R, not the relaxation's fixed point (mismatch "
                       f"{mismatch:.1e}); the process-noise model may not fit the data (e.g. a gust "
                       "slower than the record)",)
    params = {n: dataclasses.replace(p, initial=float(v)) for (n, p), v in zip(res.params.items(), theta_start)}
    res = dataclasses.replace(res, history=tuple(history), iterations=iterations, n_evaluations=n_eval,
                              elapsed=elapsed, converged=converged, message=message, warnings=warnings,
                              params=types.MappingProxyType(params), r_frozen_after=frozen_after)
    res = final_restoration(prob, res, optimizer)
    if frozen_note:   # (engine.finish of the restoration builds a new result: set again)
        res = dataclasses.replace(res, warnings=tuple(res.warnings) + frozen_note, r_frozen_after=frozen_after)
    return noise_as_std(prob, res)


def r_mismatch(prob: FilterProblem, res) -> float:
    """Largest relative difference between the filter's ``R`` and the innovation variances
    of ``res`` (0 at the relaxation's fixed point)."""
    r = np.diag(res.R)
    return float(np.max(np.abs(np.log(r / prob.R)))) if prob.R is not None else math.inf


def final_restoration(prob: FilterProblem, res, optimizer: str = "gauss-newton"):
    """The run ends after a step (no relaxation follows it): when that step's linearised
    ``diag(K C) <= 1`` left a row slightly above 1, the result is recomputed at the restored
    ``theta`` (same ``R``), so that every run ends on the constraint, not within its last
    step's linearisation error of it."""
    import time

    from ...core.engine import finish
    from ...core.statistics import residual_stats

    if not prob.constrain_kc:
        return res
    t0 = time.perf_counter()
    theta = prob.relaxation.restore(res.values)
    if np.array_equal(theta, res.values):
        return res
    with np.errstate(all="ignore"):
        Y, dY = prob.simulate_sens(theta)
    E, r, ld = residual_stats(prob.Z, Y)
    if not math.isfinite(ld):
        return res
    theta0 = np.array([p.initial for p in res.params.values()])
    return finish(prob, theta, theta0, Y, dY, E, r, ld, history=res.history, iterations=res.iterations,
                  converged=res.converged, message=res.message, n_evaluations=res.n_evaluations + 1,
                  elapsed=res.elapsed + time.perf_counter() - t0, optimizer=optimizer)


def noise_as_std(prob: FilterProblem, res):
    """The result with the process-noise entries reported as ``F_ii`` (standard deviations)
    instead of the variances ``F_ii^2`` the problem estimates: ``F = sqrt(q)``, errors by the
    delta method ``sd(F) = sd(q) / (2 F)`` (the covariance, information and colour-corrected
    covariance transformed alike; correlations unchanged); an entry at its bound 0 gets
    ``sqrt(sd(q))``, the ``F`` one standard error of ``q`` above 0."""
    import dataclasses

    sl = prob.noise_slice
    if sl.stop == sl.start:
        return res
    q = np.maximum(res.values[sl], 0.0)
    F = np.sqrt(q)
    sd_q = res.stderr[sl]
    J = np.ones(len(res.values))                      # dF/dq on the diagonal
    J[sl] = np.where(F > 0, 0.5 / np.where(F > 0, F, 1.0), 1.0)
    values = res.values.copy()
    values[sl] = F
    stderr = res.stderr * J
    stderr[sl] = np.where(F > 0, stderr[sl], np.sqrt(sd_q))
    changes = dict(values=values, stderr=stderr, covariance=res.covariance * np.outer(J, J),
                   information=res.information / np.outer(J, J))
    if getattr(res, "covariance_corrected", None) is not None:
        changes["covariance_corrected"] = res.covariance_corrected * np.outer(J, J)
    sc = getattr(res, "stderr_corrected", None)
    if sc is not None:
        sc = sc * J
        sc[sl] = np.where(F > 0, sc[sl], np.sqrt(np.asarray(res.stderr_corrected)[sl]))
        changes["stderr_corrected"] = sc
    params = {}
    for i, (n, p) in enumerate(res.params.items()):
        if sl.start <= i < sl.stop:
            kw = dict(value=float(values[i]), stderr=float(stderr[i]), initial=math.sqrt(max(p.initial, 0.0)))
            if hasattr(p, "stderr_corrected") and sc is not None:
                kw["stderr_corrected"] = float(sc[i])
            p = dataclasses.replace(p, **kw)
        params[n] = p
    changes["params"] = types.MappingProxyType(params)
    return dataclasses.replace(res, **changes)


# --------------------------------------------------------------------------------------------
# the --method fem runner
# --------------------------------------------------------------------------------------------
#: settings of the ``[fem]`` table besides the process-noise entries ``F11 = {start, free}``
#: (``jit``: compile the filter recursion; default as the output-error simulator is compiled;
#: ``riccati``: the steady-state gain's equation, :data:`~.problem.RICCATI_FORMS`)
OPTION_KEYS = ("f_update_from", "constrain_kc", "derivatives", "fd_step", "jit", "riccati", "segment_noise")


def _parse_options(model: OutputErrorModel, options: Mapping):
    names = all_noise_names(model)
    noise, noise_free, settings = {}, [], {}
    for k, v in dict(options or {}).items():
        if k in OPTION_KEYS:
            settings[k] = v
            continue
        if k not in names:
            raise InputError(f"[fem]: unknown key {k!r}; valid: {', '.join(OPTION_KEYS)} and the "
                             f"process-noise entries {', '.join(names)}")
        spec = {"start": v} if isinstance(v, (int, float)) and not isinstance(v, bool) else v
        if not isinstance(spec, Mapping) or "start" not in spec or set(spec) - {"start", "free"}:
            raise InputError(f"[fem] {k}: must be a number or {{start = ..., free = true|false}}, got {v!r}")
        start, free = spec["start"], spec.get("free", True)
        if isinstance(start, bool) or not isinstance(start, (int, float)) or not isinstance(free, bool):
            raise InputError(f"[fem] {k}: start must be a number and free true or false, got {v!r}")
        noise[k] = float(start)
        if free:
            noise_free.append(k)
    bad = {k: v for k, v in settings.items()
           if (k == "f_update_from" and (isinstance(v, bool) or not isinstance(v, int)))
           or (k in ("constrain_kc", "jit") and not isinstance(v, bool))
           or (k == "derivatives" and v not in DERIVATIVES)
           or (k == "riccati" and v not in RICCATI_FORMS)
           or (k == "segment_noise" and v not in SEGMENT_NOISE)
           or (k == "fd_step" and (isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0))}
    if bad:
        raise InputError(f"[fem]: bad value(s) {bad}; f_update_from an integer, constrain_kc and jit true/false, "
                         f"derivatives one of {', '.join(DERIVATIVES)}, fd_step a positive number, "
                         f"riccati one of {', '.join(RICCATI_FORMS)}, segment_noise one of {', '.join(SEGMENT_NOISE)}")
    return (noise or None), (noise_free if noise else None), settings


def fem_problem(base, options: Mapping | None = None):
    """The filter-error problem of the output-error problem ``base`` with the ``[fem]`` table
    ``options`` (what :func:`run_fem` estimates; several segments: a
    :class:`~.segments.SegmentedFilterProblem`)."""
    noise, noise_free, settings = _parse_options(base.model, options or {})
    if len(getattr(base, "segments", ())) > 1:   # several records: common F and R, gain per segment
        return segmented_filter_problem(base, noise, noise_free, **settings)
    settings.pop("segment_noise", None)          # one record: nothing to share
    return filter_problem_from(base, noise, noise_free, **settings)


def run_fem(base, start: Mapping[str, float] | None = None, options: Mapping | None = None, *,
            max_iter: int = 50, tol: float = 1e-4, optimizer: str = "gauss-newton"):
    """Runner of ``--method fem`` (:mod:`.methods`): ``options`` is the problem file's
    ``[fem]`` table (process-noise entries ``F11 = {start = 0.02, free = true}`` or
    ``F11 = 0.02``, and the settings :data:`OPTION_KEYS`); without entries every measured
    state gets a free ``F`` started at :func:`default_noise`.  ``start`` may also name
    ``F`` entries (they override the table's start values).  Several segments
    (:class:`~ffad_opt.identify.core.segments.SegmentedProblem`) are one :class:`~.segments.SegmentedFilterProblem`:
    common parameters, ``F`` and ``R``, each segment its own initial state and steady-state gain."""
    prob = fem_problem(base, options)
    model = base.model
    start = dict(start or {})
    noise_start = {nm: v for nm, v in prob.start_values(prob.start_vector(start)).items()
                   if nm in all_noise_names(model)}
    return estimate_filter_problem(prob, {**noise_start, **start}, max_iter=max_iter, tol=tol,
                                   optimizer=optimizer)
