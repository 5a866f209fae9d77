"""The flutter-boundary solver: Newton on the augmented eigenproblem (:func:`newton`, with
the tangent ``dy/dh`` and the growth slope ``d Re(lambda)/dV``), and :class:`FlutterSolver`
(brackets from a sweep, Newton, continuation in altitude with batched end-count checks and
re-sweeps; singularities of residualized models).

Size: ~515 lines, one concept (finding the boundary points): the continuation calls Newton with
its tangent at every step and the re-sweeps restart both, so they stay together; the evaluators
are in :mod:`.model`, the sweeps in :mod:`.tracking`, the result types in :mod:`.results`."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv

from ffad_opt import atmosphere
from ffad_opt.errors import InputError
from ffad_opt.linearize import Linearizer
from ffad_opt.trim import divergence_dynamic_pressure
from ffad_opt.units import FPS_TO_KT, KT_TO_FPS

from .inputs import DEFAULT_SPEED_RANGE_KT, DEFAULT_SWEEP_POINTS
from .model import FlutterModel
from .results import LOWER_LIMIT, WHOLE_RANGE, BoundaryResult, FlutterPoint, RangeLimitState
from .tracking import Sweep, mac, mac_pair, sweep

__all__ = ["BRANCH_NAMES", "V_TOL_FPS", "newton", "growth_slope", "FlutterSolver", "flutter_boundary"]

BRANCH_NAMES = {"eta1": "1st bending", "eta2": "1st torsion", "eta3": "2nd bending",
                "short-period": "short period", "phugoid": "phugoid"}
V_TOL_FPS = 1e-8


def newton(fm: FlutterModel, y0, h: float, c, v_tol: float = V_TOL_FPS, max_iter: int = 25, v_bounds=None):
    """Solve the augmented eigenproblem from ``y0``; returns (y, tangent dy/dh, iterations) or None.

    Converged when the airspeed step is below ``v_tol`` (ft/s) and the residual is small;
    the tangent ``dy/dh = -J^-1 F_h`` comes from the last Newton matrix (same factorisation).
    """
    y = np.array(y0, dtype=float)
    m = fm.m
    call = fm.augmented
    lo, hi = v_bounds if v_bounds is not None else (-math.inf, math.inf)
    iv = fm.nz
    for it in range(1, max_iter + 1):
        FF, J = call(y, h, c)
        # column-major CasADi data: J.reshape(m, m).T and FF.reshape(3, m).T are Fortran views
        S, info = _dgesv(J.reshape(m, m).T, FF.reshape(3, m).T)[2:]
        if info != 0:
            return None
        dv = float(S[iv, 0])
        if not math.isfinite(dv):
            return None
        y -= S[:, 0]
        fm.counts["newton_iterations"] += 1
        if not (lo < y[iv] < hi):
            return None
        if abs(dv) < v_tol and float(np.abs(FF[:m]).max()) < 1e-6 * (1.0 + abs(y[iv])):
            if not np.isfinite(S).all():
                return None
            # d Re(lambda)/dV by a rank-one update of the same solve (see growth_slope)
            fm.last_slope = -1.0 / (1.0 + S[iv, 2])
            return y, -S[:, 1], it
    return None


def growth_slope(fm: FlutterModel, y, h: float, c) -> float:
    """d Re(lambda)/dV (1/s per ft/s) of the branch at the crossing ``y``, re-trim included.

    The same Newton matrix with the airspeed column swapped for a real-part unknown sigma
    (``(A - (sigma + i omega) I) phi = 0`` at fixed V) gives ``d sigma/dV = -[J_s^-1 J_V]_V``;
    with ``J_s = J + u e_V^T``, ``u = d/dsigma - J_V``, Sherman-Morrison reduces it to
    ``-1 / (1 + [J^-1 u]_V)`` - one more right-hand side of the Newton solve.  (:func:`newton`
    computes it for free at convergence; this is the standalone version.)
    """
    m = fm.m
    FF, J = fm.augmented(y, h, c)
    w = np.linalg.solve(J.reshape(m, m).T, FF.reshape(3, m).T[:, 2])
    return float(-1.0 / (1.0 + w[fm.nz]))


@dataclass
class _Active:
    """A converged crossing being continued in altitude."""

    label: str
    direction: str
    y: np.ndarray
    tangent: np.ndarray
    c: np.ndarray
    h: float
    iterations: int = 0
    prev: tuple | None = None   # (h, y) of the previous altitude, for the second-order predictor
    slope: float = float("nan")  # d Re(lambda)/dV at the solution

    def predict(self, h: float) -> np.ndarray:
        """Tangent predictor, with a quadratic term from the previous altitude when there is one."""
        d = h - self.h
        yp = self.y + self.tangent * d
        if self.prev is not None:
            hp, yprev = self.prev
            e = hp - self.h
            if e != 0:
                a = (yprev - self.y - self.tangent * e) / (e * e)
                yp = yp + a * d * d
        return yp


class FlutterSolver:
    """Flutter boundary of one (vehicle, reduction): sweep + Newton + altitude continuation."""

    def __init__(self, model, residualize=(), truncate=(), linearizer: Linearizer | None = None,
                 include_phugoid: bool = False):
        self.fm = FlutterModel(model, residualize, truncate, linearizer)
        self.include_phugoid = include_phugoid

    # ------------------------------------------------------------ one altitude from a sweep
    def _relevant(self, label: str) -> bool:
        return self.include_phugoid or label != "phugoid"

    def _crossings_from_sweep(self, sw: Sweep, vlo: float, vhi: float):
        """Brackets of sign changes of Re along tracked branches inside [vlo, vhi]."""
        out = []
        inrange = np.flatnonzero((sw.speeds >= vlo - 1e-9) & (sw.speeds <= vhi + 1e-9))
        for j, lab in enumerate(sw.labels):
            if not self._relevant(lab):
                continue
            re = sw.eigenvalues[:, j].real
            im = sw.eigenvalues[:, j].imag
            for a, b in zip(inrange[:-1], inrange[1:]):
                if np.sign(re[a]) == np.sign(re[b]) or re[a] == 0:
                    continue
                if im[a] < -1e-9 or im[b] < -1e-9:
                    continue  # lower member of a complex pair (its conjugate is the upper track)
                direction = "destabilizing" if re[a] < 0 < re[b] else "restabilizing"
                out.append((j, lab, a, b, direction))
        return out

    def _guess_from_bracket(self, sw: Sweep, j: int, a: int, b: int):
        fm = self.fm
        ra, rb = sw.eigenvalues[a, j].real, sw.eigenvalues[b, j].real
        s = ra / (ra - rb)
        V0 = sw.speeds[a] + s * (sw.speeds[b] - sw.speeds[a])
        lam = sw.eigenvalues[a, j] + s * (sw.eigenvalues[b, j] - sw.eigenvalues[a, j])
        k = a if s < 0.5 else b
        phi = sw.vectors[k][:, j].astype(complex)
        if sw.eigenvalues[k, j].imag < 0:
            phi = phi.conj()
        w0 = abs(lam.imag)
        if abs(sw.eigenvalues[a, j].imag) < 1e-9 and abs(sw.eigenvalues[b, j].imag) < 1e-9:
            w0 = 0.0
        z0 = sw.z[a] + s * (sw.z[b] - sw.z[a])
        phi = phi / np.linalg.norm(phi)
        c = np.concatenate([phi.real, phi.imag])  # c^H phi = 1 at phi
        return fm.pack(z0, V0, w0, phi), c

    def _solve_bracket(self, sw: Sweep, j, a, b, guess=None):
        """Newton from a predictor (if given) or from the bracket; validated against the bracket."""
        fm = self.fm
        y0b, cb = self._guess_from_bracket(sw, j, a, b)
        va, vb = sw.speeds[a], sw.speeds[b]
        width = vb - va
        _, _, _, phib = fm.unpack(y0b)
        tries = ([guess] if guess is not None else []) + [(y0b, cb)]
        for y0, c in tries:
            sol = newton(fm, y0, sw.altitude_ft, c, v_bounds=(va - 2 * width - 1.0, vb + 2 * width + 1.0))
            if sol is None:
                continue
            y, t, it = sol
            _, V, w, phi = fm.unpack(y)
            if not (va - 1e-6 <= V <= vb + 1e-6):
                continue
            if mac(fm, phib[:, None], phi[:, None])[0, 0] < 0.5:
                continue
            return y, t, c, it
        # bisection on the bracket until Newton from the bracket converges on this branch
        for _ in range(12):
            vm = 0.5 * (va + vb)
            Am, Zm = fm.trimmed_a(np.array([vm]), sw.altitude_ft)
            wm, Xm = fm.eig(Am[0])
            M = mac(fm, sw.vectors[a][:, [j]], Xm)[0]
            k = int(np.argmax(M - 0.5 * np.abs(wm - sw.eigenvalues[a, j]) / (abs(sw.eigenvalues[a, j]) + 1)))
            if np.sign(wm[k].real) == np.sign(sw.eigenvalues[a, j].real):
                va = vm
                lam_a, phi_a, z_a = wm[k], Xm[:, k], Zm[0]
                sub = (vm, vb, lam_a, sw.eigenvalues[b, j], phi_a, sw.vectors[b][:, j], z_a, sw.z[b])
            else:
                vb = vm
                sub = (va, vm, sw.eigenvalues[a, j], wm[k], sw.vectors[a][:, j], Xm[:, k], sw.z[a], Zm[0])
            sw = Sweep(sw.altitude_ft, np.array(sub[:2]), np.array([[sub[2]], [sub[3]]]),
                       np.array([sub[4][:, None], sub[5][:, None]]), np.array(sub[6:8]), [sw.labels[j]],
                       sw.genesis_speed)
            j, a, b = 0, 0, 1
            y0, c = self._guess_from_bracket(sw, 0, 0, 1)
            sol = newton(fm, y0, sw.altitude_ft, c, v_bounds=(va - 1.0, vb + 1.0))
            if sol is not None:
                y, t, it = sol
                if va - 1e-6 <= y[self.fm.nz] <= vb + 1e-6:
                    return y, t, c, it
        return None

    def _divergence(self, h: float) -> dict | None:
        """Static aeroelastic divergence at altitude ``h`` (None if the model has none)."""
        qd = divergence_dynamic_pressure(dict(zip(self.fm.layout.parameter_names, self.fm.p)))
        if not math.isfinite(qd):
            return None
        v = math.sqrt(2.0 * qd / float(atmosphere.density_slugft3(h)))
        kt = v * FPS_TO_KT
        return {"altitude_ft": h, "speed_fps": v, "speed_ktas": kt,
                "speed_keas": kt * math.sqrt(float(atmosphere.density_ratio(h))), "dynamic_pressure_psf": qd}

    def _trim_limits(self, z) -> tuple:
        """The trim limits (alpha_max_deg, delta_max_deg, 0 <= C_T <= CT_max) that trim z exceeds."""
        v = dict(zip(self.fm.layout.parameter_names, self.fm.p))
        a, d, ct = math.degrees(z[0]), math.degrees(z[1]), float(z[2])
        out = []
        if abs(a) > v["alpha_max_deg"]:
            out.append(f"alpha {a:.2f} deg beyond alpha_max_deg {v['alpha_max_deg']:g}")
        if abs(d) > v["delta_max_deg"]:
            out.append(f"{self.fm.trimmer.control} {d:.2f} deg beyond delta_max_deg {v['delta_max_deg']:g}")
        if not 0.0 <= ct <= v["CT_max"]:
            out.append(f"thrust coefficient {ct:.4f} outside [0, CT_max {v['CT_max']:g}]")
        return tuple(out)

    def _point(self, h, label, direction, y, slope, it, sigma) -> FlutterPoint:
        fm = self.fm
        z, V, w, phi = fm.unpack(y)
        kt = V * FPS_TO_KT
        div = self._divergence(h)
        gm = label[3:] if label.startswith("eta") else None
        gfreq = fm.omegas[int(gm)] if gm else float("nan")
        return FlutterPoint(
            altitude_ft=h, branch=fm.branch_names.get(label, label), genesis_mode=label,
            speed_fps=float(V), speed_ktas=float(kt), speed_keas=float(kt * math.sqrt(sigma)),
            frequency_radps=float(abs(w)), frequency_hz=float(abs(w) / (2 * math.pi)), direction=direction,
            genesis_frequency_radps=float(gfreq),
            dgrowth_dV=float(slope), newton_iterations=int(it),
            trim_alpha_deg=float(math.degrees(z[0])), trim_elevator_deg=float(math.degrees(z[1])),
            beyond_static_divergence=bool(div is not None and V >= div["speed_fps"]),
            trim_limits_exceeded=self._trim_limits(z), eigenvector=phi.copy())

    def _end_state(self, sw: Sweep, vlo, vhi):
        """Unstable-eigenvalue counts at the two range ends (for the continuation checks)."""
        out = []
        for v in (vlo, vhi):
            k = int(np.argmin(np.abs(sw.speeds - v)))
            out.append(self._unstable_count(sw.eigenvalues[k]))
        return tuple(out)

    def _lower_limit_states(self, h: float, ref: Sweep, own: bool, vlo: float, range_kt: tuple, sigma: float,
                            crossings: list) -> list:
        """:class:`RangeLimitState` of every relevant branch unstable at the lower limit ``vlo``.

        ``ref``: the sweep of this altitude (``own``) or of the altitude it was continued from
        (same unstable counts at both range ends); for the latter the branches at ``vlo`` are
        found again by MAC with the reference sweep's eigenvectors there (one eigen-decomposition)."""
        fm = self.fm
        i0 = int(np.argmin(np.abs(ref.speeds - vlo)))
        unstable = [j for j, lab in enumerate(ref.labels) if self._relevant(lab)
                    and ref.eigenvalues[i0, j].real > 0 and ref.eigenvalues[i0, j].imag >= -1e-9]
        if own:
            found = [(ref.labels[j], complex(ref.eigenvalues[i0, j]), ref.z[i0]) for j in unstable]
        else:
            A, Z = fm.trimmed_a(np.array([vlo]), h)
            w, X = fm.eig(A[0])
            found = []
            for j in unstable:
                M = np.where(w.imag >= -1e-9, mac(fm, ref.vectors[i0][:, [j]], X)[0], -1.0)
                k = int(np.argmax(M))
                if w[k].real > 0:
                    found.append((ref.labels[j], complex(w[k]), Z[0]))
        div = self._divergence(h)
        out = []
        for lab, lam, z in found:
            cross = sorted(p.speed_ktas for p in crossings if p.altitude_ft == h and p.genesis_mode == lab)
            kt = range_kt[0]
            out.append(RangeLimitState(
                altitude_ft=h, branch=BRANCH_NAMES.get(lab, lab), genesis_mode=lab,
                kind=LOWER_LIMIT if cross else WHOLE_RANGE, speed_fps=float(vlo), speed_ktas=float(kt),
                speed_keas=float(kt * math.sqrt(sigma)), frequency_radps=float(abs(lam.imag)),
                frequency_hz=float(abs(lam.imag) / (2 * math.pi)), growth_rate_1ps=float(lam.real),
                damping_g=float(2 * lam.real / max(abs(lam), 1e-300)), speed_range_kt=range_kt,
                trim_alpha_deg=float(math.degrees(z[0])), trim_elevator_deg=float(math.degrees(z[1])),
                beyond_static_divergence=bool(div is not None and vlo >= div["speed_fps"]),
                trim_limits_exceeded=self._trim_limits(z), first_crossing_ktas=float(cross[0]) if cross else math.nan))
        return out

    def _unstable_count(self, w) -> int:
        """Eigenvalues with Re > 0 (complex pairs once), the phugoid pair (the two of smallest
        modulus) left out unless ``include_phugoid``."""
        w = np.asarray(w)
        if not self.include_phugoid:
            w = w[np.argsort(np.abs(w))[2:]]
        return int(np.sum((w.real > 0) & (w.imag >= -1e-9)))

    # ------------------------------------------------------------ the boundary
    def _continue(self, prev: list, h: float, vlo: float, vhi: float):
        """Continue every crossing of the previous altitude to ``h`` (predictor + Newton); None on failure."""
        fm = self.fm
        out = []
        for ac in prev:
            y0 = ac.predict(h)
            sol = newton(fm, y0, h, ac.c, v_bounds=(0.5 * vlo, 2 * vhi))
            if sol is None:
                return None
            y, t, it = sol
            V = y[self.fm.nz]
            if not (vlo <= V <= vhi):
                return None
            if mac_pair(fm, y0, y) < 0.8:      # same branch as predicted
                return None
            out.append(_Active(ac.label, ac.direction, y, t, ac.c, h, it, (ac.h, ac.y), fm.last_slope))
        return out

    def _from_sweep(self, sw: Sweep, prev: list, vlo: float, vhi: float, singular: list) -> list:
        """Solve every crossing bracketed by a sweep; predictors from ``prev`` where they match."""
        h = sw.altitude_ft
        out = []
        sing = []
        if self.fm.has_singularity and sw.det is not None:
            d = sw.det
            for a in range(len(sw.speeds) - 1):
                if np.sign(d[a]) != np.sign(d[a + 1]) and sw.speeds[a + 1] >= vlo and sw.speeds[a] <= vhi:
                    vs = self.fm.singular_speed(float(sw.speeds[a]), float(sw.speeds[a + 1]), h, d[a], d[a + 1])
                    if vs is not None:
                        sing.append(vs)
                        if vlo <= vs <= vhi:
                            singular.append(self._singularity(h, vs))
        todo = []
        for j, lab, a, b, direction in self._crossings_from_sweep(sw, vlo, vhi):
            inside = [vs for vs in sing if sw.speeds[a] < vs < sw.speeds[b]]
            if not inside:
                todo.append((sw, j, lab, a, b, direction))
                continue
            # a pole passes through infinity in this interval: look for an ordinary crossing on
            # either side of it only
            sub = self._split_at_singularity(sw, j, a, b, inside[0])
            todo += [(s2, 0, lab, 0, 1, dr) for s2, dr in sub]
        for sw_, j, lab, a, b, direction in todo:
            guess = match = best = None
            wdt = sw_.speeds[b] - sw_.speeds[a]
            for ac in prev:
                if ac.label != lab or ac.direction != direction:
                    continue
                yp = ac.predict(h)
                if sw_.speeds[a] - wdt <= yp[self.fm.nz] <= sw_.speeds[b] + wdt:
                    d = abs(yp[self.fm.nz] - 0.5 * (sw_.speeds[a] + sw_.speeds[b]))
                    if best is None or d < best:
                        best, guess, match = d, (yp, ac.c), ac
            sol = self._solve_bracket(sw_, j, a, b, guess)
            if sol is None:
                self._warnings.append(f"at {h:g} ft the {lab} branch changes sign between "
                                      f"{sw_.speeds[a] * FPS_TO_KT:.2f} and {sw_.speeds[b] * FPS_TO_KT:.2f} KTAS "
                                      "but Newton did not converge there; crossing not reported")
                continue
            y, t, c, it = sol
            pv = (match.h, match.y) if match is not None and c is match.c else None
            out.append(_Active(lab, direction, y, t, c, h, it, pv, self.fm.last_slope))
        uniq = []   # the same crossing found from two tracks
        for ac in out:
            if not any(abs(ac.y[self.fm.nz] - u.y[self.fm.nz]) < 1e-6 and abs(abs(ac.y[self.fm.nz + 1]) - abs(u.y[self.fm.nz + 1])) < 1e-6
                       for u in uniq):
                uniq.append(ac)
        return uniq

    def _split_at_singularity(self, sw: Sweep, j, a, b, vs):
        """Sub-brackets [Va, vs-d], [vs+d, Vb] of track j that hold an ordinary sign change."""
        fm = self.fm
        h = sw.altitude_ft
        dv = 1e-4 * vs
        out = []
        for end, v in ((a, vs - dv), (b, vs + dv)):
            if not (sw.speeds[a] < v < sw.speeds[b]):
                continue
            A1, Z1 = fm.trimmed_a(np.array([v]), h)
            w1, X1 = fm.eig(A1[0])
            M = mac(fm, sw.vectors[end][:, [j]], X1)[0]     # eigenvector only: |lambda| is huge here
            k = int(np.argmax(M))
            le = sw.eigenvalues[end, j]
            if np.sign(w1[k].real) == np.sign(le.real) or w1[k].imag < -1e-9:
                continue
            pair = [(sw.speeds[end], le, sw.vectors[end][:, j], sw.z[end]), (v, w1[k], X1[:, k], Z1[0])]
            pair.sort(key=lambda t: t[0])
            direction = "destabilizing" if pair[0][1].real < 0 else "restabilizing"
            out.append((Sweep(h, np.array([pair[0][0], pair[1][0]]), np.array([[pair[0][1]], [pair[1][1]]]),
                              np.array([pair[0][2][:, None], pair[1][2][:, None]]), np.array([pair[0][3], pair[1][3]]),
                              [sw.labels[j]], sw.genesis_speed), direction))
        return out

    def _singularity(self, h: float, vs: float) -> dict:
        kt = vs * FPS_TO_KT
        return {"altitude_ft": h, "speed_fps": vs, "speed_ktas": kt,
                "speed_keas": kt * math.sqrt(float(atmosphere.density_ratio(h))),
                "modes": list(self.fm.residualize),
                "note": "static matrix of the residualized modes singular (their quasi-static divergence): "
                        "an eigenvalue of the reduced model passes through infinity; the residualized model "
                        "is not valid near and above this speed"}

    def _continue_singularities(self, prev: list, h: float, vlo: float, vhi: float):
        """Singularities at ``h`` from those at the previous altitude (constant-EAS predictor,
        regula falsi on det K); None if one cannot be bracketed near its prediction."""
        out = []
        s1 = math.sqrt(float(atmosphere.density_ratio(h)))
        for s_ in prev:
            v0 = s_["speed_keas"] * KT_TO_FPS / s1
            for rel in (1e-3, 1e-2, 5e-2):
                va, vb = v0 * (1 - rel), v0 * (1 + rel)
                vs = self.fm.singular_speed(va, vb, h)
                if vs is not None:
                    break
            if vs is None:
                return None
            if vlo <= vs <= vhi:
                out.append(self._singularity(h, vs))
            else:
                return None
        return out

    def _end_counts(self, alts, vlo: float, vhi: float) -> list:
        """Unstable counts at both range ends for several altitudes (one batched evaluation)."""
        fm = self.fm
        M = len(alts)
        V = np.tile([vlo, vhi], M)
        H = np.repeat(np.asarray(alts, float), 2)
        A, _ = fm.trimmed_a(V, H)
        w = np.linalg.eigvals(A)
        fm.counts["eig_decompositions"] += 2 * M
        return [(self._unstable_count(w[2 * i]), self._unstable_count(w[2 * i + 1])) for i in range(M)]

    def boundary(self, altitudes_ft, speed_range_kt=DEFAULT_SPEED_RANGE_KT, sweep_points: int = DEFAULT_SWEEP_POINTS,
                 resweep: str = "auto", progress=None, keep_sweeps: bool = False) -> BoundaryResult:
        """Flutter points at each altitude (ascending), continued in altitude.

        ``resweep="auto"``: sweep the first altitude, then continue every crossing altitude by
        altitude (predictor + Newton); the unstable-eigenvalue counts at both ends of the speed
        range are then checked for all continued altitudes in one batched evaluation, and the
        first altitude where a count changed (a crossing entered or left the range), or where a
        continuation failed, is re-swept and the continuation restarted from there.
        ``resweep="always"`` sweeps every altitude.  ``progress(k, n)`` is called as altitudes
        are done.
        """
        if resweep not in ("auto", "always"):
            raise InputError(f"resweep={resweep!r}: choose auto or always")
        fm = self.fm
        t0 = time.perf_counter()
        counts0 = dict(fm.counts)
        lo_kt, hi_kt = speed_range_kt
        vlo, vhi = lo_kt * KT_TO_FPS, hi_kt * KT_TO_FPS
        grid = np.linspace(vlo, vhi, max(2, int(sweep_points)))
        alts = sorted(set(float(h) for h in altitudes_ft))
        for h in alts:
            atmosphere.check_altitude(h)
        N = len(alts)
        self._warnings = []
        per_alt: list = [None] * N
        sing_at: list = [None] * N
        sweeps: dict = {}
        ends_at: list = [None] * N     # unstable counts at the two range ends, per altitude
        ref_at: list = [None] * N      # the sweep whose labels hold at each altitude's lower limit
        n_sweeps = 0
        done = 0
        k = 0
        while k < N:
            sw = sweep(fm, alts[k], grid)
            n_sweeps += 1
            if keep_sweeps:
                sweeps[alts[k]] = sw
            sing_at[k] = []
            per_alt[k] = self._from_sweep(sw, per_alt[k - 1] if k > 0 else [], vlo, vhi, sing_at[k])
            ends_k = self._end_state(sw, vlo, vhi)
            ends_at[k], ref_at[k] = ends_k, (sw, True)
            done = max(done, k + 1)
            if progress is not None:
                progress(done, N)
            j = k + 1
            while j < N and resweep == "auto":
                nxt = self._continue(per_alt[j - 1], alts[j], vlo, vhi)
                if nxt is None:
                    break
                nsing = self._continue_singularities(sing_at[j - 1], alts[j], vlo, vhi) if sing_at[j - 1] else []
                if nsing is None:
                    break
                per_alt[j], sing_at[j] = nxt, nsing
                j += 1
                if progress is not None and j > done:
                    done = j
                    progress(done, N)
            restart = j
            if j > k + 1:
                for i, cnt in enumerate(self._end_counts(alts[k + 1:j], vlo, vhi)):
                    if cnt != ends_k:
                        restart = k + 1 + i
                        break
                    ends_at[k + 1 + i], ref_at[k + 1 + i] = cnt, (sw, False)
            for i in range(restart, j):
                per_alt[i] = sing_at[i] = None
            k = restart
        singular = [s_ for ss in sing_at for s_ in ss]
        points, restab, it_hist = [], [], []
        sigmas = np.atleast_1d(atmosphere.density_ratio(np.array(alts)))
        for h, acts, sigma in zip(alts, per_alt, sigmas):
            for ac in acts:
                it_hist.append(ac.iterations)
                pt = self._point(h, ac.label, ac.direction, ac.y, ac.slope, ac.iterations, sigma)
                (points if ac.direction == "destabilizing" else restab).append(pt)
        elapsed = time.perf_counter() - t0
        stats = {k2: fm.counts[k2] - counts0[k2] for k2 in fm.counts}
        stats.update({"sweeps": n_sweeps, "altitudes": N, "seconds": elapsed,
                      "newton_iterations_per_point": (sum(it_hist) / len(it_hist)) if it_hist else 0.0,
                      "newton_iterations_max": max(it_hist) if it_hist else 0})
        points.sort(key=lambda p: (p.altitude_ft, p.speed_fps))
        restab.sort(key=lambda p: (p.altitude_ft, p.speed_fps))
        divergence = [d for d in map(self._divergence, alts) if d is not None]
        limits = []
        for h, ends, ref, sigma in zip(alts, ends_at, ref_at, sigmas):
            if ends is not None and ends[0] > 0:
                limits += self._lower_limit_states(h, ref[0], ref[1], vlo, (float(lo_kt), float(hi_kt)), sigma,
                                                   points + restab)
        for p in points + restab:
            what = (f"at {p.altitude_ft:g} ft the {p.branch} {'flutter onset' if p.direction == 'destabilizing' else 'restabilization'}"
                    f" at {p.speed_ktas:.2f} KTAS")
            if p.beyond_static_divergence:
                d = next(d for d in divergence if d["altitude_ft"] == p.altitude_ft)
                self._warnings.append(f"{what} lies beyond the static divergence speed {d['speed_ktas']:.2f} KTAS "
                                      f"({d['speed_fps']:.2f} ft/s): its trim is statically unstable (trim refuses "
                                      "it), outside the model's valid range")
            if p.trim_limits_exceeded:
                self._warnings.append(f"{what}: its trim exceeds the trim limits ({'; '.join(p.trim_limits_exceeded)})")
        self._warnings += [r.describe() for r in limits]
        res = BoundaryResult(vehicle=fm.vehicle_name, model=fm.description, states=fm.states,
                             residualize=fm.residualize, truncate=fm.truncate,
                             speed_range_kt=(float(lo_kt), float(hi_kt)), altitudes_ft=alts, points=points,
                             restabilizations=restab, stats=stats, include_phugoid=self.include_phugoid,
                             singularities=singular, warnings=list(dict.fromkeys(self._warnings)),
                             divergence=divergence, range_limits=limits)
        if keep_sweeps:
            res.sweeps = sweeps  # type: ignore[attr-defined]
        return res

    # ------------------------------------------------------------ checks and plots
    def branch_eigenvalue(self, V: float, h: float, phi_ref) -> complex:
        """Eigenvalue at (V, h) whose eigenvector correlates best with ``phi_ref`` (upper half plane)."""
        fm = self.fm
        A = fm.a_matrix(V, h)
        w, X = fm.eig(A)
        M = mac(fm, np.asarray(phi_ref, complex)[:, None], X)[0]
        M = np.where(w.imag >= -1e-12, M, -1)
        return complex(w[int(np.argmax(M))])

    def curves(self, h: float, speed_range_kt=DEFAULT_SPEED_RANGE_KT, n: int = 91) -> Sweep:
        """Tracked branches on a fine sweep (for V-g-f plots and root loci)."""
        lo, hi = speed_range_kt
        return sweep(self.fm, h, np.linspace(lo * KT_TO_FPS, hi * KT_TO_FPS, n))


def flutter_boundary(vehicle="ffad", altitudes_ft=(3000.0,), speed_range_kt=DEFAULT_SPEED_RANGE_KT,
                     residualize=(), truncate=(), **kw) -> BoundaryResult:
    """Convenience: load, build and solve in one call."""
    from ffad_opt.eom import build_model
    from ffad_opt.vehicle import load_vehicle

    veh = load_vehicle(vehicle) if isinstance(vehicle, str) else vehicle
    solver = FlutterSolver(build_model(veh), residualize, truncate)
    return solver.boundary(altitudes_ft, speed_range_kt, **kw)
