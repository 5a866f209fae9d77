"""Output-error (maximum-likelihood) estimation: Gauss-Newton / Levenberg-Marquardt with the
Maine-Iliff relaxation (measurement-noise covariance ``R`` re-estimated each iteration).

For fixed ``R`` the negative log-likelihood of the output errors ``e_k = z_k - y_k(theta)`` is
``J = 1/2 sum e_k^T R^-1 e_k + N/2 ln det R``; eliminating ``R`` (its ML estimate is the
residual covariance, here its diagonal as in Jategaonkar's software) leaves the cost
``det R``.  Each iteration

1. simulates the model with forward sensitivities ``S_k = dy_k/dtheta`` (explicit recursion,
   see :mod:`.sensitivity`);
2. sets ``R = diag(sum e_k e_k^T / N)``;
3. solves ``(M + lambda diag M) d = G`` with ``M = sum S_k^T R^-1 S_k`` (information matrix)
   and ``G = sum S_k^T R^-1 e_k`` (``lambda = 0`` for Gauss-Newton);
4. accepts ``theta + alpha d`` (projected onto the bounds) when ``det R`` decreases; otherwise
   halves ``alpha`` (Gauss-Newton) or raises ``lambda`` tenfold (Levenberg-Marquardt).

It stops when the relative decrease of ``det R`` is below ``tol`` (Jategaonkar uses 1e-4).
Standard errors are Cramer-Rao bounds ``sqrt(diag M^-1)`` at the final estimate.

Parameter vector ``theta``: the free model parameters (in the order given), then the free
initial states ``x0_<state>``, then output biases ``bias_<output>`` (additive on the model
output, start 0 unless given); see :mod:`.oeproblem`.  Result types are in :mod:`.results`,
the covariance and correlation statistics in :mod:`.statistics`.
"""
from __future__ import annotations

import math
import time
import types
from typing import Mapping, Sequence

import numpy as np

from ffad_opt.errors import IdentificationError, InputError

from .diagnostics import add_diagnostics
from .model import OutputErrorModel
from .oeproblem import OEProblem, names_error, setup, start_vector
from .protocol import EstimationProblem, has_hook, segment_lengths_of
from .results import EstimationResult, IterationRecord, MultiStartResult, ParameterEstimate
from .statistics import correlation, correlation_warnings, covariance, normal_equations, residual_stats, scaled
from .simulator import Simulator

__all__ = ["bounded_step", "estimate", "estimate_problem", "finish", "evaluate_cost", "multistart", "multistart_problem",
           "METHODS", "PREDICTED_STOP", "MAX_SENSITIVITY_VALUES", "check_problem_size"]

#: stop before a step whose first-order predicted relative decrease of the cost, 2 G.d / N,
#: is below this fraction of ``tol`` (a bound on what is left, unlike the book's test on the
#: last change; it saves the final confirming simulation when Gauss-Newton converges fast)
PREDICTED_STOP = 1e-2
METHODS = ("gauss-newton", "levenberg-marquardt")

#: largest samples x fitted outputs x estimated quantities of one estimate.  The output
#: sensitivities (8 bytes each) are held at the current and at the trial point, with the
#: normal-equation and residual-diagnostics work: ~31 bytes per value above a ~150 MB base,
#: measured (ffad-opt identify, FFAD, 10^6 samples, 6 outputs, 7 estimated: 42 M values,
#: 1.44 GB peak RSS; 1 hour at 100 Hz, 12 estimated: 26 M values, 0.69 GB); 45 M values is
#: ~1.6 GB, below 2 GB with room for the log and other problem shapes.
MAX_SENSITIVITY_VALUES = 45_000_000


def check_problem_size(n_samples: int, n_outputs: int, n_estimated: int) -> None:
    """One-line :class:`IdentificationError` when the problem exceeds
    :data:`MAX_SENSITIVITY_VALUES`, naming the limit and the ways round it."""
    values = int(n_samples) * int(n_outputs) * int(n_estimated)
    if values <= MAX_SENSITIVITY_VALUES:
        return
    most = MAX_SENSITIVITY_VALUES // max(1, int(n_outputs) * int(n_estimated))
    raise IdentificationError(
        f"{n_samples} samples x {n_outputs} outputs x {n_estimated} estimated quantities = "
        f"{values / 1e6:.0f} M output sensitivities, more than the limit of {MAX_SENSITIVITY_VALUES / 1e6:.0f} M "
        f"(~1.6 GB of memory; at most {most} samples for this problem): decimate the record "
        "(identify --decimate K keeps every K-th sample) or fit a window of it (identify --start-s S --end-s E), "
        "or estimate fewer quantities")


