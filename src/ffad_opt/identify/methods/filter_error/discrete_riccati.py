"""Steady-state gain of the *exactly discretised* filter and its exact derivatives (the filter
error's ``riccati = "discrete"``; the default of the FFAD logs).

The continuous-discrete equation of :mod:`.riccati` (the book's, ``A P + P A' - (1/dt) P C'
R^-1 C P + Q = 0``) is the first-order expansion in ``dt`` of the sampled filter; it is exact
only when every mode is slow against the sample rate (``|lambda| dt << 1``).  The FFAD's third
elastic mode (146 rad/s) has ``omega dt = 2.9`` at 50 Hz, and the first-order gain over-corrects
the structural states: the innovations of az and the accelerometers are coloured (lag-1
autocorrelation -0.05..-0.07, Ljung-Box Q(20) 35-50 against 31.4, ``docs/identification.md``).
Here the gain is the one of the sampled system the recursion really is::

    Phi = e^{A dt},   Qd = int_0^dt e^{A s} Q e^{A' s} ds            (Van Loan, IEEE TAC 23, 1978)
    P = Phi (P - P C' S^-1 C P) Phi' + Qd,   S = C P C' + diag(rv),   K = P C' S^-1

(``P`` the prediction covariance at a sample, ``S`` the innovation covariance, ``K`` the gain of
``x^_k = x~_k + K nu_k``).  The filter-error problem holds the *innovation* variances ``r``
(the relaxation's ``R``, the cost's weights); the measurement-noise variances ``rv`` are the
ones for which the model's innovation variances are ``r``:

    rv + diag(C P(rv) C') = r                                           (1)

solved by Newton (Jacobian ``I + [diag(C dP/drv_i C')]_i``) from ``rv = r`` to 1e-11 relative,
or to the rounding floor of ``P`` (below 1e-8, when it stops decreasing: a mode at the unit
circle that no noise drives, e.g. a calm log's ``F = 0``); each ``P`` by Hewer's iteration from
the previous one (scipy's solver for the first), the Stein equations and the Frechet
derivatives by eigenvectors (scipy's solvers when those are ill-conditioned).  When ``r`` is
smaller than what the process noise alone explains (no positive ``rv`` solves (1)) there is no
such filter: :class:`NoDiscreteGainError` (the problem then reports a non-finite run, so the
line search steps back).

Derivatives (``R`` held, as during a Gauss-Newton step): with ``M = P - K C P`` and
``Acl = Phi (I - K C)``, differentiating the Riccati equation gives the Stein equation

    dP - Acl dP Acl' = dPhi M Phi' + Phi M dPhi' + dQd
                       - Phi [(I - K C) P dC' K' + K dC P (I - K C)' - K drv K'] Phi'

(``dPhi``, ``dQd`` by the Frechet derivative of the Van Loan exponential); ``drv`` from (1)
differentiated, ``dS = dC P C' + C dP C' + C P dC' + diag(drv)`` and ``dK = (dP C' + P dC' -
K dS) S^-1``.  Checked against central differences in ``tests/test_discrete_riccati.py``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ffad_opt.errors import IdentificationError

__all__ = ["NoDiscreteGainError", "DiscreteGain", "van_loan", "discrete_gain", "discrete_gain_derivatives",
           "pooled_discrete_gains", "pooled_gain_derivatives", "gain_noise_directions"]

_NEWTON_ITER = 30          # Newton steps on the measurement-noise variances (1)
_NEWTON_TOL = 1e-11        # |rv + diag(C P C') - r| / r
_NEWTON_FLOOR = 1e-8       # ... accepted when it stops decreasing (rounding of P)
_HEWER_ITER = 12
_HEWER_TOL = 1e-12
_EIG_COND_MAX = 1e8        # eigenvector condition number up to which Stein equations use them
_FRECHET_COND_MAX = 1e6    # ... and the Frechet derivatives of the Van Loan exponential


class NoDiscreteGainError(IdentificationError):
    """No sampled filter has the given innovation variances (see the module docstring)."""


@dataclass(frozen=True)
class DiscreteGain:
    """The sampled filter's prediction covariance ``P``, gain ``K``, closed loop
    ``Acl = Phi (I - K C)``, measurement-noise variances ``rv``, innovation covariance ``S``,
    and what the derivatives reuse (``Phi``, the Van Loan exponential ``E``, the Stein
    operator's LU factors, ``dP/drv_i``, the Jacobian of (1))."""

    P: np.ndarray
    K: np.ndarray
    Acl: np.ndarray
    rv: np.ndarray
    S: np.ndarray
    Phi: np.ndarray
    E: np.ndarray           # expm(G dt)
    G: np.ndarray           # the Van Loan generator [[-A, Q], [0, A']]
    stein: object
    dP_drv: np.ndarray      # (ny, nx, nx)
    J: np.ndarray           # (ny, ny)


def van_loan(A, Q, dt: float):
    """``(Phi, Qd, E, G)``: ``E = expm(G dt)`` of ``G = [[-A, Q], [0, A']]``, ``Phi = E22'``,
    ``Qd = Phi E12``."""
    n = len(A)
    G = np.zeros((2 * n, 2 * n))
    G[:n, :n] = -A
    G[:n, n:] = Q
    G[n:, n:] = A.T
    E = sla.expm(G * dt)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T), E, G


