"""Stabilized output error (Jategaonkar, *Flight Vehicle System Identification*, 2nd ed.,
chapter 4, test case 9): output error on an open-loop unstable plant, with the simulated
state pulled towards the measurements after every output,

    x_k <- x_k + S (z_k - y_k),   then one RK4 step to x_{k+1},

``S`` a fixed gain (rows = states, columns = fitted outputs; TC9: ``[[0, 0.05, 0], [0, 0, 0]]``).
It is the filter recursion of :mod:`ffad_opt.identify.methods.filter_error.recursion` with a constant gain, so the
sensitivities are exact: ``dx_k <- dx_k - S dy_k``.

:class:`StabilizedSimulator` has the interface of :class:`~ffad_opt.identify.core.simulator.Simulator` (bound to
one record's measured outputs), so the output-error machinery runs unchanged on it:
:func:`~ffad_opt.identify.core.oeproblem.setup` (``simulator=``), :func:`~ffad_opt.identify.core.engine.estimate`, multistart,
segments (one simulator per segment).  :func:`estimate_stabilized` is the one-call form.
The cost, ``det R`` of the stabilized residuals, is not comparable with the plain
output-error cost.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ffad_opt.errors import InputError

from ..filter_error.recursion import FilterRecord, build_filter_record
from ...core.model import OutputErrorModel
from ...core.sensitivity import wrt_indices

__all__ = ["StabilizedSimulator", "gain_matrix", "stabilized_simulator", "estimate_stabilized", "OPTION_KEYS",
           "stabilized_problem", "run_stabilized"]


def gain_matrix(model: OutputErrorModel, gain, outputs: Sequence[str]) -> np.ndarray:
    """The ``nx x len(outputs)`` stabilizing gain from an array (rows = states, columns =
    ``outputs``) or a nested mapping ``{state: {output: value}}`` (missing entries 0)."""
    outputs = tuple(outputs)
    if isinstance(gain, Mapping):
        S = np.zeros((model.nx, len(outputs)))
        for s, row in gain.items():
            i = model.index("states", s)
            if not isinstance(row, Mapping):
                raise InputError(f"stabilizing gain row {s!r} must map outputs to numbers")
            for o, v in row.items():
                if o not in outputs:
                    raise InputError(f"stabilizing gain: output {o!r} is not fitted; fitted: {', '.join(outputs)}")
                S[i, outputs.index(o)] = float(v)
    else:
        S = np.atleast_2d(np.asarray(gain, float))
        if S.shape != (model.nx, len(outputs)):
            raise InputError(f"stabilizing gain must be {model.nx} x {len(outputs)} (states {model.states} x "
                             f"outputs {outputs}), got {S.shape}")
    if not np.all(np.isfinite(S)):
        raise InputError("stabilizing gain entries must be finite")
    return S


@dataclass(frozen=True)
class StabilizedSimulator:
    """Simulator-compatible evaluators of the stabilized recursion for one record:
    ``simulate(x0, U, p) -> Y`` (all model outputs) and ``sensitivities(x0, S0, U, p) ->
    (Y, dY)``; the measured outputs ``Z`` and the gain are fixed at construction."""

    model: OutputErrorModel
    dt: float
    n: int
    wrt: tuple[str, ...]
    n_extra: int
    record: FilterRecord
    Z: np.ndarray       # (n, model.ny): measured outputs, zeros where not fitted
    gain: np.ndarray    # (nx, model.ny): zero columns where not fitted
    substeps: int = 1

    @property
    def m(self) -> int:
        return len(self.wrt) + self.n_extra

    @property
    def compiled(self) -> bool:
        return self.record.compiled

    @property
    def notes(self) -> tuple[str, ...]:
        return self.record.notes

    def simulate(self, x0, U, p) -> np.ndarray:
        return self.record.simulate(x0, U, self.Z, p, self.gain)

    def sensitivities(self, x0, S0, U, p):
        return self.record.sensitivities(x0, S0, U, self.Z, p, self.gain)


def stabilized_simulator(model: OutputErrorModel, t, y_meas, gain, *, outputs: Sequence[str] | None = None,
                         wrt: Sequence[str] | None = None, n_extra: int = 0, substeps: int = 1,
                         jit: bool = False) -> StabilizedSimulator:
    """Build the :class:`StabilizedSimulator` of one record: ``y_meas`` ``(N, len(outputs))``
    measured outputs, ``gain`` as :func:`gain_matrix`; ``wrt`` / ``n_extra`` as for
    :func:`~ffad_opt.identify.core.simulator.build_simulator` (the free parameters and estimated initial states)."""
    t = np.asarray(t, float).ravel()
    n = len(t)
    if n < 2:
        raise InputError(f"need at least 2 samples, got {n}")
    dt = float(np.mean(np.diff(t)))
    outputs = tuple(model.outputs if outputs is None else outputs)
    idx = [model.index("outputs", o) for o in outputs]
    Zs = np.atleast_2d(np.asarray(y_meas, float))
    if Zs.shape != (n, len(outputs)):
        raise InputError(f"measured outputs must have shape ({n}, {len(outputs)}) for {outputs}, got {Zs.shape}")
    S = gain_matrix(model, gain, outputs)
    Z = np.zeros((n, model.ny))
    Z[:, idx] = Zs
    G = np.zeros((model.nx, model.ny))
    G[:, idx] = S
    wrt_t = tuple(model.params[i] for i in wrt_indices(model, wrt))
    rec = build_filter_record(model, dt, n, wrt=wrt_t, n_extra=int(n_extra), substeps=substeps,
                              gain_sensitivity=False, jit=jit)
    return StabilizedSimulator(model, dt, n, wrt_t, int(n_extra), rec, Z, G, int(substeps))


def estimate_stabilized(model: OutputErrorModel, t, u, y_meas, free: Sequence[str], gain,
                        start: Mapping[str, float] | None = None, *, outputs: Sequence[str] | None = None,
                        estimate_x0: Sequence[str] = (), substeps: int = 1, jit: bool = False,
                        **estimate_kwargs):
    """Stabilized output-error estimate: :func:`~ffad_opt.identify.core.engine.estimate` on a
    :class:`StabilizedSimulator` (``method`` of the result: ``"stabilized"``; the optimizer,
    ``estimate_kwargs["method"]``, defaults to Gauss-Newton)."""
    from ...core.engine import estimate

    sim = stabilized_simulator(model, t, y_meas, gain, outputs=outputs, wrt=free,
                               n_extra=len(tuple(estimate_x0)), substeps=substeps, jit=jit)
    res = estimate(model, t, u, y_meas, free, start, outputs=outputs, estimate_x0=estimate_x0,
                   simulator=sim, **estimate_kwargs)
    return dataclasses.replace(res, method="stabilized")


#: keys of the ``[stabilized]`` table
OPTION_KEYS = ("gain",)


def stabilized_problem(base, gain):
    """The output-error problem ``base`` (:class:`~ffad_opt.identify.core.oeproblem.OEProblem` or
    :class:`~ffad_opt.identify.core.segments.SegmentedProblem`) with every record's simulator replaced by its
    :class:`StabilizedSimulator` (same free parameters, estimated initial states, substeps
    and compilation; ``gain`` as :func:`gain_matrix`, one for all segments)."""
    segs = getattr(base, "segments", None)
    if segs is not None:
        return dataclasses.replace(base, segments=tuple(stabilized_problem(s, gain) for s in segs))
    model = base.model
    sim = base.simulator
    new = stabilized_simulator(model, np.arange(len(base.Z)) * base.dt, base.Z, gain, outputs=base.outputs,
                               wrt=tuple(model.params[i] for i in base.p_idx), n_extra=len(base.x0_idx),
                               substeps=getattr(sim, "substeps", 1), jit=bool(getattr(sim, "compiled", False)))
    return dataclasses.replace(base, simulator=new)


def run_stabilized(base, start: Mapping[str, float] | None = None, options: Mapping | None = None, *,
                   max_iter: int = 50, tol: float = 1e-4, optimizer: str = "gauss-newton"):
    """Runner of ``--method stabilized`` (:mod:`.methods`): ``options`` is the problem file's
    ``[stabilized]`` table, ``gain`` = the matrix S (rows = states, columns = fitted outputs)
    or ``{state = {output = value}}``; it is required (there is no generic default)."""
    from ...core.engine import estimate_problem

    opts = dict(options or {})
    unknown = [k for k in opts if k not in OPTION_KEYS]
    if unknown:
        raise InputError(f"[stabilized]: unknown key(s) {', '.join(unknown)}; valid: {', '.join(OPTION_KEYS)}")
    if "gain" not in opts:
        raise InputError("method stabilized needs the gain S: give [stabilized] gain = [[...], ...] "
                         "(rows = states, columns = fitted outputs) in the problem file")
    res = estimate_problem(stabilized_problem(base, opts["gain"]), start, max_iter=max_iter, tol=tol,
                           optimizer=optimizer)
    return dataclasses.replace(res, method="stabilized")