def _solve(M, G, lam, active):
    """Solve (M + lam diag M) d = G on the inactive set (active entries get d = 0)."""
    any_active = bool(active.any())
    if any_active and active.all():
        return np.zeros(len(G))
    free = ~active
    Ms, s = scaled(M[np.ix_(free, free)] if any_active else M)
    if lam:
        Ms = Ms + lam * np.eye(len(Ms))
    g = (G[free] if any_active else G) / s
    try:
        z = np.linalg.solve(Ms, g)
        if not math.isfinite(float(z.sum())):  # a non-finite entry makes the sum non-finite
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        z = np.linalg.lstsq(Ms, g, rcond=1e-13)[0]
    if not any_active:
        return z / s
    d = np.zeros(len(G))
    d[free] = z / s
    return d


def bounded_step(M, G, lam, theta, lower, upper):
    """The Gauss-Newton (Levenberg ``lam``) step ``M d = G`` within the bounds: a quantity at a
    bound the step pushes beyond is held there (active set), the rest solved again; what the
    engine and the prior update (:mod:`.prior_update`) step with."""
    return _step(M, G, lam, theta, lower, upper)


def _step(M, G, lam, theta, lower, upper):
    active = np.zeros(len(theta), bool)
    at_lo = theta <= lower
    at_hi = theta >= upper
    if not (at_lo.any() or at_hi.any()):
        return _solve(M, G, lam, active)
    for _ in range(len(theta) + 1):
        d = _solve(M, G, lam, active)
        push = (~active) & ((at_lo & (d < 0)) | (at_hi & (d > 0)))
        if not np.any(push):
            return d
        active |= push
    return d


def evaluate_cost(model: OutputErrorModel, t, u, y_meas, values: Mapping[str, float],
                  problem: OEProblem | None = None, **setup_kwargs) -> float:
    """Cost ``prod_i r_i^w_i`` (``det R`` for unit weights) of the model with the given
    parameter values (inf when the simulation fails)."""
    prob = problem or setup(model, t, u, y_meas, tuple(k for k in values if k in model.params),
                            **setup_kwargs)
    theta = start_vector(prob, values)
    with np.errstate(all="ignore"):
        _, _, ld = residual_stats(prob.Z, prob.simulate(theta), prob.cost_weights)
    return math.exp(ld) if np.isfinite(ld) else (math.inf if ld > 0 else 0.0)


def estimate(
    model: OutputErrorModel,
    t,
    u,
    y_meas,
    free: Sequence[str],
    start: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    x0: Mapping[str, float] | Sequence[float] | None = None,
    fixed: Mapping[str, float] | None = None,
    estimate_x0: Sequence[str] = (),
    output_bias: Sequence[str] = (),
    max_iter: int = 50,
    tol: float = 1e-4,
    method: str = "gauss-newton",
    *,
    outputs: Sequence[str] | None = None,
    weights: Mapping[str, float] | None = None,
    max_halvings: int = 10,
    simulator: Simulator | None = None,
    problem: OEProblem | None = None,
    jit: bool = False,
    progress=None,
) -> EstimationResult:
    """Output-error maximum-likelihood estimate of ``free`` model parameters.

    Parameters
    ----------
    model : the :class:`~.model.OutputErrorModel`.
    t : ``(N,)`` uniformly spaced sample times (only the spacing is used).
    u : ``(N, nu)`` measured inputs, columns in ``model.inputs`` order.
    y_meas : ``(N, len(outputs))`` measured outputs, columns in ``outputs`` order.
    free : names of the model parameters to estimate.
    start : start values by name (free parameters, ``x0_<state>``, ``bias_<output>``);
        missing ones come from ``fixed`` / ``model.defaults`` (x0: from ``x0``; biases: 0).
    bounds : ``{name: (lower, upper)}``, ``None`` for an open side; enforced by projection
        (bound-active parameters are held in the Gauss-Newton step).
    x0 : initial state (mapping by state name or array); default: first sample of the
        outputs that share a state's name.
    fixed : values of non-free model parameters (default ``model.defaults``).
    estimate_x0 : states whose initial value is estimated too.
    output_bias : outputs that get an additive bias parameter.
    max_iter, tol : stop after ``max_iter`` iterations or when the relative decrease of
        ``det R`` is below ``tol`` (1e-4 is the book's criterion).
    method : ``"gauss-newton"`` (step halving on cost increase) or ``"levenberg-marquardt"``.
    outputs : the model outputs that are measured and fitted (default all).
    weights : per-output weights on ``R^-1`` (0 removes an output).
    simulator / problem / jit : reuse a prebuilt simulator or :class:`OEProblem`, or JIT-compile
        the simulator with the system C compiler.
    progress : ``progress(runs, None)`` after every simulation (:class:`ffad_opt.progress.Progress`).
    """
    if method not in METHODS:
        raise InputError(f"unknown method (optimizer) {method!r}; valid: {', '.join(METHODS)}")
    prob = problem or setup(model, t, u, y_meas, free, x0=x0, fixed=fixed, estimate_x0=estimate_x0,
                            output_bias=output_bias, outputs=outputs, weights=weights, bounds=bounds,
                            simulator=simulator, jit=jit)
    p_idx = getattr(prob, "p_idx", None)
    if problem is not None and p_idx is not None and tuple(free) != tuple(prob.model.params[i] for i in p_idx):
        raise IdentificationError(f"free {tuple(free)} differs from the free parameters of the given "
                                  f"problem {tuple(prob.model.params[i] for i in p_idx)}")
    return estimate_problem(prob, start, max_iter=max_iter, tol=tol, optimizer=method,
                            max_halvings=max_halvings, progress=progress)


