"""Timing and sensor-filter elements: servos, pure delays and first-order sensor filters as a
layer around any model ``f(x, u, p)``, ``g(x, u, p)`` (the equations themselves are not touched).

Elements (vehicle file ``[timing]`` table, ``docs/identification.md`` "Timing elements")
    * **servo** between a surface command and its deflection, per surface: first order
      ``tau delta' = v - delta`` (``servo_tau_s``) and/or second order
      ``delta'' = omega^2 (v - delta) - 2 zeta omega delta'`` (``servo_omega_radps``,
      ``servo_zeta``), in series when both are set;
    * **input delay** per surface: ``v(t) = u(t - tau_in)`` (``input_delay_s``);
    * **output delay** per sensor group: ``y_meas(t) = y(t - tau_out)`` (``output_delay_s``);
    * **sensor filter** per sensor group, first order, cut-off ``f_c`` (``sensor_filter_hz``):
      ``y_f' = 2 pi f_c (y - y_f)``.

    Every name has a shared form and a specific one that overrides it for one surface or group:
    ``servo_tau_s`` / ``servo_tau_<surface>_s``, ``servo_omega_radps`` /
    ``servo_omega_<surface>_radps``, ``servo_zeta`` / ``servo_zeta_<surface>``,
    ``input_delay_s`` / ``input_delay_<surface>_s``, ``output_delay_s`` /
    ``output_delay_<group>_s``, ``sensor_filter_hz`` / ``sensor_filter_<group>_hz`` (groups
    :data:`GROUPS`: ``body`` = air data and IMU channels, ``structural`` = the structural
    accelerometers).  A value 0 (or absent) means "none".  An element that is none and not
    freed adds **no state and no expression**: the wrapped functions are the model's own, so
    results are bitwise those without the layer.

Method
    Servos and filters are states.  A delay is its diagonal Pade approximant of order ``n``
    (``e^{-s tau} ~ D(-s tau) / D(s tau)``), realised as a cascade of first- and second-order
    all-pass sections (well conditioned for any order; ``n`` states per delayed signal) whose
    coefficients are expressions of ``tau``, so every derivative with respect to ``tau`` is the
    exact CasADi derivative of the approximant.  The order is the smallest with a phase error
    of at most ``tol_rad`` (:data:`PADE_TOL_RAD`) at the Nyquist frequency of the record for the
    largest delay the element may take (its value, or its upper bound when freed): the error
    falls as ``(omega tau)^(2n+1)``, so below Nyquist it is much smaller still.  The all-pass
    sections have unit gain at every frequency; only the phase is approximated.

Augmentation
    Extra states are appended after the model's states (input elements first, then output
    elements, in surface / output order), extra parameters after the model's parameters (one
    per distinct element parameter name).  :func:`steady_state` gives the extra states at
    equilibrium (servo at its command, filter at its input, the Pade sections at their DC
    values), so a trimmed initial state stays trimmed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from ffad_opt.errors import InputError

__all__ = ["GROUPS", "PADE_TOL_RAD", "MAX_PADE_ORDER", "UNITS", "timing_names", "unit_of", "check_values",
           "split_overrides", "pade_poles", "pade_order", "pade_phase_error", "Element", "Plan", "plan",
           "augment", "steady_state", "Augmented", "free_start", "free_bounds", "sensor_groups",
           "TimedModel", "timed_model", "describe", "SIM_PADE_TOL_RAD", "STEP_OMEGA_H", "specific_name"]

GROUPS = ("body", "structural")
"""Sensor groups of the output elements."""
PADE_TOL_RAD = 1e-2
"""Phase error of a delay's Pade approximant at the Nyquist frequency (rad) that sets its order."""
SIM_PADE_TOL_RAD = 1e-4
"""The same for ``simulate`` (a truth closer to a pure delay than the identification model)."""
STEP_OMEGA_H = 0.75
"""Largest |eigenvalue| x RK4 step of an element (as for the elastic modes, ``identify.ffad``)."""
MAX_PADE_ORDER = 10
"""Highest Pade order (10 states per delayed signal; beyond it a delay is too long for the rate)."""

#: shared name -> (unit, kind)
_SHARED = {"servo_tau_s": "s", "servo_omega_radps": "rad/s", "servo_zeta": "-", "input_delay_s": "s",
           "output_delay_s": "s", "sensor_filter_hz": "Hz"}
UNITS = dict(_SHARED)


def _specific(shared: str, target: str) -> str:
    for suffix in ("_s", "_radps", "_hz"):
        if shared.endswith(suffix):
            return f"{shared[:-len(suffix)]}_{target}{suffix}"
    return f"{shared}_{target}"


