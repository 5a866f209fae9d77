"""Exact linearisation of the nonlinear model at a trim point (CasADi Jacobians).

The result is the paper's Eqn 7 form: states ``u, alpha, theta, q, eta1..3, etadot1..3``
(``u`` = airspeed perturbation in ft/s), inputs ``delta1..4`` (rad) and ``thrust_coef``, and
outputs ``u, alpha, theta, q, az, nz, theta_cg, q_cg, a_plunge, a_plunge_cg`` (perturbations;
the ``_cg`` ones measured on the structure at the cg, Eqn 8).  Another vehicle of the family has
its own modes and surfaces (``eta1..N``, its surface names; :func:`paper_states`) and adds its
accelerometer outputs ``accel_<station>`` (:func:`linear_outputs`; the FFAD keeps the ten).  The altitude state of the nonlinear
model is dropped (its only effect, the density gradient, is outside the paper's model); pass
``keep_altitude=True`` to keep it.

:class:`Linearizer` builds the Jacobian functions once per model.  Its :meth:`a_of_v` returns a
CasADi function ``A(V, h, p)`` with the trim solved *inside* (root-finder), so that
``dA/dV`` includes the re-trim — what the flutter solver differentiates.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ffad_opt.eom import FFAD_LAYOUT, Layout, Model, outputs
from ffad_opt.trim import OperatingPoint, Trimmer

PAPER_STATES = ("u", "alpha", "theta", "q", "eta1", "eta2", "eta3", "etadot1", "etadot2", "etadot3")
PAPER_STATE_UNITS = ("ft/s", "rad", "rad", "rad/s", "-", "-", "-", "1/s", "1/s", "1/s")
LINEAR_OUTPUTS = ("u", "alpha", "theta", "q", "az", "nz", "theta_cg", "q_cg", "a_plunge", "a_plunge_cg")
LINEAR_OUTPUT_UNITS = ("ft/s", "rad", "rad", "rad/s", "ft/s^2", "g", "rad", "rad/s", "ft/s^2", "ft/s^2")


def paper_states(layout: Layout = FFAD_LAYOUT) -> tuple:
    """Linear states of a layout: ``u, alpha, theta, q, eta1..N, etadot1..N`` (:data:`PAPER_STATES`
    for the FFAD)."""
    return ("u", "alpha", "theta", "q") + layout.eta_names + layout.etadot_names


def paper_state_units(layout: Layout = FFAD_LAYOUT) -> tuple:
    return layout.state_units[:-1]


def linear_outputs(layout: Layout = FFAD_LAYOUT) -> tuple:
    """Linear outputs: :data:`LINEAR_OUTPUTS` and, for a vehicle whose accelerometer stations are
    not the FFAD's, its ``accel_<station>`` outputs (the FFAD's linear model keeps its ten)."""
    return LINEAR_OUTPUTS + (() if layout.stations == FFAD_LAYOUT.stations else layout.accel_outputs)


def linear_output_units(layout: Layout = FFAD_LAYOUT) -> tuple:
    return LINEAR_OUTPUT_UNITS + ("ft/s^2",) * (len(linear_outputs(layout)) - len(LINEAR_OUTPUTS))


def _out_index(layout: Layout) -> list:
    names = layout.output_names
    return [names.index(n) for n in ("airspeed",) + linear_outputs(layout)[1:]]


_OUT_INDEX = _out_index(FFAD_LAYOUT)


@dataclass(frozen=True)
class LinearModel:
    """Named continuous-time state-space model ``xdot = A x + B u, y = C x + D u``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple
    inputs: tuple
    outputs: tuple
    state_units: tuple
    input_units: tuple
    output_units: tuple
    description: str = ""
    condition: dict = field(default_factory=dict)
    #: ``F = dy/dxdot`` (outputs x states): the part of C and D that comes through the state
    #: derivative (``a_plunge_cg`` through the modal accelerations, ``a_plunge`` through alphadot).
    #: When states are removed (:func:`ffad_opt.reduce.truncate`) their derivatives vanish, and
    #: so must their part of the outputs.  ``None``: not known (no such correction).
    rate_feedthrough: np.ndarray | None = None

    def statespace(self):
        """As a python-control ``StateSpace`` with named signals."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, states=list(self.states), inputs=list(self.inputs),
                          outputs=list(self.outputs), name=self.description or "ffad")

    def index(self, kind: str, name: str) -> int:
        names = {"state": self.states, "input": self.inputs, "output": self.outputs}[kind]
        if name not in names:
            from ffad_opt.errors import InputError

            raise InputError(f"unknown {kind} {name!r}; {kind}s are {', '.join(names)}")
        return names.index(name)

    def siso(self, output: str, input: str, sign: float = 1.0):
        """(A, b, c, d) of one channel; ``sign=-1`` for the paper's "from negative elevator"."""
        i, j = self.index("output", output), self.index("input", input)
        return self.A, sign * self.B[:, [j]], self.C[[i], :], sign * self.D[[i]][:, [j]]

    def to_dict(self) -> dict:
        return {
            "description": self.description,
            "condition": self.condition,
            "states": list(self.states), "state_units": list(self.state_units),
            "inputs": list(self.inputs), "input_units": list(self.input_units),
            "outputs": list(self.outputs), "output_units": list(self.output_units),
            "A": self.A.tolist(), "B": self.B.tolist(), "C": self.C.tolist(), "D": self.D.tolist(),
        }


