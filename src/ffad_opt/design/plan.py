"""Design of the next test point's excitation: the orthogonal multisine that shrinks the flutter-speed interval.

:func:`design_input` puts :mod:`.response` (linear model and its exact parameter sensitivities
at the test condition), :mod:`.fisher` (per-harmonic information, criteria),
:mod:`.allocation` (the convex power allocation) and :mod:`.phases` (peak factor) together:

1. the harmonics ``k / T`` of the record's excitation window ``T`` inside the band (below
   Nyquist) are the candidates, on every surface;
2. ``g = dV_f/dtheta`` of the body-freedom flutter (BFF) point of the identified vehicle at
   the altitude (:mod:`ffad_opt.flutter.sensitivity`) and ``M0`` = the inverse of the ID file's
   covariance of ``theta`` (nuisance quantities marginalised);
3. the powers are allocated under mean-square budgets (deflection per surface, acceleration per
   wing accelerometer) derived from the peak limits with crest factors, one harmonic per
   surface;
4. phases minimise the largest peak / limit; the crest factors measured are fed back into the
   budgets (three passes, the best kept); a common scale then meets every limit exactly (the
   largest ratio = 1), and each surface still below its deflection limit is scaled up as far as
   every limit allows;
5. the default multisine (flat, Schroeder phases, :func:`ffad_opt.maneuvers.multisine`) of the
   same record is scaled to the largest amplitude that meets the same peak deflection and the
   same peak (or rms) wing acceleration; its information gives the width it would achieve.

Widths are of the ``confidence`` delta-method interval of the BFF speed (KTAS):
``2 z sqrt(g^T C g)`` before (``C`` the prior covariance), after the designed log
(``C = (M0 + M)^-1``) and after the default one.

The surface samples are flown linearly interpolated between samples (first-order hold, as
``simulate`` and ``identify`` assume): a sampled harmonic at ``f`` then has the amplitude
``sinc^2(f / fs)`` of the continuous one, applied to the surface columns of ``H`` and ``dH``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ffad_opt.errors import InputError
from ffad_opt.units import FPS_TO_KT, G0_FPS2

from .excitation import Excitation, window_samples
from .fisher import OBJECTIVES, criterion, harmonic_information, noise_spectrum_inverse

__all__ = ["DesignSpec", "DesignResult", "design_input", "default_multisine", "wing_stations"]

DEFAULT_BAND_HZ = (0.1, 8.0)
DEFAULT_CREST = 1.5
"""Starting crest factor of the mean-square budgets (replaced by the measured ones)."""


@dataclass(frozen=True)
class DesignSpec:
    """What to design (units in the names)."""

    airspeed_fps: float
    altitude_ft: float
    surfaces: tuple
    duration_s: float
    rate_hz: float = 50.0
    start_s: float = 1.0
    band_hz: tuple = DEFAULT_BAND_HZ
    max_deflection_deg: float = 1.5
    max_accel_g: float | None = None
    accel_limit: str = "peak"          # or "rms"
    objective: str = "flutter-speed"
    confidence: float = 0.95
    seed: int = 0


@dataclass
class DesignResult:
    excitation: Excitation
    width_before_kt: float
    width_after_kt: float
    width_default_kt: float
    default_amplitude_deg: float
    summary: dict = field(default_factory=dict)
    default_excitation: Excitation | None = None


def wing_stations(accel_outputs) -> tuple:
    """The accelerometers limited by ``--max-accel-g``: those on the wing (``wing`` in the
    station name), all when none is."""
    w = tuple(a for a in accel_outputs if "wing" in a)
    return w or tuple(accel_outputs)


def _check(spec: DesignSpec, vehicle) -> None:
    s = spec
    for v, what in ((s.airspeed_fps, "--airspeed"), (s.altitude_ft, "--altitude-ft"), (s.duration_s, "--duration-s"),
                    (s.rate_hz, "--rate-hz"), (s.max_deflection_deg, "--max-deflection-deg")):
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise InputError(f"{what} {v!r} must be a finite number")
    if s.objective not in OBJECTIVES:
        raise InputError(f"--objective {s.objective!r}: choose one of {', '.join(OBJECTIVES)}")
    if not s.surfaces:
        raise InputError(f"--surfaces: none given; surfaces are {', '.join(vehicle.surfaces)}")
    bad = [x for x in s.surfaces if x not in vehicle.surfaces]
    if bad:
        raise InputError(f"--surfaces: unknown surface(s) {', '.join(bad)}; surfaces of {vehicle.name} are "
                         f"{', '.join(vehicle.surfaces)}")
    dup = sorted({x for x in s.surfaces if s.surfaces.count(x) > 1})
    if dup:
        raise InputError(f"--surfaces: {dup[0]} given twice")
    if s.max_deflection_deg <= 0:
        raise InputError(f"--max-deflection-deg {s.max_deflection_deg:g}: the amplitude limit must be positive")
    if s.max_accel_g is not None and not (math.isfinite(s.max_accel_g) and s.max_accel_g > 0):
        raise InputError(f"--max-accel-g {s.max_accel_g:g}: the acceleration limit must be positive")
    if s.accel_limit not in ("peak", "rms"):
        raise InputError(f"--accel-limit {s.accel_limit!r}: choose peak or rms")
    if s.duration_s <= s.start_s:
        raise InputError(f"--duration-s {s.duration_s:g}: the record must be longer than the {s.start_s:g} s lead-in")
    nyq = 0.5 * s.rate_hz
    f0, f1 = s.band_hz
    if not (math.isfinite(f0) and math.isfinite(f1) and 0 <= f0 < f1):
        raise InputError(f"--band-hz {f0:g}:{f1:g}: must satisfy 0 <= F0 < F1")
    if f1 >= nyq:
        raise InputError(f"--band-hz {f0:g}:{f1:g}: reaches the Nyquist frequency {nyq:g} Hz of a {s.rate_hz:g} Hz "
                         f"record; lower F1 below {nyq:g} Hz")
    if not 0 < s.confidence < 1:
        raise InputError(f"--confidence {s.confidence:g} must be between 0 and 1")


def _bff(vehicle, altitude_ft: float, names):
    """(FlutterPoint, PointSensitivity) of the lowest BFF (genesis eta1) point at the altitude."""
    from ffad_opt.eom import build_model
    from ffad_opt.flutter import FlutterSolver
    from ffad_opt.flutter.sensitivity import BoundarySensitivity

    solver = FlutterSolver(build_model(vehicle))
    res = solver.boundary([float(altitude_ft)])
    pts = [p for p in res.points if p.genesis_mode == "eta1" and p.direction == "destabilizing"]
    if not pts:
        raise InputError(f"the identified vehicle has no body-freedom flutter point at {altitude_ft:g} ft in the "
                         "speed range: nothing to design for")
    pt = min(pts, key=lambda p: p.speed_fps)
    return pt, BoundarySensitivity(solver.fm, names).at(pt)


def _harmonic_table(exc: Excitation):
    """(surface index per harmonic, k, amplitude rad, phase) of an excitation, flattened."""
    js, ks, a, ph = [], [], [], []
    for j, s in enumerate(exc.surfaces):
        js += [j] * exc.harmonics[s].size
        ks += list(exc.harmonics[s])
        a += list(exc.amplitudes_rad[s])
        ph += list(exc.phases_rad[s])
    return np.array(js, int), np.array(ks, int), np.array(a), np.array(ph)


def default_multisine(spec: DesignSpec, amplitude_deg: float, vehicle_name: str = "") -> Excitation:
    """The default orthogonal multisine of ``ffad-opt simulate --maneuver multisine`` (flat, Schroeder
    phases, peak ``amplitude_deg`` per surface) as an :class:`Excitation` (its harmonics read off
    the window's DFT, exact on the sample grid)."""
    from ffad_opt.maneuvers import multisine

    n_rec = int(round(spec.duration_s * spec.rate_hz)) + 1
    t = np.arange(n_rec) / spec.rate_hz
    sig = multisine(t, amplitude_deg, len(spec.surfaces), spec.band_hz, spec.start_s)
    n = window_samples(spec.duration_s, spec.rate_hz, spec.start_s)
    i0 = n_rec - n
    H, A, P = {}, {}, {}
    for j, s in enumerate(spec.surfaces):
        X = np.fft.rfft(sig[j, i0:]) * 2 / n
        k = np.flatnonzero(np.abs(X) > 1e-9 * np.abs(X).max())
        H[s], A[s] = k, np.abs(X[k])
        P[s] = np.angle(X[k]) + np.pi / 2          # a sin(w t + phi) has DFT coefficient a e^{j(phi - pi/2)}
    return Excitation(vehicle_name, float(spec.rate_hz), float(spec.duration_s), float(spec.start_s), n / spec.rate_hz,
                      H, A, P, {"design": {"kind": "default multisine", "amplitude_deg": float(amplitude_deg)}})


class _Context:
    """Everything at the test condition the design and the comparison share."""

    def __init__(self, spec, vehicle, ident, noise_rms, sigma_w_fps):
        from ffad_opt.eom import layout_of
        from ffad_opt.turbulence import length_scale_w_ft

        from .response import OUTPUT_ALIASES, point_model

        lay = layout_of(vehicle)
        self.names = tuple(ident.names)
        fisher_out = [o for o in noise_rms]
        model_out = [OUTPUT_ALIASES.get(o, o) for o in fisher_out]
        self.accel = wing_stations(lay.accel_outputs)
        outs = tuple(model_out) + tuple(a for a in self.accel if a not in model_out)
        self.pm = point_model(vehicle, self.names, spec.airspeed_fps, spec.altitude_ft, outs, spec.rate_hz)
        self.nf = len(model_out)
        self.ia = [outs.index(a) for a in self.accel]
        self.R = np.array([float(noise_rms[o]) ** 2 for o in fisher_out])
        if np.any(~np.isfinite(self.R)) or np.any(self.R <= 0):
            raise InputError("the identification's residual rms must be positive and finite for every output")
        self.sigma_w = float(sigma_w_fps)
        self.L_w = length_scale_w_ft(spec.altitude_ft)
        self.spec = spec
        self.n = window_samples(spec.duration_s, spec.rate_hz, spec.start_s)
        self.T = self.n / spec.rate_hz
        self.js = [vehicle.surfaces.index(s) for s in spec.surfaces]
        self._cache = {}

    def harmonics(self, ks):
        """(M (nk, ns, k, k), accel response (nk, ns, na) complex) at harmonics ``ks``."""
        ks = np.asarray(ks, int)
        key = tuple(ks)
        if key in self._cache:
            return self._cache[key]
        w = 2 * np.pi * ks / self.T
        H, dH = self.pm.response(w)
        m = self.pm.B.shape[1]
        # the logged surface samples are linearly interpolated between samples (simulate, identify):
        # a sampled sinusoid so held has the fundamental amplitude sinc^2(f / fs) (zero phase)
        hold = np.sinc(ks / self.T / self.spec.rate_hz) ** 2
        H = H.copy()
        H[:, :, :m - 1] *= hold[:, None, None]
        dH = dH * np.concatenate([np.broadcast_to(hold[:, None], (ks.size, m - 1)), np.ones((ks.size, 1))],
                                 axis=1)[:, None, None, :]
        Pinv = noise_spectrum_inverse(self.R, H[:, :self.nf, m - 1], w, self.sigma_w, self.L_w, self.spec.airspeed_fps,
                                      self.spec.rate_hz)
        M = np.stack([harmonic_information(dH[:, :, :self.nf, j], Pinv, self.n) for j in self.js], axis=1)
        acc = np.stack([H[:, self.ia, j] for j in self.js], axis=1)
        self._cache[key] = (M, acc)
        return M, acc

    def information(self, exc: Excitation):
        js, ks, a, _ = _harmonic_table(exc)
        M, _ = self.harmonics(ks)
        surf_idx = np.array([list(self.spec.surfaces).index(exc.surfaces[j]) for j in js], int)
        return np.einsum("i,ikl->kl", a ** 2, M[np.arange(ks.size), surf_idx])

    def accel_series(self, exc: Excitation):
        """Predicted accelerometer responses over one window (na, n), ft/s^2."""
        js, ks, a, ph = _harmonic_table(exc)
        _, acc = self.harmonics(ks)
        surf_idx = np.array([list(self.spec.surfaces).index(exc.surfaces[j]) for j in js])
        Hc = acc[np.arange(ks.size), surf_idx]                   # (nh, na)
        t = np.arange(self.n) / self.spec.rate_hz
        E = np.exp(1j * np.outer(t, 2 * np.pi * ks / self.T))  # (n, nh)
        Z = (a * np.exp(1j * ph))[:, None] * Hc                 # (nh, na)
        return (E @ Z).imag.T


def _limit_value(series, kind):
    return np.abs(series).max(axis=1) if kind == "peak" else np.sqrt(np.mean(series ** 2, axis=1))


def design_input(spec: DesignSpec, vehicle, ident, noise_rms: dict, sigma_w_fps: float = 0.0,
                 progress=None) -> DesignResult:
    """Design the excitation of ``spec`` for the identified ``vehicle`` (its estimates applied),
    ``ident`` (:class:`~ffad_opt.flutter.uncertainty.IdentifiedParameters`: names, covariance),
    ``noise_rms`` (identification output -> residual rms, model units) and the identified gust
    ``sigma_w_fps`` (module doc).  Bad input is an :class:`InputError`."""
    from ffad_opt.flutter.interval_limits import normal_quantile

    t0 = time.perf_counter()
    _check(spec, vehicle)
    if not noise_rms:
        raise InputError("the identification records no residual rms per output (written by identify --json)")
    dmax = float(vehicle.params.get("delta_max_deg", 90.0))
    ctx = _Context(spec, vehicle, ident, noise_rms, sigma_w_fps)
    for s in spec.surfaces:
        trim = ctx.pm.trim_deg[s]
        if abs(trim) + spec.max_deflection_deg > dmax:
            raise InputError(f"--max-deflection-deg {spec.max_deflection_deg:g}: {s} trims at {trim:.2f} deg, so the "
                             f"excitation would pass the surface limit +-{dmax:g} deg (delta_max_deg)")
    pt, sens = _bff(vehicle, spec.altitude_ft, ctx.names)
    if spec.airspeed_fps >= pt.speed_fps:
        raise InputError(f"--airspeed {spec.airspeed_fps * FPS_TO_KT:.2f} KTAS is at or above the predicted BFF speed "
                         f"{pt.speed_ktas:.2f} KTAS at {spec.altitude_ft:g} ft: no test point there")
    g = np.asarray(sens.dspeed_fps, float) * FPS_TO_KT           # KTAS per parameter unit
    C0 = np.asarray(ident.covariance, float)
    sd_before = math.sqrt(max(float(g @ C0 @ g), 0.0))
    if not np.any(np.abs(g) * np.sqrt(np.diag(C0)) > 1e-9 * max(pt.speed_ktas, 1.0)) or sd_before <= 1e-12:
        raise InputError(f"the parameters {', '.join(ctx.names)} have no effect on the BFF speed "
                         f"({pt.speed_ktas:.2f} KTAS; dV/dtheta = {', '.join(f'{v:.3g}' for v in g)}): "
                         "there is no flutter-speed interval to shrink; free parameters that move the flutter speed")
    try:
        M0 = np.linalg.inv(C0)
    except np.linalg.LinAlgError:
        raise InputError("the prior covariance of the identified parameters is singular") from None
    M0 = 0.5 * (M0 + M0.T)

    f0, f1 = spec.band_hz
    k_lo = max(1, int(math.ceil(f0 * ctx.T - 1e-9)))
    k_hi = min(int(math.floor(f1 * ctx.T + 1e-9)), int(math.ceil(0.5 * ctx.n)) - 1)
    ks = np.arange(k_lo, k_hi + 1)
    if ks.size < len(spec.surfaces):
        raise InputError(f"--band-hz {f0:g}:{f1:g}: only {ks.size} harmonic(s) of 1/{ctx.T:g} s in the band for "
                         f"{len(spec.surfaces)} surface(s); widen the band or lengthen the record")
    M, acc = ctx.harmonics(ks)                                    # (nk, ns, k, k), (nk, ns, na)
    ns, na = len(spec.surfaces), len(ctx.accel)
    A = math.radians(spec.max_deflection_deg)
    pref = A ** 2                                                 # power unit of the allocation
    Mi = (M * pref).reshape(-1, M.shape[2], M.shape[3])          # candidate = (harmonic, surface)
    harm_of = np.repeat(ks, ns)
    surf_of = np.tile(np.arange(ns), ks.size)
    Gacc = None if spec.max_accel_g is None else spec.max_accel_g * G0_FPS2
    scale = np.abs(ident.estimates) if spec.objective != "flutter-speed" else None
    crest_s, crest_a = np.full(ns, DEFAULT_CREST), np.full(na, DEFAULT_CREST)
    from .allocation import allocate
    from .phases import optimise_phases

    best = None
    for _pass in range(3):
        rows, b = [], []
        for j in range(ns):
            rows.append(np.where(surf_of == j, 0.5, 0.0))
            b.append((1.0 / crest_s[j]) ** 2)
        if Gacc is not None:
            mag2 = (np.abs(acc) ** 2).reshape(-1, na) * pref     # (cand, na)
            for c in range(na):
                rows.append(0.5 * mag2[:, c])
                b.append((Gacc / (crest_a[c] if spec.accel_limit == "peak" else 1.0)) ** 2)
        L, b = np.array(rows), np.array(b)
        out = allocate(spec.objective, M0, Mi, L, b, surf_of, harm_of, g=g, scale=scale)
        p = out["p"]
        on = p > 1e-9 * max(p.max(), 1e-300)
        amp = np.sqrt(p[on]) * A                                  # rad
        kk, jj = harm_of[on], surf_of[on]
        w = 2 * np.pi * kk / ctx.T
        t = np.arange(ctx.n) / spec.rate_hz
        Cm = np.zeros((ns + (na if (Gacc is not None and spec.accel_limit == "peak") else 0), kk.size))
        Psi = np.zeros_like(Cm)
        for j in range(ns):
            Cm[j, jj == j] = amp[jj == j]
        lim = [A] * ns
        if Cm.shape[0] > ns:
            Hc = acc.reshape(-1, na)[np.flatnonzero(on)]          # (nh, na)
            Cm[ns:] = (amp[:, None] * np.abs(Hc)).T
            Psi[ns:] = np.angle(Hc).T
            lim += [Gacc] * na
        phi, ratio = optimise_phases(w, t, Cm, Psi, np.array(lim), seed=spec.seed)
        H_, A_, P_ = {}, {}, {}
        for j, s in enumerate(spec.surfaces):
            sel = jj == j
            order = np.argsort(kk[sel])
            H_[s], A_[s], P_[s] = kk[sel][order], amp[sel][order], phi[sel][order]
        cand = Excitation(vehicle.name, float(spec.rate_hz), float(spec.duration_s), float(spec.start_s), ctx.T,
                          H_, A_, P_)
        # the whole excitation scaled so that the largest peak (or rms) ratio is exactly one
        cand = _fill_surfaces(ctx, _scale_to_limits(ctx, _start_shift(cand), spec, Gacc), spec, Gacc)
        v = float(g @ np.linalg.solve(M0 + ctx.information(cand), g))
        if best is None or v < best[0]:
            best = (v, cand, out)
        # crest factors measured -> budgets of the next pass
        rms = np.sqrt(0.5 * np.array([np.sum(Cm[j] ** 2) for j in range(Cm.shape[0])]))
        peak = ratio * np.array(lim)
        cf = np.where(rms > 0, peak / np.maximum(rms, 1e-300), DEFAULT_CREST)
        crest_s = np.maximum(cf[:ns], 1.0)
        if Cm.shape[0] > ns:
            crest_a = np.maximum(cf[ns:], 1.0)
    _, exc, out = best
    M_des = ctx.information(exc)
    z = normal_quantile(spec.confidence)
    var_after = float(g @ np.linalg.solve(M0 + M_des, g))
    # the default multisine at the same limits
    d1 = default_multisine(spec, spec.max_deflection_deg, vehicle.name)
    fac = 1.0
    if Gacc is not None:
        fac = min(1.0, Gacc / float(_limit_value(ctx.accel_series(d1), spec.accel_limit).max()))
    dflt = default_multisine(spec, spec.max_deflection_deg * fac, vehicle.name)
    M_def = ctx.information(dflt)
    var_def = float(g @ np.linalg.solve(M0 + M_def, g))
    design_s = time.perf_counter() - t0
    acc_des = ctx.accel_series(exc)
    acc_def = ctx.accel_series(dflt)
    w_before, w_after, w_def = 2 * z * sd_before, 2 * z * math.sqrt(var_after), 2 * z * math.sqrt(var_def)
    Mrel = np.linalg.solve(M0 + M_des, M_des)
    summary = {
        "objective": spec.objective, "confidence": spec.confidence, "parameters": list(ctx.names),
        "flutter": {"branch": pt.branch, "speed_ktas": pt.speed_ktas, "frequency_radps": pt.frequency_radps,
                    "altitude_ft": spec.altitude_ft, "dspeed_ktas_dtheta": dict(zip(ctx.names, map(float, g)))},
        "width_before_kt": w_before, "width_after_kt": w_after, "width_default_kt": w_def,
        "width_ratio_default_to_designed": w_def / w_after,
        "criterion": {"relaxed": float(out["J_relaxed"]), "orthogonal": float(out["J"]), "gap": float(out["gap"]),
                      "iterations": int(out["iterations"])},
        "prior_share_after": float(g @ np.linalg.solve(M0 + M_des, M0 @ np.linalg.solve(M0 + M_des, g))) / var_after,
        "information_ratio_trace": float(np.trace(Mrel)),
        "limits": {"max_deflection_deg": spec.max_deflection_deg, "max_accel_g": spec.max_accel_g,
                   "accel_limit": spec.accel_limit, "accelerometers": list(ctx.accel)},
        "designed": {"peak_deflection_deg": exc.peak_deg(),
                     "peak_accel_g": dict(zip(ctx.accel, map(float, np.abs(acc_des).max(axis=1) / G0_FPS2))),
                     "rms_accel_g": dict(zip(ctx.accel, map(float, np.sqrt(np.mean(acc_des ** 2, axis=1)) / G0_FPS2))),
                     "harmonics": int(sum(h.size for h in exc.harmonics.values()))},
        "default": {"amplitude_deg": spec.max_deflection_deg * fac, "peak_deflection_deg": dflt.peak_deg(),
                    "peak_accel_g": dict(zip(ctx.accel, map(float, np.abs(acc_def).max(axis=1) / G0_FPS2))),
                    "rms_accel_g": dict(zip(ctx.accel, map(float, np.sqrt(np.mean(acc_def ** 2, axis=1)) / G0_FPS2))),
                    "band_hz": list(spec.band_hz)},
        "noise": {"residual_rms": {k: float(v) for k, v in noise_rms.items()}, "sigma_w_fps": float(sigma_w_fps)},
        "design_s": design_s,
    }
    info = {"condition": {"airspeed_fps": spec.airspeed_fps, "airspeed_kt": spec.airspeed_fps * FPS_TO_KT,
                          "altitude_ft": spec.altitude_ft},
            "design": summary}
    exc = Excitation(exc.vehicle, exc.rate_hz, exc.duration_s, exc.start_s, exc.period_s, exc.harmonics,
                     exc.amplitudes_rad, exc.phases_rad, info)
    if progress:
        progress(f"designed in {design_s:.1f} s")
    return DesignResult(exc, w_before, w_after, w_def, spec.max_deflection_deg * fac, summary, dflt)


def _start_shift(exc: Excitation) -> Excitation:
    """A common shift of a whole number of samples (peaks kept) to where the surfaces' deflections
    are smallest (the window starts with almost no jump)."""
    tw = exc.window_time()
    sig = exc.signals(tw)
    lvl = np.max(np.stack([np.abs(v) / max(np.abs(v).max(), 1e-300) for v in sig.values()]), axis=0)
    n0 = int(np.argmin(lvl))
    shift = n0 / exc.rate_hz
    P = {s: np.mod(exc.phases_rad[s] + 2 * np.pi * exc.harmonics[s] * shift / exc.period_s, 2 * np.pi)
         for s in exc.surfaces}
    return Excitation(exc.vehicle, exc.rate_hz, exc.duration_s, exc.start_s, exc.period_s, exc.harmonics,
                      exc.amplitudes_rad, P, exc.info)


def _scale_to_limits(ctx, exc: Excitation, spec: DesignSpec, Gacc) -> Excitation:
    """``exc`` scaled by one factor so that its largest ratio of peak deflection / limit and
    (peak or rms) wing acceleration / limit is one."""
    pk = exc.peak_deg()
    r = [pk[s] / spec.max_deflection_deg for s in exc.surfaces if exc.harmonics[s].size]
    if Gacc is not None:
        r.append(float(_limit_value(ctx.accel_series(exc), spec.accel_limit).max()) / Gacc)
    f = 1.0 / max(r)
    return Excitation(exc.vehicle, exc.rate_hz, exc.duration_s, exc.start_s, exc.period_s, exc.harmonics,
                      {s: a * f for s, a in exc.amplitudes_rad.items()}, exc.phases_rad, exc.info)


def _ratios(ctx, exc: Excitation, spec: DesignSpec, Gacc) -> float:
    pk = exc.peak_deg()
    r = [pk[s] / spec.max_deflection_deg for s in exc.surfaces if exc.harmonics[s].size]
    if Gacc is not None:
        r.append(float(_limit_value(ctx.accel_series(exc), spec.accel_limit).max()) / Gacc)
    return max(r)


def _fill_surfaces(ctx, exc: Excitation, spec: DesignSpec, Gacc, iters: int = 30) -> Excitation:
    """Each surface below its deflection limit scaled up (bisection) as far as every limit allows:
    more amplitude never lowers the information, so the common scaling's slack is used."""
    for s in exc.surfaces:
        pk = exc.peak_deg()[s]
        if exc.harmonics[s].size == 0 or pk >= spec.max_deflection_deg * (1 - 1e-9):
            continue

        def scaled(f):
            A = dict(exc.amplitudes_rad)
            A[s] = A[s] * f
            return Excitation(exc.vehicle, exc.rate_hz, exc.duration_s, exc.start_s, exc.period_s, exc.harmonics,
                              A, exc.phases_rad, exc.info)

        lo, hi = 1.0, spec.max_deflection_deg / pk
        if _ratios(ctx, scaled(hi), spec, Gacc) <= 1.0 + 1e-12:
            exc = scaled(hi)
            continue
        for _ in range(iters):
            mid = 0.5 * (lo + hi)
            if _ratios(ctx, scaled(mid), spec, Gacc) <= 1.0 + 1e-12:
                lo = mid
            else:
                hi = mid
        exc = scaled(lo)
    return exc