def specific_name(shared: str, target: str) -> str:
    """The per-surface / per-group form of a shared element name (``input_delay_s``, ``delta_mid``
    -> ``input_delay_delta_mid_s``)."""
    return _specific(shared, target)


def timing_names(surfaces: Sequence[str], groups: Sequence[str] = GROUPS) -> tuple[str, ...]:
    """Every valid element name for these surfaces and sensor groups."""
    names = list(_SHARED)
    for base in ("servo_tau_s", "servo_omega_radps", "servo_zeta", "input_delay_s"):
        names += [_specific(base, s) for s in surfaces]
    for base in ("output_delay_s", "sensor_filter_hz"):
        names += [_specific(base, g) for g in groups]
    return tuple(names)


def unit_of(name: str) -> str:
    """The unit of an element name (from its suffix)."""
    return "s" if name.endswith("_s") else "rad/s" if name.endswith("_radps") else "Hz" if name.endswith("_hz") \
        else "-"


def _unknown(names, valid) -> str | None:
    bad = [n for n in names if n not in valid]
    if not bad:
        return None
    import difflib

    hints = [m for n in bad for m in difflib.get_close_matches(n, valid, 1)]
    return (f"unknown timing element(s) {', '.join(bad)}" + (f" (did you mean {', '.join(hints)}?)" if hints else "")
            + f"; the names are {', '.join(_SHARED)} and their per-surface / per-group forms")


def check_values(values: Mapping[str, float], surfaces: Sequence[str], where: str = "timing") -> dict:
    """``values`` as floats, validated: known names, finite, non-negative; a second-order servo
    needs a positive damping.  Raises :class:`InputError` naming the entry."""
    valid = timing_names(surfaces)
    msg = _unknown(values, valid)
    if msg:
        raise InputError(f"{where}: {msg}")
    out = {}
    for k, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{where}: {k} must be a finite number, got {v!r}")
        if v < 0:
            raise InputError(f"{where}: {k} = {v!r} must be non-negative ({unit_of(k)}; 0 = none)")
        out[k] = float(v)
    return out


def split_overrides(overrides: Mapping[str, float], surfaces: Sequence[str]) -> tuple[dict, dict]:
    """``(vehicle parameter overrides, timing overrides)`` of a ``--set`` mapping."""
    valid = set(timing_names(surfaces))
    return ({k: v for k, v in overrides.items() if k not in valid},
            {k: v for k, v in overrides.items() if k in valid})


# ------------------------------------------------------------------------------------------
# Pade approximant of e^{-s} (tau = 1)
# ------------------------------------------------------------------------------------------
def pade_poles(n: int) -> np.ndarray:
    """Poles of the [n/n] Pade approximant of ``e^{-s}`` (all in the left half plane)."""
    c = [math.factorial(2 * n - k) * math.factorial(n) / (math.factorial(2 * n) * math.factorial(k)
                                                          * math.factorial(n - k)) for k in range(n + 1)]
    return np.roots(c[::-1])


def pade_phase_error(n: int, x: float) -> float:
    """|phase error| (rad) of the order-``n`` approximant at ``omega tau = x``."""
    s = 1j * x
    h = np.prod([(-s - p) / (s - p) for p in pade_poles(n)])
    return float(abs(np.angle(h * np.exp(1j * x))))


def pade_order(delay_s: float, nyquist_radps: float, tol_rad: float = PADE_TOL_RAD) -> int:
    """Smallest order whose phase error at ``nyquist_radps`` is at most ``tol_rad`` for this delay."""
    x = float(delay_s) * float(nyquist_radps)
    for n in range(1, MAX_PADE_ORDER + 1):
        if pade_phase_error(n, x) <= tol_rad:
            return n
    raise InputError(f"a delay of {delay_s:g} s is {x:.3g} rad at the record's Nyquist frequency "
                     f"({nyquist_radps / (2 * math.pi):g} Hz): beyond a Pade approximant of order {MAX_PADE_ORDER} "
                     f"(phase error {tol_rad:g} rad); give a shorter delay (or bound) or a lower sample rate")


def _sections(n: int):
    """``[(kind, a or (sigma, m2))]`` of the normalised all-pass cascade."""
    out = []
    for p in sorted(pade_poles(n), key=lambda z: (abs(z.imag) > 1e-9, z.imag)):
        if abs(p.imag) <= 1e-9 * max(1.0, abs(p)):
            out.append(("real", float(-p.real)))
        elif p.imag > 0:
            out.append(("pair", (float(-p.real), float(abs(p) ** 2))))
    return out


