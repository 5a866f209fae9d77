"""The filter-error estimation problem (maximum likelihood with process and measurement
noise): :class:`FilterProblem`; it is built by :func:`~.setup.fem_setup`, and the
method that runs it (start, relaxation until the fixed point, the ``--method fem`` runner) is
:mod:`.estimate`.

Model (Jategaonkar, *Flight Vehicle System Identification*, 2nd ed., chapter 5):

    xdot = f(x, u, theta) + F w,    z_k = g(x_k, u_k, theta) + v_k

``w`` white with unit intensity, ``F = diag(F11, F22, ...)`` estimated with the model
parameters (names :func:`noise_name`).  Only ``Q = F F'`` enters the filter, so the problem's
``theta`` holds the *variances* ``F_ii^2`` (bound below by 0): in ``F`` itself ``F = 0`` is a
degenerate stationary point (zero sensitivity, and a Gauss-Newton model that breaks down
near it), in ``F^2`` it is an ordinary bound.  Start values by name are ``F`` (standard
deviations), and :func:`~.estimate.estimate_filter_problem` reports ``F`` with its
delta-method errors.  A steady-state Kalman filter runs inside the estimator
(:mod:`.recursion`):
its gain ``K = P C' R^-1`` solves the continuous-discrete Riccati equation
(:mod:`.riccati`) with ``A = df/dx``, ``C = dg/dx`` at the reference point ``(x0, u_1)`` and
the current innovation covariance ``R``.  The cost is ``det R`` of the innovations
``nu_k = z_k - y~_k``.

Derivatives are exact: CasADi forward sensitivities of the filter recursion with respect to
``theta`` and ``vec(K)``, chained with ``dK/dtheta`` from the differentiated Riccati
equation (one Lyapunov solve per estimated quantity, ``A``, ``C`` differentiated by CasADi).
The book uses finite differences (``derivatives="forward"`` / ``"central"`` reproduce that
for comparison).

Relaxation and safeguards (as in the book: the initial ``R`` from an output-error run, ``R``
re-estimated and ``F`` compensated from iteration ``f_update_from`` on, steps projected onto
the linearised ``diag(K C) <= 1``) are the :class:`~ffad_opt.identify.core.protocol.EstimationProblem` hooks
``relax`` and ``step_constraint`` of a :class:`~.relaxation.Relaxation` object this class holds
(:attr:`FilterProblem.relaxation`; this class is its :class:`~.relaxation.FilterHost`), as the
several-record :class:`~.segments.SegmentedFilterProblem` does.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Mapping, Sequence

import numpy as np

from ffad_opt.errors import IdentificationError

from .recursion import FilterRecord
from .relaxation import Relaxation, RelaxationHooks
from ...core.model import OutputErrorModel
from ...core.oeproblem import names_error
from .discrete_riccati import NoDiscreteGainError, discrete_gain, discrete_gain_derivatives
from .riccati import gain_derivatives, steady_state_gain

__all__ = ["NOISE_KIND", "DERIVATIVES", "RICCATI_FORMS", "noise_name", "all_noise_names", "FilterGain",
           "FilterProblem"]

NOISE_KIND = "noise"
DERIVATIVES = ("exact", "forward", "central")
#: the steady-state gain: ``"continuous-discrete"`` (the book's first-order equation,
#: :mod:`.riccati`) or ``"discrete"`` (the exactly sampled filter, :mod:`.discrete_riccati`)
RICCATI_FORMS = ("continuous-discrete", "discrete")


def noise_name(i: int) -> str:
    """Name of the process-noise parameter of state ``i`` (0-based): ``F11``, ``F22``, ...
    (``F10_10`` from the tenth state on)."""
    k = int(i) + 1
    return f"F{k}{k}" if k < 10 else f"F{k}_{k}"


def all_noise_names(model: OutputErrorModel) -> tuple[str, ...]:
    return tuple(noise_name(i) for i in range(model.nx))


@dataclass(frozen=True)
class FilterGain:
    """Steady-state gain at one ``theta`` and ``R``: ``K``, Riccati ``P``, the linearisation
    ``A``, ``C``, the gain derivatives ``D[j] = dK/dtheta_j`` and ``diag(K C)`` with its
    gradient ``gradKC`` (``nx x n_theta``)."""

    K: np.ndarray
    P: np.ndarray
    A: np.ndarray
    C: np.ndarray
    D: np.ndarray | None
    KC: np.ndarray
    gradKC: np.ndarray | None


@dataclass(frozen=True)
class FilterProblem(RelaxationHooks):
    """A filter-error estimation problem (implements :class:`~ffad_opt.identify.core.protocol.EstimationProblem`
    with the ``relax`` / ``step_constraint`` hooks of its :attr:`relaxation`).
    Holds the current filter ``R`` (the relaxation state): :meth:`reset` before reusing it for
    another estimate."""

    model: OutputErrorModel
    record: FilterRecord
    lin: object
    dt: float
    U: np.ndarray
    Z: np.ndarray
    out_idx: np.ndarray
    outputs: tuple[str, ...]
    names: tuple[str, ...]
    kinds: tuple[str, ...]
    p_base: np.ndarray
    p_idx: np.ndarray
    Q_base: np.ndarray          # (nx,) process-noise variances F_ii^2 (fixed values; free ones overwritten)
    Q_idx: np.ndarray           # states whose F entry is estimated
    x0_base: np.ndarray
    x0_idx: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    f_update_from: int = 3
    constrain_kc: bool = True
    derivatives: str = "exact"
    fd_step: float = 1e-4
    #: parameter-consistent initial state (the FFAD equilibrium mode): ``x0eq(xg, u0, p) ->
    #: (x0, dx0/dxg, dx0/dp, residual)`` of :func:`~ffad_opt.identify.models.aeroelastic.family.build_ffad_simulator`, applied to the
    #: ``split`` initial state (the guess); None: the initial state is ``split``'s
    x0_equilibrium: object = None
    eq_tol: float = 1e-8
    #: the steady-state gain's equation (:data:`RICCATI_FORMS`)
    riccati: str = "continuous-discrete"
    #: the gains of several records with one measurement noise (``riccati = "discrete"``; set by
    #: :class:`~.segments.SegmentedFilterProblem`): an object with ``steady_gain(part, theta, r)``
    #: and ``derivatives(part, theta, r)``; None: this record's gain alone (``rv`` from ``R``)
    pool: object = field(default=None, compare=False, repr=False)
    _state: dict = field(default_factory=dict, compare=False, repr=False)   # the host's caches
    #: the R relaxation and the diag(K C) <= 1 safeguard of this problem (its own state)
    relaxation: Relaxation = field(init=False, compare=False, repr=False)
    #: estimation method (the engine's result names it)
    method: ClassVar[str] = "fem"

    def __post_init__(self):
        object.__setattr__(self, "relaxation", Relaxation(self))

    def reset(self, R: Sequence[float] | None = None) -> None:
        """Forget the relaxation state and the caches; ``R`` sets the filter covariance (else the
        next simulation takes it from an output-error run, ``K = 0``, at its ``theta``)."""
        self._state.clear()
        self.relaxation.reset(R)

    # the relaxation hooks R, current_R, relax, step_constraint: RelaxationHooks (composition)

    # --- protocol members ---------------------------------------------------------------
    @property
    def n_theta(self) -> int:
        return len(self.names)

    @property
    def weights(self) -> np.ndarray:
        return np.ones(len(self.outputs))

    @property
    def cost_weights(self):
        return None

    def split(self, theta):
        """``(p, q, x0)``: the model parameters, the process-noise variances ``F_ii^2`` and
        the initial state at ``theta``."""
        n_p, n_f = len(self.p_idx), len(self.Q_idx)
        p = self.p_base.copy()
        p[self.p_idx] = theta[:n_p]
        q = self.Q_base.copy()
        q[self.Q_idx] = theta[n_p:n_p + n_f]
        x0 = self.x0_base.copy()
        x0[self.x0_idx] = theta[n_p + n_f:]
        return p, q, x0

    @property
    def noise_slice(self) -> slice:
        """Where the process-noise variances are in ``theta``."""
        return slice(len(self.p_idx), len(self.p_idx) + len(self.Q_idx))

    def start_values(self, theta) -> dict[str, float]:
        """``theta`` as start values by name (``F`` entries as standard deviations), the
        inverse of :meth:`start_vector`."""
        v = np.array(theta, float)
        sl = self.noise_slice
        v[sl] = np.sqrt(np.maximum(v[sl], 0.0))
        return dict(zip(self.names, map(float, v)))

    def start_vector(self, start: Mapping[str, float] | None) -> np.ndarray:
        theta = np.concatenate([self.p_base[self.p_idx], self.Q_base[self.Q_idx], self.x0_base[self.x0_idx]])
        noise = set(all_noise_names(self.model))
        for k, v in dict(start or {}).items():
            if k in self.names:
                theta[self.names.index(k)] = float(v) ** 2 if k in noise else float(v)
            elif k not in self.model.params and k not in all_noise_names(self.model):
                raise names_error("name in start", k, self.names)
        bad = [nm for nm, v in zip(self.names, theta) if not np.isfinite(v)]
        if bad:
            raise IdentificationError(f"no start value for {bad} (give them in start, or model defaults)")
        return theta

    def model_params(self, theta) -> dict[str, float]:
        return dict(zip(self.model.params, map(float, self.split(theta)[0])))

    def initial_state(self, theta) -> dict[str, float]:
        p, _, xg = self.split(np.asarray(theta, float))
        return dict(zip(self.model.states, map(float, self.x0_used(p, xg)[0])))

    def x0_used(self, p, xg):
        """``(x0, dx0/dxg, dx0/dp)``: the initial state the filter starts from for the model
        parameters ``p`` and the ``split`` initial state ``xg`` (with an equilibrium initial
        state its Jacobians, else ``xg`` and None; a failed equilibrium gives NaN)."""
        if self.x0_equilibrium is None:
            return xg, None, None
        x0, jx, jp, res = self.x0_equilibrium(np.asarray(xg, float), np.asarray(self.U[0], float),
                                              np.asarray(p, float))
        if not float(res) <= self.eq_tol:
            return np.full(self.model.nx, np.nan), None, None
        return np.asarray(x0).ravel(), np.asarray(jx), np.asarray(jp)

    # --- gain --------------------------------------------------------------------------
    def _lin(self, p, x0):
        """``A, C`` at the reference point and their derivatives along the columns of the
        model parameters and the estimated initial states (with an equilibrium initial state
        the reference point moves with both: chain rule through ``dx0/dp``, ``dx0/dxg``)."""
        x0e, jx, jp = self.x0_used(p, x0)
        if not np.all(np.isfinite(x0e)):
            raise IdentificationError("no equilibrium initial state at these parameter values")
        A, C, dA, dC = (np.asarray(v) for v in self.lin(x0e, self.U[0], p))
        if jx is not None:   # lin differentiates along p[p_idx], then every state
            n_p = len(self.p_idx)
            dAp, dAx, dCp, dCx = dA[:, :n_p], dA[:, n_p:], dC[:, :n_p], dC[:, n_p:]
            J = np.concatenate([jp[:, self.p_idx], jx[:, self.x0_idx]], axis=1)  # dx0/d(columns)
            dA = np.concatenate([dAp, np.zeros((dA.shape[0], len(self.x0_idx)))], axis=1) + dAx @ J
            dC = np.concatenate([dCp, np.zeros((dC.shape[0], len(self.x0_idx)))], axis=1) + dCx @ J
        return A, C, dA, dC

    def linearisation(self, theta):
        """``(A, C, dA, dC, q)`` at ``theta``: :meth:`_lin` at its model parameters and initial
        state, and the process-noise variances ``q``."""
        p, q, x0 = self.split(np.asarray(theta, float))
        return self._lin(p, x0) + (q,)

    def _steady_gain(self, theta, r):
        """``(A, C, dA, dC, SteadyGain, diag(K C))`` at ``theta`` for the variances ``r``; the
        last few are kept (the relaxation, the restoration and the line search ask for the
        gain at the same ``theta`` and ``R`` several times)."""
        key = (theta.tobytes(), r.tobytes())
        cache = self._state.setdefault("gains", {})
        got = cache.get(key)
        if got is None and self.pool is not None:
            return self.pool.steady_gain(self, theta, r)
        if got is None:
            p, q, x0 = self.split(theta)
            A, C, dA, dC = self._lin(p, x0)
            if self.riccati == "discrete":
                g = discrete_gain(A, C, np.diag(q), r, self.dt)
            else:
                g = steady_state_gain(A, C, np.diag(q), np.diag(r), self.dt)
            got = (A, C, dA, dC, g, np.einsum("ij,ji->i", g.K, C))
            if len(cache) >= 8:
                cache.clear()
            cache[key] = got
        return got

    def gain(self, theta, R: Sequence[float] | None = None, derivatives: bool = True) -> FilterGain:
        """The filter gain at ``theta`` for the innovation variances ``R`` (default: the
        current relaxation ``R``), with its exact derivatives (``derivatives``)."""
        theta = np.asarray(theta, float)
        r = self.current_R() if R is None else np.asarray(R, float).ravel()
        A, C, dA, dC, g, KC = self._steady_gain(theta, r)
        if not derivatives:
            return FilterGain(g.K, g.P, A, C, None, KC, None)
        dA_all, dC_all, dQ = self.derivative_inputs(dA, dC)
        if self.pool is not None:
            D = self.pool.derivatives(self, theta, r)
        elif self.riccati == "discrete":
            D = discrete_gain_derivatives(g, C, dA_all, dC_all, dQ, self.dt)
        else:
            D = gain_derivatives(g, C, np.diag(r), self.dt, dA_all, dC_all, dQ)
        gradKC = (np.einsum("mij,ji->im", D, C) + np.einsum("ij,mji->im", g.K, dC_all))
        return FilterGain(g.K, g.P, A, C, D, KC, gradKC)

    def derivative_inputs(self, dA, dC):
        """``(dA, dC, dQ)`` per column of ``theta`` (``(m, nx, nx)``, ``(m, ny, nx)``,
        ``(m, nx, nx)``) from :meth:`_lin`'s ``vec`` columns and the process-noise entries."""
        nx, ny = self.model.nx, len(self.outputs)
        n_p, n_f, m = len(self.p_idx), len(self.Q_idx), self.n_theta
        dA_all = np.zeros((m, nx, nx))
        dC_all = np.zeros((m, ny, nx))
        dQ = np.zeros((m, nx, nx))
        cols = np.r_[np.arange(n_p), n_p + n_f + np.arange(len(self.x0_idx))].astype(int)
        dA_all[cols] = dA.T.reshape(len(cols), nx, nx).transpose(0, 2, 1)
        dC_all[cols] = dC.T.reshape(len(cols), nx, ny).transpose(0, 2, 1)
        for j, i in enumerate(self.Q_idx):
            dQ[n_p + j, i, i] = 1.0
        return dA_all, dC_all, dQ

    # --- simulation --------------------------------------------------------------------
    def ensure_R(self, theta) -> None:
        """Set the initial filter ``R`` (when none is set) from an output-error run (``K = 0``)
        at ``theta``."""
        if self.relaxation.R is None:
            p, _, x0 = self.split(theta)
            x0 = self.x0_used(p, x0)[0]
            with np.errstate(all="ignore"):
                E = self.Z - self.record.simulate(x0, self.U, self.Z, p, np.zeros((self.model.nx, len(self.outputs))))
                r = np.einsum("ki,ki->i", E, E) / len(E)
            if not (np.all(np.isfinite(r)) and np.all(r > 0)):
                raise IdentificationError("the output-error simulation (K = 0) that sets the initial filter R "
                                          "is not finite at the start values; give R or other start values")
            self.relaxation.set_R(r)

    def _key(self, theta):
        key = (np.asarray(theta, float).tobytes(), self.current_R().tobytes())
        if self.pool is not None and self.pool.theta is not None:   # the other segments move the gain too
            key += (self.pool.theta.tobytes(),)
        return key

    def simulate(self, theta) -> np.ndarray:
        """Predicted outputs ``y~_k`` (``Z - Y`` are the innovations) at ``theta``."""
        self.ensure_R(theta)
        cached = self._state.get("sens")
        if cached is not None and cached[0] == self._key(theta):
            return cached[1].copy()
        p, F, x0 = self.split(np.asarray(theta, float))
        x0 = self.x0_used(p, x0)[0]
        if not np.all(np.isfinite(x0)):
            return np.full(self.Z.shape, np.nan)
        try:
            g = self.gain(theta, derivatives=False)
        except NoDiscreteGainError:     # no sampled filter for this F and R: a failed run
            return np.full(self.Z.shape, np.nan)
        return self.record.simulate(x0, self.U, self.Z, p, g.K)

    def simulate_sens(self, theta) -> tuple[np.ndarray, np.ndarray]:
        """``Y`` and ``dY/dtheta`` (``(N, ny, n_theta)``) at ``theta`` for the current ``R``:
        exact (``derivatives="exact"``) or by finite differences of the filter run."""
        theta = np.asarray(theta, float)
        self.ensure_R(theta)
        key = self._key(theta)
        cached = self._state.get("sens")
        if cached is not None and cached[0] == key:
            return cached[1].copy(), cached[2].copy()
        if self.derivatives == "exact":
            p, _, x0 = self.split(theta)
            S0 = np.zeros((self.model.nx, self.n_theta))
            n0 = len(self.p_idx) + len(self.Q_idx)
            S0[self.x0_idx, n0 + np.arange(len(self.x0_idx))] = 1.0
            x0, jx, jp = self.x0_used(p, x0)
            if not np.all(np.isfinite(x0)):
                nan = np.full(self.Z.shape, np.nan)
                return nan, np.full(self.Z.shape + (self.n_theta,), np.nan)
            if jx is not None:   # x0 = x0eq(xg, p): dx0 = jx dxg + jp dp
                S0 = jx @ S0
                S0[:, :len(self.p_idx)] += jp[:, self.p_idx]
            try:
                g = self.gain(theta)
            except NoDiscreteGainError:  # no sampled filter for this F and R: a failed run
                return np.full(self.Z.shape, np.nan), np.full(self.Z.shape + (self.n_theta,), np.nan)
            with np.errstate(all="ignore"):
                Y, dY = self.record.sensitivities(x0, S0, self.U, self.Z, p, g.K, g.D)
        else:
            try:
                Y, dY, g = self._finite_differences(theta)
            except NoDiscreteGainError:
                return np.full(self.Z.shape, np.nan), np.full(self.Z.shape + (self.n_theta,), np.nan)
        self._state["sens"] = (key, Y, dY, g)
        return Y.copy(), dY.copy()

    def _finite_differences(self, theta):
        """``dY`` and ``d diag(KC)`` by forward or central differences (gain recomputed for
        every perturbed ``theta`` at the same ``R``; step ``fd_step * |theta_j|``, or
        ``fd_step`` at zero: the book's scheme with ``forward``)."""
        g0 = self.gain(theta, derivatives=False)
        Y = self.simulate(theta)
        m = self.n_theta
        dY = np.empty((len(Y), Y.shape[1], m))
        gradKC = np.empty((self.model.nx, m))
        D = np.empty((m,) + g0.K.shape)
        for j in range(m):
            # (a variance at 0: a step far below the variances' scale)
            h = self.fd_step * abs(theta[j]) or self.fd_step * (1e-8 if self.kinds[j] == NOISE_KIND else 1.0)
            tp = theta.copy()
            tp[j] += h
            gp, Yp = self.gain(tp, derivatives=False), self.simulate(tp)
            if self.derivatives == "central":
                tm = theta.copy()
                tm[j] -= h
                gm, Ym = self.gain(tm, derivatives=False), self.simulate(tm)
                dY[:, :, j] = (Yp - Ym) / (2 * h)
                gradKC[:, j] = (gp.KC - gm.KC) / (2 * h)
                D[j] = (gp.K - gm.K) / (2 * h)
            else:
                dY[:, :, j] = (Yp - Y) / h
                gradKC[:, j] = (gp.KC - g0.KC) / h
                D[j] = (gp.K - g0.K) / h
        return Y, dY, FilterGain(g0.K, g0.P, g0.A, g0.C, D, g0.KC, gradKC)

    def gain_sensitivities(self, theta, dK) -> np.ndarray:
        """``dY`` (``(N, ny, k)``) along gain directions ``dK`` (``(k, nx, ny)``), the model and
        the initial state held: the recursion's sensitivity to ``K`` alone (zero initial
        sensitivity, the directions in the columns without a direct model-parameter term)."""
        theta = np.asarray(theta, float)
        dK = np.asarray(dK, float)
        p, _, x0 = self.split(theta)
        x0 = self.x0_used(p, x0)[0]
        K = self.gain(theta, derivatives=False).K
        slots = np.arange(len(self.p_idx), self.n_theta)
        if not len(slots):
            raise IdentificationError("gain sensitivities need a column without a direct model-parameter term")
        out = np.empty((len(self.Z), len(self.outputs), len(dK)))
        S0 = np.zeros((self.model.nx, self.n_theta))
        for a in range(0, len(dK), len(slots)):
            chunk = dK[a:a + len(slots)]
            D = np.zeros((self.n_theta,) + K.shape)
            D[slots[:len(chunk)]] = chunk
            with np.errstate(all="ignore"):
                _, dY = self.record.sensitivities(x0, S0, self.U, self.Z, p, K, D)
            out[:, :, a:a + len(chunk)] = dY[:, :, slots[:len(chunk)]]
        return out

    def gain_at(self, theta) -> FilterGain:
        """The gain with its derivatives at ``theta`` (current ``R``), that of the sensitivity
        run there (cached; run if needed)."""
        cached = self._state.get("sens")
        if cached is not None and cached[0] == self._key(theta):
            return cached[3]
        self.simulate_sens(theta)
        return self._state["sens"][3]