class Linearizer:
    """Jacobians of one model, built once."""

    def __init__(self, model: Model, trimmer: Trimmer | None = None):
        self.model = model
        self.trimmer = trimmer or Trimmer(model, model.vehicle.elevator)
        lay = self.layout = model.layout
        NX = self.nx = lay.nx  # noqa: N806
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", lay.nu)
        p = ca.SX.sym("p", model.p0.numel())
        f = model.f(x, u, p)
        g = model.g(x, u, p)
        self.jac = ca.Function("ffad_jac", [x, u, p],
                               [ca.jacobian(f, x), ca.jacobian(f, u), ca.jacobian(g, x), ca.jacobian(g, u)],
                               ["x", "u", "p"], ["A", "B", "C", "D"])
        xd = ca.SX.sym("xdot", NX)
        self._rate_jac = ca.Function("ffad_dy_dxdot", [x, u, p],
                                     [ca.jacobian(outputs(x, u, p, model.vehicle.thrust_model, xdot=xd,
                                                          layout=lay), xd)],
                                     ["x", "u", "p"], ["F"])

    def linearize(self, op: OperatingPoint, keep_altitude: bool = False) -> LinearModel:
        A, B, C, D = (np.array(m) for m in self.jac(op.x, op.u, op.p))
        F = np.array(self._rate_jac(op.x, op.u, op.p))
        lay, NX = self.layout, self.nx  # noqa: N806
        keep = list(range(NX)) if keep_altitude else list(range(NX - 1))
        states = paper_states(lay) + (("h",) if keep_altitude else ())
        units = paper_state_units(lay) + (("ft",) if keep_altitude else ())
        oi = _out_index(lay)
        return LinearModel(
            A=A[np.ix_(keep, keep)], B=B[keep, :], C=C[np.ix_(oi, keep)], D=D[oi, :],
            states=states, inputs=lay.input_names, outputs=linear_outputs(lay), state_units=units,
            input_units=lay.input_units, output_units=linear_output_units(lay),
            rate_feedthrough=F[np.ix_(oi, keep)],
            description=f"{op.vehicle} full-order, {op.altitude_ft:g} ft, {op.airspeed_fps:g} ft/s"
                        + (f", gamma {np.degrees(op.gamma_rad):g} deg" if op.gamma_rad else ""),
            condition={"vehicle": op.vehicle, "altitude_ft": op.altitude_ft, "airspeed_fps": op.airspeed_fps,
                       "gamma_deg": float(np.degrees(op.gamma_rad)), "trim_controls": list(op.controls)},
        )

    def trimmed_ab(self, V, h, p):
        """MX expressions (A, B) of the paper form at the level trim of (V, h) with parameters p.

        The trim is solved inside by the CasADi root-finder (started from the lift balance at
        (V, h)), so derivatives in V, h and p include the re-trim.
        """
        from ffad_opt.trim import lift_balance_guess

        tr = self.trimmer
        NX = self.nx  # noqa: N806
        cond = ca.vertcat(V, h, 0)
        fixed = ca.MX.zeros(len(self.layout.surfaces))
        z_guess = ca.vertcat(*lift_balance_guess(V, h, p, self.layout))
        z = tr.root_function()(z_guess, ca.vertcat(cond, fixed, p))
        x, u = tr.state_input_function()(z, cond, fixed)
        A, B = self.jac(x, u, p)[:2]
        return A[: NX - 1, : NX - 1], B[: NX - 1, :]

    def a_of_v(self) -> ca.Function:
        """CasADi Function ``(V, h, p) -> A`` (paper form, 10x10 for the FFAD) with the level trim solved inside.

        Differentiable in V, h and p (implicit-function derivatives of the root-finder).
        """
        V = ca.MX.sym("V")
        h = ca.MX.sym("h")
        p = ca.MX.sym("p", self.model.p0.numel())
        A, _ = self.trimmed_ab(V, h, p)
        return ca.Function("A_of_V", [V, h, p], [A], ["V", "h", "p"], ["A"])