def estimate_problem(
    prob: EstimationProblem,
    start: Mapping[str, float] | None = None,
    *,
    max_iter: int = 50,
    tol: float = 1e-4,
    optimizer: str = "gauss-newton",
    max_halvings: int = 10,
    bandwidth: int | None = None,
    progress=None,
) -> EstimationResult:
    """Maximum-likelihood estimate for any :class:`~.protocol.EstimationProblem` (one record,
    several segments, filter error, stabilized output error ...): the loop of the module
    docstring, with the problem's ``relax`` hook called after every re-estimation of ``R``
    (the start and each accepted step that does not end the run) and its
    ``step_constraint`` hook on every step.  The result carries the Cramer-Rao and the
    colour-corrected standard errors and the residual diagnostics (:mod:`.diagnostics`;
    ``bandwidth`` overrides the automatic Bartlett lag count).  ``progress(runs, None)`` is
    called after every simulation with sensitivities when given."""
    t_start = time.perf_counter()
    if optimizer not in METHODS:
        raise InputError(f"unknown optimizer {optimizer!r}; valid: {', '.join(METHODS)}")
    if not tol > 0:
        raise InputError(f"tol must be positive, got {tol}")
    relax, constraint = has_hook(prob, "relax"), has_hook(prob, "step_constraint")
    theta0 = np.asarray(prob.start_vector(start), float)
    check_problem_size(len(prob.Z), np.shape(prob.Z)[1], len(theta0))
    theta = np.clip(theta0, prob.lower, prob.upper)
    W_extra = prob.weights
    wc = prob.cost_weights
    cname = "det(R)" if wc is None else "the weighted cost"
    n_samples = len(prob.Z)
    lm = optimizer == "levenberg-marquardt"
    lam = 1e-3 if lm else 0.0
    n_eval = 0

    def run(th):
        nonlocal n_eval
        n_eval += 1
        with np.errstate(all="ignore"):
            Y, dY = prob.simulate_sens(th)
        if progress is not None:
            progress(n_eval, None)
        return (Y, dY) + residual_stats(prob.Z, Y, wc)

    def relaxed(th, state):
        new = relax(th, state[3]) if relax is not None and state[3] is not None else None
        if new is None:
            return th, state
        th = np.asarray(new, float)
        return th, run(th)

    Y, dY, E, r, ld = run(theta)
    if not np.isfinite(ld) or not np.isfinite(dY.sum()):
        raise IdentificationError(
            "model simulation at the start values is not finite (diverging model); "
            "try other start values or the equation-error start")
    theta, (Y, dY, E, r, ld) = relaxed(theta, (Y, dY, E, r, ld))
    if not np.isfinite(ld):
        raise IdentificationError("simulation after the first noise-covariance update is not finite")
    history = [IterationRecord(0, math.exp(ld), 0.0, 0, lam)]
    converged = False
    message = "maximum number of iterations reached"
    it = 0

    def step(M, G, lam_):
        d = _step(M, G, lam_, theta, prob.lower, prob.upper)
        return d if constraint is None else np.asarray(constraint(theta, d), float)

    for it in range(1, max_iter + 1):
        M, G = normal_equations(dY, E, W_extra / r)
        accepted = False
        alpha = 1.0
        tries = 0
        d = step(M, G, lam)
        d_gn = step(M, G, 0.0) if lm else d
        pred = 2.0 * float(G @ d_gn) / n_samples
        if pred < PREDICTED_STOP * tol:
            # the slope along the GN step bounds the remaining decrease far below tol: stop
            # here instead of paying one more simulation for a step that cannot matter
            converged = True
            message = (f"predicted relative decrease of {cname} {pred:.1e} < "
                       f"{PREDICTED_STOP:g} tol")
            it -= 1
            break
        while tries <= max_halvings:
            trial = np.clip(theta + alpha * d, prob.lower, prob.upper)
            Yt, dYt, Et, rt, ldt = run(trial)
            if math.isfinite(ldt) and ldt <= ld and math.isfinite(float(dYt.sum())):
                accepted = True
                break
            tries += 1
            if lm:
                lam *= 10.0
                d = step(M, G, lam)
            else:
                alpha *= 0.5
        if not accepted:
            # no decrease along the (damped) step: at the minimum to round-off, or stuck.
            # With J = sum_i w_i ln r_i and r_i(theta + d) = r_i - 2/N sum_k e_ki S_ki d + ...,
            # the first-order (slope) decrease of J, i.e. the relative decrease of the cost,
            # along the GN step d is 2 G.d / N (the GN quadratic model's own decrease is half
            # of that); the slope is the conservative one, never below the model's decrease.
            converged = pred < tol
            message = (f"no further decrease of {cname} along the step (predicted relative "
                       f"decrease {pred:.1e} < tol)" if converged
                       else f"step halving failed to decrease {cname}")
            it -= 1
            break
        rel = -math.expm1(ldt - ld)
        step_norm = float(np.linalg.norm(trial - theta))
        theta, Y, dY, E, r, ld = trial, Yt, dYt, Et, rt, ldt
        if lm:
            lam = max(lam / 10.0, 1e-12)
        if rel < tol and (not lm or tries == 0):
            history.append(IterationRecord(it, math.exp(ld), step_norm, tries, lam))
            converged = True
            message = f"relative change of {cname} {rel:.2e} < tol {tol:.1e}"
            break
        theta, (Y, dY, E, r, ld) = relaxed(theta, (Y, dY, E, r, ld))
        history.append(IterationRecord(it, math.exp(ld), step_norm, tries, lam))
        if not math.isfinite(ld):
            message = f"{cname} not finite after the noise-covariance update"
            break
    return finish(prob, theta, theta0, Y, dY, E, r, ld, history=tuple(history), iterations=it,
                  converged=converged, message=message, n_evaluations=n_eval,
                  elapsed=time.perf_counter() - t_start, optimizer=optimizer, bandwidth=bandwidth)


