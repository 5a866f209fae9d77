"""Whole-record simulator of a linear time-invariant model ``x' = A(p) x + B(p) u``,
``y = C(p) x + D(p) u`` by its *exact* discretisation, with exact output sensitivities.

Inputs are linear between samples (first-order hold, as the RK4 simulator interpolates them):
with ``expm([[A, B, 0], [0, 0, I], [0, 0, 0]] dt) = [[Phi, G1, G2], ...]``,
``x[k+1] = Phi x[k] + G1 u[k] + G2 (u[k+1] - u[k]) / dt``.  The derivative of the three
blocks with respect to each free parameter is the Frechet derivative of the matrix exponential
(:func:`scipy.linalg.expm_frechet`) in the direction of ``dA/dp, dB/dp`` (CasADi Jacobians of
the matrix expressions), so the sensitivities are those of the discrete model exactly; no
substeps, and the cost of a sensitivity run is a few matrix products per sample.

Input delays (``delays``: ``(input column, parameter index)`` pairs) are applied to the sampled
inputs: ``u_j(t_k - tau)`` by linear interpolation between the samples (the first sample held
before the record starts), with the sensitivity ``-du_j/dt`` (the slope of that interpolation).

A drop-in :class:`~.simulator.Simulator` (``simulate``, ``sensitivities``) for
:func:`~.oeproblem.setup`; the model's ``f``/``g`` stay the continuous functions the other
methods (filter error) use.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np
from scipy.linalg import expm, expm_frechet

from .model import OutputErrorModel
from .simulator import Simulator

__all__ = ["LinearSimulator", "build_linear_simulator", "discretize", "delayed"]


def discretize(A, B, dt: float):
    """``(Phi, G1, G2 / dt)`` of the first-order-hold discretisation (module doc)."""
    nx, nu = B.shape
    M = np.zeros((nx + 2 * nu, nx + 2 * nu))
    M[:nx, :nx], M[:nx, nx:nx + nu], M[nx:nx + nu, nx + nu:] = A, B, np.eye(nu)
    E = expm(M * dt)
    return E[:nx, :nx], E[:nx, nx:nx + nu], E[:nx, nx + nu:] / dt


def delayed(u, dt: float, tau: float):
    """``(u(t_k - tau), d/dtau of it)`` of one sampled input (module doc)."""
    u = np.asarray(u, float)
    n = len(u)
    s = np.arange(n) - float(tau) / float(dt)
    i0 = np.clip(np.floor(s).astype(int), 0, max(n - 2, 0))
    fr = s - i0
    before = s < 0
    slope = (u[np.minimum(i0 + 1, n - 1)] - u[i0]) / dt
    v = u[i0] + fr * slope * dt
    v[before] = u[0]
    dv = -slope
    dv[before] = 0.0
    return v, dv


@dataclass(frozen=True)
class LinearSimulator(Simulator):
    """Exact discretisation of an LTI model (module doc).  ``abcd(p)`` gives the matrices,
    ``dabcd(p)`` their Jacobians with respect to the free parameters ``wrt``."""

    abcd: ca.Function | None = None
    dabcd: ca.Function | None = None
    delays: tuple = ()
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def _delayed(self, U, p):
        """The inputs after their delays, and ``[(column, parameter index, d column / d tau)]``."""
        U = np.array(U, float, copy=True)
        p = np.asarray(p, float)
        der = []
        for j, k in self.delays:
            U[:, j], dv = delayed(U[:, j], self.dt, p[k])
            der.append((j, k, dv))
        return U, der

    def _matrices(self, p):
        key = np.asarray(p, float).tobytes()
        hit = self._cache.get("m")
        if hit is not None and hit[0] == key:
            return hit[1]
        A, B, C, D = (np.asarray(v, float) for v in self.abcd(np.asarray(p, float)))
        disc = discretize(A, B, self.dt)
        self._cache["m"] = (key, (A, B, C, D, disc))
        return A, B, C, D, disc

    def simulate(self, x0, U, p) -> np.ndarray:
        A, B, C, D, (Phi, G1, G2) = self._matrices(p)
        U, _ = self._delayed(U, p)
        X = self._states(np.asarray(x0, float), U, Phi, G1, G2)
        return X @ C.T + U @ D.T

    def _states(self, x0, U, Phi, G1, G2):
        n = self.n
        dU = np.vstack([U[1:] - U[:-1], np.zeros((1, U.shape[1]))])
        drive = U @ G1.T + dU @ G2.T          # (n, nx)
        X = np.empty((n, len(x0)))
        x = x0.copy()
        for k in range(n):
            X[k] = x
            x = Phi @ x + drive[k]
        return X

    def sensitivities(self, x0, S0, U, p):
        A, B, C, D, (Phi, G1, G2) = self._matrices(p)
        U, dly = self._delayed(U, p)
        x0 = np.asarray(x0, float)
        nx, nu = B.shape
        ny = C.shape[0]
        nw = len(self.wrt)
        X = self._states(x0, U, Phi, G1, G2)
        dA, dB, dC, dD = (np.asarray(v, float) for v in self.dabcd(np.asarray(p, float)))
        # column-major vec of each matrix; reshape to (nw, rows, cols)
        dA = dA.reshape(nx, nx, nw, order="F").transpose(2, 0, 1) if nw else np.zeros((0, nx, nx))
        dB = dB.reshape(nx, nu, nw, order="F").transpose(2, 0, 1) if nw else np.zeros((0, nx, nu))
        dC = dC.reshape(ny, nx, nw, order="F").transpose(2, 0, 1) if nw else np.zeros((0, ny, nx))
        dD = dD.reshape(ny, nu, nw, order="F").transpose(2, 0, 1) if nw else np.zeros((0, ny, nu))
        M = np.zeros((nx + 2 * nu, nx + 2 * nu))
        M[:nx, :nx], M[:nx, nx:nx + nu], M[nx:nx + nu, nx + nu:] = A, B, np.eye(nu)
        dU = np.vstack([U[1:] - U[:-1], np.zeros((1, nu))])
        # forcing of the sensitivity recursion, per free parameter: dPhi x + dG1 u + dG2 du
        F = np.zeros((self.n, nx, self.m))
        gam = None
        for j in range(nw):
            if not (np.any(dA[j]) or np.any(dB[j])):
                continue
            if not np.any(dA[j]):   # G1, G2 are linear in B: G = Gamma B (Gamma once, from B = I)
                if gam is None:
                    _, g1, g2 = discretize(A, np.eye(nx), self.dt)
                    gam = (g1, g2)
                F[:, :, j] = U @ (gam[0] @ dB[j]).T + dU @ (gam[1] @ dB[j]).T
                continue
            E = np.zeros_like(M)
            E[:nx, :nx], E[:nx, nx:nx + nu] = dA[j], dB[j]
            dE = expm_frechet(M * self.dt, E * self.dt, compute_expm=False)
            dPhi, dG1, dG2 = dE[:nx, :nx], dE[:nx, nx:nx + nu], dE[:nx, nx + nu:] / self.dt
            F[:, :, j] = X @ dPhi.T + U @ dG1.T + dU @ dG2.T
        # a freed input delay: the input column's derivative drives the state like an input
        pidx = self.model_param_index()
        dly_w = []
        for col, k, dv in dly:
            if k in pidx:
                j = pidx[k]
                ddv = np.concatenate([dv[1:] - dv[:-1], [0.0]])
                F[:, :, j] += np.outer(dv, G1[:, col]) + np.outer(ddv, G2[:, col])
                dly_w.append((j, col, dv))
        S = np.array(S0, float).reshape(nx, self.m)
        Ss = np.empty((self.n, nx, self.m))
        for k in range(self.n):
            Ss[k] = S
            S = Phi @ S + F[k]
        Y = X @ C.T + U @ D.T
        dY = np.einsum("yx,kxm->kym", C, Ss)
        if nw:
            dY[:, :, :nw] += np.einsum("jyx,kx->kyj", dC, X) + np.einsum("jyu,ku->kyj", dD, U)
        for j, col, dv in dly_w:
            dY[:, :, j] += np.outer(dv, D[:, col])
        return Y, dY

    def model_param_index(self) -> dict:
        """parameter index in ``p`` -> column of the sensitivity (the free parameters)."""
        return {self.model.index("params", w): j for j, w in enumerate(self.wrt)}


def build_linear_simulator(model: OutputErrorModel, abcd: ca.Function, dt: float, n: int,
                           wrt: Sequence[str], n_extra: int = 0, delays: tuple = ()) -> LinearSimulator:
    """The :class:`LinearSimulator` of ``model`` (``abcd(p) -> A, B, C, D``)."""
    p = ca.SX.sym("p", model.np)
    wrt = tuple(wrt)
    idx = [model.index("params", w) for w in wrt]
    mats = abcd(p)
    pw = ca.vertcat(*[p[i] for i in idx]) if idx else ca.SX(0, 1)
    jac = [ca.jacobian(ca.vec(M), pw) if idx else ca.SX(M.numel(), 0) for M in mats]
    dabcd = ca.Function("dabcd", [p], jac)
    return LinearSimulator(model=model, dt=float(dt), n=int(n), wrt=wrt, n_extra=int(n_extra), sim_fn=None,
                           sens_fn=None, mode="linear", substeps=1, method="exact-discretisation",
                           abcd=abcd, dabcd=dabcd, delays=tuple(delays))
