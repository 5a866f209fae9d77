"""Nonlinear longitudinal equations of motion of the FFAD family: rigid mean-axis body + N elastic modes.

The layout (number of elastic modes, the named symmetric surface pairs, the accelerometer
stations) comes from the vehicle (:class:`Layout`, :func:`layout_of`); the tables below are
written for the FFAD (3 modes, ``delta1..4``), whose names and order are the module constants
(:data:`STATE_NAMES`, :data:`INPUT_NAMES`, :data:`OUTPUT_NAMES`).  For N modes the states are
``V, alpha, theta, q, eta1..N, etadot1..N, h`` and the inputs the vehicle's surfaces, then
``thrust_coef``.

Everything here is a pure function of CasADi expressions; :func:`build_model` wraps them in
``casadi.Function`` objects with named inputs and outputs.  Units: ft, slug, lbf, s, rad
(see ``docs/conventions.md``).

States ``x`` (in this order; the first ten are the paper's Eqn 7 state vector, with the
surge perturbation ``u`` represented by the total airspeed ``V``):

====  =========  ========  ====================================================================
 #    name       unit      meaning
====  =========  ========  ====================================================================
 0    V          ft/s      airspeed of the mean-axis origin (the cg); u = V - V0 to first order
 1    alpha      rad       angle of attack of the mean-axis x axis
 2    theta      rad       pitch attitude of the mean axes
 3    q          rad/s     pitch rate of the mean axes
 4-6  eta1..3    -         free-vibration modal coordinates (Eqn 2; deflection positive down,
                           twist leading-edge up, per the paper)
 7-9  etadot1..3 1/s       modal rates
 10   h          ft        altitude (geometric), for the local density rho(h)
====  =========  ========  ====================================================================

Inputs ``u``: ``delta1..delta4`` (rad, symmetric surface-pair deflections, positive trailing
edge down) and ``thrust_coef`` (C_T = T / (qbar S), the propulsion command; see below).

Parameters ``p``: the vehicle's parameter vector in :data:`ffad_opt.vehicle.PARAMETER_NAMES`
order, so that any coefficient can be made free (identification, calibration).

Equations (wind-axis force equations, body pitch equation, Eqn 3 for the modes):

* ``m Vdot      = T cos(alpha+eps_T) - D - m g sin(theta - alpha)``
* ``m V alphadot = -T sin(alpha+eps_T) - L + m g cos(theta - alpha) + m V q``
* ``thetadot    = q``
* ``Iyy qdot    = M + z_T T cos(eps_T)``
* ``hdot        = V sin(theta - alpha)``
* ``etaddot_i   = -2 zeta_i omega_i etadot_i - omega_i^2 eta_i + Q_i / M_i``   (Eqn 3)

with ``qbar = rho(h) V^2 / 2`` (US Standard Atmosphere 1976), and the coefficient model of
Tables 3 and 5 (the "xV" columns of Table 5 divided by V, the q and alphadot derivatives per
``q cbar / 2V`` and ``alphadot cbar / 2V``)::

    CL  = CL0 + CL_alpha a + CL_q q c/2V + CL_alphadot adot c/2V + sum_j CL_dj d_j
          + sum_i (CL_eta_i eta_i + CL_etadotV_i etadot_i / V)
    CD  = CD0 + CD_alpha a + sum_j (CD_dj d_j + CD_deltasq_j d_j^2)    (no elastic drag, Sec. 5)
    Cm  = Cm0 + Cm_alpha a + Cm_q q c/2V + Cm_alphadot adot c/2V + sum_j Cm_dj d_j
          + sum_i (Cm_eta_i eta_i + Cm_etadotV_i etadot_i / V)
    CQi = C_Qi_0 + C_Qi_alpha a + C_Qi_qV q / V + sum_j C_Qi_dj d_j
          + sum_k (C_Qi_eta_k eta_k + C_Qi_etadotV_k etadot_k / V)
    L = qbar S CL,  D = qbar S CD,  M = qbar S c Cm,  Q_i = k_Q qbar S c CQi          (Eqns 4-6)

The alphadot terms make the alpha equation implicit; it is linear in alphadot and solved in
closed form (the ``V - Z_alphadot`` denominator of the classical form).  ``C_Qi_0`` (jig-shape generalized load, not given in the paper) is set so that the static modal
deflection is zero in level 1-g trim at the design condition (3000 ft, 60 ft/s): the paper's
linear model has no speed derivative of the generalized forces (no C_Q_u in Table 5), which
holds exactly when the trim generalized load vanishes.  Effective scalings
(``mass_scale``, ``inertia_scale``, ``modal_force_scale`` = k_Q) are 1 for the as-printed
vehicle and fitted for the default one (``scripts/calibrate.py``).  The mass scale multiplies
the mass used in both inertia and weight.

Propulsion: with ``thrust_model = "constant-thrust-coefficient"`` the thrust is
``T = C_T qbar S`` (C_T the input): thrust then varies with speed like drag, so the drag and
thrust speed effects cancel (X_u = 0), which is what reproduces the paper's slightly unstable
phugoid (NOTES.md).  With ``"constant-thrust"`` the input is the thrust in lbf.

Outputs ``y``: ``airspeed`` (ft/s), ``alpha`` (rad), ``theta`` (rad), ``q`` (rad/s),
``az`` (ft/s^2, specific force along body z at the cg, positive down, what an accelerometer
reads), ``nz`` (g, load factor positive up = -az/g), ``h`` (ft), ``thrust`` (lbf),
``drag`` (lbf), ``eta1..3``, and the attitude and rate measured on the structure at the cg
(Sec. 8, Eqn 8): ``theta_cg = theta + sum_i slope_cg_i eta_i``, ``q_cg = q + sum_i slope_cg_i
etadot_i`` (``slope_cg_i``: the mode's pitch slope there, identified from Eqn 8's zeros);
``a_plunge`` (ft/s^2) = ``V (alphadot - q)`` = ``-V gammadot``, the plunge (normal, stability-axis)
acceleration of the mean axes, positive down, and ``a_plunge_cg = a_plunge + sum_i
deflection_cg_i etaddot_i``, the paper's n_z "measured at the cg on the structure" (Eqn 8).

Structural accelerometers (``accel_cb_fwd``, ``accel_cb_aft``, ``accel_wing_fwd``,
``accel_wing_aft``; stations :data:`ffad_opt.vehicle.STATIONS`): the specific force along body z
at station s, ft/s^2, positive down, gravity included (what the accelerometer reads, like
``az``: about -g in level flight)::

    accel_s = az + x_aft_s qdot + sum_i deflection_s_i etaddot_i

``x_aft_s`` (``accel_<s>_x_aft_ft``) is the station's distance aft of the cg (nose-up pitch
acceleration pushes points aft of the cg down), ``deflection_s_i`` (``accel_<s>_deflection<i>``)
the mode's deflection there (ft per unit eta_i, positive down).  Neglected (second order for
small motions): the centripetal ``q^2`` terms (stations taken on the body x-y plane), the
Coriolis term (along x only) and the tilt of the sensor axis by the elastic rotation.

Gust (turbulence) input: ``alpha_g`` (rad), a gust angle of attack added to alpha wherever
alpha enters the aerodynamic coefficients (CL, CD, Cm and every C_Qi: lift, drag, moment and
modal generalized forces), *not* in the kinematics (the wind-axis resolution of weight and
thrust, the body-axis resolution of lift and drag in ``az``, ``hdot``, ``a_plunge``), and not in
the alphadot terms (quasi-steady, uniform gust: no penetration or lag).  ``alpha_g = 0`` (the
default) builds exactly the gust-free expressions.  :func:`build_gust_functions` gives
``f``/``g`` with the vertical gust velocity ``w_g`` (ft/s, positive up: an updraft raises
alpha) as a fourth input, ``alpha_g = w_g / V``; the gust itself is :mod:`ffad_opt.turbulence`.
"""
from __future__ import annotations