def finish(prob: EstimationProblem, theta, theta0, Y, dY, E, r, ld, *, history, iterations: int,
           converged: bool, message: str, n_evaluations: int, elapsed: float,
           optimizer: str = "gauss-newton", method: str | None = None,
           bandwidth: int | None = None) -> EstimationResult:
    """The :class:`~.results.EstimationResult` at ``theta`` (``Y, dY, E, r`` consistent with
    it): Cramer-Rao covariance of the unweighted ML information, correlations, warnings,
    residual diagnostics and colour-corrected errors.  Methods with their own optimizer
    (multiple shooting) call it with their final sensitivities."""
    warnings: list[str] = []
    # Cramer-Rao bound of the noise model R = diag(r): the information matrix of the
    # unweighted ML problem (weights choose the estimator, they do not change the noise)
    M, _ = normal_equations(dY, E, 1.0 / r)
    cov, singular, cond = covariance(M, prob.names, warnings)
    sd, corr = correlation(cov, singular)
    cov[np.diag_indices_from(cov)] = np.where(singular, np.inf, np.diag(cov))
    correlation_warnings(corr, prob.names, warnings)
    at_bound = (theta <= prob.lower) | (theta >= prob.upper)
    for i in np.flatnonzero(at_bound):
        warnings.append(f"{prob.names[i]} is at its bound {theta[i]:.6g}; its standard error is not meaningful")
    zstd = np.std(prob.Z, axis=0)
    # constant to round-off (std of a constant column is a few ulp of its mean, not 0)
    flat = zstd <= 1e-12 * np.maximum(np.abs(np.mean(prob.Z, axis=0)), np.finfo(float).tiny)
    poor = [o for o, ri, si, fl in zip(prob.outputs, r, zstd, flat) if not fl and ri > si * si]
    if poor:
        warnings.append("poor fit: residual RMS exceeds the standard deviation of the measured "
                        f"signal for {', '.join(poor)} (local minimum or diverging model?); "
                        "try multistart or the equation-error start")
    stuck = [o for o, fl in zip(prob.outputs, flat) if fl]
    if stuck:
        warnings.append(f"measured {', '.join(stuck)} constant over the record (stuck or missing "
                        "sensor?): it carries no information on the motion; check the log or drop "
                        "the output")
    if not converged:
        warnings.append(f"not converged: {message}")
    params = {nm: ParameterEstimate(nm, float(theta[i]), float(sd[i]), float(theta0[i]), prob.kinds[i],
                                    bool(at_bound[i]))
              for i, nm in enumerate(prob.names)}
    rms = {o: float(np.sqrt(v)) for o, v in zip(prob.outputs, r)}
    res = EstimationResult(
        model_name=prob.model.name, method=method or getattr(prob, "method", "oem"), names=prob.names,
        params=types.MappingProxyType(params), values=np.array(theta, float), stderr=sd, covariance=cov,
        correlation=corr, information=M, cost=math.exp(ld), R=np.diag(r), outputs=prob.outputs,
        rms=types.MappingProxyType(rms), residuals=E, y_model=Y,
        model_params=types.MappingProxyType(dict(prob.model_params(theta))),
        x0=types.MappingProxyType(dict(prob.initial_state(theta))),
        history=tuple(history), iterations=iterations, converged=converged, message=message,
        warnings=tuple(warnings), n_evaluations=n_evaluations, elapsed=elapsed,
        condition=float(cond), optimizer=optimizer,
        segment_names=tuple(getattr(prob, "segment_names", ())))
    return add_diagnostics(res, dY, segment_lengths_of(prob), bandwidth, weights=getattr(prob, "cost_weights", None))


