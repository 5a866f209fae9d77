"""Trim: steady flight at a given altitude, airspeed and flight-path angle.

What is fixed, free and targeted (python-control ``find_operating_point`` style):

* fixed: altitude ``h``, airspeed ``V``, flight-path angle ``gamma`` (default 0, level),
  pitch rate ``q = 0``, modal rates ``etadot = 0``, the surfaces that are not trim controls
  (zero by default);
* free: angle of attack ``alpha`` (and ``theta = alpha + gamma``), the trim surface
  (the vehicle's elevator, ``delta3`` for the FFAD, by default), the thrust coefficient, and
  the static elastic deflections ``eta1..N``;
* targeted: ``Vdot = alphadot = qdot = 0`` and ``etaddot_i = 0`` (3 + N equations; six for
  the FFAD).  Surfaces, modes and names follow the vehicle's layout (``ffad_opt.eom.Layout``).

:class:`Trimmer` builds the CasADi root-finder (Newton on exact Jacobians) once per model;
:meth:`Trimmer.trim` is then a sub-millisecond call.  :meth:`Trimmer.optimal` solves an
optimal trim with IPOPT: a user-chosen set of surfaces, an objective (minimum drag or minimum
deflection) and deflection bounds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ffad_opt import atmosphere
from ffad_opt.eom import FFAD_LAYOUT, Layout, Model, dynamics
from ffad_opt.errors import InputError, TrimError

EQUATIONS = ("Vdot", "alphadot", "qdot", "etaddot1", "etaddot2", "etaddot3")


def equation_names(layout: Layout = FFAD_LAYOUT) -> tuple:
    """The trim equations of a layout: ``Vdot, alphadot, qdot, etaddot1..N`` (:data:`EQUATIONS`
    for the FFAD)."""
    return ("Vdot", "alphadot", "qdot") + tuple(f"etaddot{i}" for i in range(1, layout.n_modes + 1))
RESIDUAL_TOL = 1e-9
OBJECTIVES = ("min-drag", "min-deflection")


@dataclass(frozen=True)
class OperatingPoint:
    """A trimmed flight condition: full nonlinear state ``x`` and input ``u`` (model units)."""

    altitude_ft: float
    airspeed_fps: float
    gamma_rad: float
    x: np.ndarray
    u: np.ndarray
    p: np.ndarray
    residuals: dict
    vehicle: str
    controls: tuple = ("delta3",)
    info: dict = field(default_factory=dict)
    layout: Layout = FFAD_LAYOUT

    @property
    def residual_norm(self) -> float:
        return float(np.linalg.norm(list(self.residuals.values())))

    def as_dict(self) -> dict:
        """The JSON shape of ``ffad-opt trim --json`` (units in every key)."""
        x, u, lay = self.x, self.u, self.layout
        p = dict(zip(lay.parameter_names, self.p))
        rho = float(atmosphere.density_slugft3(self.altitude_ft))
        qbar = 0.5 * rho * self.airspeed_fps**2
        it = lay.thrust_index
        thrust = float(u[it] * qbar * p["S_ft2"]) if self.info.get("thrust_model", "constant-thrust-coefficient") == "constant-thrust-coefficient" else float(u[it])
        return {
            "vehicle": self.vehicle,
            "altitude_ft": self.altitude_ft,
            "airspeed_fps": self.airspeed_fps,
            "airspeed_kt": self.airspeed_fps / 1.6878098571011957,
            "gamma_deg": math.degrees(self.gamma_rad),
            "dynamic_pressure_psf": qbar,
            "alpha_deg": math.degrees(x[1]),
            "theta_deg": math.degrees(x[2]),
            "controls_deg": {s: math.degrees(u[j]) for j, s in enumerate(lay.surfaces)},
            "trim_controls": list(self.controls),
            "thrust_lbf": thrust,
            "thrust_coef": float(u[it]),
            "eta": [float(v) for v in x[4:4 + lay.n_modes]],
            "residuals": {k: float(v) for k, v in self.residuals.items()},
            "residual_norm": self.residual_norm,
            **{k: v for k, v in self.info.items() if k != "thrust_model"},
        }


def check_condition(altitude_ft: float, airspeed_fps: float, gamma_deg: float = 0.0) -> None:
    atmosphere.check_altitude(altitude_ft)
    if not (isinstance(airspeed_fps, (int, float)) and math.isfinite(airspeed_fps) and airspeed_fps > 0):
        raise InputError(f"airspeed_fps={airspeed_fps!r} must be a positive finite number")
    a = float(atmosphere.speed_of_sound_fps(altitude_ft))
    if airspeed_fps >= a:   # also keeps V**2 and the dynamic pressure finite (1e300 ft/s overflowed)
        raise InputError(f"airspeed_fps={airspeed_fps:g} is at or above the speed of sound ({a:.1f} ft/s at "
                         f"{altitude_ft:g} ft); the model's aerodynamics are incompressible (low Mach)")
    if not (math.isfinite(gamma_deg) and abs(gamma_deg) < 60):
        raise InputError(f"gamma_deg={gamma_deg!r} must be finite and within +-60 deg")


def lift_balance_guess(V, h, p, layout: Layout = FFAD_LAYOUT) -> list:
    """Start of the trim Newton iteration ``[alpha, delta, C_T, eta1..N]``: alpha from the rigid
    lift balance at (V, h) with parameters ``p`` (numbers or CasADi expressions)."""
    from ffad_opt.eom import P

    pp = P(p, layout.parameter_names)
    qbar = 0.5 * atmosphere.density_slugft3(h) * V**2
    alpha = (pp.weight_lbf * pp.mass_scale / (qbar * pp.S_ft2) - pp.CL0) / pp.CL_alpha
    return [alpha, 0.0, 0.005] + [0.0] * layout.n_modes


def mode_count(v) -> int:
    """Number of elastic modes of a parameter dict (its ``omega<i>`` entries)."""
    n = 0
    while f"omega{n + 1}" in v:
        n += 1
    return n


def modal_stiffness(v, qbar: float) -> tuple[np.ndarray, float]:
    """Static modal stiffness ``K = diag(omega^2 M) - k_Q qbar S c C_Q_eta`` (lbf ft) and the
    generalized-force factor ``k_Q qbar S c`` at dynamic pressure ``qbar`` (psf)."""
    n = mode_count(v)
    k = v["modal_force_scale"] * qbar * v["S_ft2"] * v["cbar_ft"]
    K = np.diag([v[f"omega{i}"] ** 2 * v[f"M{i}"] for i in range(1, n + 1)]) - k * np.array(
        [[v[f"C_Q{i}_eta{j}"] for j in range(1, n + 1)] for i in range(1, n + 1)])
    return K, k


def divergence_dynamic_pressure(v) -> float:
    """Dynamic pressure (psf) of static aeroelastic divergence: the smallest qbar > 0 with
    det(diag(omega^2 M) - k_Q qbar S c C_Q_eta) = 0, where the trim refuses (``inf`` if none).
    The modal stiffness depends on qbar only, so the divergence speed at altitude h is
    ``sqrt(2 qbar_div / rho(h))``."""
    K0, _ = modal_stiffness(v, 0.0)
    G = K0 - modal_stiffness(v, 1.0)[0]          # k_Q S c C_Q_eta: K(qbar) = K0 - qbar G
    mu = np.linalg.eigvals(np.linalg.solve(K0, G))   # det(K0 - q G) = 0  <=>  1/q an eigenvalue
    real = mu[(np.abs(mu.imag) <= 1e-12 * max(1.0, np.abs(mu).max())) & (mu.real > 0)].real
    return float(1.0 / real.max()) if real.size else math.inf


def static_stiffness_eigenvalues(v: dict, qbar: float) -> np.ndarray:
    """Eigenvalues (1/s^2) of M^-1 (diag(omega^2 M) - k_Q qbar S c C_Q_eta): all positive below divergence."""
    K, _ = modal_stiffness(v, qbar)
    Minv = np.diag([1.0 / v[f"M{i}"] for i in range(1, mode_count(v) + 1)])
    return np.sort(np.linalg.eigvals(Minv @ K).real)


class Trimmer:
    """Trim solver for one model (root-finder built once; calls are cheap)."""

    def __init__(self, model: Model, control: str | None = None):
        lay = self.layout = model.layout
        control = model.vehicle.elevator if control is None else control
        if control not in lay.surfaces:
            raise InputError(f"trim control {control!r} is not a surface; choose one of {', '.join(lay.surfaces)}")
        self.model = model
        self.control = control
        self._jc = lay.surfaces.index(control)
        n, ns = lay.n_modes, len(lay.surfaces)
        self.equations = equation_names(lay)
        z = ca.SX.sym("z", 3 + n)                 # alpha, delta_c, CT, eta1..N
        cond = ca.SX.sym("cond", 3)               # V, h, gamma
        fixed_u = ca.SX.sym("fixed_u", ns)        # the other surfaces (rad)
        p = ca.SX.sym("p", len(lay.parameter_names))
        x, u = self._assemble(z, cond, fixed_u)
        xdot, extra = dynamics(x, u, p, model.vehicle.thrust_model, layout=lay)
        res = ca.vertcat(xdot[0], xdot[1], xdot[3], *[xdot[4 + n + i] for i in range(n)])
        self._residual = ca.Function("trim_res", [z, ca.vertcat(cond, fixed_u, p)], [res])
        self._rf = ca.rootfinder("trim", "newton", self._residual,
                                 {"abstol": 1e-12, "max_iter": 50, "error_on_fail": False})
        self._extra = ca.Function("trim_extra", [z, cond, fixed_u, p], [extra["D"], extra["qbar"]])
        self._assemble_f = ca.Function("assemble", [z, cond, fixed_u], list(self._assemble(z, cond, fixed_u)))

    def _assemble(self, z, cond, fixed_u):
        V, h, gamma = cond[0], cond[1], cond[2]
        alpha = z[0]
        n = self.layout.n_modes
        x = ca.vertcat(V, alpha, alpha + gamma, 0, z[3:3 + n], ca.SX.zeros(n), h)
        du = [fixed_u[j] for j in range(len(self.layout.surfaces))]
        du[self._jc] = z[1]
        u = ca.vertcat(*du, z[2])
        return x, u

    def residual_function(self) -> ca.Function:
        """CasADi Function (z, [V, h, gamma, fixed_u, p]) -> the 3 + N trim residuals."""
        return self._residual

    def root_function(self) -> ca.Function:
        """The CasADi root-finder (z_guess, [V, h, gamma, fixed_u, p]) -> z; differentiable."""
        return self._rf

    def state_input_function(self) -> ca.Function:
        """CasADi Function ``(z, [V, h, gamma], fixed_u) -> (x, u)``: the model state (level
        attitude ``theta = alpha + gamma``, ``q = 0``, static ``eta = z[3:]``, ``etadot = 0``)
        and inputs (``z[1]`` on the trim control, ``fixed_u`` on the other surfaces, ``C_T =
        z[2]``) of the trim unknowns ``z = [alpha, delta_control, C_T, eta1..N]``.  Callable on
        numbers or on CasADi symbols (e.g. to build the trimmed ``A(V, h)`` symbolically)."""
        return self._assemble_f

    def initial_guess(self, V: float, h: float) -> np.ndarray:
        return np.array(lift_balance_guess(V, h, np.asarray(self.model.p0, float).ravel(), self.layout), float)

    def trim(self, altitude_ft: float, airspeed_fps: float, gamma_deg: float = 0.0,
             fixed_deg: dict | None = None, p=None, z0=None, check_limits: bool = True) -> OperatingPoint:
        check_condition(altitude_ft, airspeed_fps, gamma_deg)
        SURFACES = self.layout.surfaces  # noqa: N806
        fixed = np.zeros(len(SURFACES))
        for name, val in (fixed_deg or {}).items():
            if name not in SURFACES:
                raise InputError(f"unknown surface {name!r}; surfaces are {', '.join(SURFACES)}")
            if name == self.control:
                raise InputError(f"{name} is the trim control and cannot also be fixed")
            fixed[SURFACES.index(name)] = math.radians(val)
        pv = np.asarray(self.model.p0 if p is None else p, dtype=float).ravel()
        cond = np.array([airspeed_fps, altitude_ft, math.radians(gamma_deg)])
        arg = np.concatenate([cond, fixed, pv])
        z_init = self.initial_guess(airspeed_fps, altitude_ft) if z0 is None else np.asarray(z0, float)
        z = np.array(self._rf(z_init, arg)).ravel()
        res = np.array(self._residual(z, arg)).ravel()
        return self._finish(z, cond, fixed, pv, res, check_limits, (self.control,), {})

    def _finish(self, z, cond, fixed, pv, res, check_limits, controls, info):
        lay = self.layout
        v = dict(zip(lay.parameter_names, pv))
        residuals = dict(zip(self.equations, res))
        if not np.all(np.isfinite(z)) or not np.all(np.isfinite(res)):
            raise TrimError(f"trim at {cond[1]:g} ft, {cond[0]:g} ft/s diverged (non-finite solution)")
        worst = max(residuals, key=lambda k: abs(residuals[k]))
        if abs(residuals[worst]) > RESIDUAL_TOL:
            raise TrimError(f"trim at {cond[1]:g} ft, {cond[0]:g} ft/s did not converge: "
                            f"equation {worst} residual {residuals[worst]:.3e} > {RESIDUAL_TOL:g}")
        x, u = (np.array(a).ravel() for a in self._assemble_f(z, cond, fixed))
        if check_limits:
            amax = v["alpha_max_deg"]
            a_deg = math.degrees(x[1])
            if abs(a_deg) > 90:
                raise TrimError(f"untrimmable at {cond[1]:g} ft, {cond[0]:g} ft/s: no steady-flight trim exists "
                                f"(the equilibrium equations give alpha = {a_deg:.1f} deg)")
            if abs(a_deg) > amax:
                raise TrimError(
                    f"untrimmable at {cond[1]:g} ft, {cond[0]:g} ft/s: alpha = {a_deg:.2f} deg exceeds "
                    f"the alpha limit {amax:g} deg (alpha_max_deg; {self._why_alpha(z, cond, fixed, pv)})")
            dmax = v["delta_max_deg"]
            for j, s in enumerate(lay.surfaces):
                if abs(math.degrees(u[j])) > dmax + 1e-9:
                    raise TrimError(
                        f"untrimmable at {cond[1]:g} ft, {cond[0]:g} ft/s: {s} = {math.degrees(u[j]):.2f} deg "
                        f"exceeds the surface limit +-{dmax:g} deg (delta_max_deg)")
            if not (0.0 <= u[lay.thrust_index] <= v["CT_max"]):
                raise TrimError(
                    f"untrimmable at {cond[1]:g} ft, {cond[0]:g} ft/s: thrust coefficient {u[lay.thrust_index]:.4f} outside "
                    f"[0, {v['CT_max']:g}] (CT_max; Vdot equation needs that thrust)")
        D, qbar = (float(a) for a in self._extra(z, cond, fixed, pv))
        if check_limits:
            lam = static_stiffness_eigenvalues(v, qbar)
            if lam.min() <= 0:
                raise TrimError(
                    f"untrimmable at {cond[1]:g} ft, {cond[0]:g} ft/s: above the static aeroelastic divergence "
                    f"speed (dynamic pressure {qbar:.2f} psf; the aerodynamic stiffness of the modes exceeds "
                    "their structural stiffness, so the equilibrium is statically unstable)")
        info = {"drag_lbf": D, "thrust_model": self.model.vehicle.thrust_model, **info}
        return OperatingPoint(altitude_ft=float(cond[1]), airspeed_fps=float(cond[0]), gamma_rad=float(cond[2]),
                              x=x, u=u, p=pv, residuals=residuals, vehicle=self.model.vehicle.name,
                              controls=controls, info=info, layout=lay)

    def _why_alpha(self, z, cond, fixed, pv) -> str:
        """'too slow' where alpha falls with speed; otherwise lift is being lost to elasticity."""
        c2 = np.array(cond, float)
        c2[0] *= 1.01
        z2 = np.array(self._rf(z, np.concatenate([c2, fixed, pv]))).ravel()
        if not np.all(np.isfinite(z2)) or abs(z2[0]) >= abs(z[0]):
            return ("too fast: the trim angle of attack grows with airspeed here, lift being lost to elastic "
                    "deflection (beyond the static-aeroelastic limits of the model)")
        return "too slow for this flight condition"

    # ------------------------------------------------------------------ optimal trim
    def optimal(self, altitude_ft: float, airspeed_fps: float, surfaces=None, objective: str = "min-drag",
                bounds_deg: tuple[float, float] | None = None, gamma_deg: float = 0.0, p=None,
                fixed_deg: dict | None = None) -> OperatingPoint:
        """Optimal trim over ``surfaces`` with IPOPT; the other surfaces are held at ``fixed_deg``
        (deg, by name; zero when not given).  A surface cannot be both free and fixed.

        ``objective``: ``min-drag`` (drag force, lbf) or ``min-deflection`` (sum of squared
        deflections).  ``bounds_deg`` defaults to +-delta_max_deg of the vehicle.
        """
        check_condition(altitude_ft, airspeed_fps, gamma_deg)
        if objective not in OBJECTIVES:
            raise InputError(f"unknown objective {objective!r}; choose one of {', '.join(OBJECTIVES)}")
        lay = self.layout
        SURFACES, N_MODES, ns = lay.surfaces, lay.n_modes, len(lay.surfaces)  # noqa: N806
        surfaces = SURFACES if surfaces is None else tuple(surfaces)
        bad = [s for s in surfaces if s not in SURFACES]
        if bad or not surfaces:
            raise InputError(f"unknown surface(s) {', '.join(bad) or '(none given)'}; surfaces are {', '.join(SURFACES)}")
        fixed_deg = dict(fixed_deg or {})
        for name in fixed_deg:
            if name not in SURFACES:
                raise InputError(f"unknown surface {name!r}; surfaces are {', '.join(SURFACES)}")
            if name in surfaces:
                raise InputError(f"{name} is free in the optimal trim and cannot also be fixed; "
                                 "leave it out of the free surfaces to hold it")
        held = [math.radians(float(fixed_deg.get(s, 0.0))) for s in SURFACES]
        pv = np.asarray(self.model.p0 if p is None else p, dtype=float).ravel()
        v = dict(zip(lay.parameter_names, pv))
        lo, hi = bounds_deg if bounds_deg is not None else (-v["delta_max_deg"], v["delta_max_deg"])
        if not lo < hi:
            raise InputError(f"deflection bounds {lo:g}:{hi:g} deg are empty")
        w = ca.SX.sym("w", 1 + ns + 1 + N_MODES)   # alpha, surfaces, CT, eta
        V, h, gamma = airspeed_fps, altitude_ft, math.radians(gamma_deg)
        alpha = w[0]
        ie = 2 + ns                                 # first eta in w
        x = ca.vertcat(V, alpha, alpha + gamma, 0, w[ie:ie + N_MODES], ca.SX.zeros(N_MODES), h)
        u = w[1:ie]
        xdot, extra = dynamics(x, u, ca.DM(pv), self.model.vehicle.thrust_model, layout=lay)
        g = ca.vertcat(xdot[0], xdot[1], xdot[3], *[xdot[4 + N_MODES + i] for i in range(N_MODES)])
        J = extra["D"] if objective == "min-drag" else ca.sumsqr(u[:ns])
        amax = math.radians(v["alpha_max_deg"])
        lbw = [-amax] + [math.radians(lo) if s in surfaces else held[j] for j, s in enumerate(SURFACES)] + [0.0] \
            + [-10.0] * N_MODES
        ubw = [amax] + [math.radians(hi) if s in surfaces else held[j] for j, s in enumerate(SURFACES)] \
            + [v["CT_max"]] + [10.0] * N_MODES
        solver = ca.nlpsol("opt_trim", "ipopt", {"x": w, "f": J, "g": g},
                           {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                            "ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12})
        guess = self.trim(altitude_ft, airspeed_fps, gamma_deg, fixed_deg, p=pv,
                          check_limits=False) if self.control in surfaces else None
        w0 = np.zeros(w.numel())
        if guess is not None:
            w0[0] = guess.x[1]; w0[1:1 + ns] = guess.u[:ns]; w0[1 + ns] = guess.u[ns]; w0[ie:] = guess.x[4:4 + N_MODES]
        else:
            w0[0] = self.initial_guess(V, h)[0]; w0[1 + ns] = 0.005
        w0 = np.clip(w0, lbw, ubw)
        sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0, ubg=0)
        stats = solver.stats()
        wopt = np.array(sol["x"]).ravel()
        res = np.array(sol["g"]).ravel()
        status = stats.get("return_status", "")
        at_bound = [s for j, s in enumerate(SURFACES) if s in surfaces and
                    min(abs(wopt[1 + j] - lbw[1 + j]), abs(wopt[1 + j] - ubw[1 + j])) < 1e-6]
        if not stats.get("success", False):
            raise TrimError(f"optimal trim at {h:g} ft, {V:g} ft/s failed ({status}); "
                            f"surfaces at their bounds: {', '.join(at_bound) or 'none'}; "
                            f"largest equilibrium residual {self.equations[int(np.argmax(abs(res)))]}")
        # Polish with Newton on the equilibrium equations holding the optimal surface mix fixed.
        cond = np.array([V, h, gamma])
        jc = int(np.argmax([abs(wopt[1 + j]) if s in surfaces else -1 for j, s in enumerate(SURFACES)]))
        polisher = self if SURFACES[jc] == self.control else Trimmer(self.model, SURFACES[jc])
        fixed = wopt[1:1 + ns].copy()
        fixed[jc] = 0.0
        z0 = np.concatenate([[wopt[0], wopt[1 + jc], wopt[1 + ns]], wopt[ie:]])
        arg = np.concatenate([cond, fixed, pv])
        z = np.array(polisher._rf(z0, arg)).ravel()
        res = np.array(polisher._residual(z, arg)).ravel()
        warnings = []
        if at_bound:
            warnings.append(
                f"{', '.join(at_bound)} at the deflection bounds: the optimum is bound-limited"
                + (" (the drag model is linear in alpha and in each deflection, Table 3, with no drag-polar "
                   f"curvature; set CD_deltasq1..{ns} for an interior optimum)" if objective == "min-drag" else ""))
        info = {"objective": objective, "objective_value": float(sol["f"]), "ipopt_status": status,
                "bounds_deg": [lo, hi], "surfaces_at_bounds": at_bound, "warnings": warnings,
                "fixed_deg": {k: float(val) for k, val in fixed_deg.items()}}
        return polisher._finish(z, cond, fixed, pv, res, True, surfaces, info)