from dataclasses import dataclass

import functools

import casadi as ca

from ffad_opt import atmosphere
from ffad_opt.units import G0_FPS2, LB_IN2_TO_SLUG_FT2
from ffad_opt.vehicle import N_MODES, PARAMETER_NAMES, STATIONS, SURFACES, Vehicle, parameter_names


@dataclass(frozen=True)
class Layout:
    """The signal names of one vehicle layout: ``n_modes`` elastic modes, the named symmetric
    surface pairs ``surfaces`` (inputs, in order) and the accelerometer ``stations``.  Indices:
    states ``V alpha theta q`` (0-3), ``eta1..N`` (4..3+N), ``etadot1..N``, ``h`` (last)."""

    n_modes: int = N_MODES
    surfaces: tuple = SURFACES
    stations: tuple = STATIONS

    @property
    def eta_names(self) -> tuple:
        return tuple(f"eta{i}" for i in range(1, self.n_modes + 1))

    @property
    def etadot_names(self) -> tuple:
        return tuple(f"etadot{i}" for i in range(1, self.n_modes + 1))

    @property
    def state_names(self) -> tuple:
        return ("V", "alpha", "theta", "q") + self.eta_names + self.etadot_names + ("h",)

    @property
    def state_units(self) -> tuple:
        return ("ft/s", "rad", "rad", "rad/s") + ("-",) * self.n_modes + ("1/s",) * self.n_modes + ("ft",)

    @property
    def input_names(self) -> tuple:
        return self.surfaces + ("thrust_coef",)

    @property
    def input_units(self) -> tuple:
        return ("rad",) * len(self.surfaces) + ("-",)

    @property
    def accel_outputs(self) -> tuple:
        return tuple(f"accel_{s}" for s in self.stations)

    @property
    def output_names(self) -> tuple:
        return (("airspeed", "alpha", "theta", "q", "az", "nz", "h", "thrust", "drag") + self.eta_names
                + ("theta_cg", "q_cg", "a_plunge", "a_plunge_cg") + self.accel_outputs)

    @property
    def output_units(self) -> tuple:
        return (("ft/s", "rad", "rad", "rad/s", "ft/s^2", "g", "ft", "lbf", "lbf") + ("-",) * self.n_modes
                + ("rad", "rad/s", "ft/s^2", "ft/s^2") + ("ft/s^2",) * len(self.stations))

    @property
    def parameter_names(self) -> tuple:
        return parameter_names(self.n_modes, self.surfaces, self.stations)

    @property
    def nx(self) -> int:
        return 5 + 2 * self.n_modes

    @property
    def nu(self) -> int:
        return len(self.surfaces) + 1

    @property
    def thrust_index(self) -> int:
        """Index of ``thrust_coef`` in the input vector (after the surfaces)."""
        return len(self.surfaces)

    @property
    def h_index(self) -> int:
        return 4 + 2 * self.n_modes