def multistart(
    model: OutputErrorModel,
    t,
    u,
    y_meas,
    free: Sequence[str],
    boxes: Mapping[str, tuple[float, float]],
    n: int = 20,
    seed: int = 0,
    *,
    start: Mapping[str, float] | None = None,
    cost_rtol: float = 1e-3,
    problem: OEProblem | None = None,
    **kwargs,
) -> MultiStartResult:
    """Run :func:`estimate` from ``n`` starts drawn uniformly from ``boxes`` and keep the best.

    ``boxes`` maps estimated names to ``(low, high)``; names without a box start at ``start``
    (or the model default).  A start "reached" the optimum when its final ``det R`` is within
    ``cost_rtol`` (relative) of the best one.  Starts whose simulation diverges count as failed.
    """
    if n < 1:
        raise InputError(f"multistart needs n >= 1, got {n}")
    setup_keys = ("x0", "fixed", "estimate_x0", "output_bias", "outputs", "weights", "bounds",
                  "simulator", "jit")
    skw = {k: kwargs.pop(k) for k in setup_keys if k in kwargs}
    prob = problem or setup(model, t, u, y_meas, free, **skw)
    if "method" in kwargs:
        kwargs["optimizer"] = kwargs.pop("method")
    return multistart_problem(prob, boxes, n, seed, start=start, cost_rtol=cost_rtol, **kwargs)


def multistart_problem(
    prob: EstimationProblem,
    boxes: Mapping[str, tuple[float, float]],
    n: int = 20,
    seed: int = 0,
    *,
    start: Mapping[str, float] | None = None,
    cost_rtol: float = 1e-3,
    **kwargs,
) -> MultiStartResult:
    """:func:`multistart` for any :class:`~.protocol.EstimationProblem` (``kwargs`` go to
    :func:`estimate_problem`)."""
    if n < 1:
        raise InputError(f"multistart needs n >= 1, got {n}")
    for k in boxes:
        if k not in prob.names:
            raise names_error("name in boxes", k, prob.names)
    rng = np.random.default_rng(seed)
    base = prob.start_vector(start)
    starts = np.tile(base, (n, 1))
    for k, (lo, hi) in boxes.items():
        i = prob.names.index(k)
        starts[:, i] = rng.uniform(min(lo, hi), max(lo, hi), size=n)
    results: list[EstimationResult | None] = []
    errors: list[str] = []
    costs = np.full(n, np.inf)
    for i in range(n):
        try:
            res = estimate_problem(prob, dict(zip(prob.names, starts[i])), **kwargs)
        except IdentificationError as exc:
            results.append(None)
            errors.append(str(exc))
            continue
        results.append(res)
        errors.append("")
        costs[i] = res.cost
    if not np.any(np.isfinite(costs)):
        raise IdentificationError(f"all {n} starts failed; first error: {errors[0]}")
    ib = int(np.argmin(costs))
    reached = np.isfinite(costs) & (np.abs(costs - costs[ib]) <= cost_rtol * costs[ib])
    return MultiStartResult(results[ib], starts, costs, tuple(results), reached, tuple(errors))