class _Stein:
    """Solver of ``X - Acl X Acl' = rhs`` for several right-hand sides: by the eigenvectors of
    ``Acl`` (``Y_ij = (V^-1 rhs V^-T)_ij / (1 - l_i l_j)``, one ``O(n^3)`` product per right-hand
    side), or, when they are ill-conditioned (near a defective ``Acl``), by
    :func:`scipy.linalg.solve_discrete_lyapunov`."""

    def __init__(self, Acl):
        self.Acl = Acl
        lam, V = np.linalg.eig(Acl)
        self.rho = float(np.max(np.abs(lam)))
        self.V = None
        if np.linalg.cond(V) < _EIG_COND_MAX:
            self.V, self.Vi = V, np.linalg.inv(V)
            self.den = 1.0 - lam[:, None] * lam[None, :]

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """``rhs`` ``(m, n, n)`` -> ``X`` ``(m, n, n)`` (symmetrised)."""
        m, n, _ = rhs.shape
        if m == 0:
            return np.zeros_like(rhs)
        if self.V is not None:
            Y = (self.Vi[None] @ rhs @ self.Vi.T[None]) / self.den[None]
            X = (self.V[None] @ Y @ self.V.T[None]).real
        else:
            X = np.stack([sla.solve_discrete_lyapunov(self.Acl, rhs[j]) for j in range(m)])
        return 0.5 * (X + np.transpose(X, (0, 2, 1)))


def _scipy_dare(Phi, C, Qd, rv):
    try:
        P = sla.solve_discrete_are(Phi.T, C.T, Qd, np.diag(rv))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise IdentificationError(f"no stabilizing solution of the sampled filter's Riccati equation ({exc}); "
                                  "an unstable mode may be unobservable from the fitted outputs") from None
    if not np.all(np.isfinite(P)):
        raise IdentificationError("the sampled filter's Riccati equation gave a non-finite solution")
    return 0.5 * (P + P.T)


def _parts(Phi, C, P, rv):
    S = C @ P @ C.T + np.diag(rv)
    K = np.linalg.solve(S, C @ P).T
    return S, K, Phi @ (np.eye(len(P)) - K @ C)


