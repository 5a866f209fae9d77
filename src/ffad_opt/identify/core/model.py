"""Output-error model description: :class:`OutputErrorModel` and :func:`build_model`.

An :class:`OutputErrorModel` is a pure description: names plus two CasADi functions

* ``f(x, u, p) -> xdot``  (state equations)
* ``g(x, u, p) -> y``     (observation equations)

Its discretisation and sensitivities are in :mod:`.sensitivity`, the whole-record
evaluators in :mod:`.simulator` and the optional C compilation in :mod:`.native`.
"""
from __future__ import annotations

import types
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from ffad_opt.errors import IdentificationError, InputError

__all__ = ["OutputErrorModel", "build_model"]


def _check_names(kind: str, names: Sequence[str]) -> tuple[str, ...]:
    names = tuple(str(n) for n in names)
    seen: set[str] = set()
    for n in names:
        if not n:
            raise InputError(f"empty {kind} name")
        if n in seen:
            raise InputError(f"duplicate {kind} name {n!r}")
        seen.add(n)
    return names


@dataclass(frozen=True)
class OutputErrorModel:
    """A continuous-time state-space model for output-error estimation.

    Attributes
    ----------
    name : short identifier (e.g. ``"hfb320"``).
    states, inputs, outputs, params : names of the entries of ``x``, ``u``, ``y`` and ``p``.
    f : CasADi ``Function`` ``(x, u, p) -> (xdot)`` with named inputs ``x, u, p`` and output
        ``xdot``.
    g : CasADi ``Function`` ``(x, u, p) -> (y)`` with named output ``y``.
    constants : the fixed physical constants baked into ``f`` and ``g`` (read-only mapping;
        informative, and used by model-specific helpers such as the equation-error start).
    defaults : nominal values of the parameters ``p`` (read-only mapping, may be partial);
        used for parameters that are neither free nor given in ``fixed``.
    """

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    params: tuple[str, ...]
    f: ca.Function
    g: ca.Function
    constants: Mapping[str, float] = field(default_factory=dict)
    defaults: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for attr, kind in (("states", "state"), ("inputs", "input"), ("outputs", "output"),
                           ("params", "parameter")):
            object.__setattr__(self, attr, _check_names(kind, getattr(self, attr)))
        object.__setattr__(self, "constants",
                           types.MappingProxyType({str(k): float(v) for k, v in dict(self.constants).items()}))
        object.__setattr__(self, "defaults",
                           types.MappingProxyType({str(k): float(v) for k, v in dict(self.defaults).items()}))
        unknown = [k for k in self.defaults if k not in self.params]
        if unknown:
            raise InputError(f"model {self.name!r}: defaults for unknown parameters {unknown}")
        nx, nu, ny, npar = self.nx, self.nu, self.ny, self.np
        for fn, out, nout in ((self.f, "xdot", nx), (self.g, "y", ny)):
            if fn.n_in() != 3 or fn.n_out() != 1:
                raise InputError(f"model {self.name!r}: {fn.name()} must map (x, u, p) to one output")
            if tuple(fn.name_in()) != ("x", "u", "p") or fn.name_out(0) != out:
                raise InputError(
                    f"model {self.name!r}: {fn.name()} must have inputs named (x, u, p) and output {out!r}")
            for i, n in enumerate((nx, nu, npar)):
                if fn.numel_in(i) != n:
                    raise InputError(f"model {self.name!r}: {fn.name()} input {fn.name_in(i)} has "
                                     f"{fn.numel_in(i)} entries, names give {n}")
            if fn.numel_out(0) != nout:
                raise InputError(f"model {self.name!r}: {fn.name()} output has {fn.numel_out(0)} "
                                 f"entries, names give {nout}")

    # sizes -------------------------------------------------------------------------------
    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nu(self) -> int:
        return len(self.inputs)

    @property
    def ny(self) -> int:
        return len(self.outputs)

    @property
    def np(self) -> int:  # noqa: D401 - size, not numpy
        return len(self.params)

    # name look-ups -------------------------------------------------------------------------
    def index(self, kind: str, name: str) -> int:
        """Index of ``name`` among ``kind`` (``"states"``, ``"inputs"``, ``"outputs"``, ``"params"``)."""
        names = getattr(self, kind)
        try:
            return names.index(name)
        except ValueError:
            raise IdentificationError(
                f"unknown {kind[:-1]} name {name!r} for model {self.name!r}; valid: {', '.join(names)}"
            ) from None

    def param_vector(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        """Full parameter vector from ``defaults`` overridden by ``values`` (NaN where unset)."""
        p = np.full(self.np, np.nan)
        for k, v in self.defaults.items():
            p[self.params.index(k)] = v
        for k, v in (values or {}).items():
            p[self.index("params", k)] = float(v)
        return p


def build_model(
    name: str,
    states: Sequence[str],
    inputs: Sequence[str],
    outputs: Sequence[str],
    params: Sequence[str],
    dynamics: Callable[[dict, dict, dict], Sequence | Mapping],
    observations: Callable[[dict, dict, dict], Sequence | Mapping],
    constants: Mapping[str, float] | None = None,
    defaults: Mapping[str, float] | None = None,
) -> OutputErrorModel:
    """Build an :class:`OutputErrorModel` from Python callables over CasADi ``SX`` symbols.

    ``dynamics(x, u, p)`` and ``observations(x, u, p)`` receive dicts name -> ``SX`` scalar and
    return either a sequence (in ``states`` / ``outputs`` order) or a mapping by name.
    """
    states, inputs = _check_names("state", states), _check_names("input", inputs)
    outputs, params = _check_names("output", outputs), _check_names("parameter", params)
    x = ca.SX.sym("x", len(states))
    u = ca.SX.sym("u", len(inputs))
    p = ca.SX.sym("p", len(params))
    xs = {n: x[i] for i, n in enumerate(states)}
    us = {n: u[i] for i, n in enumerate(inputs)}
    ps = {n: p[i] for i, n in enumerate(params)}

    def _collect(val, names, what):
        if isinstance(val, Mapping):
            missing = [n for n in names if n not in val]
            extra = [k for k in val if k not in names]
            if missing or extra:
                raise InputError(f"model {name!r}: {what} missing {missing}, unknown {extra}")
            val = [val[n] for n in names]
        val = list(val)
        if len(val) != len(names):
            raise InputError(f"model {name!r}: {what} returned {len(val)} entries, expected {len(names)}")
        return ca.vertcat(*[ca.SX(v) if not isinstance(v, ca.SX) else v for v in val])

    xdot = _collect(dynamics(xs, us, ps), states, "dynamics")
    y = _collect(observations(xs, us, ps), outputs, "observations")
    f = ca.Function("f", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
    g = ca.Function("g", [x, u, p], [y], ["x", "u", "p"], ["y"])
    return OutputErrorModel(name, states, inputs, outputs, params, f, g,
                            dict(constants or {}), dict(defaults or {}))