FFAD_LAYOUT = Layout()


def layout_of(vehicle: Vehicle) -> Layout:
    """The layout of ``vehicle`` (its ``n_modes``, ``surfaces``, ``stations``)."""
    return Layout(vehicle.n_modes, tuple(vehicle.surfaces), tuple(vehicle.stations))


STATE_NAMES = FFAD_LAYOUT.state_names
STATE_UNITS = FFAD_LAYOUT.state_units
INPUT_NAMES = FFAD_LAYOUT.input_names
INPUT_UNITS = FFAD_LAYOUT.input_units
ACCEL_OUTPUTS = FFAD_LAYOUT.accel_outputs
OUTPUT_NAMES = FFAD_LAYOUT.output_names
OUTPUT_UNITS = FFAD_LAYOUT.output_units
NX, NU = len(STATE_NAMES), len(INPUT_NAMES)


@functools.lru_cache(maxsize=32)
def _index_of(names: tuple) -> dict:
    return {n: i for i, n in enumerate(names)}


class P:
    """Named access to a parameter vector ``p`` (CasADi or numeric) in the order ``names``
    (a vehicle's :attr:`~ffad_opt.vehicle.Vehicle.parameter_names`; the FFAD's by default)."""

    def __init__(self, p, names: tuple = PARAMETER_NAMES):
        self._p = p
        self._index = _index_of(tuple(names))

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return self._p[self._index[name]]

    def __getitem__(self, name):
        return self._p[self._index[name]]


