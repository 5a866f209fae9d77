"""The filter-error method over several records / time segments: :class:`SegmentedFilterProblem`.

Built from the output-error problem of the data (:class:`~ffad_opt.identify.core.segments.SegmentedProblem`) by
:func:`segmented_filter_problem`.  Every segment is its own
:class:`~.problem.FilterProblem` (its own inputs, measured outputs, initial state and
**its own steady-state gain**: the Riccati equation is solved at the segment's own reference
point ``(x0, u_1)``, so records flown at different trim conditions each get their own ``A``,
``C``, ``K``).  The segments share the model parameters, the process-noise matrix ``F`` and
one innovation covariance ``R`` (the cost is ``det R`` of the innovations of all segments).
The filter is restarted at every segment's first sample; no recursion crosses a boundary.

With the exactly sampled gain (``riccati = "discrete"``) the segments also share the
**measurement noise** (``segment_noise = "sensor"``, the default; :class:`NoisePool`): one
``rv`` for which the segments' model innovation variances, weighted by their samples, are
``R`` (:func:`~.discrete_riccati.pooled_discrete_gains`), so each segment's gain is its own
Kalman gain.  ``segment_noise = "innovation"`` is the former form: every segment solves for
the ``rv`` that makes *its own* innovation variances ``R``, which gives a log flown where the
gust response is larger than average (faster, nearer the flutter speed) too small a
measurement noise and too large a gain, and biased the process noise and the second mode's
damping low (docs/identification.md, "Several logs: one sensor noise").

``theta``: the common free model parameters, the free process-noise variances ``F_ii^2``,
then per segment its estimated initial states ``x0_<state>[<segment>]``.  Segments of equal
length and time step share one compiled filter record.

The relaxation and the ``diag(K C) <= 1`` safeguard are the single-record method's (the
object :class:`~.relaxation.Relaxation`: ``relax``, ``restore``, ``step_constraint``),
applied to the stacked rows of all segments: ``diag(K_s C_s) <= 1`` for every segment ``s``;
the ``F`` compensation after an ``R`` update uses the mean over the segments of ``c_ij^2``
(when those give no filter for the new ``R``, :func:`~.relaxation.compensation_weights` of
that RMS ``C`` and the first segment's ``A``).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ffad_opt.errors import IdentificationError

from .discrete_riccati import gain_noise_directions, pooled_discrete_gains, pooled_gain_derivatives
from .problem import NOISE_KIND, FilterGain, FilterProblem, all_noise_names
from .relaxation import Relaxation, RelaxationHooks
from .setup import default_noise, filter_problem_from
from ...core.oeproblem import names_error
from ...core.segments import segment_name, stack_sensitivities

__all__ = ["SEGMENT_NOISE", "NoisePool", "SegmentedFilterProblem", "segmented_filter_problem"]

#: what the segments of a several-record filter-error problem share besides ``R`` (module doc):
#: ``"sensor"`` (one measurement noise, the default) or ``"innovation"`` (the former form)
SEGMENT_NOISE = ("sensor", "innovation")


class NoisePool:
    """The gains of all segments with one measurement noise (:func:`pooled_discrete_gains`)
    for the :class:`~.problem.FilterProblem` s of a :class:`SegmentedFilterProblem`: a part
    asks for its gain at its local ``theta``; the other segments are taken at the global
    ``theta`` last given to :meth:`at` (with the asking part's columns replaced by its own)."""

    def __init__(self, parts, columns, n_common: int):
        self.parts = tuple(parts)
        self.columns = tuple(np.asarray(c, int) for c in columns)
        self.n_common = int(n_common)
        n = np.array([len(p.Z) for p in self.parts], float)
        self.weights = n / n.sum()
        self.theta = None
        self._cache: dict = {}

    def at(self, theta) -> None:
        """The global ``theta`` the other segments are evaluated at."""
        self.theta = np.asarray(theta, float).copy()

    def _global(self, part, theta):
        s = self.parts.index(part)
        if self.theta is None:
            raise IdentificationError("pooled filter gains: no global parameter vector set")
        th = self.theta.copy()
        th[self.columns[s]] = theta
        return s, th

    def _solve(self, th, r):
        key = ("gain", th.tobytes(), np.asarray(r).tobytes())
        got = self._cache.get(key)
        if got is None:
            lins = [p.linearisation(th[c]) for p, c in zip(self.parts, self.columns)]
            gains = pooled_discrete_gains([(A, C, np.diag(q), p.dt) for (A, C, _, _, q), p in zip(lins, self.parts)],
                                          r, self.weights)
            got = [(A, C, dA, dC, g, np.einsum("ij,ji->i", g.K, C)) for (A, C, dA, dC, _), g in zip(lins, gains)]
            if len(self._cache) >= 8:
                self._cache.clear()
            self._cache[key] = got
        return got

    def steady_gain(self, part, theta, r):
        """``(A, C, dA, dC, DiscreteGain, diag(K C))`` of ``part`` at its local ``theta``."""
        s, th = self._global(part, np.asarray(theta, float))
        return self._solve(th, r)[s]

    def derivatives(self, part, theta, r) -> np.ndarray:
        """``dK/dtheta`` of ``part`` in its local columns, ``R`` held
        (:func:`pooled_gain_derivatives`)."""
        s, th = self._global(part, np.asarray(theta, float))
        return self._derived(th, r)[0][s]

    def _derived(self, th, r):
        """:func:`pooled_gain_derivatives` at the global ``th``: every segment's ``dK_s`` in its
        own columns and the ``drv`` of every segment's own columns (cached)."""
        key = ("deriv", th.tobytes(), np.asarray(r).tobytes())
        got = self._cache.get(key)
        if got is None:
            sol = self._solve(th, r)
            systems = []
            for p, (A, C, dA, dC, g, _) in zip(self.parts, sol):
                dA_all, dC_all, dQ = p.derivative_inputs(dA, dC)
                systems.append((C, dA_all, dC_all, dQ, p.dt))
            got = pooled_gain_derivatives([e[4] for e in sol], systems, self.weights, self.n_common)
            self._cache[key] = got
        return got

    def cross_terms(self, theta, r):
        """What :meth:`derivatives` leaves to the host: per segment ``s`` the gain's change
        with the measurement noise, ``dK_s/drv`` (``(ny, nx, ny)``), and ``drv`` of every
        segment's own columns (``(m_s - n_common, ny)``): a segment's own quantity (its initial
        state) moves the common ``rv`` and with it every other segment's gain."""
        th = np.asarray(theta, float)
        key = ("cross", th.tobytes(), np.asarray(r).tobytes())
        got = self._cache.get(key)
        if got is None:
            sol = self._solve(th, r)
            got = ([gain_noise_directions(e[4], e[1]) for e in sol], self._derived(th, r)[1])
            self._cache[key] = got
        return got


class SegmentedFilterProblem(RelaxationHooks):
    """Filter-error problem of several segments (see the module docstring); implements
    :class:`~ffad_opt.identify.core.protocol.EstimationProblem` with the ``relax`` / ``step_constraint`` hooks and
    the members :func:`~.estimate.estimate_filter_problem` uses."""

    method = "fem"

    def __init__(self, parts: Sequence[FilterProblem], segment_names: Sequence[str], names, kinds,
                 columns, lower, upper, pool: NoisePool | None = None):
        self.parts = tuple(parts)
        #: the segments' gains with one measurement noise (None: each its own, ``"innovation"``)
        self.pool = pool
        self.segment_names = tuple(segment_names)
        self.names = tuple(names)
        self.kinds = tuple(kinds)
        self.columns = tuple(np.asarray(c, int) for c in columns)
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        first = self.parts[0]
        self.model = first.model
        self.outputs = first.outputs
        self.Q_idx = first.Q_idx
        self.p_idx = first.p_idx
        self.f_update_from = first.f_update_from
        self.constrain_kc = first.constrain_kc
        self.derivatives = first.derivatives
        self.Z = np.concatenate([p.Z for p in self.parts], axis=0)
        self.lengths = tuple(len(p.Z) for p in self.parts)
        self._state: dict = {}   # caches
        #: the R relaxation and the diag(K C) <= 1 safeguard over the stacked rows (its own state)
        self.relaxation = Relaxation(self)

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

    @property
    def dt(self) -> float:
        return self.parts[0].dt

    @property
    def noise_slice(self) -> slice:
        return self.parts[0].noise_slice

    @property
    def offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.lengths)])

    def local(self, theta, i: int) -> np.ndarray:
        return np.asarray(theta, float)[self.columns[i]]

    def reset(self, R: Sequence[float] | None = None) -> None:
        """Forget the relaxation state (also of every segment); ``R`` sets the common filter
        covariance (else the next simulation takes it from the output-error runs)."""
        self._state.clear()
        self.relaxation.reset(R)
        for p in self.parts:
            p.reset(R)

    # the relaxation hooks R, current_R, relax, step_constraint: RelaxationHooks (composition)

    def _sync(self) -> None:
        """Give every segment the common filter ``R`` (their gains use it)."""
        r = self.relaxation.R
        for p in self.parts:
            if r is None:
                p.reset()
            elif p.R is None or not np.array_equal(p.R, r):
                p.reset(r)

    def ensure_R(self, theta) -> None:
        """Set the common initial filter ``R`` (when none is set) from the output-error runs
        (``K = 0``) of all segments at ``theta``, and give it to every segment."""
        if self.relaxation.R is None:
            E = []
            for i, p in enumerate(self.parts):
                pp, _, x0 = p.split(self.local(theta, i))
                x0 = p.x0_used(pp, x0)[0]
                with np.errstate(all="ignore"):
                    E.append(p.Z - p.record.simulate(x0, p.U, p.Z, pp, np.zeros((self.model.nx, len(self.outputs)))))
            E = np.concatenate(E, axis=0)
            r = np.einsum("ki,ki->i", E, E) / len(E)
            if not (np.all(np.isfinite(r)) and np.all(r > 0)):
                raise IdentificationError("the output-error simulation (K = 0) that sets the initial filter R "
                                          "is not finite at the start values; give R or other start values")
            self.relaxation.set_R(r)
        self._sync()

    def start_values(self, theta) -> dict[str, float]:
        v = np.array(theta, float)
        sl = self.noise_slice
        v[sl] = np.sqrt(np.maximum(v[sl], 0.0))
        return dict(zip(self.names, map(float, v)))

    def start_vector(self, start: Mapping[str, float] | None) -> np.ndarray:
        """Start ``theta`` (``F`` entries by name as standard deviations); an unsuffixed
        per-segment name (``x0_V``) sets it in every segment."""
        start = dict(start or {})
        noise = set(all_noise_names(self.model))
        theta = np.full(self.n_theta, np.nan)
        for i, p in enumerate(self.parts):
            loc = {k: v for k, v in start.items() if k in p.names or k in self.model.params or k in noise}
            theta[self.columns[i]] = p.start_vector(loc)
        for k, v in start.items():
            if k in self.names:
                theta[self.names.index(k)] = float(v) ** 2 if k in noise else float(v)
            elif k not in self.model.params and k not in noise and not any(k in p.names for p in self.parts):
                raise names_error("name in start", k, self.names)
        return theta

    def simulate(self, theta) -> np.ndarray:
        self.ensure_R(theta)
        if self.pool is not None:
            self.pool.at(theta)
        return np.concatenate([p.simulate(self.local(theta, i)) for i, p in enumerate(self.parts)], axis=0)

    def simulate_sens(self, theta) -> tuple[np.ndarray, np.ndarray]:
        theta = np.asarray(theta, float)
        self.ensure_R(theta)
        if self.pool is None:
            return stack_sensitivities(self.parts, self.local, theta, self.offsets, self.columns,
                                       len(self.outputs), self.n_theta)
        self.pool.at(theta)
        key = (theta.tobytes(), self.current_R().tobytes())
        got = self._state.get("sens")
        if got is None or got[0] != key:     # (the cross terms cost record runs: kept for this theta, R)
            Y, dY = stack_sensitivities(self.parts, self.local, theta, self.offsets, self.columns,
                                        len(self.outputs), self.n_theta)
            if np.all(np.isfinite(Y)):
                self._add_cross_terms(theta, dY)
            got = self._state["sens"] = (key, Y, dY)
        return got[1].copy(), got[2].copy()

    def _own_columns(self, i: int) -> np.ndarray:
        return self.columns[i][self.pool.n_common:]

    def _add_cross_terms(self, theta, dY) -> None:
        """With one measurement noise a segment's own quantities (its initial state) move the
        other segments' gains through ``rv``: their output sensitivities in those columns
        (exact: each segment's sensitivity to ``K`` along ``dK/drv_i``, times ``drv``; by
        central differences of its run with ``derivatives = "forward"/"central"``)."""
        if not any(len(self._own_columns(t)) for t in range(len(self.parts))):
            return
        r = self.current_R()
        off = self.offsets
        if self.derivatives == "exact":
            dirs, owns = self.pool.cross_terms(theta, r)
            for s, part in enumerate(self.parts):
                dYr = part.gain_sensitivities(self.local(theta, s), dirs[s])        # (N_s, ny, ny_rv)
                for t in range(len(self.parts)):
                    if t != s and len(owns[t]):
                        dY[off[s]:off[s + 1]][:, :, self._own_columns(t)] += dYr @ owns[t].T
            return
        for t in range(len(self.parts)):
            for j in self._own_columns(t):
                h = self.parts[t].fd_step * max(1.0, abs(theta[j]))
                tp, tm = theta.copy(), theta.copy()
                tp[j] += h
                tm[j] -= h
                for s, part in enumerate(self.parts):
                    if s == t:
                        continue
                    self.pool.at(tp)
                    yp = part.simulate(self.local(tp, s))
                    self.pool.at(tm)
                    ym = part.simulate(self.local(tm, s))
                    dY[off[s]:off[s + 1]][:, :, j] += (yp - ym) / (2 * h)
        self.pool.at(theta)

    def model_params(self, theta) -> dict[str, float]:
        return self.parts[0].model_params(self.local(theta, 0))

    def initial_state(self, theta) -> dict[str, float]:
        out = {}
        for i, (p, nm) in enumerate(zip(self.parts, self.segment_names)):
            out.update({segment_name(s, nm): v for s, v in p.initial_state(self.local(theta, i)).items()})
        return out

    # --- gains of all segments, stacked -------------------------------------------------
    def _stack(self, gains) -> FilterGain:
        """One :class:`FilterGain` standing for all segments: ``KC`` / ``gradKC`` stacked
        (rows of segment after segment, ``gradKC`` in global columns); ``C`` the RMS over
        the segments (the ``F`` compensation uses ``c_ij^2``); ``K``, ``P``, ``A`` of the first (the
        compensation's ``C A^k`` of a state no output measures)."""
        KC = np.concatenate([g.KC for g in gains])
        grad = None
        if all(g.gradKC is not None for g in gains):
            grad = np.zeros((len(KC), self.n_theta))
            nx = self.model.nx
            for i, g in enumerate(gains):
                grad[i * nx:(i + 1) * nx][:, self.columns[i]] = g.gradKC
        C = np.sqrt(np.mean([g.C * g.C for g in gains], axis=0))
        g0 = gains[0]
        return FilterGain(g0.K, g0.P, g0.A, C, None, KC, grad)

    def gain(self, theta, R: Sequence[float] | None = None, derivatives: bool = True) -> FilterGain:
        r = self.current_R() if R is None else np.asarray(R, float)
        if self.pool is not None:
            self.pool.at(theta)
        g = self._stack([p.gain(self.local(theta, i), r, derivatives) for i, p in enumerate(self.parts)])
        return self._cross_kc(theta, r, g) if derivatives else g

    def gains(self, theta) -> list[FilterGain]:
        """Each segment's gain at ``theta`` (current ``R``), without derivatives."""
        if self.pool is not None:
            self.pool.at(theta)
        return [p.gain(self.local(theta, i), self.current_R(), False) for i, p in enumerate(self.parts)]

    def gain_at(self, theta) -> FilterGain:
        """The stacked gains with derivatives of the sensitivity runs at ``theta``."""
        if self.pool is not None:
            self.pool.at(theta)
        self.simulate_sens(theta)  # cached per segment
        g = self._stack([p.gain_at(self.local(theta, i)) for i, p in enumerate(self.parts)])
        return self._cross_kc(theta, self.current_R(), g)

    def _cross_kc(self, theta, r, g: FilterGain) -> FilterGain:
        """``g`` with the rows of ``d diag(K_s C_s)`` in the other segments' own columns
        (through the common measurement noise, :meth:`_add_cross_terms`)."""
        if self.pool is None or g.gradKC is None or self.derivatives != "exact":
            return g
        dirs, owns = self.pool.cross_terms(np.asarray(theta, float), np.asarray(r, float))
        grad = g.gradKC.copy()
        nx = self.model.nx
        for s, part in enumerate(self.parts):
            C = part.gain(self.local(theta, s), r, derivatives=False).C
            dkc = np.einsum("kij,ji->ik", dirs[s], C)                  # d diag(K_s C_s) / drv_k
            for t in range(len(self.parts)):
                if t != s and len(owns[t]):
                    grad[s * nx:(s + 1) * nx][:, self._own_columns(t)] += dkc @ owns[t].T
        return FilterGain(g.K, g.P, g.A, g.C, g.D, g.KC, grad)