def _dare(Phi, C, Qd, rv, P0=None):
    """``(P, S, K, Acl, Stein solver)`` of the filter Riccati equation at ``rv``: Hewer's
    (Newton-Kleinman) iteration ``P = Acl P Acl' + Phi K Rv K' Phi' + Qd`` from ``P0`` (the
    solution at the previous ``rv``), else, or when it does not converge, scipy's solver."""
    if P0 is not None:
        P = P0
        for _ in range(_HEWER_ITER):
            S, K, Acl = _parts(Phi, C, P, rv)
            st = _Stein(Acl)
            if st.rho >= 1.0:
                break
            L = Phi @ K
            Pn = st.solve(((L * rv) @ L.T + Qd)[None])[0]
            done = np.max(np.abs(Pn - P)) <= _HEWER_TOL * np.max(np.abs(Pn))
            P = Pn
            if done:
                S, K, Acl = _parts(Phi, C, P, rv)
                return P, S, K, Acl, _Stein(Acl)
    P = _scipy_dare(Phi, C, Qd, rv)
    S, K, Acl = _parts(Phi, C, P, rv)
    return P, S, K, Acl, _Stein(Acl)


def discrete_gain(A, C, Q, r, dt: float) -> DiscreteGain:
    """The sampled filter whose innovation variances are ``r`` (module docstring): the one
    record of :func:`pooled_discrete_gains` (the same arithmetic, the same numbers)."""
    return pooled_discrete_gains([(A, C, Q, dt)], r, [1.0])[0]


def discrete_gain_derivatives(g: DiscreteGain, C, dA, dC, dQ, dt: float) -> np.ndarray:
    """Exact ``dK/dtheta_j`` (``(m, nx, ny)``) with the innovation variances held; ``dA``,
    ``dC``, ``dQ`` ``(m, ...)`` the derivatives of ``A``, ``C``, ``Q = F F'``."""
    C = np.asarray(C, float)
    dC = np.asarray(dC, float)
    dP, q = _fixed_noise_parts(g, C, dA, dC, dQ, dt)
    drv = -np.linalg.solve(g.J, q.T).T                                         # (m, ny)
    return _gain_from(g, C, dC, dP, drv)


def _fixed_noise_parts(g: DiscreteGain, C, dA, dC, dQ, dt: float):
    """``(dP, q)``: ``dP/dtheta_j`` at fixed measurement-noise variances (the Stein equation
    of the module docstring) and ``q_j = diag(dC P C' + C P dC' + C dP C')``, the change of the
    model's innovation variances at fixed ``rv`` (what (1) differentiated balances by ``drv``)."""
    C = np.asarray(C, float)
    dA = np.asarray(dA, float)
    dC = np.asarray(dC, float)
    dQ = np.asarray(dQ, float)
    m, n = dA.shape[0], len(g.P)
    P, K, Phi, E = g.P, g.K, g.Phi, g.E
    M = P - K @ C @ P
    IKC = np.eye(n) - K @ C
    # Frechet derivative of the Van Loan exponential along each direction (zero ones skipped)
    dPhi = np.zeros((m, n, n))
    dQd = np.zeros((m, n, n))
    live = [j for j in range(m) if np.any(dA[j]) or np.any(dQ[j])]
    if live:
        dG = np.zeros((len(live), 2 * n, 2 * n))
        dG[:, :n, :n] = -dA[live]
        dG[:, :n, n:] = dQ[live]
        dG[:, n:, n:] = np.transpose(dA[live], (0, 2, 1))
        dE = _frechet_expm(g.G * dt, dG * dt)
        dPhi[live] = np.transpose(dE[:, n:, n:], (0, 2, 1))
        dq = dPhi[live] @ E[:n, n:][None] + Phi[None] @ dE[:, :n, n:]
        dQd[live] = 0.5 * (dq + np.transpose(dq, (0, 2, 1)))
    T = IKC[None] @ P[None] @ np.transpose(dC, (0, 2, 1)) @ K.T[None]       # (I-KC) P dC' K'
    rhs = (dPhi @ (M @ Phi.T)[None] + (Phi @ M)[None] @ np.transpose(dPhi, (0, 2, 1)) + dQd
           - Phi[None] @ (T + np.transpose(T, (0, 2, 1))) @ Phi.T[None])
    dP = g.stein.solve(rhs)
    # (1) differentiated: J drv = -diag(dC P C' + C P dC' + C dP C')
    CPdC = C[None] @ P[None] @ np.transpose(dC, (0, 2, 1))
    q = np.einsum("mii->mi", CPdC + np.transpose(CPdC, (0, 2, 1)) + C[None] @ dP @ C.T[None])
    return dP, q


