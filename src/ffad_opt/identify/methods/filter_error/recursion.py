"""The output-corrected simulation shared by the filter-error method and the stabilized
output error: per-sample CasADi functions and a whole-record evaluator.

At every sample ``k`` (``x~_1 = x0``)

    y~_k = g(x~_k, u_k, p),   nu_k = z_k - y~_k,   x^_k = x~_k + K nu_k,
    x~_{k+1} = RK4(x^_k; u_k, u_{k+1}, p)

with a constant gain ``K`` (``nx x ny``): the steady-state Kalman gain (filter-error method,
:mod:`.estimate`) or a fixed stabilizing gain ``S`` (stabilized output error,
:mod:`ffad_opt.identify.methods.stabilized.estimate`).  Forward sensitivities ``S~_k = dx~_k/dtheta`` are exact:

    dy~_k = C_k S~_k + g_p,   S^_k = S~_k - K dy~_k + [dK_j nu_k]_j,
    S~_{k+1} = Phi_x S^_k + Phi_p

where ``[dK_j nu_k]_j`` is the sensitivity with respect to ``vec(K)``,
``kron(nu_k', I) = dx^_k / dvec(K)``, times ``dvec(K)/dtheta`` (``D``, one column per
estimated quantity, from :func:`~.riccati.gain_derivatives`); for a fixed gain it is absent.
The RK4 step with its sensitivities and the output Jacobians are the same CasADi builders
as output error uses (:mod:`ffad_opt.identify.core.sensitivity`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from ffad_opt.errors import InputError

from ...core.model import OutputErrorModel
from .native import compile_filter_record
from ...core.native import compile_cached
from ...core.sensitivity import output_sensitivity, rk4_step, sensitivity_step, wrt_indices
from ...core.simulator import as_f64, call_buffered

__all__ = ["FilterSampleFunctions", "filter_sample_functions", "FilterRecord", "build_filter_record",
           "linearization"]


@dataclass(frozen=True)
class FilterSampleFunctions:
    """One sample of the output-corrected recursion (fitted outputs ``out_idx`` only):

    * ``step(x, uk, uk1, p, z, K) -> (x_next, y)``
    * ``sens(x, S, uk, uk1, p, z, K[, D]) -> (x_next, S_next, y, dyT)``, ``dyT`` ``(m x ny)``;
      ``D`` (``nx*ny x m``, column-major ``vec(K)`` per column) only with ``gain_sensitivity``.
    """

    step: ca.Function
    sens: ca.Function
    m: int
    ny: int
    gain_sensitivity: bool
    substeps: int


def _interval(model: OutputErrorModel, dt: float, substeps: int, wrt, n_extra: int):
    """``run(x, S, uk, uk1, p) -> (x_next, S_next)`` over one sample interval: ``substeps``
    RK4 steps with linearly interpolated inputs (``S=None``: the state only)."""
    h = dt / substeps
    step = rk4_step(model, h)
    sens = sensitivity_step(model, h, wrt, n_extra)

    def run(x, S, uk, uk1, p):
        for i in range(substeps):
            a = uk if i == 0 else uk + (uk1 - uk) * (i / substeps)
            b = uk1 if i + 1 == substeps else uk + (uk1 - uk) * ((i + 1) / substeps)
            if S is None:
                x = step(x, a, b, p)
            else:
                x, S = sens(x, S, a, b, p)
        return x, S

    return run


def filter_sample_functions(model: OutputErrorModel, dt: float, wrt: Sequence[str] | None = None,
                            n_extra: int = 0, out_idx: Sequence[int] | None = None,
                            substeps: int = 1, gain_sensitivity: bool = True) -> FilterSampleFunctions:
    """Build the per-sample functions (``wrt``: model parameters with direct sensitivity
    columns; ``n_extra`` further columns, e.g. process-noise parameters and initial states,
    act only through ``S0`` and ``D``).  One substep is SX and expanded; with ``substeps > 1``
    the substeps are composed in MX (small generated code, as in :mod:`ffad_opt.identify.core.sensitivity`)."""
    if not dt > 0:
        raise InputError(f"time step must be positive, got {dt}")
    substeps = int(substeps)
    if substeps < 1:
        raise InputError(f"substeps must be >= 1, got {substeps}")
    idx = wrt_indices(model, wrt)
    wrt = tuple(model.params[i] for i in idx)
    out_idx = list(range(model.ny)) if out_idx is None else [int(i) for i in out_idx]
    nx, nu, ny, npar = model.nx, model.nu, len(out_idx), model.np
    n_extra = int(n_extra)
    m = len(idx) + n_extra
    big = substeps > 1
    Sym = ca.MX if big else ca.SX
    x, S = Sym.sym("x", nx), Sym.sym("S", nx, m)
    uk, uk1, p = Sym.sym("uk", nu), Sym.sym("uk1", nu), Sym.sym("p", npar)
    z, K = Sym.sym("z", ny), Sym.sym("K", nx, ny)
    D = Sym.sym("D", nx * ny, m)
    run = _interval(model, dt, substeps, wrt, n_extra)
    # state only
    y0 = model.g(x, uk, p)[out_idx]
    xn0, _ = run(x + ca.mtimes(K, z - y0), None, uk, uk1, p)
    # state and sensitivities
    y_all, dy_all = output_sensitivity(model, wrt, n_extra)(x, S, uk, p)
    y, dy = y_all[out_idx], dy_all[out_idx, :]
    nu_k = z - y
    Sh = S - ca.mtimes(K, dy)
    if gain_sensitivity:
        # d x^ / d vec(K) = kron(nu', I), applied to the columns of D = dvec(K)/dtheta
        Sh = Sh + ca.mtimes(ca.kron(nu_k.T, Sym.eye(nx)), D)
    xn, Sn = run(x + ca.mtimes(K, nu_k), Sh, uk, uk1, p)
    outs = [xn, Sn, y, dy.T]
    if not big:
        outs = ca.cse(outs)
    step_fn = ca.Function("fsample", [x, uk, uk1, p, z, K], [xn0, y0],
                          ["x", "uk", "uk1", "p", "z", "K"], ["x_next", "y"])
    ins = [x, S, uk, uk1, p, z, K] + ([D] if gain_sensitivity else [])
    names = ["x", "S", "uk", "uk1", "p", "z", "K"] + (["D"] if gain_sensitivity else [])
    sens_fn = ca.Function("fsample_sens", ins, outs, names, ["x_next", "S_next", "y", "dyT"])
    if not big:
        step_fn, sens_fn = step_fn.expand(), sens_fn.expand()
    return FilterSampleFunctions(step_fn, sens_fn, m, ny, bool(gain_sensitivity), substeps)


@dataclass(frozen=True)
class FilterRecord:
    """Whole-record evaluators of the output-corrected recursion: ``simulate(x0, U, Z, p, K)
    -> Y`` and ``sensitivities(x0, S0, U, Z, p, K[, D]) -> (Y, dY)`` with ``dY`` ``(N, ny, m)``.
    Compiled: the per-sample functions in a C loop (``native``, a
    :class:`~.native.NativeFilterRecord`; ``sim_fn``/``sens_fn`` None); else one
    ``mapaccum`` each (``sim_fn``, ``sens_fn``; compiled themselves when the loop could not
    be built but their code could)."""

    n: int
    nx: int
    ny: int
    m: int
    gain_sensitivity: bool
    sim_fn: ca.Function | None
    sens_fn: ca.Function | None
    compiled: bool = False
    notes: tuple[str, ...] = ()
    native: object = None
    _buffers: dict = field(default_factory=dict, compare=False, repr=False)

    def simulate(self, x0, U, Z, p, K) -> np.ndarray:
        Y = np.empty((self.n, self.ny))
        # CasADi is column-major: C-order (N, nu) is the nu x N input; K goes in transposed
        args = (as_f64(x0).ravel(), as_f64(U), as_f64(Z), as_f64(p).ravel(), as_f64(np.asarray(K, float).T))
        if self.native is not None:
            self.native.simulate(self.n, *args, Y)
        else:
            call_buffered(self.sim_fn, args, (Y,), self._buffers)
        return Y

    def sensitivities(self, x0, S0, U, Z, p, K, D=None) -> tuple[np.ndarray, np.ndarray]:
        Y = np.empty((self.n, self.ny))
        dY = np.empty((self.n, self.ny, self.m))
        args = [as_f64(x0).ravel(), as_f64(np.asarray(S0, float).T), as_f64(U), as_f64(Z),
                as_f64(p).ravel(), as_f64(np.asarray(K, float).T)]
        if self.gain_sensitivity:
            if D is None:
                raise InputError("the filter recursion needs the gain derivatives D")
            # D[j] = dK/dtheta_j (nx, ny); CasADi's (nx*ny x m) column-major is (m, ny, nx) in C order
            args.append(as_f64(np.transpose(np.asarray(D, float), (0, 2, 1))))
        if self.native is not None:
            self.native.sensitivities(self.n, *args[:6], args[6] if self.gain_sensitivity else None, Y, dY)
        else:
            call_buffered(self.sens_fn, args, (Y, dY), self._buffers)
        return Y, dY


def build_filter_record(model: OutputErrorModel, dt: float, n: int, wrt: Sequence[str] | None = None,
                        n_extra: int = 0, out_idx: Sequence[int] | None = None, substeps: int = 1,
                        gain_sensitivity: bool = True, jit: bool = False,
                        jit_flags: Sequence[str] = ("-O2",)) -> FilterRecord:
    """Whole-record evaluators for ``n`` samples (``jit``: the per-sample functions compiled
    into a C loop over the samples, :mod:`.native`, cached on disk and independent of
    ``n``; without a compiler the virtual machine runs two ``mapaccum`` functions and
    ``notes`` says why)."""
    if n < 2:
        raise InputError(f"need at least 2 samples, got {n}")
    sf = filter_sample_functions(model, dt, wrt, n_extra, out_idx, substeps, gain_sensitivity)
    nx, nu, npar, ny, m = model.nx, model.nu, model.np, sf.ny, sf.m
    notes: list[str] = []
    if jit:
        native = compile_filter_record(sf.step, sf.sens, nx, nu, ny, npar, m, gain_sensitivity,
                                       tuple(jit_flags), notes)
        if native is not None:
            return FilterRecord(int(n), nx, ny, m, bool(gain_sensitivity), None, None, True, tuple(notes), native)
    x0, U, Z = ca.MX.sym("x0", nx), ca.MX.sym("U", nu, n), ca.MX.sym("Z", ny, n)
    p, K = ca.MX.sym("p", npar), ca.MX.sym("K", nx, ny)
    Ub = ca.horzcat(U[:, 1:], U[:, n - 1])
    P, KK = ca.repmat(p, 1, n), ca.repmat(K, 1, n)
    _, Y = sf.step.mapaccum("fsim_acc", n)(x0, U, Ub, P, Z, KK)
    sim_fn = ca.Function("fsimulate", [x0, U, Z, p, K], [Y], ["x0", "U", "Z", "p", "K"], ["Y"])
    S0 = ca.MX.sym("S0", nx, m)
    args = [x0, S0, U, Ub, P, Z, KK]
    ins = [x0, S0, U, Z, p, K]
    if gain_sensitivity:
        D = ca.MX.sym("D", nx * ny, m)
        args.append(ca.repmat(D, 1, n))
        ins.append(D)
    _, _, Ys, dYT = sf.sens.mapaccum("fsens_acc", n, 2)(*args)
    sens_fn = ca.Function("fsensitivities", ins, [Ys, dYT])
    compiled = False
    if jit:
        got = compile_cached([sim_fn, sens_fn], tuple(jit_flags), notes)
        compiled = got[0] is not sim_fn
        sim_fn, sens_fn = got
    return FilterRecord(int(n), nx, ny, m, bool(gain_sensitivity), sim_fn, sens_fn, compiled, tuple(notes))


def linearization(model: OutputErrorModel, idx: Sequence[int], x_dirs: Sequence[int] = (),
                  out_idx: Sequence[int] | None = None) -> ca.Function:
    """``lin(x, u, p) -> (A, C, dA, dC)``: ``A = df/dx``, ``C = dg/dx`` (fitted outputs) and
    their exact derivatives with respect to ``p[idx]`` and then the states ``x_dirs`` (initial
    states that are estimated move the reference point), as ``(nx*nx, m)`` and ``(ny*nx, m)``
    column-major ``vec`` columns."""
    out_idx = list(range(model.ny)) if out_idx is None else [int(i) for i in out_idx]
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    p = ca.SX.sym("p", model.np)
    A = ca.jacobian(model.f(x, u, p), x)
    C = ca.jacobian(model.g(x, u, p)[out_idx], x)
    dirs = ca.vertcat(*([p[i] for i in idx] + [x[i] for i in x_dirs]))
    if dirs.numel() == 0:
        dA, dC = ca.SX(model.nx * model.nx, 0), ca.SX(len(out_idx) * model.nx, 0)
    else:
        dA, dC = ca.jacobian(ca.vec(A), dirs), ca.jacobian(ca.vec(C), dirs)
    return ca.Function("lin", [x, u, p], [A, C, dA, dC], ["x", "u", "p"], ["A", "C", "dA", "dC"]).expand()