# ------------------------------------------------------------------------------------------
# the plan: which elements are active, with which parameter
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Element:
    """One active element: ``kind`` (servo1, servo2, delay, filter), the input or output it acts
    on (``target``), its parameter names (``params``) and, for a delay, the Pade ``order``."""

    kind: str
    target: str
    side: str           # "input" or "output"
    params: tuple[str, ...]
    order: int = 0

    @property
    def n_states(self) -> int:
        return {"servo1": 1, "servo2": 2, "filter": 1}.get(self.kind, self.order)


@dataclass(frozen=True)
class Plan:
    """The active elements (in augmentation order) and their parameter names."""

    elements: tuple[Element, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def empty(self) -> bool:
        return not self.elements

    @property
    def param_names(self) -> tuple[str, ...]:
        seen = []
        for e in self.elements:
            seen += [p for p in e.params if p not in seen]
        return tuple(seen)

    @property
    def state_names(self) -> tuple[str, ...]:
        out = []
        for e in self.elements:
            if e.kind == "servo1":
                out.append(f"servo_{e.target}")
            elif e.kind == "servo2":
                out += [f"servo2_{e.target}", f"servo2_{e.target}_rate"]
            elif e.kind == "filter":
                out.append(f"filter_{e.target}")
            else:
                pre = "delay_in" if e.side == "input" else "delay_out"
                out += [f"{pre}_{e.target}_{k + 1}" for k in range(e.order)]
        return tuple(out)

    def fastest_radps(self, values: Mapping[str, float], bounds: Mapping[str, tuple] | None = None) -> float:
        """Largest eigenvalue magnitude of the elements (1/s) over their values and bounds (for the
        RK4 step: the smallest time constants, the largest frequencies)."""
        bounds = bounds or {}

        def lo(k):
            return min([values[k]] + [b for b in bounds.get(k, ()) if b > 0])

        def hi(k):
            return max([values[k]] + [b for b in bounds.get(k, ()) if math.isfinite(b)])
        w = 0.0
        for e in self.elements:
            if e.kind == "servo1":
                w = max(w, 1.0 / lo(e.params[0]))
            elif e.kind == "servo2":
                om, z = hi(e.params[0]), hi(e.params[1])
                w = max(w, om * (z + math.sqrt(max(z * z - 1.0, 0.0))) if z > 1 else om)
            elif e.kind == "filter":
                w = max(w, 2 * math.pi * hi(e.params[0]))
            else:
                w = max(w, float(np.max(np.abs(pade_poles(e.order)))) / lo(e.params[0]))
        return w


def _resolve(values: Mapping[str, float], shared: str, target: str) -> str:
    spec = _specific(shared, target)
    return spec if spec in values else shared


def plan(values: Mapping[str, float], surfaces: Sequence[str], outputs: Mapping[str, str], *,
         free: Sequence[str] = (), nyquist_radps: float | None = None,
         bounds: Mapping[str, tuple] | None = None, tol_rad: float = PADE_TOL_RAD) -> Plan:
    """The active elements for element ``values`` (validated, absent = 0), the model's
    ``surfaces`` (input names) and ``outputs`` (sensor output name -> group).  An element is
    active when its parameter is positive or in ``free``; a delay needs ``nyquist_radps`` (its
    Pade order is chosen for its value, or its upper bound in ``bounds`` when freed)."""
    free = set(free)
    bounds = bounds or {}
    values = dict(values)
    free &= set(timing_names(surfaces))     # the other free names are the model's own

    def active(name):
        return values.get(name, 0.0) > 0 or name in free

    def delay_order(name):
        tau = max([values.get(name, 0.0)] + [b for b in bounds.get(name, ()) if math.isfinite(b)])
        if nyquist_radps is None:
            raise InputError("a delay element needs the record's sample rate")
        return pade_order(tau, nyquist_radps, tol_rad) if tau > 0 else 1

    els = []
    for s in surfaces:
        d = _resolve(values, "input_delay_s", s)
        if active(d):
            els.append(Element("delay", s, "input", (d,), delay_order(d)))
        t = _resolve(values, "servo_tau_s", s)
        if active(t):
            els.append(Element("servo1", s, "input", (t,)))
        om = _resolve(values, "servo_omega_radps", s)
        if active(om):
            z = _resolve(values, "servo_zeta", s)
            if not (values.get(z, 0.0) > 0 or z in free):
                raise InputError(f"timing: {om} needs a positive damping {z} (second-order servo)")
            els.append(Element("servo2", s, "input", (om, z)))
    for o, grp in outputs.items():
        fc = _resolve(values, "sensor_filter_hz", grp)
        if active(fc):
            els.append(Element("filter", o, "output", (fc,)))
        d = _resolve(values, "output_delay_s", grp)
        if active(d):
            els.append(Element("delay", o, "output", (d,), delay_order(d)))
    return Plan(tuple(els))


# ------------------------------------------------------------------------------------------
# the augmented functions
# ------------------------------------------------------------------------------------------
def _delay_rhs(z, v, tau, order):
    """(zdot list, output) of the all-pass cascade of ``order`` for the delay ``tau``."""
    dz, k = [], 0
    for kind, c in _sections(order):
        if kind == "real":
            a = c / tau
            dz.append(-a * z[k] + v)
            v = 2 * a * z[k] - v
            k += 1
        else:
            sig, m2 = c[0] / tau, c[1] / tau ** 2
            dz += [z[k + 1], -m2 * z[k] - 2 * sig * z[k + 1] + v]
            v = v - 4 * sig * z[k + 1]
            k += 2
    return dz, v


def _delay_steady(v, tau, order):
    zs = []
    for kind, c in _sections(order):
        if kind == "real":
            zs.append(tau * v / c)
        else:
            zs += [tau ** 2 * v / c[1], 0 * v]
    return zs


@dataclass(frozen=True)
class Augmented:
    """``f``, ``g`` of the augmented model (states: the model's, then :attr:`Plan.state_names`;
    parameters: the model's, then :attr:`Plan.param_names`) and ``steady(x, u, p) -> x`` (the
    extra states at equilibrium for the model states of ``x`` and the input ``u``)."""

    f: ca.Function
    g: ca.Function
    steady: ca.Function
    plan: Plan = field(default_factory=Plan)


def _parts(f: ca.Function, g: ca.Function, pl: Plan, input_names, output_names):
    nx, nu, npar = f.size1_in(0), f.size1_in(1), f.size1_in(2)
    nz, nt = sum(e.n_states for e in pl.elements), len(pl.param_names)
    x, u, p = ca.SX.sym("x", nx + nz), ca.SX.sym("u", nu), ca.SX.sym("p", npar + nt)
    return nx, nu, npar, nz, x, u, p


def augment(f: ca.Function, g: ca.Function, pl: Plan, input_names: Sequence[str],
            output_names: Sequence[str]) -> Augmented:
    """Wrap ``f(x, u, p)``, ``g(x, u, p)`` with the elements of ``pl`` (module doc).  An empty
    plan returns ``f`` and ``g`` themselves."""
    input_names, output_names = list(input_names), list(output_names)
    if pl.empty:
        x = ca.SX.sym("x", f.size1_in(0))
        u, p = ca.SX.sym("u", f.size1_in(1)), ca.SX.sym("p", f.size1_in(2))
        return Augmented(f, g, ca.Function("timing_steady", [x, u, p], [x], ["x", "u", "p"], ["x_steady"]), pl)
    nx, nu, npar, nz, x, u, p = _parts(f, g, pl, input_names, output_names)
    xb, z, pb = x[:nx], x[nx:], p[:npar]
    par = {n: p[npar + i] for i, n in enumerate(pl.param_names)}
    ue = [u[j] for j in range(nu)]
    dz, k = [], 0
    for e in (e for e in pl.elements if e.side == "input"):
        j = input_names.index(e.target)
        zi = [z[k + i] for i in range(e.n_states)]
        if e.kind == "delay":
            d, ue[j] = _delay_rhs(zi, ue[j], par[e.params[0]], e.order)
        elif e.kind == "servo1":
            d, ue[j] = [(ue[j] - zi[0]) / par[e.params[0]]], zi[0]
        else:
            om, ze = par[e.params[0]], par[e.params[1]]
            d, ue[j] = [zi[1], om ** 2 * (ue[j] - zi[0]) - 2 * ze * om * zi[1]], zi[0]
        dz += d
        k += e.n_states
    uev = ca.vertcat(*ue)
    y = g(xb, uev, pb)
    yo = [y[i] for i in range(y.shape[0])]
    for e in (e for e in pl.elements if e.side == "output"):
        i = output_names.index(e.target)
        zi = [z[k + m] for m in range(e.n_states)]
        if e.kind == "filter":
            d, yo[i] = [2 * math.pi * par[e.params[0]] * (yo[i] - zi[0])], zi[0]
        else:
            d, yo[i] = _delay_rhs(zi, yo[i], par[e.params[0]], e.order)
        dz += d
        k += e.n_states
    fa = ca.Function(f.name() + "_timed", [x, u, p], [ca.vertcat(f(xb, uev, pb), *dz)], ["x", "u", "p"],
                     [f.name_out(0)])
    ga = ca.Function(g.name() + "_timed", [x, u, p], [ca.vertcat(*yo)], ["x", "u", "p"], [g.name_out(0)])
    # steady state: every element at its DC value (unit gain), in the same order
    ys = g(xb, u, pb)
    zs = []
    for e in pl.elements:
        v = u[input_names.index(e.target)] if e.side == "input" else ys[output_names.index(e.target)]
        if e.kind == "delay":
            zs += _delay_steady(v, par[e.params[0]], e.order)
        elif e.kind == "servo2":
            zs += [v, 0 * v]
        else:
            zs.append(v)
    st = ca.Function("timing_steady", [x, u, p], [ca.vertcat(xb, *zs)], ["x", "u", "p"], ["x_steady"])
    return Augmented(fa.expand(), ga.expand(), st.expand(), pl)


def steady_state(aug: Augmented, x_model, u, p) -> np.ndarray:
    """The augmented initial state (numbers) for the model state ``x_model`` at input ``u``."""
    nz = sum(e.n_states for e in aug.plan.elements)
    x = np.concatenate([np.asarray(x_model, float).ravel(), np.zeros(nz)])
    return np.asarray(aug.steady(x, np.asarray(u, float), np.asarray(p, float))).ravel()


# ------------------------------------------------------------------------------------------
# identification: start values and bounds of freed elements
# ------------------------------------------------------------------------------------------
def free_start(name: str, value: float, dt_s: float) -> float:
    """Start of a freed element: its value, or (none, 0) one sample interval for a time constant or
    delay, half the Nyquist frequency for a filter, 1.5 rad/sample... (see docs)."""
    if value > 0:
        return float(value)
    if name.endswith("_hz"):
        return 0.25 / dt_s
    if name.endswith("_radps"):
        return 0.5 * math.pi / dt_s
    if name.startswith("servo_zeta"):
        return 0.7
    return float(dt_s)


def free_bounds(name: str, start: float) -> tuple[float, float]:
    """Default bounds of a freed element: a factor of 2 either side of its start (the Pade order
    and the RK4 step are chosen for them; give wider ones in a problem file when needed)."""
    return (0.5 * start, 2.0 * start)


# ------------------------------------------------------------------------------------------
# a wrapped simulation model (ffad_opt.record_integrator.Simulator takes any .f / .g / .vehicle)
# ------------------------------------------------------------------------------------------
def sensor_groups(outputs: Sequence[str], structural_prefix: str = "accel_") -> dict[str, str]:
    """``{output: group}``: the structural accelerometers (names starting ``structural_prefix``)
    in ``structural``, every other sensor output in ``body``."""
    return {o: ("structural" if o.startswith(structural_prefix) else "body") for o in outputs}


@dataclass(frozen=True)
class TimedModel:
    """A simulation model (``f``, ``g``, ``vehicle``) with timing elements: ``base`` is the wrapped
    model, ``aug`` the :class:`Augmented` functions, ``values`` the element values (in the order of
    ``plan.param_names`` they are appended to ``p``)."""

    base: object
    aug: Augmented
    values: Mapping[str, float]

    @property
    def f(self):
        return self.aug.f

    @property
    def g(self):
        return self.aug.g

    @property
    def vehicle(self):
        return self.base.vehicle

    @property
    def plan(self) -> Plan:
        return self.aug.plan

    def parameters(self, p) -> np.ndarray:
        """The model's ``p`` followed by the element values."""
        return np.concatenate([np.asarray(p, float).ravel(), [self.values[n] for n in self.plan.param_names]])


def timed_model(base, pl: Plan, values: Mapping[str, float], input_names: Sequence[str],
                output_names: Sequence[str]) -> TimedModel:
    """``base`` (with ``f``, ``g``) wrapped by the elements of ``pl`` (:func:`augment`)."""
    return TimedModel(base, augment(base.f, base.g, pl, input_names, output_names),
                      {n: float(values.get(n, 0.0)) for n in pl.param_names})


def describe(pl: Plan, values: Mapping[str, float]) -> str:
    """One line: the active elements and their values (``none`` for an empty plan)."""
    if pl.empty:
        return "none"
    groups: dict = {}
    for e in pl.elements:
        groups.setdefault((e.kind, e.params, e.order), []).append(e.target)
    parts = []
    for (kind, params, order), targets in groups.items():
        v = ", ".join(f"{n}={values.get(n, 0.0):g}" for n in params)
        parts.append(f"{kind} on {','.join(targets)} ({v}{f', Pade order {order}' if kind == 'delay' else ''})")
    return "; ".join(parts)