def _gain_from(g: DiscreteGain, C, dC, dP, drv) -> np.ndarray:
    """``dK/dtheta_j`` from ``dP`` at fixed noise and the noise variances' change ``drv``."""
    P, K = g.P, g.K
    dP = dP + np.einsum("mi,iab->mab", drv, g.dP_drv)
    dS = (dC @ (P @ C.T)[None] + C[None] @ dP @ C.T[None] + (C @ P)[None] @ np.transpose(dC, (0, 2, 1))
          + drv[:, :, None] * np.eye(len(drv[0]))[None])
    num = dP @ C.T[None] + P[None] @ np.transpose(dC, (0, 2, 1)) - K[None] @ dS
    return np.linalg.solve(g.S[None], np.transpose(num, (0, 2, 1))).transpose(0, 2, 1)


def pooled_discrete_gains(systems, r, weights) -> list[DiscreteGain]:
    """The sampled filters of several records with **one** measurement-noise variance ``rv``
    (the same sensors on every record) whose pooled innovation variances are ``r``:

        sum_s w_s diag(S_s(rv)) = r,     S_s = C_s P_s(rv) C_s' + diag(rv)                (2)

    ``systems``: ``(A, C, Q, dt)`` per record; ``weights`` ``w_s`` (sum 1: the records' shares
    of the samples).  Each record gets its own Kalman gain ``K_s = P_s C_s' S_s^-1``.  Holding
    one innovation variance ``r`` for records flown at different speeds (each record solving
    (1) for its own ``rv``) gives every record but an average one the wrong measurement noise
    and so a wrong gain: a record whose gust response is larger than the average one gets too
    small an ``rv`` (docs/identification.md, "several logs").  Newton on (2) as in
    :func:`discrete_gain`, Jacobian ``sum_s w_s J_s``; each returned gain carries that pooled
    Jacobian as its ``J``."""
    r = np.asarray(r, float)
    r = np.diag(r).copy() if r.ndim == 2 else r.ravel()
    w = np.asarray(weights, float)
    pre = []
    for A, C, Q, dt in systems:
        A = np.asarray(A, float)
        C = np.asarray(C, float)
        Q = 0.5 * (np.asarray(Q, float) + np.asarray(Q, float).T)
        Phi, Qd, E, G = van_loan(A, Q, dt)
        pre.append((C, Phi, Qd, E, G))
    rv, Ps = r.copy(), [None] * len(pre)
    best = None
    for _ in range(_NEWTON_ITER):
        parts = []
        h = -r.copy()
        J = np.zeros((len(r), len(r)))
        for s, (C, Phi, Qd, E, G) in enumerate(pre):
            P, S, K, Acl, st = _dare(Phi, C, Qd, rv, Ps[s])
            Ps[s] = P
            PK = Phi @ K
            dP_drv = st.solve(np.einsum("ai,bi->iab", PK, PK))
            parts.append((P, S, K, Acl, st, dP_drv))
            h += w[s] * np.diag(S)
            J += w[s] * (np.eye(len(r)) + np.einsum("ja,iab,jb->ji", C, dP_drv, C))
        err = float(np.max(np.abs(h) / r))
        if err <= _NEWTON_TOL:
            break
        if best is not None and err <= _NEWTON_FLOOR and err > 0.5 * best[0]:
            break     # at the rounding floor of P (a mode at the unit circle no noise drives)
        if best is None or err < best[0]:
            best = (err, rv, parts, J)
        step = np.linalg.solve(J, h)
        t = 1.0
        while np.any(rv - t * step <= 0):
            t *= 0.5
            if t < 1e-6:
                raise NoDiscreteGainError(
                    "the innovation variances R are below what the process noise alone gives "
                    "(no positive measurement noise): F too large for this R")
        rv = rv - t * step
    else:
        if best is None or best[0] > _NEWTON_FLOOR:
            raise NoDiscreteGainError("the measurement-noise variances of the sampled "
                                      f"filter{'s' if len(pre) > 1 else ''} did not converge")
        _, rv, parts, J = best
    out = []
    for (C, Phi, Qd, E, G), (P, S, K, Acl, st, dP_drv) in zip(pre, parts):
        if st.rho >= 1.0 + 1e-9:
            raise IdentificationError("the sampled filter is not stabilizing (Phi (I - K C) has an eigenvalue "
                                      "outside the unit circle)")
        out.append(DiscreteGain(P, K, Acl, rv, S, Phi, E, G, st, dP_drv, J))
    return out