def mass_properties(p: P):
    """Effective mass (slug) and pitch inertia (slug ft^2) from Table 1 and the scalings."""
    m = p.weight_lbf / G0_FPS2 * p.mass_scale
    iyy = p.Iyy_lbin2 * LB_IN2_TO_SLUG_FT2 * p.inertia_scale
    return m, iyy


def aero_coefficients(x, u, p: P, alphadot, alpha_g=0, layout: Layout = FFAD_LAYOUT):
    """CL, CD, Cm and the modal coefficients CQ (list of N) at state x, input u, given alphadot.

    ``alpha_g`` (rad): gust angle of attack, added to alpha in every coefficient (module doc)."""
    N_MODES, SURFACES = layout.n_modes, layout.surfaces  # noqa: N806 (this vehicle's layout)
    V, alpha, q = x[0], x[1], x[3]
    if not _is_zero(alpha_g):
        alpha = alpha + alpha_g
    eta = [x[4 + i] for i in range(N_MODES)]
    etadot = [x[4 + N_MODES + i] for i in range(N_MODES)]
    d = [u[j] for j in range(len(SURFACES))]
    c2v = p.cbar_ft / (2 * V)
    cl = p.CL0 + p.CL_alpha * alpha + p.CL_q * q * c2v + p.CL_alphadot * alphadot * c2v
    cm = p.Cm0 + p.Cm_alpha * alpha + p.Cm_q * q * c2v + p.Cm_alphadot * alphadot * c2v
    cd = p.CD0 + p.CD_alpha * alpha
    for j, s in enumerate(SURFACES):
        cl += p[f"CL_{s}"] * d[j]
        cm += p[f"Cm_{s}"] * d[j]
        cd += p[f"CD_{s}"] * d[j] + p[f"CD_deltasq{j + 1}"] * d[j] ** 2
    for i in range(1, N_MODES + 1):
        cl += p[f"CL_eta{i}"] * eta[i - 1] + p[f"CL_etadotV{i}"] * etadot[i - 1] / V
        cm += p[f"Cm_eta{i}"] * eta[i - 1] + p[f"Cm_etadotV{i}"] * etadot[i - 1] / V
    cq = []
    for i in range(1, N_MODES + 1):
        c = p[f"C_Q{i}_0"] + p[f"C_Q{i}_alpha"] * alpha + p[f"C_Q{i}_qV"] * q / V
        for j, s in enumerate(SURFACES):
            c += p[f"C_Q{i}_{s}"] * d[j]
        for k in range(1, N_MODES + 1):
            c += p[f"C_Q{i}_eta{k}"] * eta[k - 1] + p[f"C_Q{i}_etadotV{k}"] * etadot[k - 1] / V
        cq.append(c)
    return cl, cd, cm, cq


