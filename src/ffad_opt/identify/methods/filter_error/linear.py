"""The filter-error recursion (output-corrected simulation with a constant gain ``K``) of a
linear time-invariant model by its *exact* discretisation: the filter record of the
``vehicle-linear`` model (:mod:`.vehicle_linear`) for ``--method fem``.

A drop-in for :class:`~.filter_recursion.FilterRecord` (``simulate(x0, U, Z, p, K)``,
``sensitivities(x0, S0, U, Z, p, K, D)``), built on the output-error
:class:`~.linear_simulator.LinearSimulator` of the same model (its first-order-hold
discretisation ``Phi, G1, G2`` and their Frechet derivatives).  At every sample

    y~_k = C x~_k + D u_k,   nu_k = z_k - y~_k,   x^_k = x~_k + K nu_k,
    x~_{k+1} = Phi x^_k + G1 u_k + G2 (u_{k+1} - u_k) / dt

and the sensitivities (``D_j = dK/dtheta_j`` from the differentiated Riccati equation)

    dy~_k = C S~_k + dC_j x~_k + dD_j u_k,   S^_k = S~_k - K dy~_k + D_j nu_k,
    S~_{k+1} = Phi S^_k + dPhi_j x^_k + dG1_j u_k + dG2_j du_k,

i.e. ``S~_{k+1} = Phi (I - K C) S~_k + F_k`` with a forcing ``F_k`` that is computed for the
whole record at once after the state pass: the loop over the samples is one small matrix
product per sample.  This is the recursion of :mod:`.filter_recursion` with the RK4 steps
replaced by the exact transition (no substeps: the RK4 form needs 7 substeps per sample for
Geri's sensor filters, and its CasADi ``mapaccum`` over 1882 samples took 12.7 s to build and
about 5 s per sensitivity run, against about 0.1 s here).  A fixed input delay is applied to
the inputs as in the output-error simulator; a freed one is refused (fem takes fixed delays).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.linalg import expm_frechet

from ffad_opt.errors import IdentificationError, InputError

from ffad_opt.identify.core.linear_simulator import LinearSimulator, discretize

__all__ = ["LinearFilterRecord", "linear_filter_record"]


@dataclass(frozen=True)
class LinearFilterRecord:
    """Whole-record filter recursion of ``sim``'s LTI model (module doc) for the fitted
    outputs ``out_idx``; ``m`` sensitivity columns: the model parameters ``sim.wrt`` first, then
    ``m - len(wrt)`` columns (process noise, initial states) that act through ``S0`` and ``D``
    only."""

    sim: LinearSimulator
    out_idx: tuple
    n: int
    nx: int
    ny: int
    m: int
    gain_sensitivity: bool = True
    compiled: bool = False
    notes: tuple[str, ...] = ()
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def _setup(self, U, p):
        A, B, C, D, (Phi, G1, G2) = self.sim._matrices(p)
        U, dly = self.sim._delayed(U, p)
        pidx = self.sim.model_param_index()
        if any(k in pidx for _, k, _ in dly):
            raise IdentificationError("the linear filter record takes fixed input delays only")
        oi = list(self.out_idx)
        dU = np.vstack([U[1:] - U[:-1], np.zeros((1, U.shape[1]))])
        return A, B, C[oi], D[oi], Phi, G1, G2, U, dU

    def _pass(self, x0, U, dU, Z, Phi, G1, G2, C, D, K):
        """States ``x~_k``, outputs ``y~_k``, innovations and ``x^_k`` of the recursion."""
        K = np.asarray(K, float)
        Mcl = Phi - Phi @ K @ C
        drive = U @ G1.T + dU @ G2.T + (np.asarray(Z, float) - U @ D.T) @ (Phi @ K).T
        X = np.empty((self.n, self.nx))
        x = np.asarray(x0, float).ravel().copy()
        for k in range(self.n):
            X[k] = x
            x = Mcl @ x + drive[k]
        Y = X @ C.T + U @ D.T
        nu = Z - Y
        return X, Y, nu, X + nu @ K.T, Mcl

    def simulate(self, x0, U, Z, p, K) -> np.ndarray:
        _, _, C, D, Phi, G1, G2, U, dU = self._setup(U, p)
        return self._pass(x0, U, dU, Z, Phi, G1, G2, C, D, K)[1]

    def _derivatives(self, p, A, B):
        """``(dPhi, dG1, dG2, dC, dD)`` per free model parameter (cached per ``p``)."""
        key = np.asarray(p, float).tobytes()
        hit = self._cache.get("d")
        if hit is not None and hit[0] == key:
            return hit[1]
        nx, nu = B.shape
        nw = len(self.sim.wrt)
        oi = list(self.out_idx)
        ny_all = self.sim.model.ny
        dA, dB, dC, dD = (np.asarray(v, float) for v in self.sim.dabcd(np.asarray(p, float)))
        dA = dA.reshape(nx, nx, nw, order="F").transpose(2, 0, 1) if nw else np.zeros((0, nx, nx))
        dB = dB.reshape(nx, nu, nw, order="F").transpose(2, 0, 1) if nw else np.zeros((0, nx, nu))
        dC = dC.reshape(ny_all, nx, nw, order="F").transpose(2, 0, 1)[:, oi] if nw else np.zeros((0, len(oi), nx))
        dD = dD.reshape(ny_all, nu, nw, order="F").transpose(2, 0, 1)[:, oi] if nw else np.zeros((0, len(oi), nu))
        dt = self.sim.dt
        M = np.zeros((nx + 2 * nu, nx + 2 * nu))
        M[:nx, :nx], M[:nx, nx:nx + nu], M[nx:nx + nu, nx + nu:] = A, B, np.eye(nu)
        blocks, gam = [], None
        for j in range(nw):
            if not np.any(dA[j]):   # G1, G2 linear in B: G = Gamma B
                if gam is None:
                    _, g1, g2 = discretize(A, np.eye(nx), dt)
                    gam = (g1, g2)
                blocks.append((None, gam[0] @ dB[j], gam[1] @ dB[j]))
                continue
            E = np.zeros_like(M)
            E[:nx, :nx], E[:nx, nx:nx + nu] = dA[j], dB[j]
            dE = expm_frechet(M * dt, E * dt, compute_expm=False)
            blocks.append((dE[:nx, :nx], dE[:nx, nx:nx + nu], dE[:nx, nx + nu:] / dt))
        out = (blocks, dC, dD)
        self._cache["d"] = (key, out)
        return out

    def sensitivities(self, x0, S0, U, Z, p, K, D=None) -> tuple[np.ndarray, np.ndarray]:
        """``(Y, dY)``, ``dY`` ``(N, ny, m)``; ``D``: ``dK/dtheta`` as ``(m, nx, ny)``."""
        if D is None:
            raise InputError("the filter recursion needs the gain derivatives D")
        A, B, C, Dm, Phi, G1, G2, U, dU = self._setup(U, p)
        K = np.asarray(K, float)
        Z = np.asarray(Z, float)
        X, Y, nu, Xh, Mcl = self._pass(x0, U, dU, Z, Phi, G1, G2, C, Dm, K)
        blocks, dC, dD = self._derivatives(p, A, B)
        nw = len(blocks)
        Dk = np.asarray(D, float)                       # (m, nx, ny)
        # x^ forcing through the gain: D_j nu_k for every column; minus K (dC x + dD u) for parameters
        H = np.einsum("ky,jxy->kxj", nu, Dk)            # (n, nx, m)
        gY = np.zeros((self.n, self.ny, self.m))
        if nw:
            gY[:, :, :nw] = np.einsum("jyx,kx->kyj", dC, X) + np.einsum("jyu,ku->kyj", dD, U)
            H[:, :, :nw] -= np.einsum("xy,kyj->kxj", K, gY[:, :, :nw])
        F = np.einsum("zx,kxj->kzj", Phi, H)
        for j, (dPhi, dG1, dG2) in enumerate(blocks):
            F[:, :, j] += U @ dG1.T + dU @ dG2.T
            if dPhi is not None:
                F[:, :, j] += Xh @ dPhi.T
        S = np.array(S0, float).reshape(self.nx, self.m)
        Ss = np.empty((self.n, self.nx, self.m))
        for k in range(self.n):
            Ss[k] = S
            S = Mcl @ S + F[k]
        dY = np.einsum("yx,kxm->kym", C, Ss) + gY
        return Y, dY


def linear_filter_record(sim: LinearSimulator, m: int, out_idx: Sequence[int]) -> LinearFilterRecord:
    """The :class:`LinearFilterRecord` of ``sim`` with ``m`` sensitivity columns."""
    if m < len(sim.wrt):
        raise InputError(f"the filter record needs at least the {len(sim.wrt)} parameter columns, got {m}")
    return LinearFilterRecord(sim, tuple(int(i) for i in out_idx), int(sim.n), int(sim.model.nx),
                              len(out_idx), int(m), True, False,
                              ("exact discretisation of the linear model (linear_filter)",))