def segmented_filter_problem(base, noise: Mapping[str, float] | None = None,
                             noise_free: Sequence[str] | None = None, segment_noise: str = "sensor",
                             **settings) -> SegmentedFilterProblem:
    """The :class:`SegmentedFilterProblem` of the output-error problem ``base`` (a
    :class:`~ffad_opt.identify.core.segments.SegmentedProblem`): per segment :func:`~.setup.filter_problem_from`
    its :class:`~ffad_opt.identify.core.oeproblem.OEProblem` (same data, initial-state choice and equilibrium mode,
    estimated initial states, substeps, compilation), the same process-noise entries in every
    segment (``noise``: start values; default :func:`~.setup.default_noise` of the
    stacked data), one filter record per distinct segment shape, and the bounds of ``base``
    for the common parameters (its segments' problems do not carry them) and the per-segment
    initial states.  ``segment_noise`` (:data:`SEGMENT_NOISE`): with ``riccati = "discrete"`` and
    several segments, ``"sensor"`` gives them one measurement noise (:class:`NoisePool`; module
    doc)."""
    if segment_noise not in SEGMENT_NOISE:
        raise IdentificationError(f"[fem] segment_noise = {segment_noise!r}: choose "
                                  f"{' or '.join(repr(v) for v in SEGMENT_NOISE)}")
    segs = base.segments
    if len(getattr(base, "segments", ())) and any(len(getattr(s, "bias_idx", ())) for s in segs):
        raise IdentificationError("method fem does not estimate output biases; remove them "
                                  "(outputs.bias / --bias) or use oem / stabilized")
    if noise is None:
        noise = default_noise(base.model, base.outputs, base.Z, base.dt)
    records: dict = {}
    parts = []
    for seg in segs:
        key = (len(seg.Z), round(float(seg.dt), 12), len(seg.x0_idx))
        p = filter_problem_from(seg, noise, noise_free, record=records.get(key), **settings)
        records.setdefault(key, p.record)
        parts.append(p)
    first = parts[0]
    n_c = len(first.p_idx) + len(first.Q_idx)
    names = list(first.names[:n_c])
    kinds = list(first.kinds[:n_c])
    lower = list(first.lower[:n_c])
    upper = list(first.upper[:n_c])
    # the common parameters' bounds are those of ``base`` (its segments' problems have none)
    common = {nm: (lo, hi) for nm, lo, hi in zip(base.names, base.lower, base.upper)}
    for k, nm in enumerate(names[:len(first.p_idx)]):
        lower[k], upper[k] = common[nm]
    columns = []
    for p, seg, sn, bcols in zip(parts, segs, base.segment_names, base.columns):
        if p.names[:n_c] != first.names[:n_c]:
            raise IdentificationError(f"segment {sn!r} estimates {p.names[:n_c]}, segment "
                                      f"{base.segment_names[0]!r} {first.names[:n_c]}")
        cols = list(range(n_c))
        n_p = len(p.p_idx)
        for k, (nm, kd) in enumerate(zip(p.names[n_c:], p.kinds[n_c:])):
            cols.append(len(names))
            names.append(segment_name(nm, sn))
            kinds.append(kd)
            b = bcols[n_p + k]            # the OE problem's column of the same initial state
            lower.append(base.lower[b])
            upper.append(base.upper[b])
        columns.append(cols)
    assert all(k != NOISE_KIND for k in kinds[n_c:])
    pool = None
    if segment_noise == "sensor" and len(parts) > 1 and first.riccati == "discrete":
        pool = NoisePool(parts, columns, n_c)
        for p in parts:
            object.__setattr__(p, "pool", pool)
    return SegmentedFilterProblem(parts, base.segment_names, names, kinds, columns, lower, upper, pool)
