"""The relaxation and the ``diag(K C) <= 1`` safeguard of the filter-error method: the object
:class:`Relaxation`, which each filter-error problem holds (composition; the one-record
:class:`~.problem.FilterProblem` and the several-record :class:`~.segments.SegmentedFilterProblem`),
and the explicit interface it needs from that problem, the protocol :class:`FilterHost`.

It implements the :class:`~ffad_opt.identify.core.protocol.EstimationProblem` hooks ``relax``
and ``step_constraint`` (Jategaonkar, *Flight Vehicle System Identification*, 2nd ed.,
chapter 5), which the host forwards:

* **R relaxation**: the filter ``R`` is held for the first ``f_update_from`` re-estimations,
  then adopted after every step (every other update Aitken-extrapolated), the free ``F``
  entries rescaled to keep the gain about the same (``F_j <- F_j sum_i c_ij^2/r_i
  sqrt(r_i'/r_i) / sum_i c_ij^2/r_i``, the change halved up to twice when it raises
  ``det R``; when that gives no filter for the new ``R``, again with a state no output
  measures weighted by the first power of ``A`` that brings it to the outputs,
  :func:`compensation_weights`); a mismatch ``R`` vs ``cov(nu)`` growing three times in a row
  freezes ``R``.
* **diag(K C) <= 1**: steps projected onto the linearised constraint
  (:func:`constraint_projection`, the book's eq. 5.39), rows left above 1 restored by damped
  Newton steps (:meth:`Relaxation.restore`), start values with ``F`` reduced until the
  gain satisfies it (:meth:`Relaxation.feasible_start`).

The relaxation state (the filter ``R`` and its bookkeeping) is the :class:`Relaxation`'s own;
the host reads ``R`` through it (:meth:`Relaxation.current_R`) and keeps only its caches.
"""
from __future__ import annotations

import math
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from ffad_opt.errors import IdentificationError, InputError

from ...core.statistics import normal_equations, scaled

__all__ = ["FilterHost", "Relaxation", "RelaxationHooks", "compensation_weights", "constraint_projection"]


def constraint_projection(M, Gc, s) -> np.ndarray:
    """``-M^-1 Gc' (Gc M^-1 Gc')^-1 s``: the smallest change (in the metric ``M``) that
    moves the linearised rows ``Gc`` by ``-s`` (Jategaonkar eq. 5.39)."""
    Ms, sc = scaled(M)
    G = Gc / sc[None, :]
    X = np.linalg.lstsq(Ms, G.T, rcond=1e-13)[0]
    lam = np.linalg.lstsq(G @ X, s, rcond=1e-13)[0]
    return -(X @ lam) / sc


def compensation_weights(A, C) -> np.ndarray:
    """``(ny, nx)`` weights of the ``F`` compensation: how much output ``i`` sees state ``j``.
    ``c_ij^2`` (the book's) for every state some output measures directly; for a state no
    output measures (a column of ``C`` all zero, e.g. the gust state when every output is a
    sensor-filter state) ``(C A^k)_ij^2`` with the smallest ``k`` that makes its column
    nonzero: the leading term ``(C A^k)_ij s^k / k!`` of output ``i``'s response a time ``s``
    after a disturbance of state ``j``, so the outputs are weighted by what reaches them first,
    as ``c_ij^2`` does for a measured state (``k = 0``).  Behind first-order sensor filters
    ``k = 1`` and ``(C A)_ij = 2 pi f_c c_ij`` (``c_ij`` the unfiltered model's), so one
    cut-off on every channel gives exactly the book's factor of the model without filters.
    With the book's weights the factor of such a state is 1 (no output weighs it), ``F`` is
    not rescaled when ``R`` is adopted, and with the sampled gain a much smaller ``R`` then has
    no filter at all ("F too large for this R"), so ``R`` was never adopted
    (docs/identification.md, "The sampled gain with sensor filters"); :meth:`Relaxation.relax`
    uses these weights when the book's give no filter.  A state no power of ``A`` brings to an
    output keeps weight 0 (factor 1)."""
    A = np.asarray(A, float)
    C = np.asarray(C, float)
    M = C
    W = M * M
    missing = ~np.any(M != 0, axis=0)
    for _ in range(len(A) - 1):
        if not missing.any():
            break
        M = M @ A
        reach = missing & np.any(M != 0, axis=0)
        W[:, reach] = M[:, reach] * M[:, reach]
        missing &= ~reach
    return W


