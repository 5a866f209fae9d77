"""Discretisation and forward sensitivities of an :class:`~.model.OutputErrorModel`.

* :func:`rk4_step` -- one fixed-step 4th-order Runge-Kutta step with the input convention of
  Jategaonkar's FVSysID software: ``u_k`` at the start of the step, ``(u_k + u_{k+1})/2`` at
  the two half-step stages and ``u_{k+1}`` at the end.
* :func:`sensitivity_step` -- the same step with the explicit forward-sensitivity recursion
  ``S_{k+1} = dF/dx S_k + dF/dp``, where ``F`` is the RK4 map: either the chain rule through
  the four RK4 stages with the sparse Jacobians of ``f`` ("staged") or one CasADi Jacobian of
  the *one-step* map ("jacobian"), whichever needs fewer operations (:func:`operation_cost`,
  :func:`choose_sensitivity_method`; never the Jacobian of a whole-record fold).
* :func:`output_sensitivity` -- ``y_k`` and ``dy_k/dtheta = dg/dx S_k + dg/dp``.
* :func:`sample_functions` -- one sample interval (``substeps`` RK4 steps) with its outputs as
  one function (:class:`SampleFunctions`), which :mod:`.simulator` runs over a record.

Everything here is a pure function of its arguments.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca

from ffad_opt.errors import InputError

from .model import OutputErrorModel

__all__ = [
    "SENS_METHODS",
    "rk4_step",
    "wrt_indices",
    "stage_jacobian",
    "output_jacobian",
    "operation_cost",
    "choose_sensitivity_method",
    "sensitivity_step",
    "output_sensitivity",
    "SampleFunctions",
    "sample_functions",
    "MAX_SUBSTEPS",
    "check_substeps",
]


SENS_METHODS = ("auto", "staged", "jacobian", "jacobian-reverse")

#: most RK4 substeps per sample interval.  The default keeps omega*h <= 0.75 for the fastest
#: mode (FFAD: 3 at 100 Hz, 5 at 50 Hz, 36 at the slowest accepted log rate); RK4's error falls
#: as h^4, so 100 is far past any accuracy need, while the cost grows linearly with it
#: (``--substeps 100000000`` ran for minutes with no bound).
MAX_SUBSTEPS = 100


def check_substeps(substeps, option: str = "substeps") -> int:
    """``substeps`` as an int in ``1..MAX_SUBSTEPS``, else one-line :class:`InputError`."""
    substeps = int(substeps)
    if substeps < 1:
        raise InputError(f"{option} must be >= 1, got {substeps}")
    if substeps > MAX_SUBSTEPS:
        raise InputError(f"{option}={substeps} is more than the maximum {MAX_SUBSTEPS} RK4 steps per sample "
                         f"interval (the default keeps omega*h <= 0.75 for the fastest mode; more only "
                         f"costs time); give at most {MAX_SUBSTEPS} or leave it at the default")
    return substeps


def _rk4_expr(model: OutputErrorModel, dt: float, x, uk, uk1, p):
    um = 0.5 * (uk + uk1)
    k1 = model.f(x, uk, p)
    k2 = model.f(x + 0.5 * dt * k1, um, p)
    k3 = model.f(x + 0.5 * dt * k2, um, p)
    k4 = model.f(x + dt * k3, uk1, p)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_step(model: OutputErrorModel, dt: float) -> ca.Function:
    """``F(x, uk, uk1, p) -> x_next``: one RK4 step of length ``dt`` (SX, expanded)."""
    if not dt > 0:
        raise InputError(f"time step must be positive, got {dt}")
    x = ca.SX.sym("x", model.nx)
    uk = ca.SX.sym("uk", model.nu)
    uk1 = ca.SX.sym("uk1", model.nu)
    p = ca.SX.sym("p", model.np)
    xn = _rk4_expr(model, dt, x, uk, uk1, p)
    return ca.Function("rk4", [x, uk, uk1, p], [xn], ["x", "uk", "uk1", "p"], ["x_next"]).expand()


def wrt_indices(model: OutputErrorModel, wrt: Sequence[str] | None) -> list[int]:
    if wrt is None:
        return list(range(model.np))
    return [model.index("params", n) for n in wrt]


def _pad(direct, rows: int, n_extra: int):
    return ca.horzcat(direct, ca.SX(rows, int(n_extra))) if n_extra else direct


def _value_and_jacobians(model: OutputErrorModel, fn: ca.Function, idx: list[int], name: str) -> ca.Function:
    """``(x, u, p) -> (fn, dfn/dx, dfn/dp_idx)`` for ``fn`` = model.f or model.g (SX; sparse)."""
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    p = ca.SX.sym("p", model.np)
    v = fn(x, u, p)
    vp = ca.jacobian(v, p[idx]) if idx else ca.SX(v.shape[0], 0)
    return ca.Function(name, [x, u, p], [v, ca.jacobian(v, x), vp]).expand()


def stage_jacobian(model: OutputErrorModel, idx: list[int]) -> ca.Function:
    """``(x, u, p) -> (f, df/dx, df/dp_idx)`` (SX; sparse Jacobians)."""
    return _value_and_jacobians(model, model.f, idx, "f_jac")


def _sens_step_expr(model: OutputErrorModel, h: float, x, S, ua, ub, p, idx: list[int], n_extra: int,
                    method: str, fj: ca.Function | None = None):
    """SX ``(x_next, S_next)`` of one RK4 step of length ``h`` with forward sensitivities.

    ``staged``: the chain rule through the four stages, ``dk_i = f_x(x_i) (S + c_i dk_{i-1}) +
    f_p(x_i)``, with the sparse Jacobians of ``f`` (the dense Jacobian of the step map is never
    formed); ``jacobian`` / ``jacobian-reverse``: one CasADi Jacobian of the step map with
    respect to ``(x, p_wrt)`` (forward or reverse mode chosen by CasADi / reverse only), then
    ``S_next = dF/dx S + dF/dp``.  Both are exact derivatives of the same step.
    """
    nx = model.nx
    if method == "staged":
        fj = fj or stage_jacobian(model, idx)
        um = 0.5 * (ua + ub)

        def stage(xs, Ss, u):
            f, fx, fp = fj(xs, u, p)
            return f, ca.mtimes(fx, Ss) + _pad(fp, nx, n_extra)

        k1, d1 = stage(x, S, ua)
        k2, d2 = stage(x + 0.5 * h * k1, S + 0.5 * h * d1, um)
        k3, d3 = stage(x + 0.5 * h * k2, S + 0.5 * h * d2, um)
        k4, d4 = stage(x + h * k3, S + h * d3, ub)
        return (x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4),
                S + h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4))
    if method not in ("jacobian", "jacobian-reverse"):
        raise InputError(f"unknown sensitivity method {method!r}; valid: {', '.join(SENS_METHODS)}")
    xn = _rk4_expr(model, h, x, ua, ub, p)
    # one Jacobian with respect to (x, p_wrt) shares the AD sweeps (25 % fewer operations
    # than two separate Jacobians)
    opts = {"allow_forward": False} if method == "jacobian-reverse" else {}
    J = ca.jacobian(xn, ca.vertcat(x, p[idx]) if idx else x, opts)
    return xn, ca.mtimes(J[:, :nx], S) + _pad(J[:, nx:], nx, n_extra)


def _sym(model: OutputErrorModel, m: int):
    return (ca.SX.sym("x", model.nx), ca.SX.sym("S", model.nx, m), ca.SX.sym("uk", model.nu),
            ca.SX.sym("uk1", model.nu), ca.SX.sym("p", model.np))


def operation_cost(fn: ca.Function, compiled: bool = False) -> int:
    """Cost of evaluating the SX function ``fn``.

    CasADi's virtual machine: its number of instructions.  Compiled code (``compiled``): its
    multiplications plus 4 per division and 10 per other non-trivial operation; additions are
    free (fused into multiply-adds or overlapped), which matches the measured times (HFB-320:
    the staged recursion has 9 % more instructions but 7 % fewer multiplications, and runs
    7 % faster compiled).
    """
    if not compiled:
        return fn.n_instructions()
    free = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER, ca.OP_ASSIGN,
            ca.OP_ADD, ca.OP_SUB, ca.OP_TWICE, ca.OP_NEG}
    cost = 0
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        if op == ca.OP_MUL:
            cost += 1
        elif op == ca.OP_DIV:
            cost += 4
        elif op not in free:
            cost += 10
    return cost


def choose_sensitivity_method(model: OutputErrorModel, dt: float, wrt: Sequence[str] | None = None,
                              n_extra: int = 0, compiled: bool = False) -> str:
    """The sensitivity formulation with the lowest :func:`operation_cost` for this model and
    ``wrt`` (one step; ``compiled``: the cost model of compiled code)."""
    idx = wrt_indices(model, wrt)
    x, S, uk, uk1, p = _sym(model, len(idx) + int(n_extra))
    fj = stage_jacobian(model, idx)
    best = None
    for method in ("staged", "jacobian", "jacobian-reverse"):
        out = _sens_step_expr(model, dt, x, S, uk, uk1, p, idx, int(n_extra), method, fj)
        cost = operation_cost(ca.Function("count", [x, S, uk, uk1, p], list(out)), compiled)
        if best is None or cost < best[0]:
            best = (cost, method)
    return best[1]


def sensitivity_step(model: OutputErrorModel, dt: float, wrt: Sequence[str] | None = None,
                     n_extra: int = 0, method: str = "auto") -> ca.Function:
    """Forward-sensitivity RK4 step.

    ``step(x, S, uk, uk1, p) -> (x_next, S_next)`` with ``S = dx/dtheta`` of shape
    ``nx x (len(wrt) + n_extra)``.  The first ``len(wrt)`` columns are sensitivities to the
    model parameters named in ``wrt`` (default: all), the ``n_extra`` trailing columns are
    sensitivities to quantities with no direct effect on the step (e.g. initial states):

    ``S_next = (dF/dx) S + [dF/dp_wrt, 0]``  (``method``: see :data:`SENS_METHODS`; ``auto``
    takes the formulation with the fewest operations).
    """
    idx = wrt_indices(model, wrt)
    if method == "auto":
        method = choose_sensitivity_method(model, dt, wrt, n_extra)
    x, S, uk, uk1, p = _sym(model, len(idx) + int(n_extra))
    xn, Sn = _sens_step_expr(model, dt, x, S, uk, uk1, p, idx, int(n_extra), method)
    return ca.Function("rk4_sens", [x, S, uk, uk1, p], [xn, Sn],
                       ["x", "S", "uk", "uk1", "p"], ["x_next", "S_next"]).expand()


def _output_sens_expr(model: OutputErrorModel, x, S, u, p, idx: list[int], n_extra: int):
    y = model.g(x, u, p)
    J = ca.jacobian(y, ca.vertcat(x, p[idx])) if idx else ca.jacobian(y, x)
    return y, ca.mtimes(J[:, :model.nx], S) + _pad(J[:, model.nx:], model.ny, n_extra)


def output_sensitivity(model: OutputErrorModel, wrt: Sequence[str] | None = None,
                       n_extra: int = 0) -> ca.Function:
    """``out(x, S, u, p) -> (y, dy)`` with ``dy = dg/dx S + [dg/dp_wrt, 0]`` (``ny x m``)."""
    idx = wrt_indices(model, wrt)
    x, S, u, _, p = _sym(model, len(idx) + int(n_extra))
    y, dy = _output_sens_expr(model, x, S, u, p, idx, int(n_extra))
    return ca.Function("out_sens", [x, S, u, p], [y, dy], ["x", "S", "u", "p"], ["y", "dy"]).expand()


@dataclass(frozen=True)
class SampleFunctions:
    """Per-sample functions (one sample interval = ``substeps`` RK4 steps, inputs linearly
    interpolated between ``u_k`` and ``u_{k+1}``):

    * ``step(x, uk, uk1, p) -> (x_next, y)`` with ``y = g(x, uk, p)`` (sample ``k``);
    * ``sens(x, S, uk, uk1, p) -> (x_next, S_next, y, dyT)`` with ``dyT = (dy_k/dtheta)^T``
      (``m x ny``: the record layout that the normal equations read without a copy);
    * ``out(x, u, p) -> y`` and ``out_sens(x, S, u, p) -> (y, dyT)`` for the last sample.

    One sample's state step, sensitivity step and outputs are one SX function, so the
    subexpressions they share (``f`` and ``g`` at ``(x_k, u_k)``) are evaluated once.
    """

    step: ca.Function
    sens: ca.Function
    out: ca.Function
    out_sens: ca.Function
    method: str
    substeps: int


def sample_functions(model: OutputErrorModel, dt: float, wrt: Sequence[str] | None = None,
                     n_extra: int = 0, substeps: int = 1, method: str = "auto",
                     compiled: bool = False) -> SampleFunctions:
    """Build the :class:`SampleFunctions` of ``model`` for a sample interval ``dt``.

    With ``substeps > 1`` one RK4 substep (SX) is called ``substeps`` times from a small MX
    function (instead of inlining all substeps), which keeps the generated C code small.
    """
    if not dt > 0:
        raise InputError(f"time step must be positive, got {dt}")
    substeps = check_substeps(substeps)
    idx = wrt_indices(model, wrt)
    n_extra = int(n_extra)
    m = len(idx) + n_extra
    h = dt / substeps
    if method == "auto":
        method = choose_sensitivity_method(model, h, wrt, n_extra, compiled)
    fj = stage_jacobian(model, idx) if method == "staged" else None
    x, S, uk, uk1, p = _sym(model, m)
    names_s = ["x", "S", "uk", "uk1", "p"]
    names_x = ["x", "uk", "uk1", "p"]
    y = model.g(x, uk, p)
    y_s, dy = _output_sens_expr(model, x, S, uk, p, idx, n_extra)
    out = ca.Function("out", [x, uk, p], [y], ["x", "u", "p"], ["y"]).expand()
    out_sens = ca.Function("out_sens", [x, S, uk, p], [y_s, dy.T], ["x", "S", "u", "p"],
                           ["y", "dyT"]).expand()
    if substeps == 1:
        xn = _rk4_expr(model, h, x, uk, uk1, p)
        xs, Sn = _sens_step_expr(model, h, x, S, uk, uk1, p, idx, n_extra, method, fj)
        step = ca.Function("sample", [x, uk, uk1, p], [xn, y], names_x, ["x_next", "y"])
        sens = ca.Function("sample_sens", [x, S, uk, uk1, p], ca.cse([xs, Sn, y_s, dy.T]),
                           names_s, ["x_next", "S_next", "y", "dyT"])
        return SampleFunctions(step.expand(), sens.expand(), out, out_sens, method, 1)
    # one substep (SX), composed substeps times (MX)
    ua, ub = ca.SX.sym("ua", model.nu), ca.SX.sym("ub", model.nu)
    sub = ca.Function("substep", [x, ua, ub, p], [_rk4_expr(model, h, x, ua, ub, p)]).expand()
    sub_s = ca.Function("substep_sens", [x, S, ua, ub, p],
                        ca.cse(list(_sens_step_expr(model, h, x, S, ua, ub, p, idx, n_extra, method, fj))))
    sub_s = sub_s.expand()
    X, SS = ca.MX.sym("x", model.nx), ca.MX.sym("S", model.nx, m)
    Uk, Uk1, P = ca.MX.sym("uk", model.nu), ca.MX.sym("uk1", model.nu), ca.MX.sym("p", model.np)
    xa, xs, Sa = X, X, SS
    for i in range(substeps):
        a = Uk + (Uk1 - Uk) * (i / substeps)
        b = Uk + (Uk1 - Uk) * ((i + 1) / substeps)
        xa = sub(xa, a, b, P)
        xs, Sa = sub_s(xs, Sa, a, b, P)
    yk = out(X, Uk, P)
    yks, dyk = out_sens(X, SS, Uk, P)
    step = ca.Function("sample", [X, Uk, Uk1, P], [xa, yk], names_x, ["x_next", "y"])
    sens = ca.Function("sample_sens", [X, SS, Uk, Uk1, P], [xs, Sa, yks, dyk], names_s,
                       ["x_next", "S_next", "y", "dyT"])
    return SampleFunctions(step, sens, out, out_sens, method, substeps)


def output_jacobian(model: OutputErrorModel, idx: list[int]) -> ca.Function:
    """``(x, u, p) -> (g, dg/dx, dg/dp_idx)`` (SX; sparse Jacobians)."""
    return _value_and_jacobians(model, model.g, idx, "g_jac")