def pooled_gain_derivatives(gains, systems, weights, n_common: int) -> list[np.ndarray]:
    """``dK_s/dtheta`` of :func:`pooled_discrete_gains` with ``r`` held, per record in its own
    columns: ``systems`` ``(C, dA, dC, dQ, dt)`` per record (``(m_s, ...)`` derivatives, the
    first ``n_common`` columns the quantities every record shares, the others the record's
    own, e.g. its initial state).  (2) differentiated: ``J drv = -sum_s w_s q_s`` for a common
    column; a record's own column moves ``rv`` by ``-J^-1 w_s q_s``, which moves every
    record's gain: returned are the records' ``dK_s`` in their own columns and, per record,
    ``drv`` of its own columns (``(m_s - n_common, ny)``), which with
    :func:`gain_noise_directions` give the other records' gains along them."""
    w = np.asarray(weights, float)
    parts = [_fixed_noise_parts(g, C, dA, dC, dQ, dt) for g, (C, dA, dC, dQ, dt) in zip(gains, systems)]
    J = gains[0].J
    qc = sum(w[s] * q[:n_common] for s, (_, q) in enumerate(parts))
    drv_c = -np.linalg.solve(J, qc.T).T if n_common else np.zeros((0, len(J)))
    out, owns = [], []
    for s, (g, (C, dA, dC, dQ, dt), (dP, q)) in enumerate(zip(gains, systems, parts)):
        own = -np.linalg.solve(J, (w[s] * q[n_common:]).T).T if len(q) > n_common else np.zeros((0, len(J)))
        out.append(_gain_from(g, np.asarray(C, float), np.asarray(dC, float), dP, np.concatenate([drv_c, own])))
        owns.append(own)
    return out, owns


def gain_noise_directions(g: DiscreteGain, C) -> np.ndarray:
    """``dK/drv_i`` (``(ny, nx, ny)``): the gain's change with each measurement-noise
    variance, the model held."""
    C = np.asarray(C, float)
    ny, n = C.shape
    return _gain_from(g, C, np.zeros((ny, ny, n)), np.zeros((ny, n, n)), np.eye(ny))


def _frechet_expm(G, dG) -> np.ndarray:
    """Frechet derivatives of ``expm`` at ``G`` along each ``dG[j]``: by the eigenvectors of
    ``G`` (``V (W o (V^-1 dG V)) V^-1``, ``W_ij = (e^l_i - e^l_j) / (l_i - l_j)``, written
    ``e^((l_i + l_j)/2) sinhc((l_i - l_j)/2)`` so that equal eigenvalues need no special case),
    or, when they are ill-conditioned, :func:`scipy.linalg.expm_frechet` one by one."""
    lam, V = np.linalg.eig(G)
    if np.linalg.cond(V) < _FRECHET_COND_MAX:
        Vi = np.linalg.inv(V)
        z = 0.5 * (lam[:, None] - lam[None, :])
        small = np.abs(z) < 1e-4
        sinhc = np.where(small, 1.0 + z * z / 6.0, np.sinh(np.where(small, 1.0, z)) / np.where(small, 1.0, z))
        W = np.exp(0.5 * (lam[:, None] + lam[None, :])) * sinhc
        return (V[None] @ (W[None] * (Vi[None] @ dG @ V[None])) @ Vi[None]).real
    return np.stack([sla.expm_frechet(G, d, compute_expm=False) for d in dG])
