"""The linear model of the next test point and the sensitivities of its frequency response.

At the test condition (airspeed ``V``, altitude ``h``) the identified vehicle (parameters
``theta`` among them, the rest fixed) is trimmed level, its timing elements (servos, delays,
sensor filters of the vehicle's ``[timing]`` table, :mod:`ffad_opt.timing`) are put around it
and it is linearised: ``x' = A x + B u``, ``y = C x + D u`` with the inputs ``u`` = the
surfaces (rad) and the vertical gust ``w_g`` (ft/s).  The trim depends on ``theta`` (the
trim unknowns ``z`` solve ``R(z, theta) = 0``), so the exact total derivatives are

    dM/dtheta = dM/dtheta|_z + dM/dz  dz/dtheta,   dz/dtheta = -R_z^-1 R_theta

for ``M`` each of ``A, B, C, D`` (CasADi SX Jacobians, second derivatives of the equations of
motion).  The frequency response ``H(jw) = C (jw I - A)^-1 B + D`` and its sensitivities

    dH/dtheta_k = dC_k X + C (jw I - A)^-1 (dA_k X + dB_k) + dD_k,   X = (jw I - A)^-1 B

follow by one batched complex solve per frequency.  Units: the model's (ft, s, rad, ft/s^2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ffad_opt.errors import InputError

__all__ = ["OUTPUT_ALIASES", "PointModel", "point_model"]

OUTPUT_ALIASES = {"altitude": "h"}
"""Identification output name -> model output name (``identify`` reports ``altitude``)."""


@dataclass(frozen=True)
class PointModel:
    """Linear model at one condition with its parameter derivatives (``k`` = len(names))."""

    names: tuple              # theta
    theta: np.ndarray         # values (vehicle units)
    surfaces: tuple           # input columns 0..ns-1 (rad); column ns is w_g (ft/s)
    outputs: tuple            # output rows (model names)
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dA: np.ndarray            # (k, n, n)
    dB: np.ndarray            # (k, n, m)
    dC: np.ndarray            # (k, p, n)
    dD: np.ndarray            # (k, p, m)
    airspeed_fps: float
    altitude_ft: float
    trim_deg: dict            # surface -> trim deflection (deg)

    def response(self, omega_radps):
        """(H (nf, p, m), dH (nf, k, p, m)) at the frequencies ``omega_radps`` (rad/s)."""
        w = np.atleast_1d(np.asarray(omega_radps, float))
        n = self.A.shape[0]
        k, m = len(self.names), self.B.shape[1]
        Z = 1j * w[:, None, None] * np.eye(n)[None] - self.A[None]
        X = np.linalg.solve(Z, np.broadcast_to(self.B, (w.size,) + self.B.shape).astype(complex))
        H = np.einsum("pn,fnm->fpm", self.C, X) + self.D[None]
        Y = np.einsum("knj,fjm->fnkm", self.dA, X) + self.dB.transpose(1, 0, 2)[None]   # (nf, n, k, m)
        S = np.linalg.solve(Z, Y.reshape(w.size, n, k * m)).reshape(w.size, n, k, m)
        dH = (np.einsum("kpn,fnm->fkpm", self.dC, X) + np.einsum("pn,fnkm->fkpm", self.C, S)
              + self.dD[None])
        return H, dH


def point_model(vehicle, names, airspeed_fps: float, altitude_ft: float, outputs, rate_hz: float) -> PointModel:
    """:class:`PointModel` of ``vehicle`` (its parameters at their values, ``names`` the
    sensitivity parameters) trimmed level at (``airspeed_fps``, ``altitude_ft``), for the model
    ``outputs`` (names of :attr:`ffad_opt.eom.Layout.output_names`) and the timing elements of
    the vehicle's file at a record of ``rate_hz`` (its Nyquist frequency sets the Pade orders)."""
    from ffad_opt import timing as _timing
    from ffad_opt.eom import build_gust_functions, layout_of
    from ffad_opt.eom import build_model
    from ffad_opt.trim import Trimmer, lift_balance_guess

    lay = layout_of(vehicle)
    names = tuple(names)
    bad = [n for n in names if n not in lay.parameter_names]
    if bad:
        raise InputError(f"parameter(s) {', '.join(bad)} are not parameters of vehicle {vehicle.name!r}")
    outputs = tuple(OUTPUT_ALIASES.get(o, o) for o in outputs)
    badout = [o for o in outputs if o not in lay.output_names]
    if badout:
        raise InputError(f"output(s) {', '.join(badout)} are not outputs of vehicle {vehicle.name!r}")
    model = build_model(vehicle)
    tr = Trimmer(model, vehicle.elevator)
    op = tr.trim(float(altitude_ft), float(airspeed_fps))     # TrimError / InputError on a bad condition
    fw, gw = build_gust_functions(vehicle)
    nx, nu = lay.nx, lay.nu
    npar = len(lay.parameter_names)
    # gust as the last input column (ffad_opt.record_integrator.GustModel's form)
    xs, us, ps = ca.SX.sym("x", nx), ca.SX.sym("u", nu + 1), ca.SX.sym("p", npar)
    f3 = ca.Function("f_gust", [xs, us, ps], [fw(xs, us[:nu], ps, us[nu])])
    g3 = ca.Function("g_gust", [xs, us, ps], [gw(xs, us[:nu], ps, us[nu])])
    tvals = _timing.check_values(dict(getattr(vehicle, "timing", {})), lay.surfaces, "timing")
    sensors = _timing.sensor_groups(tuple(o for o in ("airspeed", "alpha", "theta", "q", "nz", "h")) + lay.accel_outputs)
    tplan = _timing.plan(tvals, lay.surfaces, sensors, nyquist_radps=math.pi * float(rate_hz))
    aug = _timing.augment(f3, g3, tplan, lay.input_names + ("w_g",), lay.output_names)
    tpar = np.array([tvals.get(n, 0.0) for n in tplan.param_names], float)

    theta = ca.SX.sym("theta", len(names))
    pv = ca.SX(ca.DM(np.asarray(vehicle.vector(), float)))
    idx = [lay.parameter_names.index(n) for n in names]
    for j, i in enumerate(idx):
        pv[i] = theta[j]
    p_ext = ca.vertcat(pv, ca.DM(tpar)) if tpar.size else pv
    z = ca.SX.sym("z", 3 + lay.n_modes)
    cond = ca.DM([float(airspeed_fps), float(altitude_ft), 0.0])
    fixed = ca.DM.zeros(len(lay.surfaces))
    R = tr.residual_function()(z, ca.vertcat(cond, fixed, pv))
    x, u = tr.state_input_function()(z, cond, fixed)
    u_ext = ca.vertcat(u, 0)
    x_ext = aug.steady(ca.vertcat(x, ca.SX.zeros(sum(e.n_states for e in tplan.elements))), u_ext, p_ext)
    xa, ua = ca.SX.sym("xa", x_ext.shape[0]), ca.SX.sym("ua", nu + 1)
    fa, ga = aug.f(xa, ua, p_ext), aug.g(xa, ua, p_ext)
    oi = [lay.output_names.index(o) for o in outputs]
    cols = list(range(len(lay.surfaces))) + [nu]          # surfaces and w_g (thrust held)
    J = ca.Function("design_jac", [xa, ua, theta], [ca.jacobian(fa, xa), ca.jacobian(fa, ua)[:, cols],
                                             ca.jacobian(ga, xa)[oi, :], ca.jacobian(ga, ua)[oi, cols]])
    mats = J(x_ext, u_ext, theta)
    flat = ca.vertcat(*[ca.vec(M) for M in mats])
    F = ca.Function("design_lin", [z, theta], [flat, ca.jacobian(flat, z), ca.jacobian(flat, theta), R,
                                        ca.jacobian(R, z), ca.jacobian(R, theta)])
    th0 = np.array([float(vehicle.params[n]) for n in names])
    z0 = np.array(tr.root_function()(lift_balance_guess(float(airspeed_fps), float(altitude_ft),
                                                        np.asarray(vehicle.vector(), float), lay),
                                     ca.vertcat(cond, fixed, ca.DM(np.asarray(vehicle.vector(), float))))).ravel()
    v, vz, vt, r, rz, rt = (np.array(a) for a in F(z0, th0))
    if np.abs(r).max() > 1e-8:
        raise InputError(f"the identified vehicle cannot be trimmed at {airspeed_fps:g} ft/s, {altitude_ft:g} ft")
    dz = -np.linalg.solve(rz, rt)
    dv = vt + vz @ dz                                    # (len(flat), k)
    n, p, m = int(x_ext.shape[0]), len(oi), len(cols)
    sizes = [(n, n), (n, m), (p, n), (p, m)]
    out, dout, a = [], [], 0
    for (r_, c_) in sizes:
        cnt = r_ * c_
        out.append(v[a:a + cnt].reshape(c_, r_).T)       # CasADi vec is column-major
        dout.append(dv[a:a + cnt].T.reshape(len(names), c_, r_).transpose(0, 2, 1))
        a += cnt
    trim_deg = {s: math.degrees(float(op.u[j])) for j, s in enumerate(lay.surfaces)}
    return PointModel(names, th0, tuple(lay.surfaces), outputs, *out, *dout, float(airspeed_fps), float(altitude_ft),
                      trim_deg)
