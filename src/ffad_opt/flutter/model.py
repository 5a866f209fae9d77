"""The trimmed aeroelastic ``A(V, h)`` of the flutter analysis: symbolic mode reduction
(:func:`reduce_symbolic`), the buffered CasADi evaluators and :class:`FlutterModel` (level
trim + A at vectors of speeds, det K of residualized modes, the augmented eigenproblem
``F(y; h, c)`` with its exact Jacobians that :func:`~.solver.newton` solves).

``y = [z, V, omega, Re phi, Im phi]``: the trim unknowns ``z`` (``FlutterModel.nz`` of them:
alpha, trim surface, C_T, eta1..N; :data:`NZ` = 6 for the FFAD), the airspeed, the frequency and
the complex eigenvector.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ffad_opt import atmosphere
from ffad_opt.errors import InputError, TrimError
from ffad_opt.linearize import PAPER_STATES, Linearizer, paper_states
from ffad_opt.units import FPS_TO_KT
from ffad_opt.vehicle import N_MODES

__all__ = ["MODE_NUMBERS", "MODE_NAMES", "TRIM_ITERATIONS", "NZ", "model_description",
           "reduce_symbolic", "FlutterModel"]

MODE_NUMBERS = (1, 2, 3)
MODE_NAMES = {1: "1st bending", 2: "1st torsion", 3: "2nd bending"}
TRIM_ITERATIONS = 7
NZ = 3 + N_MODES  # trim unknowns of the FFAD: alpha, trim surface, CT, eta1..3 (FlutterModel.nz in general)
RIGID_BRANCH_NAMES = {"short-period": "short period", "phugoid": "phugoid"}


def branch_names(vehicle) -> dict:
    """Genesis label -> branch name: ``eta<i>`` -> the vehicle's ``mode_names[i-1]`` (``mode i``
    where it names none), and the rigid-body branches."""
    names = tuple(getattr(vehicle, "mode_names", ()) or ())
    return {**{f"eta{i}": (names[i - 1] if i <= len(names) else f"mode {i}")
               for i in range(1, vehicle.n_modes + 1)}, **RIGID_BRANCH_NAMES}


def model_description(residualize=(), truncate=()) -> str:
    parts = []
    for modes, what in ((truncate, "truncated"), (residualize, "residualized")):
        if modes:
            parts.append(f"mode{'s' if len(modes) > 1 else ''} {','.join(map(str, modes))} {what}")
    return "full-order model" if not parts else ", ".join(parts)


def reduce_symbolic(A, residualize=(), truncate=(), states=PAPER_STATES):
    """Symbolic counterpart of :func:`ffad_opt.reduce.reduce` on a CasADi A in the paper states
    ``states`` (10x10 for the FFAD; :func:`ffad_opt.linearize.paper_states` of the vehicle).

    Truncation deletes rows/columns; residualization is ``A11 - A12 A22^-1 A21``
    (``casadi.solve``).  Returns (A_reduced, state names, det K) where K is the stiffness block
    (etaddot rows, eta columns) of the residualized modes: A22 = [[0, I], [K, C]] is singular
    exactly where det K = 0, the quasi-static divergence of the residualized modes, at which an
    eigenvalue of the reduced model passes through infinity (1 if nothing is residualized).
    """
    both = set(residualize) & set(truncate)
    if both:
        raise InputError(f"mode(s) {','.join(map(str, sorted(both)))} cannot be both residualized and truncated")
    names = list(states)
    if truncate:
        drop = {f"eta{i}" for i in truncate} | {f"etadot{i}" for i in truncate}
        keep = [k for k, s in enumerate(names) if s not in drop]
        A = A[keep, keep]
        names = [names[k] for k in keep]
    if residualize:
        dropn = [f"eta{i}" for i in residualize] + [f"etadot{i}" for i in residualize]
        drop = [names.index(s) for s in dropn]
        keep = [k for k in range(len(names)) if k not in drop]
        A11, A12, A21, A22 = A[keep, keep], A[keep, drop], A[drop, keep], A[drop, drop]
        k = len(residualize)
        det_k = ca.det(A22[k:, :k])   # A22 = [[0, I], [K, C]]: singular iff the stiffness K is
        A = A11 - ca.mtimes(A12, ca.solve(A22, A21))
        names = [names[k] for k in keep]
        return A, tuple(names), det_k
    return A, tuple(names), ca.DM(1.0)


class _Buffered:
    """A CasADi Function evaluated through ``Function.buffer()`` on preallocated numpy arrays."""

    def __init__(self, f: ca.Function):
        self.f = f
        self._buf, self._trigger = f.buffer()
        self.args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))
        self.calls = 0

    def __call__(self, *args):
        for dst, src in zip(self.args, args):
            dst[:] = src if np.ndim(src) <= 1 else np.ravel(src)
        self._trigger()
        self.calls += 1
        return self.res


class FlutterModel:
    """Trimmed aeroelastic ``A(V, h)`` (full or reduced) and the augmented eigenproblem.

    Built once per (vehicle model, reduction); everything after construction is numeric.

    * :meth:`trimmed_a` — trim + A at a vector of speeds (one mapped SX call: the level trim is a
      fixed number of Newton steps unrolled in SX from the lift-balance guess, checked against
      the residual tolerance, with the CasADi root-finder of :class:`~ffad_opt.trim.Trimmer` as
      fallback).
    * :attr:`augmented` — the buffered ``F(y; h, c)`` and its Jacobian, which
      :func:`~ffad_opt.flutter.solver.newton` solves, ``y = [z, V, omega, Re phi, Im phi]``.
    """

    def __init__(self, model, residualize=(), truncate=(), linearizer: Linearizer | None = None, p=None):
        residualize, truncate = tuple(sorted(set(residualize))), tuple(sorted(set(truncate)))
        lay = self.layout = model.layout
        self.mode_numbers = tuple(range(1, lay.n_modes + 1))
        NZ = self.nz = 3 + lay.n_modes  # noqa: N806 (this vehicle's trim unknowns)
        for i in residualize + truncate:
            if i not in self.mode_numbers:
                raise InputError(f"unknown mode {i!r} (modes are {', '.join(map(str, self.mode_numbers))})")
        if set(residualize) & set(truncate):
            raise InputError(f"mode(s) {','.join(map(str, sorted(set(residualize) & set(truncate))))} "
                             "cannot be both residualized and truncated")
        self.model = model
        self.lin = linearizer or Linearizer(model)
        self.trimmer = self.lin.trimmer
        self.residualize, self.truncate = residualize, truncate
        self.description = model_description(residualize, truncate)
        self.vehicle_name = model.vehicle.name
        self.branch_names = branch_names(model.vehicle)
        self.p = np.asarray(model.p0 if p is None else p, dtype=float).ravel()
        vp = model.vehicle.params
        self.omegas = {i: vp[f"omega{i}"] for i in self.mode_numbers}
        self.zetas = {i: vp[f"zeta{i}"] for i in self.mode_numbers}
        self._lift = (vp["weight_lbf"] * vp["mass_scale"] / vp["S_ft2"], vp["CL0"], vp["CL_alpha"])

        pdm = ca.DM(self.p)
        z = ca.SX.sym("z", NZ)
        V = ca.SX.sym("V")
        h = ca.SX.sym("h")
        cond = ca.vertcat(V, h, 0)
        fixed = ca.SX.zeros(len(lay.surfaces))
        R = self.trimmer.residual_function()(z, ca.vertcat(cond, fixed, pdm))
        x, u = self.trimmer.state_input_function()(z, cond, fixed)
        nl = lay.nx - 1   # paper states: all but the altitude
        A_full = self.lin.jac(x, u, pdm)[0][:nl, :nl]
        A, self.states, det_k = reduce_symbolic(A_full, residualize, truncate, paper_states(lay))
        n = self.n = len(self.states)
        self.elastic_modes = tuple(i for i in self.mode_numbers if f"eta{i}" in self.states)
        self.state_scale = np.ones(n)  # state scaling for eigenvector correlation
        for k, s in enumerate(self.states):
            if s.startswith("eta") and not s.startswith("etadot"):
                self.state_scale[k] = self.omegas[int(s[3:])]
        self._iu = self.states.index("u")

        # (1) trimmed A at one speed: unrolled Newton from the lift-balance guess (SX).
        RJ = ca.Function("trim_RJ", [z, V, h], [R, ca.jacobian(R, z)])
        Fz = ca.Function("A_of_z", [z, V, h], [A])
        rho = atmosphere.density_slugft3(h)
        wl, cl0, cla = self._lift
        zk = ca.vertcat((wl / (0.5 * rho * V**2) - cl0) / cla, 0, 0.005, ca.SX.zeros(lay.n_modes))
        for _ in range(TRIM_ITERATIONS):
            r, Jr = RJ(zk, V, h)
            zk = zk - ca.solve(Jr, r)
        r, _ = RJ(zk, V, h)
        Dk = ca.Function("det_K", [z, V, h], [det_k])
        self._trim_a = ca.Function("trimmed_A", [V, h], [ca.densify(Fz(zk, V, h)), zk, ca.norm_inf(r),
                                                          ca.densify(Dk(zk, V, h))],
                                   ["V", "h"], ["A", "z", "residual", "det_K"])
        self.has_singularity = bool(residualize)
        self.last_det = np.ones(0)
        self._mapped: dict[int, _Buffered] = {}
        self._single = _Buffered(self._trim_a)

        # (2) augmented eigenproblem residual and exact Jacobians.
        m = self.m = NZ + 2 + 2 * n
        y = ca.SX.sym("y", m)
        c = ca.SX.sym("c", 2 * n)
        zy, Vy, wy = y[:NZ], y[NZ], y[NZ + 1]
        pr, pi = y[NZ + 2:NZ + 2 + n], y[NZ + 2 + n:]
        Ry = RJ(zy, Vy, h)[0]
        Ay = Fz(zy, Vy, h)
        cr, ci = c[:n], c[n:]
        F = ca.vertcat(Ry, ca.mtimes(Ay, pr) + wy * pi, ca.mtimes(Ay, pi) - wy * pr,
                       ca.dot(cr, pr) + ca.dot(ci, pi) - 1, ca.dot(cr, pi) - ca.dot(ci, pr))
        Jy = ca.jacobian(F, y)
        # growth-rate column: d/d sigma of (A - (sigma + i omega) I) phi minus dF/dV (see growth_slope)
        dsig = ca.vertcat(ca.DM.zeros(NZ), -pr, -pi, ca.DM.zeros(2))
        self._aug = ca.Function("flutter_F", [y, h, c],
                                [ca.densify(ca.horzcat(F, ca.jacobian(F, h), dsig - Jy[:, NZ])), ca.densify(Jy)],
                                ["y", "h", "c"], ["F_Fh_u", "J"])
        self.augmented = _Buffered(self._aug)
        self.counts = {"a_evaluations": 0, "eig_decompositions": 0, "newton_iterations": 0}
        #: d Re(lambda)/dV at the last converged :func:`~ffad_opt.flutter.solver.newton` solve
        self.last_slope = float("nan")

    # ---------------------------------------------------------------- evaluations
    def _mapped_fn(self, N: int) -> _Buffered:
        f = self._mapped.get(N)
        if f is None:
            f = self._mapped[N] = _Buffered(self._trim_a.map(N))
        return f

    def trimmed_a(self, speeds_fps, h_ft):
        """(A (N, n, n), z (N, nz)) at the given speeds (and altitude, scalar or per speed); level trim."""
        V = np.atleast_1d(np.asarray(speeds_fps, dtype=float))
        N, n = V.size, self.n
        f = self._mapped_fn(N)
        H = np.broadcast_to(np.asarray(h_ft, dtype=float), (N,))
        Ad, zd, rd, dd = f(V, H)
        self.last_det = dd.copy()
        self.counts["a_evaluations"] += N
        A = np.transpose(Ad.reshape(N, n, n), (0, 2, 1)).copy()
        z = zd.reshape(N, self.nz).copy()
        bad = ~(np.isfinite(rd) & (rd < 1e-9) & np.isfinite(Ad.reshape(N, -1)).all(axis=1))
        for k in np.flatnonzero(bad):
            A[k], z[k] = self._trim_fallback(V[k], float(H[k]))
            self.last_det[k] = np.nan
        return A, z

    def _trim_fallback(self, V: float, h: float):
        tr = self.trimmer
        arg = np.concatenate([[V, h, 0.0], np.zeros(len(self.layout.surfaces)), self.p])
        zz = np.array(tr.root_function()(tr.initial_guess(V, h), arg)).ravel()
        res = np.array(tr.residual_function()(zz, arg)).ravel()
        if not (np.all(np.isfinite(zz)) and np.max(np.abs(res)) < 1e-8):
            raise TrimError(f"trim at {h:g} ft, {V:g} ft/s ({V * FPS_TO_KT:.1f} kt) did not converge; "
                            "narrow the speed range (flutter-boundary --speed-range-kt LOW:HIGH)")
        y = np.zeros(self.m)
        y[:self.nz] = zz
        y[self.nz] = V
        return self.a_at(y, h), zz

    def a_at(self, y, h: float) -> np.ndarray:
        """A at the trim variables and speed of ``y`` (via the augmented function's Jacobian block)."""
        n = self.n
        _, J = self.augmented(y, h, np.zeros(2 * n))
        Jm = J.reshape(self.m, self.m).T
        return Jm[self.nz:self.nz + n, self.nz + 2:self.nz + 2 + n].copy()

    def a_matrix(self, V: float, h: float) -> np.ndarray:
        """Trimmed A (n x n) at one speed — the evaluator used by the benchmark baseline too."""
        Ad, zd, rd, _ = self._single(V, h)
        self.counts["a_evaluations"] += 1
        if not (rd[0] < 1e-9 and np.all(np.isfinite(Ad))):
            return self._trim_fallback(V, h)[0]
        return Ad.reshape(self.n, self.n).T.copy()

    def det_k(self, V: float, h: float) -> float:
        """det K of the residualized modes at (V, h) (1 if none are residualized)."""
        out = self._single(V, h)
        self.counts["a_evaluations"] += 1
        return float(out[3][0])

    def singular_speed(self, va: float, vb: float, h: float, fa=None, fb=None, tol: float = 1e-9):
        """Speed in [va, vb] where det K changes sign (Illinois regula falsi), or None."""
        fa = self.det_k(va, h) if fa is None else fa
        fb = self.det_k(vb, h) if fb is None else fb
        if not (np.isfinite(fa) and np.isfinite(fb)) or np.sign(fa) == np.sign(fb):
            return None
        side = 0
        for _ in range(100):
            vm = (va * fb - vb * fa) / (fb - fa)
            fm_ = self.det_k(vm, h)
            if fm_ == 0 or vb - va < tol:
                return vm
            if np.sign(fm_) == np.sign(fa):
                va, fa = vm, fm_
                if side == -1:
                    fb *= 0.5
                side = -1
            else:
                vb, fb = vm, fm_
                if side == 1:
                    fa *= 0.5
                side = 1
            if abs(vb - va) < tol or abs(fm_) < 1e-14 * (abs(fa) + abs(fb)):
                return vm
        return 0.5 * (va + vb)

    def eig(self, A):
        """Eigenvalues/vectors (batched), counted."""
        w, X = np.linalg.eig(A)
        self.counts["eig_decompositions"] += 1 if A.ndim == 2 else A.shape[0]
        return w, X

    # ---------------------------------------------------------------- helpers
    def unpack(self, y):
        n = self.n
        return y[:self.nz], y[self.nz], y[self.nz + 1], y[self.nz + 2:self.nz + 2 + n] + 1j * y[self.nz + 2 + n:]

    def pack(self, z, V, w, phi):
        return np.concatenate([z, [V, w], phi.real, phi.imag])