def _is_zero(value) -> bool:
    """True for a plain number equal to 0 (the gust-free default; expressions are never skipped)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value == 0


def thrust_lbf(u, qbar, p: P, thrust_model: str, layout: Layout = FFAD_LAYOUT):
    if thrust_model == "constant-thrust-coefficient":
        return u[layout.thrust_index] * qbar * p.S_ft2
    return u[layout.thrust_index]


def dynamics(x, u, p_vec, thrust_model: str = "constant-thrust-coefficient", alpha_g=0,
             layout: Layout = FFAD_LAYOUT):
    """State derivative xdot = f(x, u, p) and a dict of intermediate quantities (all CasADi).

    ``alpha_g`` (rad): gust angle of attack in the aerodynamic coefficients only (module doc).
    ``layout``: the vehicle's modes, surfaces and stations (:func:`layout_of`)."""
    N_MODES = layout.n_modes  # noqa: N806
    p = P(p_vec, layout.parameter_names)
    V, alpha, theta, q, h = x[0], x[1], x[2], x[3], x[layout.h_index]
    eta = [x[4 + i] for i in range(N_MODES)]
    etadot = [x[4 + N_MODES + i] for i in range(N_MODES)]
    m, iyy = mass_properties(p)
    g = G0_FPS2
    rho = atmosphere.density_slugft3(h)
    qbar = 0.5 * rho * V**2
    S, c = p.S_ft2, p.cbar_ft
    eps = p.thrust_incidence_deg * ca.pi / 180
    T = thrust_lbf(u, qbar, p, thrust_model, layout)
    gamma = theta - alpha
    # Lift and moment without the alphadot terms, then the alphadot terms (linear in alphadot).
    cl0, cd, cm0, _ = aero_coefficients(x, u, p, 0, alpha_g, layout)
    c2v = c / (2 * V)
    # m V adot = -T sin(a+eps) - qbar S (cl0 + CL_alphadot c2v adot) + m g cos(gamma) + m V q
    alphadot = (-T * ca.sin(alpha + eps) - qbar * S * cl0 + m * g * ca.cos(gamma) + m * V * q) / (
        m * V + qbar * S * p.CL_alphadot * c2v)
    cl, cd, cm, cq = aero_coefficients(x, u, p, alphadot, alpha_g, layout)
    L, D, M = qbar * S * cl, qbar * S * cd, qbar * S * c * cm
    Vdot = (T * ca.cos(alpha + eps) - D - m * g * ca.sin(gamma)) / m
    qdot = (M + p.thrust_offset_z_ft * T * ca.cos(eps)) / iyy
    hdot = V * ca.sin(gamma)
    etaddot = []
    for i in range(1, N_MODES + 1):
        Qi = p.modal_force_scale * qbar * S * c * cq[i - 1]
        w, z, Mi = p[f"omega{i}"], p[f"zeta{i}"], p[f"M{i}"]
        etaddot.append(-2 * z * w * etadot[i - 1] - w**2 * eta[i - 1] + Qi / Mi)
    xdot = ca.vertcat(Vdot, alphadot, q, qdot, *etadot, *etaddot, hdot)
    # Specific force along body z at the cg (accelerometer, positive down).
    az = (-L * ca.cos(alpha) - D * ca.sin(alpha) - T * ca.sin(eps)) / m
    extra = dict(qbar=qbar, L=L, D=D, M=M, T=T, CL=cl, CD=cd, Cm=cm, CQ=cq, az=az, mass=m, iyy=iyy, rho=rho)
    return xdot, extra


