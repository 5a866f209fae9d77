"""The multiple-shooting NLP of :mod:`.estimate`: the problem description
(:class:`ShootingSegment`, :class:`ShootingProblem`), its CasADi/IPOPT solver with
structure-exploiting exact derivatives (:func:`build_nlp`), the node start guess
(:func:`initial_nodes`) and the condensed output sensitivities
(:func:`condensed_sensitivities`).

Decision vector ``w = (theta, nodes)``: the estimated quantities, then per segment the states
at the starts of intervals 2, 3, ... (interval 1 starts at the segment's ``x0``: fixed
values or ``theta`` entries).  Every segment is padded to a multiple of ``k`` samples (last
input repeated, padding masked out of the cost), and all intervals of all segments are one
``map`` of one expanded SX interval function.

Interval ``j`` depends only on ``v_j = (s_j, theta)`` (its start state and the estimated
quantities, through the model parameters and the output biases), so every derivative IPOPT
needs is a sum of small dense per-interval blocks: the Jacobian of the continuity constraints
(``dx_end_j/dv_j`` and ``-I`` on the next node) and the Hessian of the Lagrangian
``sigma f + lam' g`` (``d2(sigma cost_j + lam_j' x_end_j)/dv_j^2``).  Each block type is one
mapped SX function; a constant sparse 0/1 matrix scatters (and sums) the blocks into the
sparse matrix.  CasADi's own derivatives of the whole mapped NLP are exact too but cost an
order of magnitude more to build and to evaluate (the estimated quantities couple all
intervals).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...core.model import OutputErrorModel
from ...core.sensitivity import rk4_step

__all__ = ["ShootingSegment", "ShootingProblem", "ShootingNLP", "sample_step", "build_nlp", "initial_nodes",
           "condensed_sensitivities"]


@dataclass(frozen=True)
class ShootingSegment:
    """One record segment: ``U (N, nu)``, ``Z (N, ny_used)``, the base initial state ``x0``
    and the estimated entries of it / of the output biases as indices into ``theta``
    (``-1``: fixed / no bias)."""

    name: str
    U: np.ndarray
    Z: np.ndarray
    x0: np.ndarray
    x0_theta: tuple[int, ...]
    bias_theta: tuple[int, ...]

    @property
    def n(self) -> int:
        return len(self.U)


@dataclass(frozen=True)
class ShootingProblem:
    """Model, fitted outputs, the parameter vector ``theta`` and the segments.

    ``theta[:len(p_idx)]`` are the free model parameters (``p[p_idx]``, the rest of ``p`` is
    ``p_base``); further entries are referenced by the segments (``x0_theta``,
    ``bias_theta``)."""

    model: OutputErrorModel
    dt: float
    out_idx: np.ndarray
    outputs: tuple[str, ...]
    weights: np.ndarray
    names: tuple[str, ...]
    kinds: tuple[str, ...]
    p_base: np.ndarray
    p_idx: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    segments: tuple[ShootingSegment, ...]
    #: RK4 steps per sample interval (inputs linearly interpolated), as the problem's simulator
    substeps: int = 1

    @property
    def n_theta(self) -> int:
        return len(self.names)

    @property
    def Z(self) -> np.ndarray:
        return np.vstack([s.Z for s in self.segments])


@dataclass(frozen=True)
class ShootingNLP:
    solver: ca.Function          # IPOPT: x0 = w, p = w_i / r_i
    outputs_fn: ca.Function      # w -> Y (ny_used x N_total), model outputs incl. biases
    jac_fn: ca.Function          # w -> (dvec(Y)/dw, dg/dw), sparse
    g_fn: ca.Function            # w -> continuity defects
    n_theta: int
    n_w: int
    n_c: int
    k: int
    node_slices: tuple           # per segment: (first entry in w, number of nodes, node samples)


@dataclass(frozen=True)
class _Layout:
    """Bookkeeping of the intervals (all segments, padded)."""

    m: int                       # number of intervals
    cols: tuple                  # per interval: w column of each entry of v_j (-1: fixed x0 entry)
    U: np.ndarray                # nu x (k+1) m   input blocks
    Z: np.ndarray                # ny x k m       measured outputs (padded)
    mask: np.ndarray             # 1 x k m        1 on samples, 0 on padding
    bsel: np.ndarray             # ny x nth m     bias = bsel_j theta
    keep: np.ndarray             # padded sample -> stacked record sample (-1 padding)
    cont: tuple                  # intervals with a successor node, in constraint order
    node_slices: tuple


def _layout(sp: ShootingProblem, k: int) -> _Layout:
    nx, ny, nth = sp.model.nx, len(sp.out_idx), sp.n_theta
    cols, U, Z, mask, bsel, keep, cont, slices = [], [], [], [], [], [], [], []
    col, m, n_done = nth, 0, 0
    for seg in sp.segments:
        n_int = -(-seg.n // k)
        pad = n_int * k - seg.n
        Up = np.vstack([seg.U, np.repeat(seg.U[-1:], pad + 1, axis=0)])
        U.extend(Up[j * k:j * k + k + 1].T for j in range(n_int))
        Z.append(np.vstack([seg.Z, np.zeros((pad, ny))]).T)
        mask.append(np.concatenate([np.ones(seg.n), np.zeros(pad)])[None, :])
        keep.append(np.concatenate([n_done + np.arange(seg.n), np.full(pad, -1)]))
        bs = np.zeros((ny, nth))
        for i, ti in enumerate(seg.bias_theta):
            if ti >= 0:
                bs[i, ti] = 1.0
        for j in range(n_int):
            s_cols = list(seg.x0_theta) if j == 0 else [col + nx * (j - 1) + i for i in range(nx)]
            cols.append(tuple(s_cols) + tuple(range(nth)))
            bsel.append(bs)
        cont.extend(range(m, m + n_int - 1))
        slices.append((col, n_int - 1, tuple(range(0, n_int * k, k))))
        col += nx * (n_int - 1)
        m += n_int
        n_done += seg.n
    return _Layout(m, tuple(cols), np.hstack(U), np.hstack(Z), np.hstack(mask), np.hstack(bsel),
                   np.concatenate(keep), tuple(cont), tuple(slices))


def sample_step(model: OutputErrorModel, dt: float, substeps: int = 1) -> ca.Function:
    """``(x, uk, uk1, p) -> x_next`` over one sample interval: ``substeps`` RK4 steps with the
    input interpolated linearly (one step: the book's convention), as
    :func:`~ffad_opt.identify.core.sensitivity.sample_functions` does (expanded SX)."""
    if substeps == 1:
        return rk4_step(model, dt)
    sub = rk4_step(model, dt / substeps)
    x, uk, uk1 = ca.SX.sym("x", model.nx), ca.SX.sym("uk", model.nu), ca.SX.sym("uk1", model.nu)
    p = ca.SX.sym("p", model.np)
    xa = x
    for i in range(substeps):
        xa = sub(xa, uk + (uk1 - uk) * (i / substeps), uk + (uk1 - uk) * ((i + 1) / substeps), p)
    return ca.Function("sample_step", [x, uk, uk1, p], [xa], ["x", "uk", "uk1", "p"], ["x_next"])


def _local_functions(sp: ShootingProblem, k: int):
    """Expanded SX functions of one interval in ``v = (s, theta)``:
    ``interval(s, th, U, Z, mask, bsel, wr) -> (x_end, cost, Y)``, ``jac_x(s, th, U, bsel)``
    ``= dx_end/dv``, ``jac_y(s, th, U, bsel) = dvec(Y)/dv`` and
    ``hess(s, th, sigma, lam, U, Z, mask, bsel, wr)`` the Hessian of ``sigma cost + lam' x_end``."""
    model, nx, ny, nth = sp.model, sp.model.nx, len(sp.out_idx), sp.n_theta
    step = sample_step(model, sp.dt, sp.substeps)
    s, th = ca.SX.sym("s", nx), ca.SX.sym("th", nth)
    U, Z, mask = ca.SX.sym("U", model.nu, k + 1), ca.SX.sym("Z", ny, k), ca.SX.sym("mask", 1, k)
    bsel, wr = ca.SX.sym("bsel", ny, nth), ca.SX.sym("wr", ny)
    sigma, lam = ca.SX.sym("sigma"), ca.SX.sym("lam", nx)
    pmap = {int(i): j for j, i in enumerate(sp.p_idx)}
    p = ca.vertcat(*[th[pmap[i]] if i in pmap else float(np.nan_to_num(sp.p_base[i])) for i in range(model.np)])
    bias = ca.mtimes(bsel, th)
    out = list(int(i) for i in sp.out_idx)
    x, ys, cost = s, [], 0
    for j in range(k):
        y = model.g(x, U[:, j], p)[out] + bias
        e = Z[:, j] - y
        cost += 0.5 * mask[j] * ca.dot(wr, e * e)
        ys.append(y)
        x = step(x, U[:, j], U[:, j + 1], p)
    Y = ca.horzcat(*ys)
    v = ca.vertcat(s, th)
    interval = ca.Function("ms_interval", [s, th, U, Z, mask, bsel, wr], [x, cost, Y])
    jac_x = ca.Function("ms_interval_jac_x", [s, th, U, bsel], [ca.densify(ca.jacobian(x, v))])
    jac_y = ca.Function("ms_interval_jac_y", [s, th, U, bsel], [ca.densify(ca.jacobian(ca.vec(Y), v))])
    H, _ = ca.hessian(sigma * cost + ca.dot(lam, x), v)
    hess = ca.Function("ms_interval_hessian", [s, th, sigma, lam, U, Z, mask, bsel, wr], [ca.densify(H)])
    return interval, jac_x, jac_y, hess


def _scatter(blocks, nr: int, nv: int, rows, cols, shape, triu: bool = False, const=()):
    """Sparse MX of ``shape`` from mapped dense blocks ``blocks`` (``nr x nv m``): block ``j``
    entry ``(a, b)`` goes to ``(rows[j][a], cols[j][b])`` (skipped where either is -1; only
    ``row <= col`` if ``triu``), duplicates summed; ``const``: constant ``(row, col, value)``
    entries added."""
    rows = np.asarray(rows, dtype=np.int64)            # (m, nr)
    cols = np.asarray(cols, dtype=np.int64)            # (m, nv)
    m = len(rows)
    Rb = np.broadcast_to(rows[:, :, None], (m, nr, nv))
    Cb = np.broadcast_to(cols[:, None, :], (m, nr, nv))
    # flat index of block j entry (a, b) in vec(blocks): column j nv + b, row a
    Fb = (np.arange(m)[:, None, None] * nv + np.arange(nv)[None, None, :]) * nr + np.arange(nr)[None, :, None]
    ok = (Rb >= 0) & (Cb >= 0)
    if triu:
        ok &= Rb <= Cb
    F = Fb[ok]
    R = np.concatenate([Rb[ok], np.asarray([r for r, _, _ in const], dtype=np.int64)])
    C = np.concatenate([Cb[ok], np.asarray([c for _, c, _ in const], dtype=np.int64)])
    key = C * shape[0] + R                       # compressed-column order: by column, then row
    uniq, nz = np.unique(key, return_inverse=True)
    pattern = ca.Sparsity.triplet(shape[0], shape[1], (uniq % shape[0]).tolist(), (uniq // shape[0]).tolist())
    n_blk = len(F)
    T = ca.DM(ca.Sparsity.triplet(len(uniq), nr * nv * m, nz[:n_blk].tolist(), F.tolist()), 1.0)
    vals = ca.mtimes(T, ca.vec(blocks))
    if const:
        c0 = np.zeros(len(uniq))
        np.add.at(c0, nz[n_blk:], [v for _, _, v in const])
        vals = vals + ca.DM(c0)
    return ca.MX(pattern, vals)


def build_nlp(sp: ShootingProblem, k: int, ipopt: dict) -> ShootingNLP:
    """The IPOPT solver of the multiple-shooting NLP with ``k`` samples per interval."""
    nx, ny, nth = sp.model.nx, len(sp.out_idx), sp.n_theta
    nv = nx + nth
    lay = _layout(sp, k)
    interval, jac_x, jac_y, hess = _local_functions(sp, k)
    theta = ca.MX.sym("theta", nth)
    nodes = [ca.MX.sym(f"nodes{i}", nx, nn) for i, (_, nn, _) in enumerate(lay.node_slices)]
    starts = []
    for seg, nd in zip(sp.segments, nodes):
        x0 = ca.vertcat(*[theta[ti] if ti >= 0 else float(seg.x0[i]) for i, ti in enumerate(seg.x0_theta)])
        starts.append(ca.horzcat(x0, nd))
    S = ca.horzcat(*starts)
    w = ca.vertcat(theta, *[ca.vec(nd) for nd in nodes])
    n_w = int(w.numel())
    wr = ca.MX.sym("wr", ny)
    U, Z, mask, bsel = ca.DM(lay.U), ca.DM(lay.Z), ca.DM(lay.mask), ca.DM(lay.bsel)
    x_end, costs, Yall = interval.map(lay.m)(S, theta, U, Z, mask, bsel, wr)
    cont = list(lay.cont)
    nxt = ca.horzcat(*[nd for nd in nodes if nd.shape[1]]) if cont else None
    g = ca.vec(x_end[:, cont] - nxt) if cont else ca.MX(0, 1)
    n_c = int(g.numel())
    kept = np.flatnonzero(lay.keep >= 0)
    Ymod = Yall[:, kept.tolist()]
    f = ca.sum2(costs)

    # d g / d w: dx_end_j/dv_j on the rows of interval j's constraint, -I on the next node
    row_of = {j: c for c, j in enumerate(cont)}
    g_rows = [[row_of[j] * nx + i for i in range(nx)] if j in row_of else [-1] * nx for j in range(lay.m)]
    minus_i = [(row_of[j] * nx + i, lay.cols[j + 1][i], -1.0) for j in cont for i in range(nx)]
    Jx = jac_x.map(lay.m)(S, theta, U, bsel)
    Jg = _scatter(Jx, nx, nv, g_rows, lay.cols, (n_c, n_w), const=minus_i) if cont else ca.MX(0, n_w)
    # d vec(Y) / d w (the record rows, padding dropped)
    pos = -np.ones(len(lay.keep), dtype=np.int64)
    pos[kept] = lay.keep[kept]
    y_rows = [[int(pos[j * k + a // ny]) * ny + a % ny if pos[j * k + a // ny] >= 0 else -1
               for a in range(ny * k)] for j in range(lay.m)]
    Jy = _scatter(jac_y.map(lay.m)(S, theta, U, bsel), ny * k, nv, y_rows, lay.cols, (ny * len(kept), n_w))
    # Hessian of the Lagrangian (upper triangle)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_c)
    Lam = ca.MX.zeros(nx, lay.m)
    if cont:
        Lam[:, cont] = ca.reshape(lam_g, nx, len(cont))
    Hb = hess.map(lay.m)(S, theta, lam_f, Lam, U, Z, mask, bsel, wr)
    Hw = _scatter(Hb, nv, nv, lay.cols, lay.cols, (n_w, n_w), triu=True)

    opts = {"ipopt": dict(ipopt), "print_time": False, "show_eval_warnings": False,
            "hess_lag": ca.Function("ms_hessian", [w, wr, lam_f, lam_g], [Hw],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
            "cache": {"nlp_jac_g": ca.Function("nlp_jac_g", [w, wr], [g, Jg], ["x", "p"], ["g", "jac_g_x"])}}
    solver = ca.nlpsol("ms", "ipopt", {"x": w, "p": wr, "f": f, "g": g}, opts)
    # wr enters Y and g only through the shared map call: evaluate those at wr = 1
    ones = ca.DM.ones(ny)

    def at_ones(name, outs):
        return ca.Function(name, [w], ca.Function(name + "_wr", [w, wr], outs).call([w, ones]))

    return ShootingNLP(solver, at_ones("ms_outputs", [Ymod]), at_ones("ms_jacobians", [Jy, Jg]),
                       at_ones("ms_defects", [g]), nth, n_w, n_c, k, lay.node_slices)


def initial_nodes(sp: ShootingProblem, nlp: ShootingNLP, theta: np.ndarray) -> np.ndarray:
    """Start ``w``: ``theta``, then the node guesses: measured states where a state is a
    fitted output, the others by integrating each interval (``theta``) from the previous
    node guess."""
    model, k = sp.model, nlp.k
    meas = {i: sp.outputs.index(s) for i, s in enumerate(model.states) if s in sp.outputs}
    advance = p = None
    if len(meas) < model.nx:
        p = sp.p_base.copy()
        p[sp.p_idx] = theta[:len(sp.p_idx)]
        p = np.nan_to_num(p)
        advance = sample_step(model, sp.dt, sp.substeps).mapaccum("ms_guess", k)
    parts = []
    for seg, (_, nn, starts) in zip(sp.segments, nlp.node_slices):
        x = seg.x0.copy()
        for i, ti in enumerate(seg.x0_theta):
            if ti >= 0:
                x[i] = theta[ti]
        nodes = np.zeros((nn, model.nx))
        for j in range(nn):
            a, b = starts[j], starts[j + 1]
            if advance is not None:
                X = np.array(advance(x, seg.U[a:b].T, seg.U[a + 1:b + 1].T, np.tile(p[:, None], (1, k))))
                x = X[:, -1].copy()
                if not np.all(np.isfinite(x)):
                    x = np.zeros(model.nx)
            for i, o in meas.items():
                bias = theta[seg.bias_theta[o]] if seg.bias_theta[o] >= 0 else 0.0
                x[i] = seg.Z[b, o] - bias
            nodes[j] = x
        parts.append(nodes.ravel())  # column-major vec of (nx, nn) = row-major (nn, nx)
    return np.concatenate([theta, *parts])


def condensed_sensitivities(nlp: ShootingNLP, w: np.ndarray, n_out: int, ny: int) -> np.ndarray:
    """``(N, ny, n_theta)`` output sensitivities along the continuity manifold:
    ``dY/dtheta + dY/dnodes dnodes/dtheta`` with ``dnodes/dtheta = -C_s^-1 C_theta`` (``C_s``
    block lower-bidiagonal, ``-I`` on the diagonal: a sparse forward substitution)."""
    import scipy.sparse as sps
    import scipy.sparse.linalg as spla

    Jy, Jc = (sps.csc_matrix(J.sparse()) for J in nlp.jac_fn(w))
    nth = nlp.n_theta
    S = Jy[:, :nth].toarray()
    if nlp.n_c:
        dn = -spla.spsolve(Jc[:, nth:].tocsc(), Jc[:, :nth].toarray())
        S = S + Jy[:, nth:] @ np.asarray(dn).reshape(nlp.n_c, nth)
    # rows of Jy: vec of (ny x N) column-major = sample-major, output-minor
    return np.ascontiguousarray(np.asarray(S).reshape(n_out, ny, nth))
