"""Calibration of the effective scalings to the paper's published results (an estimation problem).

The as-printed tables reproduce the structure of the paper's results but land ~10 % off
(NOTES.md).  Three effective scalings are estimated: ``mass_scale`` and ``inertia_scale``
(the rigid-body mass and pitch inertia actually used) and ``modal_force_scale`` (the modal
generalized forces, close to one mean chord in ft).  The data are the paper's published
eigenvalues (Eqn 1, Eqn 8), the zeros and gain of theta/(-delta3) (Eqn 1) and the flutter
points of Table 6, expressed as eigenvalue conditions: at the published flutter speed the
branch's eigenvalue is ``i omega_f`` (real part zero, imaginary part the flutter frequency).

Every residual is a smooth function of eigenvalues of CasADi matrices (A, and the zero-dynamics
matrix ``(I - b (c A b)^-1 c A) A``), so the Jacobian is exact: CasADi differentiates the
matrices (trim included, through the root-finder) and first-order eigenvalue perturbation
``dlambda = w^H dA v / (w^H v)`` carries it to the eigenvalues.  The estimator is Gauss-Newton
with Levenberg-Marquardt damping; the standard error of each scaling follows from the
residual weights (each residual is scaled by the paper's rounding, so a unit residual is one
rounding step).

Table 7's conversion back to coefficients is fitted separately (two constants, one for the
force entries, one for the moment entries): see :func:`table7_conversion`.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ffad_opt.eom import build_model
from ffad_opt.linearize import Linearizer
from ffad_opt.trim import Trimmer, modal_stiffness
from ffad_opt.units import KT_TO_FPS
from ffad_opt.vehicle import PARAMETER_NAMES, SURFACES, Vehicle

FREE = ("mass_scale", "inertia_scale", "modal_force_scale")
REFERENCE_CONDITION = (3000.0, 60.0)   # ft, ft/s: jig-shape condition (eta = 0 in trim)


def paper_results() -> dict:
    with open(str(resources.files("ffad_opt.problems") / "paper-results.toml"), "rb") as fh:
        return tomllib.load(fh)


def jig_shape_loads(vehicle: Vehicle, condition=REFERENCE_CONDITION) -> dict:
    """C_Qi_0 such that the trim generalized loads vanish (eta = 0) at ``condition``.

    With eta = 0 the trim is the rigid trim; C_Qi_0 = -(C_Qi_alpha alpha0 + C_Qi_delta3 delta0).
    """
    modes = range(1, vehicle.n_modes + 1)
    zero = {f"C_Q{i}_0": 0.0 for i in modes}
    v0 = vehicle.with_params(zero)
    # rigid trim: make the modes infinitely stiff by zeroing their generalized forces
    stiff = v0.with_params({"modal_force_scale": 1e-12})
    op = Trimmer(build_model(stiff), vehicle.elevator).trim(*condition, check_limits=False)
    p = dict(zip(vehicle.parameter_names, vehicle.vector()))
    alpha, q = op.x[1], 0.0
    out = {}
    for i in modes:
        cq = p[f"C_Q{i}_alpha"] * alpha + sum(p[f"C_Q{i}_{s}"] * op.u[j] for j, s in enumerate(vehicle.surfaces))
        out[f"C_Q{i}_0"] = -float(cq)
    return out


@dataclass(frozen=True)
class Target:
    """One residual group: ``kind`` in pole, zero, gain, flutter."""

    name: str
    kind: str
    model: str           # 'rigid' | 'full'
    altitude_ft: float
    airspeed_fps: float
    value: tuple
    scale: tuple


def targets() -> list[Target]:
    r = paper_results()
    e1, e8, t6 = r["eqn1"], r["eqn8"], r["table6"]
    out = []
    for zt, wt in e1["poles"]:
        out.append(Target(f"Eqn 1 pole [{zt},{wt}]", "pole", "rigid", e1["altitude_ft"], e1["airspeed_fps"],
                          (zt, wt), (0.01, 0.01 * wt)))
    for a in e1["theta_zeros"]:
        out.append(Target(f"Eqn 1 theta zero [{a}]", "zero", "rigid", e1["altitude_ft"], e1["airspeed_fps"],
                          (a,), (0.02 * a,)))
    out.append(Target("Eqn 1 theta gain", "gain", "rigid", e1["altitude_ft"], e1["airspeed_fps"],
                      (e1["theta_gain"],), (0.02 * e1["theta_gain"],)))
    for zt, wt in e8["poles"]:
        out.append(Target(f"Eqn 8 pole [{zt},{wt}]", "pole", "full", e8["altitude_ft"], e8["airspeed_fps"],
                          (zt, wt), (0.01, 0.01 * wt)))
    # flutter: eigenvalue i*omega at the published speed (0.5 kt rounding ~ 0.15 rad/s of real part)
    h = t6["altitude_ft"]
    out.append(Target("Table 6 BFF", "flutter", "full", h, t6["bff_speed_kt"] * KT_TO_FPS,
                      (0.0, t6["bff_frequency_radps"]), (0.15, 0.5)))
    out.append(Target("Table 6 BT", "flutter", "full", h, t6["bt_speed_kt"] * KT_TO_FPS,
                      (0.0, t6["bt_frequency_radps"]), (0.3, 2.0)))
    return out


class Calibrator:
    """Gauss-Newton estimation of :data:`FREE` from :func:`targets`."""

    def __init__(self, vehicle: Vehicle):
        self.vehicle = vehicle
        self.model = build_model(vehicle)
        self.lin = Linearizer(self.model)
        V = ca.MX.sym("V"); h = ca.MX.sym("h"); p = ca.MX.sym("p", len(PARAMETER_NAMES))
        A, B = self.lin.trimmed_ab(V, h, p)
        idx = [PARAMETER_NAMES.index(n) for n in FREE]
        dA = ca.jacobian(ca.vec(A), p)[:, idx]
        dB = ca.jacobian(ca.vec(B), p)[:, idx]
        self.f = ca.Function("calib_AB", [V, h, p], [A, B, dA, dB])
        self.idx = idx

    def residuals(self, pvec, with_jacobian=True):
        """Weighted residuals r (dimensionless) and their Jacobian J wrt FREE."""
        rows, jrows, labels = [], [], []
        cache = {}
        el = SURFACES.index(self.vehicle.elevator)
        for t in targets():
            key = (t.altitude_ft, t.airspeed_fps)
            if key not in cache:
                A, B, dA, dB = (np.array(m) for m in self.f(t.airspeed_fps, t.altitude_ft, pvec))
                cache[key] = (A, B, dA.reshape(10, 10, -1, order="F"), dB.reshape(10, B.shape[1], -1, order="F"))
            A, B, dA, dB = cache[key]
            if t.model == "rigid":
                A, dA, B, dB = A[:4, :4], dA[:4, :4], B[:4], dB[:4]
            if t.kind in ("pole", "flutter"):
                lam, dlam = _eig_near(A, dA, t)
                if t.kind == "pole":
                    r, dr = _zeta_wn(lam, dlam)
                else:
                    r, dr = np.array([lam.real, lam.imag]), np.vstack([dlam.real, dlam.imag])
            elif t.kind in ("zero", "gain"):
                b, db = -B[:, [el]], -dB[:, [el], :]
                c = np.zeros((1, A.shape[0])); c[0, 2] = 1.0   # theta
                gain = (c @ A @ b).item()
                dgain = np.array([(c @ (dA[:, :, k] @ b + A @ db[:, :, k])).item() for k in range(len(FREE))])
                if t.kind == "gain":
                    r, dr = np.array([gain]), dgain[None, :]
                else:
                    Z = (np.eye(A.shape[0]) - b @ (c @ A) / gain) @ A
                    dZ = np.empty_like(dA)
                    for k in range(len(FREE)):
                        dP = -(db[:, :, k] @ (c @ A) + b @ (c @ dA[:, :, k])) / gain + b @ (c @ A) * dgain[k] / gain**2
                        dZ[:, :, k] = dP @ A + (np.eye(A.shape[0]) - b @ (c @ A) / gain) @ dA[:, :, k]
                    lam, dlam = _eig_near(Z, dZ, t, real_target=-t.value[0])
                    r, dr = np.array([-lam.real]), -dlam.real[None, :]
            r = (r - np.array(t.value)) / np.array(t.scale)
            dr = dr / np.array(t.scale)[:, None]
            rows.append(r); jrows.append(dr)
            labels += [f"{t.name} {c}" for c in _components(t.kind)]
        return np.concatenate(rows), np.vstack(jrows), labels

    def fit(self, max_iter: int = 30, tol: float = 1e-10):
        """Gauss-Newton/LM from the as-printed values; returns a dict report."""
        v = self.vehicle
        theta = np.array([v.params[n] for n in FREE])
        labels = []

        def resid(th):
            pv = self._pvec(th)
            r, J, lab = self.residuals(pv)
            labels[:] = lab
            return r, J, pv

        def done(cost, cost_new, step):
            return (cost - cost_new) / max(cost, 1e-300) < tol or np.linalg.norm(step) < 1e-12

        theta, r, J, cost, pv, history = _levenberg_marquardt(resid, theta, max_iter, 1e-3, 0.0, done)
        cov = np.linalg.inv(J.T @ J)
        return {"values": dict(zip(FREE, theta.tolist())), "stderr": dict(zip(FREE, np.sqrt(np.diag(cov)).tolist())),
                "cost": float(cost), "residuals": dict(zip(labels, r.tolist())), "iterations": len(history),
                "history": history, "pvec": pv}

    def _pvec(self, theta):
        v = self.vehicle.with_params(dict(zip(FREE, theta)))
        v = v.with_params(jig_shape_loads(v))
        return np.array(v.vector())


def _levenberg_marquardt(resid, theta, max_iter, lam, ridge, done):
    """Gauss-Newton with Levenberg-Marquardt damping (diagonal scaling ``diag(H) + ridge``).

    ``resid(theta) -> (r, J, extra)``; a step is kept when 0.5|r|^2 falls, and the loop ends
    when ``done(cost, cost_new, step)`` after a kept step, or when the damping exceeds 1e8.
    Returns ``theta, r, J, cost, extra, history`` at the last kept point.
    """
    r, J, extra = resid(theta)
    cost = 0.5 * r @ r
    history = []
    for it in range(max_iter):
        H = J.T @ J
        step = -np.linalg.solve(H + lam * np.diag(np.diag(H) + ridge), J.T @ r)
        r_new, J_new, extra_new = resid(theta + step)
        cost_new = 0.5 * r_new @ r_new
        history.append({"iteration": it, "cost": float(cost_new), "step_norm": float(np.linalg.norm(step))})
        if cost_new < cost:
            stop = done(cost, cost_new, step)
            theta, r, J, cost, extra = theta + step, r_new, J_new, cost_new, extra_new
            lam = max(lam / 10, 1e-9)
            if stop:
                break
        else:
            lam *= 10
            if lam > 1e8:
                break
    return theta, r, J, cost, extra, history


def _components(kind):
    return {"pole": ("zeta", "wn"), "flutter": ("Re", "Im"), "zero": ("root",), "gain": ("K",)}[kind]


def _eig_near(A, dA, t: Target, real_target=None):
    w, vl, vr = sla.eig(A, left=True, right=True)
    if real_target is not None:
        k = int(np.argmin(np.abs(w - real_target) + 1e3 * np.abs(w.imag)))
    elif t.kind == "pole":
        z, wn = t.value
        tgt = complex(-z * wn, wn * math.sqrt(max(0.0, 1 - z * z)))
        k = int(np.argmin(np.abs(w - tgt) / wn))
    else:
        k = int(np.argmin(np.abs(w - complex(*t.value))))
    lam, l, rv = w[k], vl[:, k], vr[:, k]
    den = l.conj() @ rv
    dlam = np.array([(l.conj() @ dA[:, :, j] @ rv) / den for j in range(dA.shape[2])])
    if lam.imag < 0:
        lam, dlam = lam.conjugate(), dlam.conjugate()
    return lam, dlam


def _zeta_wn(lam, dlam):
    s, w = lam.real, lam.imag
    wn = abs(lam)
    dwn = (s * dlam.real + w * dlam.imag) / wn
    zeta = -s / wn
    dzeta = -dlam.real / wn + s * dwn / wn**2
    return np.array([zeta, wn]), np.vstack([dzeta, dwn])


# ---------------------------------------------------------------------- Table 7
TABLE7_FORCE = ("CL_alpha", "CL_q", "CL_delta2", "CL_delta3", "CL_delta4", "CD_alpha", "CD_delta1", "CD_delta2",
                "CD_delta3", "CD_delta4")
TABLE7_MOMENT = ("Cm_alpha", "Cm_q", "Cm_delta2", "Cm_delta3", "Cm_delta4")


def static_elastic_coefficients(vehicle: Vehicle, altitude_ft: float, airspeed_fps: float) -> dict:
    """Static-elastic adjusted coefficients (Table 7's quantities, Eqn 13) at a condition.

    The quasi-static modal deflection eta_s solves etaddot = 0 with etadot = 0; each adjusted
    derivative is the total derivative of CL, Cm (and CD) through eta_s.  q derivatives are
    per q cbar/2V as in Table 3.  Alphadot and drag derivatives are unchanged here (Table 5
    has no alphadot generalized force and Sec. 5 assumes no elastic drag).
    """
    from ffad_opt import atmosphere

    p = vehicle.params
    rho = float(atmosphere.density_slugft3(altitude_ft))
    qbar = 0.5 * rho * airspeed_fps**2
    V, c = airspeed_fps, p["cbar_ft"]
    K, k = modal_stiffness(p, qbar)
    def deta(col):   # d eta_s / d x for generalized-force column col (vector of N modes)
        return np.linalg.solve(K, k * np.asarray(col))
    out = {}
    modes = range(1, vehicle.n_modes + 1)
    xs = {"alpha": [p[f"C_Q{i}_alpha"] for i in modes],
          "q": [p[f"C_Q{i}_qV"] / V * 2 * V / c for i in modes]}
    for s in vehicle.surfaces:
        xs[s] = [p[f"C_Q{i}_{s}"] for i in modes]
    for var, col in xs.items():
        e = deta(col)
        for coef in ("CL", "Cm"):
            base = p[f"{coef}_{var}"]
            out[f"{coef}_{var}"] = base + sum(p[f"{coef}_eta{i}"] * e[i - 1] for i in modes)
    for coef in ("CL_alphadot", "Cm_alphadot", "CD_alpha") + tuple(f"CD_{s}" for s in vehicle.surfaces):
        out[coef] = p[coef]
    return out


def table7_conversion(vehicle: Vehicle) -> dict:
    """Fit the two constants of the paper's conversion of Table 7 (force entries, moment entries).

    Least squares in log space over the entries whose ratio is a pure conversion
    (:data:`TABLE7_FORCE`, :data:`TABLE7_MOMENT`); returns the constants, the per-entry
    ratio residuals and the converted values of every entry.
    """
    r = paper_results()
    t7 = {k: v for k, v in r["table7"].items() if k != "source"}
    ours = static_elastic_coefficients(vehicle, r["eqn14"]["altitude_ft"], r["eqn14"]["airspeed_fps"])
    f_force = math.exp(np.mean([math.log(t7[k] / ours[k]) for k in TABLE7_FORCE]))
    f_moment = math.exp(np.mean([math.log(t7[k] / ours[k]) for k in TABLE7_MOMENT]))
    converted = {k: ours[k] * (f_moment if k.startswith("Cm") else f_force) for k in t7}
    return {"force_factor": f_force, "moment_factor": f_moment, "adjusted": ours, "converted": converted,
            "paper": t7, "ratio_error": {k: converted[k] / t7[k] - 1 for k in t7}}


# ---------------------------------------------------------------------- Eqn 8 numerators (stretch)
def _numerator_fit(A, b, c0, d0, Ec, Ed, feats, max_iter=50, starts=20, seed=0, spread=0.5):
    """Fit phi (3) in ``c = c0 + phi @ Ec, d = d0 + phi @ Ed`` to a numerator's gain and zeros.

    ``feats``: list of (kind, value, scale) with kind ``gain`` (root-locus gain K), ``real``
    (a in the factor (s + a)) or ``quad`` ((zeta, wn)).  Zeros are eigenvalues of
    ``A - b c / d`` when d != 0, else of the zero-dynamics matrix ``(I - b (c A b)^-1 c A) A``
    (relative degree 2, theta); their derivatives in phi are exact (first-order eigenvalue
    perturbation; c, d are linear in phi).  Gauss-Newton/LM from several starts.
    """
    n = A.shape[0]
    direct = abs(np.asarray(d0).item()) > 0 or bool(np.any(Ed != 0))

    def system(phi):
        c = c0 + phi @ Ec
        dc = [Ec[k:k + 1] for k in range(3)]
        if direct:
            d = np.asarray(d0).item() + float(phi @ Ed)
            Z = A - b @ c / d
            dZ = np.stack([-(b @ dc[k]) / d + b @ c * Ed[k] / d**2 for k in range(3)], axis=2)
            return d, np.array(Ed, float), Z, dZ
        g = (c @ A @ b).item()
        dg = np.array([(dc[k] @ A @ b).item() for k in range(3)])
        P = np.eye(n) - b @ (c @ A) / g
        dZ = np.stack([(-(b @ (dc[k] @ A)) / g + b @ (c @ A) * dg[k] / g**2) @ A for k in range(3)], axis=2)
        return g, dg, P @ A, dZ

    def resid(phi):
        g, dg, Z, dZ = system(phi)
        w, vl, vr = sla.eig(Z, left=True, right=True)
        res, jac = [], []
        for kind, val, sc in feats:
            if kind == "gain":
                res.append((g - val) / sc); jac.append(dg / sc)
                continue
            tgt = -val if kind == "real" else complex(-val[0] * val[1], val[1] * math.sqrt(1 - val[0] ** 2))
            k = int(np.argmin(np.abs(w - tgt) + (1e3 * np.abs(w.imag) if kind == "real" else 0)))
            den = vl[:, k].conj() @ vr[:, k]
            dl = np.array([(vl[:, k].conj() @ dZ[:, :, j] @ vr[:, k]) / den for j in range(3)])
            lam = w[k]
            if kind == "real":
                res.append((-lam.real - val) / sc); jac.append(-dl.real / sc)
            else:
                if lam.imag < 0:
                    lam, dl = lam.conjugate(), dl.conjugate()
                zw, dzw = _zeta_wn(lam, dl)
                res += [(zw[0] - val[0]) / sc[0], (zw[1] - val[1]) / sc[1]]
                jac += [dzw[0] / sc[0], dzw[1] / sc[1]]
        return np.array(res), np.vstack(jac)

    rng = np.random.default_rng(seed)
    best = None
    for phi in [np.zeros(3)] + list(rng.normal(0.0, spread, (starts, 3))):
        phi, rr, J, cost, _, _ = _levenberg_marquardt(
            lambda ph: (*resid(ph), None), phi, max_iter, 1e-2, 1e-12,
            lambda c, c2, step: (c - c2) < 1e-12 * max(c, 1))
        if best is None or cost < best[1]:
            best = (phi, cost, rr)
    return best


def _labels(feats):
    out = []
    for kind, val, _ in feats:
        if kind == "gain":
            out.append("gain")
        elif kind == "real":
            out.append(f"zero [{val}]")
        else:
            out += [f"zero [{val[0]},{val[1]}] zeta", f"zero [{val[0]},{val[1]}] wn"]
    return out


def _eqn8_model(vehicle: Vehicle):
    r = paper_results()["eqn8"]
    L = Linearizer(build_model(vehicle))
    return r, L.linearize(L.trimmer.trim(r["altitude_ft"], r["airspeed_fps"]))


def fit_cg_slopes(vehicle: Vehicle, **kw) -> dict:
    """Identify each mode's pitch slope at the cg from Eqn 8's theta/(-delta3) numerator.

    The measured attitude is ``theta_cg = theta + sum_i slope_cg_i eta_i`` (Sec. 8).  Targets:
    gain (1 %), real zeros (1 %), quadratic zeros (1 % in wn, 0.02 in zeta).
    """
    r, lm = _eqn8_model(vehicle)
    A, b, c, d = lm.siso("theta", vehicle.elevator, -1.0)
    base = {f"slope_cg{i}": vehicle.params[f"slope_cg{i}"] for i in (1, 2, 3)}
    c0 = c - sum(base[f"slope_cg{i}"] * np.eye(A.shape[0])[lm.states.index(f"eta{i}")] for i in (1, 2, 3))
    Ec = np.zeros((3, A.shape[0]))
    for i in range(3):
        Ec[i, lm.states.index(f"eta{i + 1}")] = 1.0
    feats = [("gain", r["theta_gain"], 0.01 * r["theta_gain"])]
    feats += [("real", a, 0.01 * a) for a in r["theta_zeros_real"]]
    feats += [("quad", (z, w), (0.02, 0.01 * w)) for z, w in r["theta_zeros_quadratic"]]
    phi, cost, rr = _numerator_fit(A, b, c0, np.zeros((1, 1)), Ec, np.zeros(3), feats, **kw)
    return {"values": {f"slope_cg{i + 1}": float(phi[i]) for i in range(3)}, "cost": float(cost),
            "residuals": dict(zip(_labels(feats), rr.tolist()))}


def fit_cg_deflections(vehicle: Vehicle, **kw) -> dict:
    """Identify each mode's plunge deflection at the cg from Eqn 8's n_z/(-delta3) numerator.

    The paper's plunge acceleration at the cg is ``V (alphadot - q) + sum_i deflection_cg_i
    etaddot_i`` (positive down; Sec. 8).  Its feedthrough gain is published per degree
    (-0.2276 ft/s^2/deg); zeros at infinity are not targets.  Zero-valued zeros use an
    absolute scale of 0.0005 (the published rounding).
    """
    r, lm = _eqn8_model(vehicle)
    A, b, c, d = lm.siso("a_plunge_cg", vehicle.elevator, -1.0)
    ks = [lm.states.index(f"etadot{i}") for i in (1, 2, 3)]
    base = np.array([vehicle.params[f"deflection_cg{i}"] for i in (1, 2, 3)])
    Ec = A[ks, :]
    Ed = b[ks, 0]
    c0 = c - base @ Ec
    d0 = d - base @ Ed
    k_rad = r["nz_gain_per_deg"] * 180 / math.pi
    feats = [("gain", k_rad, 0.01 * abs(k_rad))]
    feats += [("real", a, 0.01 * abs(a) if a else 0.0005) for a in r["nz_zeros_real"]]
    feats += [("quad", (z, w), (0.02, 0.01 * w)) for z, w in r["nz_zeros_quadratic"]]
    phi, cost, rr = _numerator_fit(A, b, c0, d0, Ec, Ed, feats, **kw)
    return {"values": {f"deflection_cg{i + 1}": float(phi[i]) for i in range(3)}, "cost": float(cost),
            "residuals": dict(zip(_labels(feats), rr.tolist()))}