@runtime_checkable
class FilterHost(Protocol):
    """What :class:`Relaxation` uses of its filter-error problem, and nothing else (a test
    checks both hosts against it).  Arrays over the parameter vector ``theta``: ``lower``,
    ``upper``; ``noise_slice`` the free process-noise variances ``F_ii^2`` in ``theta``,
    ``Q_idx`` their states; ``Z`` the measured outputs (samples x ``outputs``)."""

    outputs: tuple[str, ...]
    Z: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    Q_idx: np.ndarray
    f_update_from: int
    constrain_kc: bool

    @property
    def noise_slice(self) -> slice: ...

    def gain(self, theta, R: Sequence[float] | None = None, derivatives: bool = True):
        """The filter gain (``C``, ``KC``, ``gradKC``; several segments: their rows stacked)."""

    def gain_at(self, theta):
        """The gain with derivatives of the sensitivity run at ``theta``."""

    def simulate(self, theta) -> np.ndarray:
        """The filter's predicted outputs at ``theta``."""

    def simulate_sens(self, theta) -> tuple[np.ndarray, np.ndarray]:
        """Outputs and output sensitivities at ``theta``."""

    def ensure_R(self, theta) -> None:
        """Set the initial ``R`` (:meth:`Relaxation.set_R`) from an output-error run when none is set."""


#: the members of :class:`FilterHost` (the test of the contract compares against them)
HOST_MEMBERS = ("outputs", "Z", "lower", "upper", "Q_idx", "f_update_from", "constrain_kc", "noise_slice",
                "gain", "gain_at", "simulate", "simulate_sens", "ensure_R")


