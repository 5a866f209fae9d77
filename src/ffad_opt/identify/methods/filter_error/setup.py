"""Construction of a one-record filter-error problem: :func:`fem_setup` (from data and names)
and :func:`filter_problem_from` (from the output-error problem of the data, the path of
``--method fem``), with the default process-noise start values :func:`default_noise`.

The problem itself is :class:`~.problem.FilterProblem`; the estimate that runs it is
:mod:`.estimate`; several records are :mod:`.segments` (one problem per segment,
each built here).
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from ffad_opt.errors import IdentificationError, InputError

from .problem import DERIVATIVES, NOISE_KIND, RICCATI_FORMS, FilterProblem, all_noise_names, noise_name
from .recursion import build_filter_record, linearization
from ...core.model import OutputErrorModel
from ...core.oeproblem import (bound_vectors, check_data_count, check_parameter_names, check_parameters_set,
                        initial_state_vector, names_error, record_data)

__all__ = ["fem_setup", "default_noise", "filter_problem_from"]


def fem_setup(
    model: OutputErrorModel,
    t,
    u,
    y_meas,
    free: Sequence[str],
    noise: Mapping[str, float],
    *,
    noise_free: Sequence[str] | None = None,
    x0: Mapping[str, float] | Sequence[float] | None = None,
    fixed: Mapping[str, float] | None = None,
    estimate_x0: Sequence[str] = (),
    outputs: Sequence[str] | None = None,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    substeps: int = 1,
    f_update_from: int = 3,
    constrain_kc: bool = True,
    derivatives: str = "exact",
    fd_step: float = 1e-4,
    jit: bool = False,
    x0_equilibrium=None,
    eq_tol: float = 1e-8,
    record=None,
    riccati: str = "continuous-discrete",
) -> FilterProblem:
    """Validate the data and names and build a :class:`FilterProblem`.

    ``noise`` gives the process-noise start values by name (``{"F11": 0.02, ...}``; states
    not named have no process noise); ``noise_free`` the ones estimated (default all named).
    ``theta`` = free model parameters, then the free ``F`` entries (state order), then the
    estimated initial states ``x0_<state>``.  ``F`` entries are unbounded (a bound at 0 would
    trap them: ``F = 0`` is a stationary point of the cost, which depends on ``F^2`` only).
    ``x0_equilibrium``: a parameter-consistent initial state ``x0eq(x0, u0, p)`` (the FFAD
    equilibrium mode, :class:`~ffad_opt.identify.models.aeroelastic.family.FFADSimulator` ``x0_fn``; exact sensitivities through its
    Jacobians, also in the linearisation point of the gain).  ``record``: a prebuilt
    :class:`~.recursion.FilterRecord` of the same shape (segments of equal length share one).
    """
    n, dt, U, Z, outputs, out_idx = record_data(model, t, u, y_meas, outputs)
    if derivatives not in DERIVATIVES:
        raise InputError(f"unknown derivatives {derivatives!r}; valid: {', '.join(DERIVATIVES)}")
    if riccati not in RICCATI_FORMS:
        raise InputError(f"unknown riccati {riccati!r}; valid: {', '.join(RICCATI_FORMS)}")
    if int(f_update_from) < 1:
        raise InputError(f"f_update_from must be >= 1, got {f_update_from}")
    free = tuple(free)
    fixed = dict(fixed or {})
    check_parameter_names(model, free, fixed)
    p_base = model.param_vector({k: v for k, v in fixed.items() if k not in free})
    p_idx = np.array([model.params.index(nm) for nm in free], dtype=int)
    check_parameters_set(model, p_base, p_idx)

    all_noise = all_noise_names(model)
    Q_base = np.zeros(model.nx)  # variances F_ii^2
    for k, v in dict(noise).items():
        if k not in all_noise:
            raise names_error("process-noise parameter", k, all_noise)
        if not (math.isfinite(float(v)) and float(v) >= 0):
            raise InputError(f"process-noise start {k} = {v} must be finite and >= 0")
        Q_base[all_noise.index(k)] = float(v) ** 2
    noise_free = tuple(noise) if noise_free is None else tuple(noise_free)
    for k in noise_free:
        if k not in noise:
            raise IdentificationError(f"free process-noise parameter {k!r} has no start value in noise")
    Q_idx = np.array(sorted(all_noise.index(k) for k in noise_free), dtype=int)

    x0v = initial_state_vector(model, x0, outputs, Z)
    x0_idx = np.array([model.index("states", s) for s in estimate_x0], dtype=int)

    names = free + tuple(all_noise[i] for i in Q_idx) + tuple(f"x0_{model.states[i]}" for i in x0_idx)
    kinds = ("param",) * len(free) + (NOISE_KIND,) * len(Q_idx) + ("x0",) * len(x0_idx)
    check_data_count(n, len(outputs), len(names))
    lower, upper = bound_vectors(model, names, bounds)

    lower[len(free):len(free) + len(Q_idx)] = 0.0  # variances
    if record is None:
        record = build_filter_record(model, dt, n, wrt=free, n_extra=len(Q_idx) + len(x0_idx),
                                     out_idx=out_idx, substeps=substeps, gain_sensitivity=True, jit=jit)
    elif (record.n, record.m, record.ny) != (n, len(names), len(outputs)):
        raise InputError(f"the given filter record is for {record.n} samples, {record.m} columns, "
                         f"{record.ny} outputs; this problem has {n}, {len(names)}, {len(outputs)}")
    x_dirs = range(model.nx) if x0_equilibrium is not None else x0_idx
    lin = linearization(model, list(p_idx), list(x_dirs), list(out_idx))
    return FilterProblem(model, record, lin, dt, U, Z, out_idx, outputs, names, kinds, p_base, p_idx,
                         Q_base, Q_idx, x0v, x0_idx, lower, upper, int(f_update_from), bool(constrain_kc),
                         derivatives, float(fd_step), x0_equilibrium=x0_equilibrium, eq_tol=float(eq_tol),
                         riccati=riccati)


def default_noise(model: OutputErrorModel, outputs: Sequence[str], Z, dt: float) -> dict[str, float]:
    """Process-noise start values when none are given: for every state that is also a
    fitted output, a tenth of the random-walk intensity of its measured increments,
    ``0.1 std(diff z) / sqrt(dt)`` (the whole increment as process noise would be
    ``std(diff z) / sqrt(dt)``); states that are not measured get none."""
    Z = np.asarray(Z, float)
    out = {}
    for i, s in enumerate(model.states):
        if s in outputs:
            dz = np.diff(Z[:, list(outputs).index(s)])
            v = 0.1 * float(np.std(dz)) / math.sqrt(dt)
            if v > 0:
                out[noise_name(i)] = v
    return out


def _single_record(base):
    segs = getattr(base, "segments", None)
    if segs is None:
        return base
    if len(segs) != 1:
        raise IdentificationError(f"filter_problem_from takes one record; got {len(segs)} segments "
                                  "(methods.filter_error.segments.segmented_filter_problem takes several)")
    return segs[0]


def filter_problem_from(base, noise: Mapping[str, float] | None = None, noise_free: Sequence[str] | None = None,
                        record=None, jit: bool | None = None, **settings) -> FilterProblem:
    """The :class:`FilterProblem` of the output-error problem ``base`` (an
    :class:`~ffad_opt.identify.core.oeproblem.OEProblem`, or a one-segment :class:`~ffad_opt.identify.core.segments.SegmentedProblem`):
    the same model, data, fitted outputs, free parameters, bounds, initial state (the fixed
    values; the FFAD's equilibrium initial state stays parameter-consistent, with its exact
    sensitivities), estimated initial states, RK4 substeps and compilation; ``noise`` the
    process-noise start values (default :func:`default_noise`); ``record`` a prebuilt filter
    record to reuse (:func:`fem_setup`; an output-error simulator of mode ``"linear"``, a
    :class:`~.linear_simulator.LinearSimulator`, gives the exact-discretisation record of
    :mod:`.linear`); ``jit`` compiles the filter recursion (default: when the
    output-error simulator of ``base`` is compiled)."""
    outer, base = base, _single_record(base)
    model = base.model
    if len(getattr(base, "bias_idx", ())):
        raise IdentificationError("method fem does not estimate output biases; remove them "
                                  "(outputs.bias) or use oem / stabilized")
    if not np.all(np.asarray(base.weights) == 1.0):
        raise IdentificationError("method fem fits all outputs with unit weights; remove outputs.weights "
                                  "(a zero weight: leave the output out of outputs.fit)")
    n = len(base.Z)
    t = np.arange(n) * base.dt
    free = tuple(model.params[i] for i in base.p_idx)
    fixed = {k: float(v) for i, (k, v) in enumerate(zip(model.params, base.p_base))
             if i not in set(base.p_idx.tolist()) and np.isfinite(v)}
    # the free parameters' bounds: a several-record problem holds them itself (its segments'
    # problems are built without), so a one-segment one gives its own
    bounds = {nm: (lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None)
              for nm, lo, hi in zip(outer.names, outer.lower, outer.upper)
              if nm in free and (np.isfinite(lo) or np.isfinite(hi))}
    sim = base.simulator
    noise = default_noise(model, base.outputs, base.Z, base.dt) if noise is None else dict(noise)
    if not noise:
        raise IdentificationError("method fem: no process-noise parameter (no fitted output is a state); "
                                  "give F11.. in the [fem] table")
    if record is None and getattr(sim, "mode", None) == "linear":
        # an LTI model (vehicle-linear): the recursion by its exact discretisation (linear_filter)
        from .linear import linear_filter_record

        if tuple(sim.wrt) != free:
            raise IdentificationError("the linear simulator's parameters differ from the problem's free set")
        nf = len(noise) if noise_free is None else len(noise_free)
        record = linear_filter_record(sim, len(free) + nf + len(base.x0_idx), base.out_idx)
    return fem_setup(model, t, base.U, base.Z, free, noise, noise_free=noise_free, x0=base.x0_base,
                     fixed=fixed, estimate_x0=tuple(model.states[i] for i in base.x0_idx),
                     outputs=base.outputs, bounds=bounds or None, substeps=getattr(sim, "substeps", 1),
                     jit=bool(getattr(sim, "compiled", False)) if jit is None else bool(jit), x0_equilibrium=getattr(sim, "x0_fn", None),
                     eq_tol=float(getattr(sim, "eq_tol", 1e-8)), record=record, **settings)