def outputs(x, u, p_vec, thrust_model: str = "constant-thrust-coefficient", xdot=None, alpha_g=0,
            layout: Layout = FFAD_LAYOUT):
    """The output vector y (the layout's ``output_names``).  ``xdot``: use this state derivative
    in the outputs that depend on it (alphadot, pitch and modal accelerations) instead of f(x, u),
    e.g. a symbol, to differentiate y with respect to the state derivative (ffad_opt.linearize).
    ``alpha_g``: gust angle of attack (rad, module doc)."""
    n = layout.n_modes
    xdot_f, e = dynamics(x, u, p_vec, thrust_model, alpha_g, layout)
    xdot = xdot_f if xdot is None else xdot
    p = P(p_vec, layout.parameter_names)
    a_plunge = x[0] * (xdot[1] - x[3])
    # x[3 + i]: eta_i, x[3 + n + i]: etadot_i, xdot[3 + n + i]: etaddot_i (i = 1..n)
    a_plunge_cg = a_plunge + sum(p[f"deflection_cg{i}"] * xdot[3 + n + i] for i in range(1, n + 1))
    theta_cg = x[2] + sum(p[f"slope_cg{i}"] * x[3 + i] for i in range(1, n + 1))
    q_cg = x[3] + sum(p[f"slope_cg{i}"] * x[3 + n + i] for i in range(1, n + 1))
    # structural accelerometers: z specific force at each station (module doc)
    accel = [e["az"] + p[f"accel_{s}_x_aft_ft"] * xdot[3]
             + sum(p[f"accel_{s}_deflection{i}"] * xdot[3 + n + i] for i in range(1, n + 1))
             for s in layout.stations]
    return ca.vertcat(x[0], x[1], x[2], x[3], e["az"], -e["az"] / G0_FPS2, x[layout.h_index], e["T"], e["D"],
                      *[x[4 + i] for i in range(n)], theta_cg, q_cg, a_plunge, a_plunge_cg, *accel)


@dataclass(frozen=True)
class Model:
    """CasADi functions of the nonlinear model for one vehicle.

    ``f(x, u, p) -> xdot`` and ``g(x, u, p) -> y`` take the full parameter vector ``p``;
    ``p0`` is the vehicle's value of it.
    """

    vehicle: Vehicle
    f: ca.Function
    g: ca.Function
    p0: ca.DM

    @property
    def layout(self) -> Layout:
        return layout_of(self.vehicle)

    @property
    def state_names(self):
        return self.layout.state_names

    @property
    def input_names(self):
        return self.layout.input_names

    @property
    def output_names(self):
        return self.layout.output_names


def build_gust_functions(vehicle: Vehicle) -> tuple[ca.Function, ca.Function]:
    """``f(x, u, p, w_g) -> xdot`` and ``g(x, u, p, w_g) -> y`` with a vertical gust ``w_g``
    (ft/s, positive up) entering as ``alpha_g = w_g / V`` (module doc).  ``w_g = 0`` gives the
    values of :func:`build_model`'s ``f`` and ``g``."""
    lay = layout_of(vehicle)
    x = ca.SX.sym("x", lay.nx)
    u = ca.SX.sym("u", lay.nu)
    p = ca.SX.sym("p", len(lay.parameter_names))
    wg = ca.SX.sym("w_g")
    ag = wg / x[0]
    xdot, _ = dynamics(x, u, p, vehicle.thrust_model, ag, lay)
    y = outputs(x, u, p, vehicle.thrust_model, alpha_g=ag, layout=lay)
    f = ca.Function("ffad_f_gust", [x, u, p, wg], [xdot], ["x", "u", "p", "w_g"], ["xdot"])
    g = ca.Function("ffad_g_gust", [x, u, p, wg], [y], ["x", "u", "p", "w_g"], ["y"])
    return f, g


def build_model(vehicle: Vehicle) -> Model:
    """Build the CasADi functions (SX, expanded) for ``vehicle``."""
    lay = layout_of(vehicle)
    x = ca.SX.sym("x", lay.nx)
    u = ca.SX.sym("u", lay.nu)
    p = ca.SX.sym("p", len(lay.parameter_names))
    xdot, _ = dynamics(x, u, p, vehicle.thrust_model, layout=lay)
    y = outputs(x, u, p, vehicle.thrust_model, layout=lay)
    f = ca.Function("ffad_f", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
    g = ca.Function("ffad_g", [x, u, p], [y], ["x", "u", "p"], ["y"])
    return Model(vehicle=vehicle, f=f, g=g, p0=ca.DM(vehicle.vector()))
