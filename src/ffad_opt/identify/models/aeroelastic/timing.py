"""The timing elements (:mod:`ffad_opt.timing`) in an FFAD identification: which are active for a
log, their start values and bounds when freed, and the wrapped :class:`~ffad_opt.identify.core.model.OutputErrorModel`.

* Output elements (output delay, sensor filter per sensor group) act on every log.
* Input elements (servo, input delay) act only when the log's surface columns are *commands*
  (``# surface_columns: commands``, :func:`ffad_opt.flightlog.surface_columns`); with measured
  deflections (the default of every log) they are not applied: a nonzero value is noted, a
  freed one is refused (it has no effect on such a log).
* A freed element that is none (0) starts at :func:`ffad_opt.timing.free_start` with the bounds
  :func:`ffad_opt.timing.free_bounds` unless the problem gives them; the Pade orders and the RK4
  substeps are chosen for the bounds (:meth:`ffad_opt.timing.Plan.fastest_radps`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import casadi as ca

from ffad_opt import timing as _timing
from ffad_opt.errors import IdentificationError

from ...core.model import OutputErrorModel

__all__ = ["TimingSetup", "timing_setup", "with_timing", "is_timing_name", "without_input_elements"]


def is_timing_name(name: str, surfaces: Sequence[str]) -> bool:
    return name in _timing.timing_names(surfaces)


@dataclass(frozen=True)
class TimingSetup:
    """The active elements of an identification: ``plan``, the element values (start values of
    the freed ones), default ``bounds`` of the freed ones and ``notes``."""

    plan: _timing.Plan = field(default_factory=_timing.Plan)
    values: Mapping[str, float] = field(default_factory=dict)
    bounds: Mapping[str, tuple] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def empty(self) -> bool:
        return self.plan.empty

    def substeps(self, dt: float) -> int:
        """RK4 substeps per sample the elements need (0 when there are none)."""
        if self.plan.empty:
            return 0
        w = self.plan.fastest_radps(self.values, self.bounds)
        return max(1, int(math.ceil(w * dt / _timing.STEP_OMEGA_H)))


def without_input_elements(values: Mapping[str, float], free: Sequence[str], names, notes: list, why: str,
                           how: str, remedy: str) -> dict:
    """``values`` with the servo and input-delay elements at zero for a record whose surface
    columns are deflections, not commands (they do not act on it): freeing one is an error,
    one set in the vehicle is a note in ``notes``.  ``why`` says what the columns are,
    ``how`` how that is known, ``remedy`` what else to do (the messages of the caller's record)."""
    inputs_named = [n for n in names if n.startswith(("servo_", "input_delay"))]
    bad = [f for f in free if f in inputs_named]
    if bad:
        raise IdentificationError(f"{', '.join(bad)}: {why}{how}, so servo and input-delay elements do not act on "
                                  f"it; free output elements only, or {remedy}")
    on = sorted(k for k in inputs_named if values.get(k, 0.0) > 0)
    if on:
        notes.append(f"{', '.join(on)} not applied: {why}")
    return {k: (0.0 if k in inputs_named else v) for k, v in values.items()}


def timing_setup(vehicle, surfaces: Sequence[str], outputs: Sequence[str], free: Sequence[str], dt: float,
                 commands: bool, start: Mapping[str, float] | None = None,
                 fixed: Mapping[str, float] | None = None,
                 bounds: Mapping[str, tuple] | None = None) -> TimingSetup:
    """The :class:`TimingSetup` for logs sampled at ``dt`` with these fitted ``outputs``;
    ``commands``: the surface columns are commands (else measured deflections)."""
    names = set(_timing.timing_names(surfaces))
    values = {**dict(getattr(vehicle, "timing", {})),
              **{k: float(v) for k, v in (fixed or {}).items() if k in names},
              **{k: float(v) for k, v in (start or {}).items() if k in names}}
    values = _timing.check_values(values, surfaces, "timing")
    free_t = [f for f in free if f in names]
    notes = []
    if not commands:
        values = without_input_elements(values, free_t, names, notes, "the log's surface columns are measured "
                                        "deflections", " (no '# surface_columns: commands' line)",
                                        "mark a log of commands")
    bnds = {}
    for k in free_t:
        if not values.get(k, 0.0) > 0:
            values[k] = _timing.free_start(k, 0.0, dt)
            notes.append(f"{k} is freed from none: started at {values[k]:g} {_timing.unit_of(k)}")
        given = (bounds or {}).get(k)
        b = tuple(given) if given is not None and all(math.isfinite(x) for x in given) else None
        bnds[k] = b if b is not None else _timing.free_bounds(k, values[k])
        if not bnds[k][0] > 0:
            bnds[k] = (max(bnds[k][0], 1e-3 * values[k]), bnds[k][1])
    groups = _timing.sensor_groups(outputs)
    pl = _timing.plan(values, surfaces, groups, free=free_t, nyquist_radps=math.pi / dt, bounds=bnds)
    return TimingSetup(pl, values, bnds, tuple(notes))


def with_timing(model: OutputErrorModel, setup: TimingSetup) -> tuple[OutputErrorModel, ca.Function | None]:
    """``model`` with the elements of ``setup`` (states and parameters appended), and the
    steady-state completion ``steady(x, u, p) -> x`` (None when there are none: ``model`` itself)."""
    if setup.empty:
        return model, None
    aug = _timing.augment(model.f, model.g, setup.plan, model.inputs, model.outputs)
    pl = setup.plan
    m = OutputErrorModel(model.name, model.states + pl.state_names, model.inputs, model.outputs,
                         model.params + pl.param_names, aug.f, aug.g, constants=model.constants,
                         defaults={**dict(model.defaults), **{n: setup.values[n] for n in pl.param_names}})
    return m, aug.steady
