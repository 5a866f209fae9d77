"""The harmonic-power allocation: a convex design problem over the powers ``p_i = a_i^2``.

    minimise   J(M0 + sum_i p_i M_i)       (J convex in M, :func:`.fisher.criterion`)
    subject to L p <= b,  p >= 0

where the rows of ``L p <= b`` are linear budgets (the mean-square deflection of each surface,
``sum_{i on s} p_i / 2 <= (A_s / c_s)^2``, and the mean-square acceleration of each wing
accelerometer, ``sum_i p_i |H_ci|^2 / 2 <= (G / c_a)^2``, ``c`` the crest factors).  Solved by
Frank-Wolfe (conditional gradient): the linear minimisation over the polytope is a small LP
(scipy HiGHS), the step an exact line search of the convex criterion; it stops when the
Frank-Wolfe duality gap (an upper bound of ``J(p) - J*``) is below ``tol`` times ``J``.  Then
the *orthogonality* of the multisine (one surface per harmonic) is imposed in rounds: a harmonic
shared by several surfaces is kept on the one that contributes the most to the criterion, the
others are forbidden there, and the allocation is re-solved (the relaxed optimum is a lower
bound; the loss is reported).
"""
from __future__ import annotations

import numpy as np

from .fisher import criterion

__all__ = ["allocate", "frank_wolfe"]


def _line_search(fun, lo=0.0, hi=1.0, iters=40):
    gr = (np.sqrt(5) - 1) / 2
    a, b = lo, hi
    c, d = b - gr * (b - a), a + gr * (b - a)
    fc, fd = fun(c), fun(d)
    for _ in range(iters):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - gr * (b - a)
            fc = fun(c)
        else:
            a, c, fc = c, d, fd
            d = a + gr * (b - a)
            fd = fun(d)
    x = 0.5 * (a + b)
    return min((x, fun(x)), (1.0, fun(1.0)), key=lambda q: q[1])[0]


def frank_wolfe(objective, M0, Mi, L, b, g=None, scale=None, p0=None, allowed=None, tol=1e-4, max_iter=400):
    """(p, J, gap, iterations) of the module problem; ``allowed`` (bool per candidate) restricts
    the support."""
    from scipy.optimize import linprog

    n = Mi.shape[0]
    allowed = np.ones(n, bool) if allowed is None else np.asarray(allowed, bool)
    bounds = [(0, None) if a else (0, 0) for a in allowed]
    p = np.zeros(n) if p0 is None else np.where(allowed, p0, 0.0)
    J, grad = criterion(objective, M0, Mi, p, g, scale)
    gap, it = np.inf, 0
    for it in range(1, max_iter + 1):
        res = linprog(grad, A_ub=L, b_ub=b, bounds=bounds, method="highs")
        if res.status != 0:
            break
        s = res.x
        gap = float(grad @ (p - s))
        if gap <= tol * abs(J):
            break
        d = s - p
        gam = _line_search(lambda t: criterion(objective, M0, Mi, p + t * d, g, scale)[0])
        p = p + gam * d
        J, grad = criterion(objective, M0, Mi, p, g, scale)
    return p, J, gap, it


def allocate(objective, M0, Mi, L, b, surface_of, harmonic_of, g=None, scale=None, tol=1e-4, max_rounds=8):
    """Relaxed then orthogonal allocation.  Returns a dict: ``p`` (orthogonal), ``J``,
    ``J_relaxed`` (the lower bound), ``gap``, ``iterations``, ``rounds``.

    Rounds: solve on the allowed (harmonic, surface) pairs; where a harmonic carries power on
    several surfaces, keep it on the one contributing the most (``-dJ/dp_i p_i``) and forbid the
    others there; harmonics without power stay open to every surface; until no harmonic is shared.
    """
    allowed = np.ones(len(harmonic_of), bool)
    p, J, gap, it = frank_wolfe(objective, M0, Mi, L, b, g, scale, tol=tol)
    J_r, its, rounds = J, it, 0
    for rounds in range(1, max_rounds + 1):
        _, grad = criterion(objective, M0, Mi, p, g, scale)
        contrib = -grad * p
        on = p > 1e-12 * max(p.max(), 1e-300)
        shared = False
        for k in np.unique(harmonic_of[on]):
            idx = np.flatnonzero((harmonic_of == k) & on)
            if idx.size > 1:
                shared = True
                best = idx[np.argmax(contrib[idx])]
                allowed[np.flatnonzero(harmonic_of == k)] = False
                allowed[best] = True
        if not shared:
            break
        p, J, gap, it = frank_wolfe(objective, M0, Mi, L, b, g, scale, p0=np.where(allowed, p, 0.0), allowed=allowed,
                                    tol=tol)
        its += it
    return {"p": p, "J": J, "J_relaxed": J_r, "gap": gap, "iterations": its, "rounds": rounds}
