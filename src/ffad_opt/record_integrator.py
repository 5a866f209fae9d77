"""The nonlinear record integrator of :func:`ffad_opt.simulate.simulate`: fixed-step classical
RK4 with an internal step of at most ``max_step_s`` (an integer number of steps per log sample,
inputs linearly interpolated between samples), one expanded SX ``casadi.Function`` per sample
interval, integrated by its ``mapaccum`` over chunks of :data:`CHUNK_SAMPLES` intervals (time
and memory linear in the number of samples); :class:`GustModel` adds the vertical gust as an
extra input column, given at every internal step (``Simulator.run(..., fine=...)``: a
continuous random process is not band-limited to the log rate, so it is not interpolated
between log samples like the surface commands).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MAX_STEP_S", "CHUNK_SAMPLES", "GustModel", "Simulator"]

MAX_STEP_S = 0.002
"""Largest internal RK4 step (s)."""

CHUNK_SAMPLES = 2000
"""Sample intervals per ``mapaccum`` chunk."""


@dataclass(frozen=True)
class GustModel:
    """A model whose input has the vertical gust ``w_g`` (ft/s, up) as a sixth column, for
    :class:`Simulator` (``f``/``g`` of :func:`ffad_opt.eom.build_gust_functions`); ``base`` is
    the gust-free :class:`~ffad_opt.eom.Model`."""

    base: object
    f: object
    g: object

    @property
    def vehicle(self):
        return self.base.vehicle

    @classmethod
    def of(cls, model) -> "GustModel":
        import casadi as ca

        from ffad_opt.eom import build_gust_functions

        fw, gw = build_gust_functions(model.vehicle)
        nx, nu, npar = model.f.size1_in(0), model.f.size1_in(1), model.f.size1_in(2)
        x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu + 1), ca.SX.sym("p", npar)
        f = ca.Function("ffad_f_gust_input", [x, u, p], [fw(x, u[:nu], p, u[nu])], ["x", "u", "p"], ["xdot"])
        g = ca.Function("ffad_g_gust_input", [x, u, p], [gw(x, u[:nu], p, u[nu])], ["x", "u", "p"], ["y"])
        return cls(model, f.expand(), g.expand())


class Simulator:
    """The integration functions of one model at one sample rate (built once, reusable)."""

    def __init__(self, model, rate_hz: float, max_step_s: float = MAX_STEP_S):
        import casadi as ca

        self.model = model
        self.rate_hz = float(rate_hz)
        dt = 1.0 / self.rate_hz
        self.substeps = max(1, int(math.ceil(dt / max_step_s - 1e-9)))
        self.step_s = dt / self.substeps
        nx, nu = model.f.size1_in(0), model.f.size1_in(1)
        npar = model.f.size1_in(2)
        #: trailing input columns given on the internal-step grid (the gust: a continuous random
        #: process is not band-limited to the log rate, see :meth:`run`)
        self.fine_columns = 1 if _has_gust(model) else 0
        nf, n = self.fine_columns, self.substeps
        x = ca.SX.sym("x", nx)
        uk = ca.SX.sym("uk", nu)
        uk1 = ca.SX.sym("uk1", nu)
        wk = ca.SX.sym("wk", nf * (n + 1))     # fine columns at the n + 1 step nodes, node-major
        p = ca.SX.sym("p", npar)
        h = self.step_s
        xi = x

        def at(j2):   # inputs at fraction j2 / (2 n) of the interval
            u = uk + (uk1 - uk) * (j2 / (2 * n))
            if not nf:
                return u
            a, b = j2 // 2, (j2 + 1) // 2    # node(s): the fine columns linear between nodes
            w = 0.5 * (wk[a * nf:(a + 1) * nf] + wk[b * nf:(b + 1) * nf])
            return ca.vertcat(u[:nu - nf], w)

        for j in range(n):
            # first-order hold between the samples (fine columns: between the step nodes)
            ua, um, ub = at(2 * j), at(2 * j + 1), at(2 * j + 2)
            k1 = model.f(xi, ua, p)
            k2 = model.f(xi + 0.5 * h * k1, um, p)
            k3 = model.f(xi + 0.5 * h * k2, um, p)
            k4 = model.f(xi + h * k3, ub, p)
            xi = xi + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if hasattr(ca, "cse"):  # common subexpressions of the inlined stages (parameter-only terms)
            xi = ca.cse(xi)
        self.step = ca.Function("ffad_sample_step", [x, uk, uk1, wk, p], [xi], ["x", "uk", "uk1", "wk", "p"],
                                ["x_next"])
        self._cache: dict[tuple, object] = {}

    def _function(self, kind: str, n: int):
        """``mapaccum`` of ``n`` steps (``kind="x"``) or ``g`` mapped over ``n`` samples (``"y"``),
        built once per length (the full chunk, plus a few remainders)."""
        key = (kind, n)
        if key not in self._cache:
            if len(self._cache) > 8:
                self._cache = {k: v for k, v in self._cache.items() if k[1] == CHUNK_SAMPLES}
            self._cache[key] = self.step.mapaccum("ffad_sim", n) if kind == "x" else self.model.g.map(n)
        return self._cache[key]

    def run(self, x0, U, p, progress=None, fine=None) -> tuple[np.ndarray, np.ndarray]:
        """States (N, nx) and outputs (N, ny) for inputs ``U`` (N, nu) from ``x0``.

        ``fine`` ((N - 1) * substeps + 1, :attr:`fine_columns`): the trailing input columns
        (the gust of a :class:`GustModel`) at every internal RK4 step node, linear between the
        nodes; its every ``substeps``-th row must be those columns of ``U`` (the outputs are
        ``g`` at the samples).  Without it those columns too are linear between the samples.
        The record is integrated in chunks of :data:`CHUNK_SAMPLES` sample intervals (one
        ``mapaccum`` call each, the last state carried over): building one ``mapaccum`` over a
        whole long record costs time and memory faster than linear in its length (measured:
        4.4 GB for 400 000 samples), chunks keep both linear.  ``progress(done, total)`` is
        called after each chunk when given.
        """
        U = np.asarray(U, dtype=float)
        n = U.shape[0]
        nf, m = self.fine_columns, self.substeps
        if nf:
            if fine is None:    # linear between the samples, like the other inputs
                s = np.arange(m + 1) / m
                Uf = U[:, U.shape[1] - nf:]
                fine = np.empty(((n - 1) * m + 1, nf))
                fine[:-1] = (Uf[:-1, None, :] * (1 - s[None, :-1, None])
                             + Uf[1:, None, :] * s[None, :-1, None]).reshape(-1, nf)
                fine[-1] = Uf[-1]
            fine = np.asarray(fine, dtype=float).reshape(-1, nf)
            if fine.shape[0] != (n - 1) * m + 1:
                raise ValueError(f"fine inputs: {fine.shape[0]} rows for {n} samples of {m} steps")
            if not np.array_equal(fine[::m], U[:, U.shape[1] - nf:]):
                raise ValueError("fine inputs differ from the sampled ones at the samples")
        x0 = np.asarray(x0, dtype=float).ravel()
        p = np.asarray(p, dtype=float).ravel()
        X = np.empty((n, x0.size))
        Y = np.empty((n, self.model.g.size1_out(0)))
        X[0] = x0
        xk = x0
        for a in range(0, n - 1, CHUNK_SAMPLES):
            b = min(a + CHUNK_SAMPLES, n - 1)        # steps a -> a+1, ..., b-1 -> b
            sim = self._function("x", b - a)
            if nf:   # interval k: nodes k m .. (k + 1) m
                idx = np.arange(a, b)[:, None] * m + np.arange(m + 1)[None, :]
                W = fine[idx].reshape(b - a, -1).T
            else:
                W = np.zeros((0, b - a))
            Xc = np.asarray(sim(xk, U[a:b].T, U[a + 1:b + 1].T, W, p))
            X[a + 1:b + 1] = Xc.T
            xk = Xc[:, -1]
            if progress is not None:
                progress(b, n - 1)
        for a in range(0, n, CHUNK_SAMPLES):
            b = min(a + CHUNK_SAMPLES, n)
            gmap = self._function("y", b - a)
            Y[a:b] = np.asarray(gmap(X[a:b].T, U[a:b].T, p)).T
        return X, Y


def _has_gust(model) -> bool:
    """A :class:`GustModel`, bare or wrapped by timing elements (``.base``)."""
    while model is not None:
        if isinstance(model, GustModel):
            return True
        model = getattr(model, "base", None)
    return False
