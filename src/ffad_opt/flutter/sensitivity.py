"""Exact sensitivities of the flutter boundary to vehicle parameters, and re-solves at other values.

At a flutter point the augmented eigenproblem of :mod:`.model` holds,
``F(y, theta) = 0`` with ``y = [z, V, omega, Re phi, Im phi]`` (trim variables, airspeed,
frequency, eigenvector) and the rows: trim residual ``R(z, V, h; p) = 0``,
``(A(z, V, h; p) - i omega I) phi = 0``, ``c^H phi = 1``.  Here the vehicle parameter vector
``p`` (:data:`ffad_opt.vehicle.PARAMETER_NAMES`) is a CasADi *symbol*, so the implicit-function
theorem gives, at the solution,

    dy/dtheta = -J^-1 dF/dtheta,      J = dF/dy (the Newton matrix of the boundary solve),

for any chosen parameters ``theta`` (Table 5 coefficients, modal frequencies or dampings,
mass data, scalings ... by name): rows ``V`` and ``omega`` of it are d(V_f)/d(theta) and
d(omega_f)/d(theta), *the re-trim included* (the trim rows move ``z`` with ``theta``), and they do
not depend on the normalisation vector ``c`` (fixed).  All derivatives are exact CasADi SX
Jacobians (second derivatives of the equations of motion); one LAPACK solve per point.

:meth:`BoundarySensitivity.resolve` solves the same equations at other parameter values
(Monte Carlo draws, finite-difference checks): batched Newton from the nominal solution, every
(draw, point) pair a column of one mapped CasADi call, each column frozen once converged, so its
result does not depend on the batch it is in.  It follows the nominal branch (eigenvector
correlation MAC >= 0.8 with it is required); a draw that moves the flutter onset to another
branch, or beyond the reach of Newton, is returned as NaN.

Units: V in ft/s, omega in rad/s, parameters in the vehicle file's units.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ffad_opt.errors import InputError
from ffad_opt.linearize import paper_states
from ffad_opt.vehicle import PARAMETER_NAMES, unknown_parameters_message

from .model import FlutterModel, reduce_symbolic

__all__ = ["BoundarySensitivity", "PointSensitivity", "ResolveProblem", "check_parameter_names", "newton_batch",
           "resolve_points"]

V_TOL_FPS = 1e-8
MAC_MIN = 0.8
MAP_BLOCK = 256
"""Columns of one mapped CasADi call in :func:`resolve_points` (building a map costs ~N)."""


def check_parameter_names(names, valid: tuple = PARAMETER_NAMES, what: str = "parameter") -> tuple[str, ...]:
    """The names as a tuple; an unknown one (not in ``valid``, the vehicle's parameter names) is
    an :class:`InputError` naming it (with a hint)."""
    names = tuple(names)
    msg = unknown_parameters_message(names, what, valid)
    if msg is not None:
        raise InputError(msg)
    if len(set(names)) != len(names):
        raise InputError(f"{what} names repeated: {', '.join(names)}")
    return names


@dataclass(frozen=True)
class PointSensitivity:
    """Derivatives of one flutter point (altitude, branch) with respect to ``names``."""

    altitude_ft: float
    branch: str
    names: tuple
    speed_fps: float
    frequency_radps: float
    dspeed_fps: np.ndarray        # d V_f / d theta_k, ft/s per parameter unit
    dfrequency_radps: np.ndarray  # d omega_f / d theta_k, rad/s per parameter unit
    y: np.ndarray                 # augmented solution [z, V, omega, Re phi, Im phi]
    c: np.ndarray                 # normalisation vector (c^H phi = 1)
    dy: np.ndarray                # dy/dtheta (m, k): the whole tangent (Newton predictor of re-solves)


class BoundarySensitivity:
    """Implicit-function derivatives and re-solves of the flutter points of one :class:`FlutterModel`.

    ``names``: the parameters theta (any of :data:`PARAMETER_NAMES`).  The parameter vector
    at which points are given is ``fm.p`` (the vehicle the boundary was solved for).
    """

    def __init__(self, fm: FlutterModel, names):
        self.names = check_parameter_names(names, fm.layout.parameter_names)
        if not self.names:
            raise InputError("no parameters given for the flutter sensitivities")
        self.fm = fm
        NZ = fm.nz  # noqa: N806 (this vehicle's trim unknowns)
        self.index = np.array([fm.layout.parameter_names.index(n) for n in self.names])
        self.p = np.asarray(fm.p, float).copy()
        tr, lin = fm.trimmer, fm.lin
        theta = ca.SX.sym("theta", len(self.names))
        p = ca.SX(ca.DM(self.p))        # the other parameters stay numbers (smaller expressions)
        for k, i in enumerate(self.index):
            p[int(i)] = theta[k]
        z = ca.SX.sym("z", NZ)
        V = ca.SX.sym("V")
        h = ca.SX.sym("h")
        cond = ca.vertcat(V, h, 0)
        fixed = ca.SX.zeros(len(fm.layout.surfaces))
        # the same equations as FlutterModel's augmented function, with p symbolic
        R = tr.residual_function()(z, ca.vertcat(cond, fixed, p))
        x, u = tr.state_input_function()(z, cond, fixed)
        nl = fm.layout.nx - 1
        A, states, _ = reduce_symbolic(lin.jac(x, u, p)[0][:nl, :nl], fm.residualize, fm.truncate, paper_states(fm.layout))
        n = self.n = len(states)
        m = self.m = NZ + 2 + 2 * n
        y = ca.SX.sym("y", m)
        c = ca.SX.sym("c", 2 * n)
        zv = ca.vertcat(z, V)
        Ry = ca.substitute(R, zv, y[:NZ + 1])
        Ay = ca.substitute(A, zv, y[:NZ + 1])
        wy, pr, pi = y[NZ + 1], y[NZ + 2:NZ + 2 + n], y[NZ + 2 + n:]
        cr, ci = c[:n], c[n:]
        F = ca.vertcat(Ry, ca.mtimes(Ay, pr) + wy * pi, ca.mtimes(Ay, pi) - wy * pr,
                       ca.dot(cr, pr) + ca.dot(ci, pi) - 1, ca.dot(cr, pi) - ca.dot(ci, pr))
        J = ca.densify(ca.jacobian(F, y))
        self.function = ca.Function("flutter_F_theta", [y, h, c, theta],
                                    [ca.densify(F), J, ca.densify(ca.jacobian(F, theta))],
                                    ["y", "h", "c", "theta"], ["F", "J", "F_theta"])
        #: (y, h, c, theta) -> (F, J): what :meth:`resolve` maps over draws (picklable)
        self.newton_function = ca.Function("flutter_F_J", [y, h, c, theta], [ca.densify(F), J],
                                           ["y", "h", "c", "theta"], ["F", "J"])
        self.theta = self.p[self.index].copy()

    # ------------------------------------------------------------------ states of the points
    def states(self, points, v_tol: float = V_TOL_FPS):
        """(Y (points, m), C (points, 2n)) of :class:`~ffad_opt.flutter.results.FlutterPoint` s:
        the trim at each point's speed, its eigenvector (the member of the conjugate pair with
        eigenvalue ``+i omega``) and frequency, ``c = phi / |phi|^2``; polished by Newton at
        the nominal parameters (one batched solve) and checked to be the same crossing."""
        fm = self.fm
        pts = list(points)
        if not pts:
            return np.zeros((0, self.m)), np.zeros((0, 2 * self.n))
        Vs = np.array([p.speed_fps for p in pts])
        Hs = np.array([p.altitude_ft for p in pts])
        A, Z = fm.trimmed_a(Vs, Hs)
        Y, C = [], []
        for k, pt in enumerate(pts):
            phi = np.asarray(pt.eigenvector, complex)
            lam = 1j * pt.frequency_radps
            if np.linalg.norm(A[k] @ phi.conj() - lam * phi.conj()) < np.linalg.norm(A[k] @ phi - lam * phi):
                phi = phi.conj()
            cc = phi / np.vdot(phi, phi).real
            Y.append(fm.pack(Z[k], pt.speed_fps, pt.frequency_radps, phi))
            C.append(np.concatenate([cc.real, cc.imag]))
        Y, C = np.array(Y), np.array(C)
        T = np.tile(self.theta, (len(pts), 1))
        Y, ok = newton_batch(self.newton_function, Y, Hs, C, T, v_tol)
        ok &= np.abs(Y[:, self.fm.nz] - Vs) < 1e-5 * (1.0 + Vs)
        for k in np.flatnonzero(~ok):
            pt = pts[k]
            raise InputError(f"flutter point at {pt.altitude_ft:g} ft ({pt.branch}, {pt.speed_ktas:.2f} KTAS) "
                             "does not solve the augmented eigenproblem of this model")
        return Y, C

    def all(self, points) -> list[PointSensitivity]:
        """d(V_f)/d(theta), d(omega_f)/d(theta) at every flutter point (one batched evaluation)."""
        pts = list(points)
        if not pts:
            return []
        Y, C = self.states(pts)
        N, m, k = len(pts), self.m, len(self.names)
        call = _MappedCall(self.function, N)
        _, Jv, Ftv = call(Y.T, [p.altitude_ft for p in pts], C.T, np.tile(self.theta, (N, 1)).T)
        J = Jv.reshape(N, m, m).transpose(0, 2, 1)
        Ft = Ftv.reshape(N, k, m).transpose(0, 2, 1)
        S = -np.linalg.solve(J, Ft)                    # (N, m, k): dy/dtheta
        out = []
        for i, pt in enumerate(pts):
            sgn = 1.0 if Y[i, self.fm.nz + 1] >= 0 else -1.0   # the reported frequency is |omega|
            out.append(PointSensitivity(altitude_ft=pt.altitude_ft, branch=pt.branch, names=self.names,
                                        speed_fps=float(Y[i, self.fm.nz]), frequency_radps=float(abs(Y[i, self.fm.nz + 1])),
                                        dspeed_fps=S[i, self.fm.nz].copy(), dfrequency_radps=sgn * S[i, self.fm.nz + 1],
                                        y=Y[i].copy(), c=C[i].copy(), dy=S[i].copy()))
        return out

    def at(self, point) -> PointSensitivity:
        return self.all([point])[0]

    # ------------------------------------------------------------------ re-solves
    def resolve(self, sens: list[PointSensitivity], thetas, v_tol: float = V_TOL_FPS, max_iter: int = 20):
        """Flutter speed and frequency of every point at every ``theta`` row (``names`` order):
        arrays (draws, points), ft/s and rad/s (NaN where not solved on the nominal branch)."""
        return resolve_points(ResolveProblem.of(self, sens), thetas, v_tol, max_iter)


@dataclass(frozen=True)
class ResolveProblem:
    """What :func:`resolve_points` needs (picklable, for Monte Carlo tasks on Dask workers)."""

    newton_function: ca.Function   # (y, h, c, theta) -> (F, J)
    n: int                         # states of the (reduced) model
    theta0: np.ndarray             # nominal parameter values (k,)
    Y0: np.ndarray                 # nominal solutions (points, m)
    H: np.ndarray                  # altitudes (points,)
    C: np.ndarray                  # normalisation vectors (points, 2n)
    DY: np.ndarray                 # tangents dy/dtheta (points, m, k)

    @classmethod
    def of(cls, bs: BoundarySensitivity, sens) -> "ResolveProblem":
        if not sens:
            raise InputError("no flutter points to re-solve")
        return cls(bs.newton_function, bs.n, bs.theta.copy(), np.array([s.y for s in sens]),
                   np.array([s.altitude_ft for s in sens]), np.array([s.c for s in sens]),
                   np.array([s.dy for s in sens]))


class _MappedCall:
    """``f.map(N)`` evaluated through ``Function.buffer()`` into preallocated numpy arrays (the
    DM -> numpy conversion of a large mapped Jacobian costs more than the evaluation)."""

    def __init__(self, f: ca.Function, N: int):
        self.f = f.map(N)
        self._buf, self._trigger = self.f.buffer()
        self.args = [np.zeros(self.f.nnz_in(i)) for i in range(self.f.n_in())]
        self.res = [np.zeros(self.f.nnz_out(i)) for i in range(self.f.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args):
        for dst, src in zip(self.args, args):
            dst[:] = np.ravel(src, order="F")      # CasADi data are column-major
        self._trigger()
        return self.res


def newton_batch(function: ca.Function, Y, H, C, T, v_tol: float = V_TOL_FPS, max_iter: int = 20):
    """Newton on ``F(y; h, c, theta) = 0`` for every row of (Y, H, C, T) at once.

    ``function``: (y, h, c, theta) -> (F, J).  Rows are evaluated in mapped blocks of
    :data:`MAP_BLOCK` columns; a row is frozen once its airspeed step is below ``v_tol``, so its
    result does not depend on the other rows.  Returns (Y, converged) .
    """
    Y = np.array(Y, float)
    N, m = Y.shape
    NZ = m - 2 - np.shape(C)[1]  # noqa: N806 (y = [z, V, omega, phi]; C holds 2n columns)
    active = np.ones(N, bool)
    ok = np.zeros(N, bool)
    B = max(1, min(MAP_BLOCK, N))
    call = _MappedCall(function, B)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        Fb = np.empty((idx.size, m))
        Jb = np.empty((idx.size, m, m))
        for a in range(0, idx.size, B):
            blk = idx[a:a + B]
            pad = np.concatenate([blk, np.full(B - blk.size, blk[-1])])   # last block padded
            Fv, Jv = call(Y[pad].T, H[pad], C[pad].T, T[pad].T)
            k = blk.size
            Fb[a:a + k] = Fv.reshape(B, m)[:k]                           # column-major (m, B) -> rows
            Jb[a:a + k] = Jv.reshape(B, m, m)[:k].transpose(0, 2, 1)     # block j: column-major m x m
        with np.errstate(all="ignore"):
            try:
                S = np.linalg.solve(Jb, Fb[:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:
                S = np.stack([_safe_solve(Jb[i], Fb[i]) for i in range(idx.size)])
        Y[idx] -= S
        bad = ~np.isfinite(S).all(axis=1)
        done = (np.abs(S[:, NZ]) < v_tol) & ~bad & (np.abs(Fb).max(axis=1) < 1e-3 * (1.0 + np.abs(Y[idx, NZ])))
        ok[idx[done]] = True
        active[idx[done | bad]] = False
    return Y, ok


def resolve_points(prob: ResolveProblem, thetas, v_tol: float = V_TOL_FPS, max_iter: int = 20):
    """Flutter speed and frequency of every nominal point at every parameter row ``thetas``.

    Each (draw, point) starts from the first-order prediction ``y0 + dy/dtheta (theta -
    theta0)`` and is corrected by :func:`newton_batch`.  Returns (V (draws, points) ft/s,
    |omega| (draws, points) rad/s); NaN where Newton failed or left the branch (MAC < 0.8 with
    the nominal eigenvector).
    """
    Y0, H, C, DY = prob.Y0, prob.H, prob.C, prob.DY
    n = prob.n
    P = np.atleast_2d(np.asarray(thetas, float))
    nd, npt, m = P.shape[0], Y0.shape[0], Y0.shape[1]
    NZ = m - 2 - 2 * n  # noqa: N806 (y = [z, V, omega, Re phi, Im phi])
    dP = P - prob.theta0[None, :]
    Y = (Y0[None, :, :] + np.einsum("pmk,dk->dpm", DY, dP)).reshape(nd * npt, m)  # row = draw * npt + point
    Y, ok = newton_batch(prob.newton_function, Y, np.tile(H, nd), np.tile(C, (nd, 1)), np.repeat(P, npt, axis=0),
                         v_tol, max_iter)
    i0 = NZ + 2
    phi = Y[:, i0:i0 + n] + 1j * Y[:, i0 + n:]
    phi0 = np.tile(Y0[:, i0:i0 + n] + 1j * Y0[:, i0 + n:], (nd, 1))
    with np.errstate(all="ignore"):
        mac = np.abs(np.sum(phi0.conj() * phi, axis=1)) ** 2 / (np.sum(np.abs(phi0) ** 2, axis=1)
                                                               * np.sum(np.abs(phi) ** 2, axis=1))
    ok &= np.isfinite(mac) & (mac >= MAC_MIN)
    V = np.where(ok, Y[:, NZ], np.nan).reshape(nd, npt)
    W = np.where(ok, np.abs(Y[:, NZ + 1]), np.nan).reshape(nd, npt)
    return V, W


def _safe_solve(J, F):
    try:
        return np.linalg.solve(J, F)
    except np.linalg.LinAlgError:
        return np.full(F.shape, math.nan)
