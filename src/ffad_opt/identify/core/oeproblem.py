"""The output-error estimation problem: :class:`OEProblem` (data, names, bounds and the
record simulator of one estimation, fixed across iterations and starts), built and validated
by :func:`setup`; :func:`start_vector` turns start values by name into ``theta``.

Parameter vector ``theta``: the free model parameters (in the order given), then the free
initial states ``x0_<state>``, then output biases ``bias_<output>``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ffad_opt.errors import IdentificationError, InputError

from .model import OutputErrorModel
from .simulator import Simulator, build_simulator

__all__ = ["OEProblem", "names_error", "check_data_count", "record_data", "check_parameter_names",
           "check_parameters_set", "initial_state_vector", "bound_vectors", "setup", "start_vector"]


@dataclass(frozen=True)
class OEProblem:
    """Everything about one estimation that does not change between iterations / starts."""

    model: OutputErrorModel
    simulator: Simulator
    dt: float
    U: np.ndarray              # (N, nu)
    Z: np.ndarray              # (N, ny_used)
    out_idx: np.ndarray        # indices of the fitted outputs in model.outputs
    outputs: tuple[str, ...]
    weights: np.ndarray        # (ny_used,)
    names: tuple[str, ...]     # theta names
    kinds: tuple[str, ...]
    p_base: np.ndarray         # full model parameter vector (fixed values; free entries overwritten)
    p_idx: np.ndarray          # theta[:nf] -> p[p_idx]
    x0_base: np.ndarray
    x0_idx: np.ndarray         # theta[nf:nf+nx0] -> x0[x0_idx]
    bias_idx: np.ndarray       # theta[nf+nx0:] -> Y[:, bias_idx] (indices into used outputs)
    lower: np.ndarray
    upper: np.ndarray

    @property
    def n_theta(self) -> int:
        return len(self.names)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_all_outputs", len(self.out_idx) == self.model.ny
                           and bool(np.all(self.out_idx == np.arange(self.model.ny))))
        object.__setattr__(self, "_cost_weights",
                           None if bool(np.all(self.weights == 1.0)) else self.weights.copy())

    @property
    def cost_weights(self) -> np.ndarray | None:
        """Output weights of the cost ``sum_i w_i ln r_i``; None when all are 1 (``ln det R``)."""
        return self._cost_weights

    @property
    def all_outputs(self) -> bool:
        """All model outputs are fitted, in model order (no column selection needed)."""
        return self._all_outputs

    #: estimation method name (results, JSON); implements :class:`~.protocol.EstimationProblem`
    method = "oem"

    def start_vector(self, start: Mapping[str, float] | None) -> np.ndarray:
        return start_vector(self, start)

    def model_params(self, theta: np.ndarray) -> dict[str, float]:
        return dict(zip(self.model.params, map(float, self.split(theta)[0])))

    def initial_state(self, theta: np.ndarray) -> dict[str, float]:
        p, x0, _ = self.split(theta)
        used = getattr(self.simulator, "initial_state", None)  # e.g. the FFAD equilibrium x0
        if used is not None:
            x0 = used(x0, self.U, p)
        return dict(zip(self.model.states, map(float, x0)))

    def split(self, theta: np.ndarray):
        nf, nx0 = len(self.p_idx), len(self.x0_idx)
        p = self.p_base.copy()
        p[self.p_idx] = theta[:nf]
        x0 = self.x0_base.copy()
        x0[self.x0_idx] = theta[nf:nf + nx0]
        return p, x0, theta[nf + nx0:]

    def simulate(self, theta: np.ndarray) -> np.ndarray:
        p, x0, b = self.split(theta)
        Y = self.simulator.simulate(x0, self.U, p)
        if not self.all_outputs:
            Y = Y[:, self.out_idx]
        if len(b):
            Y[:, self.bias_idx] += b
        return Y

    def simulate_sens(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, x0, b = self.split(theta)
        nf, nx0 = len(self.p_idx), len(self.x0_idx)
        S0 = np.zeros((self.model.nx, nf + nx0))
        S0[self.x0_idx, nf + np.arange(nx0)] = 1.0
        Y, dY = self.simulator.sensitivities(x0, S0, self.U, p)
        if not self.all_outputs:
            Y = Y[:, self.out_idx]
            dY = dY[:, self.out_idx, :]
        if len(b):
            Y[:, self.bias_idx] += b
            db = np.zeros((dY.shape[0], dY.shape[1], len(b)))
            db[:, self.bias_idx, np.arange(len(b))] = 1.0
            dY = np.concatenate([dY, db], axis=2)
        return Y, dY


def names_error(kind: str, name: str, valid: Sequence[str]) -> IdentificationError:
    return IdentificationError(f"unknown {kind} {name!r}; valid: {', '.join(valid)}")


def check_data_count(n: int, ny: int, n_theta: int) -> None:
    """Raise unless the ``n x ny`` measured numbers exceed the ``n_theta`` estimated
    quantities plus the ``ny`` noise variances."""
    if n * ny <= n_theta + ny:
        raise IdentificationError(
            f"too few data: {n} samples x {ny} outputs = {n * ny} numbers for {n_theta} estimated "
            f"quantities + {ny} noise variances (need more than {n_theta + ny})")


def record_data(model: OutputErrorModel, t, u, y_meas, outputs: Sequence[str] | None):
    """The validated data of one record: ``(n, dt, U, Z, outputs, out_idx)`` with ``U``
    ``(n, nu)`` and ``Z`` ``(n, len(outputs))`` (given transposed: turned), ``outputs`` the
    fitted output names (default all model outputs) and ``out_idx`` their model indices.
    Raises on fewer than 2 samples, a non-uniform time vector, unknown or duplicate output
    names, wrong shapes or non-finite values."""
    t = np.asarray(t, float).ravel()
    U = np.atleast_2d(np.asarray(u, float))
    Z = np.atleast_2d(np.asarray(y_meas, float))
    n = len(t)
    if n < 2:
        raise InputError(f"need at least 2 samples, got {n}")
    if U.shape == (model.nu, n) and model.nu != n:
        U = U.T
    if U.shape != (n, model.nu):
        raise InputError(f"inputs must have shape ({n}, {model.nu}) for {model.inputs}, got {U.shape}")
    dts = np.diff(t)
    dt = float(np.mean(dts))
    if not dt > 0 or np.max(np.abs(dts - dt)) > 1e-3 * dt:
        raise InputError("time vector must be uniformly spaced and increasing "
                         f"(steps {dts.min():.6g}..{dts.max():.6g})")
    outputs = tuple(model.outputs if outputs is None else outputs)
    out_idx = np.array([model.index("outputs", o) for o in outputs], dtype=int)
    if len(set(outputs)) != len(outputs):
        raise InputError(f"duplicate output names in {outputs}")
    if Z.shape == (len(outputs), n) and len(outputs) != n:
        Z = Z.T
    if Z.shape != (n, len(outputs)):
        raise InputError(f"measured outputs must have shape ({n}, {len(outputs)}) for {outputs}, got {Z.shape}")
    if not np.all(np.isfinite(U)) or not np.all(np.isfinite(Z)):
        raise InputError("inputs and measured outputs must be finite")
    return n, dt, U, Z, outputs, out_idx


def check_parameter_names(model: OutputErrorModel, free: tuple[str, ...], fixed: Mapping[str, float]) -> None:
    """Raise on a free or fixed name that is not a model parameter, or a repeated free name."""
    for name in free:
        if name not in model.params:
            raise names_error(f"parameter for model {model.name!r}:", name, model.params)
    if len(set(free)) != len(free):
        raise IdentificationError(f"duplicate names in free: {free}")
    for name in fixed:
        if name not in model.params:
            raise names_error(f"fixed parameter for model {model.name!r}:", name, model.params)


def check_parameters_set(model: OutputErrorModel, p_base: np.ndarray, p_idx: np.ndarray) -> None:
    """Raise unless every model parameter is free (``p_idx``) or has a value in ``p_base``."""
    not_set = [model.params[i] for i in range(model.np) if np.isnan(p_base[i]) and i not in p_idx]
    if not_set:
        raise IdentificationError(f"parameters {not_set} are neither free nor given a value (fixed/defaults)")


def initial_state_vector(model: OutputErrorModel, x0, outputs: Sequence[str], Z: np.ndarray) -> np.ndarray:
    """The initial state ``(nx,)``: ``x0`` by state name or as a vector; ``None``: the first
    measured sample of each state (every state must then be a fitted output)."""
    outputs = tuple(outputs)
    if x0 is None:
        x0v = np.full(model.nx, np.nan)
        for i, s in enumerate(model.states):
            if s in outputs:
                x0v[i] = Z[0, outputs.index(s)]
        missing = [s for s, v in zip(model.states, x0v) if np.isnan(v)]
        if missing:
            raise IdentificationError(f"x0 not given and states {missing} are not measured outputs")
    elif isinstance(x0, Mapping):
        x0v = np.full(model.nx, np.nan)
        for k, v in x0.items():
            x0v[model.index("states", k)] = float(v)
        missing = [s for s, v in zip(model.states, x0v) if np.isnan(v)]
        if missing:
            raise IdentificationError(f"x0 misses states {missing}")
    else:
        x0v = np.asarray(x0, float).ravel()
        if x0v.shape != (model.nx,):
            raise InputError(f"x0 must have {model.nx} entries {model.states}, got {x0v.shape}")
    return x0v


def bound_vectors(model: OutputErrorModel, names: Sequence[str],
                  bounds: Mapping[str, tuple[float | None, float | None]] | None) -> tuple[np.ndarray, np.ndarray]:
    """``(lower, upper)`` over the estimated ``names`` from ``bounds`` by name (``None``: no
    bound); a bound on a model parameter that is not estimated this run is ignored.  A base
    name (``x0_V``) bounds each of its per-segment names (``x0_V[log2]``,
    :func:`~.segments.segment_name`) when it is not itself estimated."""
    names = tuple(names)
    lower = np.full(len(names), -np.inf)
    upper = np.full(len(names), np.inf)
    for k, (lo, hi) in (bounds or {}).items():
        idx = [names.index(k)] if k in names else [i for i, nm in enumerate(names)
                                                   if "[" in nm and nm.split("[", 1)[0] == k]
        if not idx:
            if k in model.params:
                continue  # bound on a parameter that is fixed this run: ignore
            raise names_error("name in bounds", k, names)
        for i in idx:
            lower[i] = -np.inf if lo is None else float(lo)
            upper[i] = np.inf if hi is None else float(hi)
            if not lower[i] < upper[i]:
                raise InputError(f"bounds of {k!r}: lower {lo} must be below upper {hi}")
    return lower, upper


def setup(
    model: OutputErrorModel,
    t,
    u,
    y_meas,
    free: Sequence[str],
    *,
    x0: Mapping[str, float] | Sequence[float] | None = None,
    fixed: Mapping[str, float] | None = None,
    estimate_x0: Sequence[str] = (),
    output_bias: Sequence[str] = (),
    outputs: Sequence[str] | None = None,
    weights: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    simulator: Simulator | None = None,
    jit: bool = False,
    count_check: bool = True,
) -> OEProblem:
    """Validate the data and names and build the record simulator (see :func:`estimate`).

    ``count_check=False`` skips the too-few-data check (a segment of a several-segment
    estimate: the check applies to all segments together, :mod:`.segments`)."""
    n, dt, U, Z, outputs, out_idx = record_data(model, t, u, y_meas, outputs)
    w = np.ones(len(outputs))
    for k, v in (weights or {}).items():
        if k not in outputs:
            raise names_error("output in weights", k, outputs)
        if not v >= 0:
            raise InputError(f"weight of output {k!r} must be >= 0, got {v}")
        w[outputs.index(k)] = float(v)
    keep = w > 0
    if not np.any(keep):
        raise InputError("all output weights are zero")
    outputs = tuple(o for o, k in zip(outputs, keep) if k)
    out_idx, Z, w = out_idx[keep], Z[:, keep], w[keep]

    free = tuple(free)
    if not free and not estimate_x0 and not output_bias:
        raise IdentificationError("nothing to estimate: 'free' is empty")
    fixed = dict(fixed or {})
    check_parameter_names(model, free, fixed)
    for name in fixed:
        if name in free:
            raise IdentificationError(f"parameter {name!r} is both free and fixed")
    p_base = model.param_vector(fixed)
    p_idx = np.array([model.params.index(nm) for nm in free], dtype=int)

    x0v = initial_state_vector(model, x0, outputs, Z)
    estimate_x0 = tuple(estimate_x0)
    x0_idx = np.array([model.index("states", s) for s in estimate_x0], dtype=int)
    output_bias = tuple(output_bias)
    for o in output_bias:
        if o not in outputs:
            raise names_error("output for bias", o, outputs)
    bias_idx = np.array([outputs.index(o) for o in output_bias], dtype=int)

    names = free + tuple(f"x0_{s}" for s in estimate_x0) + tuple(f"bias_{o}" for o in output_bias)
    kinds = ("param",) * len(free) + ("x0",) * len(estimate_x0) + ("bias",) * len(output_bias)
    if len(set(names)) != len(names):
        raise IdentificationError(f"duplicate estimated names: {names}")
    if count_check:
        check_data_count(n, len(outputs), len(names))
    lower, upper = bound_vectors(model, names, bounds)
    check_parameters_set(model, p_base, p_idx)

    if simulator is None:
        simulator = build_simulator(model, dt, n, wrt=free, n_extra=len(estimate_x0), jit=jit)
    else:
        if (simulator.model is not model or simulator.n != n or simulator.wrt != free
                or simulator.n_extra != len(estimate_x0) or abs(simulator.dt - dt) > 1e-9 * dt):
            raise IdentificationError("the given simulator was built for another model, record length, "
                                      "time step or free-parameter set")
    return OEProblem(model, simulator, dt, U, Z, out_idx, outputs, w, names, kinds, p_base, p_idx,
                     x0v, x0_idx, bias_idx, lower, upper)


def start_vector(prob: OEProblem, start: Mapping[str, float] | None) -> np.ndarray:
    start = dict(start or {})
    theta = np.full(prob.n_theta, np.nan)
    nf, nx0 = len(prob.p_idx), len(prob.x0_idx)
    theta[:nf] = prob.p_base[prob.p_idx]
    theta[nf:nf + nx0] = prob.x0_base[prob.x0_idx]
    theta[nf + nx0:] = 0.0
    for k, v in start.items():
        if k in prob.names:
            theta[prob.names.index(k)] = float(v)
        elif k not in prob.model.params:
            raise names_error("name in start", k, prob.names)
    missing = [nm for nm, v in zip(prob.names, theta) if np.isnan(v)]
    if missing:
        raise IdentificationError(f"no start value for {missing} (give them in start, or model defaults)")
    return theta
