"""Steady-state Kalman gain of the continuous-discrete filter and its exact derivatives.

The filter-error method (Jategaonkar, *Flight Vehicle System Identification*, 2nd ed.,
chapter 5) uses one constant gain ``K = P C' R^-1`` over a record, where ``P`` is the
stabilizing solution of the algebraic Riccati equation

    A P + P A' - (1/dt) P C' R^-1 C P + Q = 0,        Q = F F'

(``A = df/dx``, ``C = dg/dx`` at a reference point, ``R`` the innovation covariance, ``dt``
the sample interval).  The dual form of :func:`scipy.linalg.solve_continuous_are` solves it
too, but takes ~8 ms for four states (its balancing) against ~0.2 ms here.  Differentiating the equation with respect to a parameter ``theta_j``
gives a Lyapunov equation for ``dP_j``

    Acl dP_j + dP_j Acl' = -(dA_j P + P dA_j' - (1/dt) (P dC_j' R^-1 C P + P C' R^-1 dC_j P) + dQ_j),

``Acl = A - (1/dt) P C' R^-1 C`` (stable at the stabilizing solution), and
``dK_j = (dP_j C' + P dC_j') R^-1``.  Everything here is plain numpy / scipy on small dense
matrices; the model Jacobians come from CasADi (:mod:`.recursion`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ffad_opt.errors import IdentificationError

__all__ = ["SteadyGain", "steady_state_gain", "gain_derivatives", "KRON_MAX_STATES"]

#: up to this many states the m Lyapunov equations share one LU factorisation of the
#: ``nx^2 x nx^2`` Kronecker form; above it each is solved by Bartels-Stewart
KRON_MAX_STATES = 12


@dataclass(frozen=True)
class SteadyGain:
    """Stabilizing Riccati solution ``P``, gain ``K = P C' R^-1`` and the closed-loop
    matrix ``Acl = A - (1/dt) K C`` of the continuous-discrete filter."""

    P: np.ndarray
    K: np.ndarray
    Acl: np.ndarray


def _stable_subspace_solution(A, G, Q) -> np.ndarray:
    """``P = U2 U1^-1`` from the eigenvectors ``[U1; U2]`` of the Hamiltonian
    ``[[A', -G], [-Q, -A]]`` that belong to its ``n`` stable eigenvalues (Potter's method, as
    the book; the Newton refinement in :func:`steady_state_gain` then removes the
    eigenvector round-off)."""
    n = len(A)
    H = np.block([[A.T, -G], [-Q, -A]])
    w, V = np.linalg.eig(H)
    stable = np.flatnonzero(w.real < 0)
    if len(stable) != n:
        raise np.linalg.LinAlgError(f"the Hamiltonian has {len(stable)} stable eigenvalues, expected {n}")
    U = V[:, stable]
    P = np.linalg.solve(U[:n].T, U[n:].T).T.real
    return 0.5 * (P + P.T)


def steady_state_gain(A, C, Q, R, dt: float, refine: int = 2) -> SteadyGain:
    """Solve ``A P + P A' - (1/dt) P C' R^-1 C P + Q = 0`` for its stabilizing ``P``.

    ``R`` is the (diagonal or full) innovation covariance, ``Q = F F'``.  The stable invariant
    subspace of the Hamiltonian matrix (ordered real Schur form; the book uses its
    eigenvectors, Potter's method) gives ``P``, then ``refine`` Newton-Kleinman steps (one
    Lyapunov solve each) take it to rounding accuracy.  Raises
    :class:`~ffad_opt.errors.IdentificationError` when no stabilizing solution exists (e.g. an
    unstable mode that no output observes).
    """
    A = np.asarray(A, float)
    C = np.asarray(C, float)
    R = np.atleast_2d(np.asarray(R, float))
    Q = 0.5 * (np.asarray(Q, float) + np.asarray(Q, float).T)
    Ri = np.linalg.inv(R)
    G = C.T @ Ri @ C / dt
    try:
        P = _stable_subspace_solution(A, G, Q)
        for _ in range(int(refine)):
            # Newton-Kleinman: Acl X + X Acl' + P G P + Q = 0 with Acl = A - P G
            Acl = A - P @ G
            P = _lyapunov_many(Acl, -(P @ G @ P + Q)[None])[0]
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise IdentificationError(
            f"no stabilizing solution of the filter Riccati equation ({exc}); an unstable mode "
            "may be unobservable from the fitted outputs, or F/R are degenerate") from None
    if not np.all(np.isfinite(P)):
        raise IdentificationError("the filter Riccati equation gave a non-finite solution")
    K = P @ C.T @ Ri
    Acl = A - (K @ C) / dt
    if np.max(np.linalg.eigvals(Acl).real) >= 0:
        raise IdentificationError("the filter Riccati solution is not stabilizing (A - K C / dt has an "
                                  "eigenvalue in the right half plane)")
    return SteadyGain(P, K, Acl)


def _lyapunov_many(Acl: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``X_j`` with ``Acl X_j + X_j Acl' = rhs_j`` for every ``j`` (``rhs`` is ``(m, n, n)``)."""
    m, n, _ = rhs.shape
    if m == 0:
        return np.zeros_like(rhs)
    if n <= KRON_MAX_STATES:
        eye = np.eye(n)
        # row-major vec: vec(A X) = (A kron I) vec(X), vec(X A') = (I kron A) vec(X)
        # (formed by broadcasting: np.kron costs more than the solve at these sizes)
        L = (Acl[:, None, :, None] * eye[None, :, None, :]
             + eye[:, None, :, None] * Acl[None, :, None, :]).reshape(n * n, n * n)
        # LAPACK gesv directly (numpy's solve is several times slower at n*n = 121 with
        # threaded BLAS, scipy's wrappers cost more than the solve at n*n = 16)
        _, _, X, info = sla.lapack.dgesv(L, np.ascontiguousarray(rhs.reshape(m, n * n).T))
        if info != 0:
            raise np.linalg.LinAlgError("singular Lyapunov operator (Acl has eigenvalues summing to 0)")
        X = X.T.reshape(m, n, n)
    else:
        X = np.stack([sla.solve_continuous_lyapunov(Acl, rhs[j]) for j in range(m)])
    return 0.5 * (X + np.transpose(X, (0, 2, 1)))


def gain_derivatives(gain: SteadyGain, C, R, dt: float, dA, dC, dQ) -> np.ndarray:
    """Exact ``dK/dtheta_j`` (``(m, nx, ny)``) from the differentiated Riccati equation.

    ``dA`` ``(m, nx, nx)``, ``dC`` ``(m, ny, nx)`` and ``dQ`` ``(m, nx, nx)`` are the
    derivatives of ``A``, ``C`` and ``Q = F F'`` with respect to each estimated quantity (``R``
    is held fixed, as during a Gauss-Newton step of the filter-error method).
    """
    C = np.asarray(C, float)
    Ri = np.linalg.inv(np.atleast_2d(np.asarray(R, float)))
    P = gain.P
    dA = np.asarray(dA, float)
    dC = np.asarray(dC, float)
    dQ = np.asarray(dQ, float)
    PCtRi = P @ C.T @ Ri                                   # = K
    dAP = dA @ P                                           # (m, nx, nx)
    # P dC' R^-1 C P + P C' R^-1 dC P = T + T' with T = K dC P
    T = PCtRi[None] @ dC @ P[None]
    rhs = dAP + np.transpose(dAP, (0, 2, 1)) - (T + np.transpose(T, (0, 2, 1))) / dt + dQ
    dP = _lyapunov_many(gain.Acl, -rhs)
    return dP @ (C.T @ Ri)[None] + P[None] @ np.transpose(dC, (0, 2, 1)) @ Ri[None]