class Relaxation:
    """The filter ``R`` (relaxation state), the ``relax`` / ``step_constraint`` hooks and the
    ``diag(K C) <= 1`` restoration of the filter-error problem ``host`` (a :class:`FilterHost`)."""

    def __init__(self, host: FilterHost):
        self.host = host
        self._state: dict = {}

    def set_R(self, r) -> None:
        """Set the filter ``R`` without touching the bookkeeping (the host's initial ``R``)."""
        self._state["R"] = r

    # --- the filter R -------------------------------------------------------------------
    @property
    def R(self) -> np.ndarray | None:
        """Diagonal of the innovation covariance the filter gain uses now (None before the
        first simulation)."""
        r = self._state.get("R")
        return None if r is None else r.copy()

    def current_R(self) -> np.ndarray:
        """The filter ``R`` now (the array itself, not a copy); raises
        :class:`~ffad_opt.errors.IdentificationError` before the first simulation."""
        r = self._state.get("R")
        if r is None:
            raise IdentificationError("filter R not set: simulate first (or reset(R=...))")
        return r

    def reset(self, R: Sequence[float] | None = None) -> None:
        """Forget the relaxation state; ``R`` sets the filter covariance (else the next
        simulation takes it from an output-error run, ``K = 0``, at its ``theta``)."""
        self._state.clear()
        if R is not None:
            r = np.array(R, float).ravel()
            if r.shape != (len(self.host.outputs),) or not np.all(r > 0):
                raise InputError(f"R must be {len(self.host.outputs)} positive variances, got {r}")
            self._state["R"] = r

    @property
    def relax_calls(self) -> int:
        """How many times :meth:`relax` has been called since the last :meth:`reset`."""
        return int(self._state.get("n_relax", 0))

    @property
    def frozen(self) -> int | None:
        """The relaxation call at which the divergence guard froze ``R`` (None: not frozen)."""
        return self._state.get("frozen")

    def information(self, theta) -> np.ndarray:
        """The information matrix ``sum S' R^-1 S`` of the innovations at ``theta`` for the
        current ``R`` (the metric of the ``diag(K C)`` projection and restoration)."""
        _, dY = self.host.simulate_sens(theta)
        M, _ = normal_equations(dY, np.zeros(dY.shape[:2]), 1.0 / self.current_R())
        return M

    # --- hooks -------------------------------------------------------------------------
    def relax(self, theta, r) -> np.ndarray | None:
        """After a re-estimation ``r`` of the innovation variances: keep the filter ``R``
        for the first ``f_update_from`` calls (the start and the first ``f_update_from - 1``
        steps), then adopt ``r`` and rescale the free ``F`` entries to compensate.  When the
        rescaled ``F`` raises ``det R``, the change is halved (up to twice) and the ``F`` with
        the lowest ``det R`` is kept; ``R`` is adopted in any case (so the iteration reaches
        the fixed point ``R = cov(nu)``; refusing it, as the book does, stalls ``R`` wherever
        one compensation happened to raise the cost).  Then, with ``constrain_kc``, ``theta``
        is moved back onto ``diag(K C) <= 1`` where the last step (its linearisation) or the
        new ``R`` left it above (:meth:`restore`).

        Divergence guard: when the mismatch ``max |ln(r / R)|`` has grown three times in a
        row (and exceeds 1e-3), the relaxation is diverging (the data do not fit the
        process-noise model, e.g. a gust much slower than the record) and ``R`` is frozen
        (:attr:`frozen`; the estimate then converges for that ``R`` and says so)."""
        st = self._state
        st["n_relax"] = st.get("n_relax", 0) + 1
        theta = np.asarray(theta, float)
        r = np.asarray(r, float).ravel()
        M = self.information(theta)  # metric of the restoration (sensitivities cached at theta)
        out = theta
        ok = bool(np.all(np.isfinite(r)) and np.all(r > 0))
        if ok and st["n_relax"] > self.host.f_update_from and not st.get("frozen"):
            hist = st.setdefault("mismatch", [])
            hist.append(float(np.max(np.abs(np.log(r / self.current_R())))))
            if len(hist) >= 4 and hist[-1] > 1e-3 and all(a < b for a, b in zip(hist[-4:], hist[-3:])):
                st["frozen"] = st["n_relax"]
            else:
                out = self._compensated(theta, r)
        if self.host.constrain_kc:
            out = self.restore(out, M)
        return None if out is theta else out

    def _accelerated(self, r) -> np.ndarray:
        """The relaxation target: ``r`` itself, or on every other update the Aitken
        extrapolation of the relaxation ``log R <- log r``: it converges linearly (by about
        x0.67 per iteration on the HFB-320), so ``log R + delta / (1 - c)`` with ``c`` the
        ratio of two successive changes ``delta`` (accepted for ``0 < c < 0.95``) jumps to
        its limit along the dominant mode."""
        st = self._state
        delta = np.log(r) - np.log(self.current_R())
        prev = st.get("delta")
        st["delta"] = delta
        if prev is None or st.get("extrapolated"):
            st["extrapolated"] = False
            return r
        c = float(delta @ prev) / max(float(prev @ prev), 1e-300)
        st["extrapolated"] = bool(0.0 < c < 0.95)
        return self.current_R() * np.exp(delta / (1.0 - c)) if st["extrapolated"] else r

    def compensate(self, theta, r) -> np.ndarray:
        """Adopt the innovation variances ``r`` as the filter ``R`` with the free ``F`` entries
        rescaled for them (the relaxation's step, outside the engine's schedule); ``theta``
        with the new ``F``, or ``theta`` itself with ``R`` kept when the new ``R`` gives no
        finite filter run."""
        return self._compensated(np.asarray(theta, float), np.asarray(r, float).ravel())

    def _compensated(self, theta, r) -> np.ndarray:
        """Adopt ``r`` (or its extrapolation) as the filter ``R`` and return ``theta`` with the
        free ``F`` entries rescaled for it (see :meth:`relax`): by the book's weights
        ``c_ij^2``, and when none of their trials gives a finite filter run (no sampled filter
        for the new ``R``: "F too large for this R") by :func:`compensation_weights`, which
        also weigh the states no output measures (the gust behind sensor-filter states, whose
        book factor is 1); ``R`` is kept only when neither gives one."""
        st = self._state
        r_old = self.current_R()
        r = self._accelerated(r)
        g = self.host.gain_at(theta)
        C = g.C
        W = C * C                                          # (ny, nx): c_ij^2
        best = self._trials(theta, r, r_old, W)
        if not math.isfinite(best[1]):
            W2 = compensation_weights(g.A, C)
            if not np.array_equal(W2, W):
                best = self._trials(theta, r, r_old, W2)
        if not math.isfinite(best[1]):
            st["R"] = r_old  # the new R gives no finite filter run: keep the old one
            return theta
        return best[2]

    def _trials(self, theta, r, r_old, W):
        """``(infeasible, cost, theta)`` of the best of up to three trials: the free ``F``
        entries rescaled by the factor of the weights ``W`` (``(ny, nx)``, divided by
        ``r_old`` here), the change halved while it raises ``det R`` or leaves
        ``diag(K C) > 1``; ``R`` set to ``r``."""
        w = W / r_old[:, None]                             # c_ij^2 / r_i
        den = w.sum(axis=0)
        num = (w * np.sqrt(r / r_old)[:, None]).sum(axis=0)
        factor = np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0)
        n_f = len(self.host.Q_idx)
        sl = self.host.noise_slice
        F_old = theta[sl].copy()                           # variances F_ii^2
        F_new = F_old * factor[self.host.Q_idx] ** 2
        cost_before = float(np.sum(np.log(r)))
        self._state["R"] = r.copy()
        best = None  # (infeasible, cost, theta): feasible diag(K C) <= 1 first, then det R
        for _ in range(3 if n_f else 1):
            trial = theta.copy()
            trial[sl] = np.clip(F_new, self.host.lower[sl], self.host.upper[sl])
            try:
                # outputs only (the engine runs the sensitivities at the chosen one)
                with np.errstate(all="ignore"):
                    E = self.host.Z - self.host.simulate(trial)
                    rt = np.einsum("ki,ki->i", E, E) / len(E)
                cost = float(np.sum(np.log(rt))) if np.all(np.isfinite(rt)) and np.all(rt > 0) else math.inf
                over = self.host.constrain_kc and bool(np.any(self.host.gain(trial, derivatives=False).KC > 1.0 + 1e-6))
            except IdentificationError:  # no stabilizing gain for this F, R
                cost, over = math.inf, True
            if best is None or (over, cost) < best[:2]:
                best = (over, cost, trial)
            if cost <= cost_before and not over:
                break
            F_new = 0.5 * (F_new + F_old)
        return best

    def restore(self, theta, M=None, tol: float = 1e-9, max_iter: int = 8) -> np.ndarray:
        """``theta`` moved onto ``diag(K C) <= 1 + tol`` by damped Newton steps on the violated
        rows (metric ``M``, default the information at ``theta``; a step is halved until the
        largest violation shrinks); ``theta`` itself when it already satisfies it."""
        theta = np.asarray(theta, float)
        out = theta
        if not np.any(self.host.gain(out, derivatives=False).KC > 1.0 + tol):
            return out
        g = self.host.gain(out)
        for _ in range(max_iter):
            viol = g.KC > 1.0 + tol
            if not viol.any():
                break
            if M is None:
                M = self.information(theta)
            worst = float(np.max(g.KC - 1.0))
            d = constraint_projection(M, g.gradKC[viol], g.KC[viol] - 1.0)
            for _ in range(6):
                trial = np.clip(out + d, self.host.lower, self.host.upper)
                try:
                    gt = self.host.gain(trial)
                except IdentificationError:
                    gt = None
                if gt is not None and float(np.max(gt.KC - 1.0)) < worst:
                    break
                d = 0.5 * d
            else:
                break
            out, g = trial, gt
        return out

    def feasible_start(self, theta) -> np.ndarray:
        """``theta`` with its free ``F`` entries halved until ``diag(K C) <= 1`` at the
        current (initial) ``R``: a gain above 1 makes the correction overshoot, and the filter
        run can diverge before any step (a smaller ``F`` gives a smaller gain)."""
        theta = np.asarray(theta, float).copy()
        self.host.ensure_R(theta)
        if not self.host.constrain_kc or not len(self.host.Q_idx):
            return theta
        sl = self.host.noise_slice
        for _ in range(30):
            try:
                if not np.any(self.host.gain(theta, derivatives=False).KC > 1.0):
                    break
            except IdentificationError:
                pass
            theta[sl] *= 0.25   # F halved
        return theta

    def step_constraint(self, theta, d) -> np.ndarray:
        """Project the step ``d`` so that the linearised ``diag(K C) + gradKC d <= 1``
        (Jategaonkar eq. 5.39 over the rows it would violate).  A row already above 1 is only
        kept from rising (its restoration is :meth:`restore`'s job), so the projected step
        stays a descent direction of the cost."""
        if not self.host.constrain_kc:
            return d
        g = self.host.gain_at(theta)
        s = np.minimum(g.KC, 1.0) + g.gradKC @ d - 1.0
        viol = s > 0
        if not np.any(viol):
            return d
        return d + constraint_projection(self.information(theta), g.gradKC[viol], s[viol])


class RelaxationHooks:
    """The engine's hooks of a filter-error problem that holds its :class:`Relaxation` as
    ``self.relaxation`` (composition; the host's only requirement here): ``R``, ``current_R``,
    ``relax`` and ``step_constraint`` forward to it.  Shared by the one-record and the segmented
    problem."""

    @property
    def R(self) -> np.ndarray | None:
        """Diagonal of the innovation covariance the filter gain uses now (None before the first
        simulation)."""
        return self.relaxation.R

    def current_R(self) -> np.ndarray:
        """The filter ``R`` now (:meth:`.relaxation.Relaxation.current_R`)."""
        return self.relaxation.current_R()

    def relax(self, theta, r) -> np.ndarray | None:
        """The engine's ``relax`` hook (:meth:`.relaxation.Relaxation.relax`)."""
        return self.relaxation.relax(theta, r)

    def step_constraint(self, theta, d) -> np.ndarray:
        """The engine's ``step_constraint`` hook (:meth:`.relaxation.Relaxation.step_constraint`)."""
        return self.relaxation.step_constraint(theta, d)
