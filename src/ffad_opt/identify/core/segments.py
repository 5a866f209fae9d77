"""Several records / time segments in one estimate: :class:`SegmentedProblem`.

Every segment is its own :class:`~.oeproblem.OEProblem` (own inputs, measured outputs, time
step, simulator and initial state); they share the model, the common (free and fixed) model
parameters, the fitted outputs and one noise covariance ``R``.  Each segment is simulated
from its own initial state at its own first sample: the state is never integrated across a
segment boundary.  ``Y``, ``dY`` and ``Z`` are stacked segment after segment.

Parameter vector: the common free model parameters, then per segment its estimated initial
states and output biases, named ``x0_<state>[<segment>]`` and ``bias_<output>[<segment>]``.
Per segment the initial state is

* ``"first-sample"``: the first measured sample of the outputs that share a state's name
  (states that are not measured take ``x0`` values), fixed;
* ``"fixed"``: the given values (e.g. the first sample of *another* segment, the book's
  TC11 set-up), fixed;
* ``"estimate"``: estimated (all states, or the ``estimate_x0`` subset), started at the given
  values or the first sample.

:func:`build_segmented` validates the segments and builds one simulator per distinct
(record length, time step, number of initial-state columns): equal-length segments share it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from ffad_opt.errors import IdentificationError, InputError

from .model import OutputErrorModel
from .oeproblem import OEProblem, bound_vectors, check_data_count, names_error, setup, start_vector

__all__ = ["X0_CHOICES", "Segment", "SegmentedProblem", "build_segmented", "segment_name", "stack_sensitivities"]

X0_CHOICES = ("first-sample", "fixed", "estimate")


def segment_name(name: str, segment: str) -> str:
    """Name of a per-segment quantity: ``x0_alpha[elv1]``."""
    return f"{name}[{segment}]"


@dataclass(frozen=True)
class Segment:
    """One record (or time slice of one) of a segmented estimate."""

    name: str
    t: np.ndarray                    # (n,) uniformly spaced sample times
    u: np.ndarray                    # (n, nu) inputs
    z: np.ndarray                    # (n, ny) measured outputs (columns as the problem's outputs)
    x0: str = "first-sample"         # one of X0_CHOICES
    x0_values: Mapping[str, float] | Sequence[float] | None = None
    estimate_x0: tuple[str, ...] = ()   # subset of states for x0 = "estimate" (default all)
    output_bias: tuple[str, ...] = ()
    simulator: object = None         # prebuilt simulator for this segment (optional)


def stack_sensitivities(parts, local, theta, offsets, columns, ny: int, n_theta: int):
    """``(Y, dY)`` stacked over segments: part ``i`` simulated at its local vector
    ``local(theta, i)`` fills rows ``offsets[i]:offsets[i+1]`` and its sensitivity columns
    ``columns[i]`` of the common ``n_theta`` (the other columns are zero: a segment's initial
    state does not move another segment's outputs)."""
    Y = np.empty((int(offsets[-1]), ny))
    dY = np.zeros((int(offsets[-1]), ny, n_theta))
    for i, part in enumerate(parts):
        Yi, dYi = part.simulate_sens(local(theta, i))
        Y[offsets[i]:offsets[i + 1]] = Yi
        dY[offsets[i]:offsets[i + 1]][:, :, columns[i]] = dYi
    return Y, dY


@dataclass(frozen=True)
class SegmentedProblem:
    """The estimation problem of several segments (see the module docstring); implements
    :class:`~.protocol.EstimationProblem`."""

    model: OutputErrorModel
    segments: tuple[OEProblem, ...]
    segment_names: tuple[str, ...]
    names: tuple[str, ...]
    kinds: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    outputs: tuple[str, ...]
    Z: np.ndarray                    # (N_total, ny) stacked
    weights: np.ndarray
    columns: tuple[np.ndarray, ...]  # per segment: global theta index of each local entry
    n_common: int
    lengths: tuple[int, ...]
    _cost_weights: np.ndarray | None = field(default=None, repr=False)
    #: estimation method name (results, JSON)
    method = "oem"

    @property
    def n_theta(self) -> int:
        return len(self.names)

    @property
    def cost_weights(self) -> np.ndarray | None:
        return self._cost_weights

    @property
    def dt(self) -> float:
        return self.segments[0].dt

    @property
    def offsets(self) -> np.ndarray:
        """First stacked row of each segment (and the total as the last entry)."""
        return np.concatenate([[0], np.cumsum(self.lengths)])

    def local(self, theta: np.ndarray, i: int) -> np.ndarray:
        """Segment ``i``'s own parameter vector (its :class:`OEProblem` ``theta``)."""
        return np.asarray(theta, float)[self.columns[i]]

    def start_vector(self, start: Mapping[str, float] | None) -> np.ndarray:
        """Start ``theta``: common parameters from the first segment, per-segment entries from
        each segment; ``start`` may name any estimated quantity, and an unsuffixed per-segment
        name (``x0_V``) sets it in every segment."""
        start = dict(start or {})
        theta = np.full(self.n_theta, np.nan)
        for i, seg in enumerate(self.segments):
            loc = {k: v for k, v in start.items() if k in seg.names or k in self.model.params}
            theta[self.columns[i]] = start_vector(seg, loc)
        for k, v in start.items():
            if k in self.names:
                theta[self.names.index(k)] = float(v)
            elif k not in self.model.params and not any(k in s.names for s in self.segments):
                raise names_error("name in start", k, self.names)
        return theta

    def simulate(self, theta: np.ndarray) -> np.ndarray:
        return np.concatenate([seg.simulate(self.local(theta, i))
                               for i, seg in enumerate(self.segments)], axis=0)

    def simulate_sens(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return stack_sensitivities(self.segments, self.local, theta, self.offsets, self.columns,
                                   len(self.outputs), self.n_theta)

    def model_params(self, theta: np.ndarray) -> dict[str, float]:
        p, _, _ = self.segments[0].split(self.local(theta, 0))
        return dict(zip(self.model.params, map(float, p)))

    def initial_state(self, theta: np.ndarray) -> dict[str, float]:
        out = {}
        for i, (seg, nm) in enumerate(zip(self.segments, self.segment_names)):
            p, x0, _ = seg.split(self.local(theta, i))
            used = getattr(seg.simulator, "initial_state", None)
            if used is not None:
                x0 = used(x0, seg.U, p)
            out.update({segment_name(s, nm): float(v) for s, v in zip(self.model.states, x0)})
        return out


def _x0_spec(model: OutputErrorModel, seg: Segment, outputs: Sequence[str]):
    """``(x0, estimate_x0)`` for :func:`~.oeproblem.setup` from the segment's x0 choice."""
    if seg.x0 not in X0_CHOICES:
        raise InputError(f"segment {seg.name!r}: unknown x0 choice {seg.x0!r}; valid: {', '.join(X0_CHOICES)}")
    vals = seg.x0_values
    if seg.x0 == "fixed" and vals is None:
        raise IdentificationError(f"segment {seg.name!r}: x0 = 'fixed' needs x0 values")
    est = tuple(seg.estimate_x0) if seg.x0 == "estimate" else ()
    if seg.estimate_x0 and seg.x0 != "estimate":
        raise IdentificationError(f"segment {seg.name!r}: estimate_x0 given but x0 = {seg.x0!r} "
                                  "(use x0 = 'estimate')")
    if seg.x0 == "estimate" and not est:
        est = tuple(model.states)
    if seg.x0 == "fixed" or vals is None:
        return vals, est
    # first-sample / estimate with some values given: measured states from the first sample,
    # the rest from the given values (which take precedence where both exist for "estimate")
    z0 = np.atleast_2d(np.asarray(seg.z, float))
    x0 = {}
    for s in model.states:
        if s in outputs and z0.size:
            x0[s] = float(z0[0, list(outputs).index(s)])
    if isinstance(vals, Mapping):
        for k, v in vals.items():
            if k not in model.states:
                raise names_error(f"state in x0 of segment {seg.name!r}:", k, model.states)
            if seg.x0 == "estimate" or k not in x0:
                x0[k] = float(v)
    else:
        x0 = dict(zip(model.states, np.asarray(vals, float).ravel()))
    return x0, est


def build_segmented(
    model: OutputErrorModel,
    segments: Sequence[Segment],
    free: Sequence[str],
    *,
    fixed: Mapping[str, float] | None = None,
    outputs: Sequence[str] | None = None,
    weights: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    simulator_factory: Callable[[float, int, int], object] | None = None,
    jit: bool = False,
) -> SegmentedProblem:
    """Validate ``segments`` and build the :class:`SegmentedProblem`.

    ``simulator_factory(dt, n, n_extra)`` builds a segment simulator (default
    :func:`~.simulator.build_simulator` for ``free``); it is called once per distinct
    ``(dt, n, n_extra)``.  ``bounds`` may name common parameters, per-segment quantities
    (``x0_h[seg2]``) or unsuffixed per-segment names (``x0_h``: every segment).
    """
    from .simulator import build_simulator

    segments = tuple(segments)
    if not segments:
        raise InputError("no segments given")
    seg_names = tuple(s.name for s in segments)
    if len(set(seg_names)) != len(seg_names):
        raise InputError(f"duplicate segment names: {', '.join(seg_names)}")
    for s in seg_names:
        if not s or any(c in s for c in "[] "):
            raise InputError(f"segment name {s!r} must be non-empty without spaces or brackets")
    free = tuple(free)
    outputs = tuple(model.outputs if outputs is None else outputs)
    if simulator_factory is None:
        def simulator_factory(dt, n, n_extra):
            return build_simulator(model, dt, n, wrt=free, n_extra=n_extra, jit=jit)
    sims: dict = {}
    probs: list[OEProblem] = []
    for seg in segments:
        n = len(np.asarray(seg.t).ravel())
        if n <= model.nx:
            raise IdentificationError(f"segment {seg.name!r} has {n} samples, not more than the "
                                      f"{model.nx} states of model {model.name!r}")
        x0, est = _x0_spec(model, seg, outputs)
        t = np.asarray(seg.t, float).ravel()
        dt = float(np.mean(np.diff(t)))
        sim = seg.simulator
        if sim is None:
            key = (round(dt, 12), n, len(est))
            if key not in sims:
                sims[key] = simulator_factory(dt, n, len(est))
            sim = sims[key]
        try:
            prob = setup(model, t, seg.u, seg.z, free, x0=x0, fixed=fixed, estimate_x0=est,
                         output_bias=tuple(seg.output_bias), outputs=outputs, weights=weights,
                         simulator=sim, count_check=False)
        except (InputError, IdentificationError) as exc:
            raise type(exc)(f"segment {seg.name!r}: {exc}") from None
        probs.append(prob)

    first = probs[0]
    names = list(free)
    kinds = ["param"] * len(free)
    columns = []
    for prob, sn in zip(probs, seg_names):
        if prob.outputs != first.outputs or not np.array_equal(prob.weights, first.weights):
            raise IdentificationError(f"segment {sn!r} fits outputs {prob.outputs}, segment "
                                      f"{seg_names[0]!r} {first.outputs}: all segments share R")
        cols = list(range(len(free)))
        for nm, kd in zip(prob.names[len(free):], prob.kinds[len(free):]):
            cols.append(len(names))
            names.append(segment_name(nm, sn))
            kinds.append(kd)
        columns.append(np.array(cols, dtype=int))
    if not names:
        raise IdentificationError("nothing to estimate: no free parameters, initial states or biases")
    lengths = tuple(len(p.Z) for p in probs)
    check_data_count(sum(lengths), len(first.outputs), len(names))

    lower, upper = bound_vectors(model, names, bounds)
    Z = np.concatenate([p.Z for p in probs], axis=0)
    cw = first.cost_weights
    return SegmentedProblem(model, tuple(probs), seg_names, tuple(names), tuple(kinds), lower, upper,
                            first.outputs, Z, first.weights.copy(), tuple(columns), len(free), lengths,
                            None if cw is None else cw.copy())
