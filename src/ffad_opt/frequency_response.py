"""Frequency responses from a flight record and from a linear(ised) model (pure numpy / scipy).

Estimators (``docs/frequency-response.md``)
    * :func:`welch_frf` -- the multiple-input **H1** estimate ``H(f) = S_yu(f) S_uu(f)^-1`` from
      Welch-averaged cross-spectra (``scipy.signal.csd``: Hann window, 50 % overlap, linear detrend
      per segment by default), with the **multiple coherence** ``gamma^2_{y:u} = S_yu S_uu^-1 S_uy
      / S_yy`` of every output on all inputs together and the **ordinary coherence**
      ``|S_yu_j|^2 / (S_uu_jj S_yy)`` of every pair.  Several inputs are well posed when
      ``S_uu`` is well conditioned at every frequency, as it is for orthogonal multisines (each
      harmonic on one input) or independent random inputs; the condition number is returned.
    * :func:`harmonic_frf` -- for a periodic orthogonal multisine: the DFT of every period of the
      record (rectangular window, no leakage for a steady periodic response), averaged over the
      periods, at the harmonics each input excites (each harmonic on one input, so
      ``H_ij(f_k) = Y_i(f_k) / U_j(f_k)``).

Confidence band (Bendat & Piersol, *Random Data*, 4th ed., Sec. 9.2.4 and 9.3; Goodman 1965)
    The H1 estimate of one output row is a complex least-squares regression over ``n`` averages
    with ``q`` inputs.  For Gaussian noise independent of the inputs, ``|H^ - H|^2 / (s^2 [S_uu^-1]_jj)``
    is ``F(2, 2(n - q))``: the true ``H_ij`` lies, with probability ``P``, within the circle of
    radius ``r`` about the estimate, ``r^2 = F_{2, 2(n-q); P} (1 - gamma^2_{y:u}) S_yy [S_uu^-1]_jj
    / (n - q)`` (for one input the classical ``(2 / (n_f - 2)) F_{2, n_f - 2} (1 - gamma^2) S_yy / S_uu``,
    ``n_f = 2 n``).  Welch segments overlap, so ``n`` is the *equivalent* number of independent
    averages of the window and overlap (Welch 1967: ``n_d / (1 + 2 sum_k (1 - k/n_d) rho_k^2)``,
    ``rho_k`` the window's overlap correlation at lag ``k`` segments; Hann, 50 %: ``rho_1 = 0.167``).
    The magnitude band is ``|H^| -+ r``, the phase band ``+- asin(r / |H^|)`` (unbounded when
    ``r >= |H^|``).  For the harmonic estimator with ``P >= 2`` periods the same construction
    with the period-to-period scatter ``s^2`` of the output DFT gives ``r^2 = F_{2, 2(P-1); P} s^2
    / (P |U_j|^2)`` (the input is the known command).  Coverage: ``bench/frf_coverage.py``.

The model's side (its FRF at the record's condition, the sampled-data hold) is :mod:`ffad_opt.model_frf`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ffad_opt.errors import InputError

__all__ = ["WINDOWS", "FRFEstimate", "equivalent_averages", "f_quantile", "band_radius",
           "welch_frf", "harmonic_frf", "lpm_frf", "lpm_frf_record", "excited_lines", "phase_deg", "magnitude_band",
           "phase_halfwidth_deg"]

WINDOWS = ("hann", "hamming", "boxcar", "blackman")


@dataclass(frozen=True)
class FRFEstimate:
    """An FRF estimate: ``f_hz`` (nf,), ``H`` (nf, p, m) complex, ``radius`` (nf, p, m) of the
    confidence circle (NaN where none), ``coherence`` (nf, p, m) ordinary, ``multiple_coherence``
    (nf, p), ``Syy`` (nf, p) and ``Suu`` (nf, m, m) spectra (one-sided densities, unit^2/Hz),
    ``condition`` (nf,) of ``S_uu``, ``n_averages`` (segments or periods) and ``n_effective``."""

    estimator: str
    f_hz: np.ndarray
    H: np.ndarray
    radius: np.ndarray
    coherence: np.ndarray
    multiple_coherence: np.ndarray
    Syy: np.ndarray
    Suu: np.ndarray
    condition: np.ndarray
    n_averages: int
    n_effective: float
    confidence: float
    settings: Mapping = field(default_factory=dict)
    input_of_line: np.ndarray | None = None   # harmonic: index of the input each line excites


# ------------------------------------------------------------------------------ statistics
def f_quantile(dfd: float, confidence: float) -> float:
    """Quantile ``F_{2, dfd}`` at ``confidence`` (closed form: ``(dfd/2) ((1-P)^(-2/dfd) - 1)``)."""
    if not dfd > 0:
        return math.nan
    return 0.5 * dfd * ((1.0 - confidence) ** (-2.0 / dfd) - 1.0)


def equivalent_averages(window: str, nperseg: int, step: int, n_segments: int) -> float:
    """Welch's equivalent number of independent averages of ``n_segments`` segments of
    ``nperseg`` samples ``step`` apart (``n_d / (1 + 2 sum_k (1 - k/n_d) rho_k^2)``)."""
    import scipy.signal as ss

    w = ss.get_window(window, nperseg)
    e = float(np.sum(w * w))
    s = 0.0
    for k in range(1, n_segments):
        lag = k * step
        if lag >= nperseg:
            break
        rho = float(np.sum(w[:nperseg - lag] * w[lag:])) / e
        s += (1.0 - k / n_segments) * rho * rho
    return n_segments / (1.0 + 2.0 * s)


def band_radius(n_eff: float, n_inputs: int, confidence: float, noise_psd, inv_diag) -> np.ndarray:
    """Radius of the confidence circle: ``F_{2,2(n-q)} noise_psd [S_uu^-1]_jj / (n - q)``, square-rooted,
    ``noise_psd = (1 - gamma^2_{y:u}) S_yy``."""
    dof = n_eff - n_inputs
    if not dof > 0:
        return np.full(np.broadcast(noise_psd, inv_diag).shape, np.nan)
    return np.sqrt(np.maximum(f_quantile(2.0 * dof, confidence) * noise_psd * inv_diag / dof, 0.0))


def magnitude_band(H, radius):
    """(lo, hi) of ``|H|`` from the circle (lo clipped at 0)."""
    a = np.abs(H)
    return np.maximum(a - radius, 0.0), a + radius


def phase_halfwidth_deg(H, radius) -> np.ndarray:
    """Half-width of the phase band, deg (180 where the circle contains the origin, NaN with no band)."""
    a = np.abs(H)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = radius / a
    out = np.degrees(np.arcsin(np.clip(ratio, 0.0, 1.0)))
    out = np.where(ratio >= 1.0, 180.0, out)
    return np.where(np.isnan(radius), np.nan, out)


def phase_deg(H, axis: int = 0) -> np.ndarray:
    """Unwrapped phase (deg) along ``axis``, shifted by 360 deg so the first value is in (-180, 180]."""
    ph = np.degrees(np.unwrap(np.angle(H), axis=axis))
    first = np.take(ph, [0], axis=axis)
    return ph - 360.0 * np.ceil((first - 180.0) / 360.0)


# ------------------------------------------------------------------------------ estimators
def _check_arrays(u, y) -> tuple[np.ndarray, np.ndarray]:
    u, y = np.asarray(u, float), np.asarray(y, float)
    if u.ndim == 1:
        u = u[:, None]
    if y.ndim == 1:
        y = y[:, None]
    if u.ndim != 2 or y.ndim != 2 or u.shape[0] != y.shape[0]:
        raise InputError(f"inputs {u.shape} and outputs {y.shape} must be (samples, channels) of one length")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise InputError("inputs and outputs must be finite")
    return u, y


def welch_frf(u, y, fs_hz: float, nperseg: int, *, overlap: float = 0.5, window: str = "hann",
              detrend: str = "linear", confidence: float = 0.95) -> FRFEstimate:
    """Multiple-input H1 estimate from Welch cross-spectra (module doc): ``u`` (N, m), ``y`` (N, p)."""
    import scipy.signal as ss

    u, y = _check_arrays(u, y)
    n, m = u.shape
    p = y.shape[1]
    if window not in WINDOWS:
        raise InputError(f"window {window!r}: choose one of {', '.join(WINDOWS)}")
    if not 0.0 <= overlap < 1.0:
        raise InputError(f"overlap {overlap:g} must be in [0, 1)")
    nperseg = int(nperseg)
    if nperseg < 8 or nperseg > n:
        raise InputError(f"segment of {nperseg} samples: needs 8 .. {n} (the record's length)")
    noverlap = int(round(overlap * nperseg))
    step = nperseg - noverlap
    nseg = (n - noverlap) // step
    kw = dict(fs=fs_hz, window=window, nperseg=nperseg, noverlap=noverlap, detrend=detrend, scaling="density")
    f, _ = ss.csd(u[:, 0], u[:, 0], **kw)
    Suu = np.empty((f.size, m, m), complex)
    Syu = np.empty((f.size, p, m), complex)
    Syy = np.empty((f.size, p))
    # scipy.signal.csd(x, y) = conj(X) Y: S_ab = E[A B*] is csd(b, a)
    for a in range(m):
        for b in range(a, m):
            Suu[:, a, b] = ss.csd(u[:, b], u[:, a], **kw)[1]
            Suu[:, b, a] = np.conj(Suu[:, a, b])
        Suu[:, a, a] = Suu[:, a, a].real
    for i in range(p):
        Syy[:, i] = ss.csd(y[:, i], y[:, i], **kw)[1].real
        for j in range(m):
            Syu[:, i, j] = ss.csd(u[:, j], y[:, i], **kw)[1]
    keep = np.ones(f.size, bool)
    keep[0] = False                               # DC: removed by the detrend
    f, Suu, Syu, Syy = f[keep], Suu[keep], Syu[keep], Syy[keep]
    cond = np.linalg.cond(Suu)
    good = np.isfinite(cond) & (cond < 1e12)
    Sinv = np.full_like(Suu, np.nan)
    Sinv[good] = np.linalg.inv(Suu[good])
    H = np.einsum("fij,fjk->fik", Syu, Sinv)
    explained = np.einsum("fij,fjk,fik->fi", Syu, Sinv, np.conj(Syu)).real
    with np.errstate(invalid="ignore", divide="ignore"):
        mcoh = np.clip(explained / Syy, 0.0, 1.0)
        diag_uu = np.einsum("fjj->fj", Suu).real
        coh = np.abs(Syu) ** 2 / (diag_uu[:, None, :] * Syy[:, :, None])
    n_eff = equivalent_averages(window, nperseg, step, nseg)
    noise = (1.0 - mcoh) * Syy
    inv_diag = np.einsum("fjj->fj", Sinv).real
    radius = band_radius(n_eff, m, confidence, noise[:, :, None], inv_diag[:, None, :])
    settings = {"window": window, "nperseg": nperseg, "noverlap": noverlap, "overlap": noverlap / nperseg,
                "detrend": detrend, "segment_s": nperseg / fs_hz, "resolution_hz": fs_hz / nperseg}
    return FRFEstimate("welch-H1", f, H, radius, coh, mcoh, Syy, Suu, cond, int(nseg), float(n_eff),
                       float(confidence), settings)


def excited_lines(U: np.ndarray, rel_tol: float = 1e-3, cross_tol: float = 1e-2) -> np.ndarray:
    """Index of the input exciting each DFT line of ``U`` (nf, m), -1 where none does: the line's
    largest input has at least ``rel_tol`` of that input's peak, and every other input at most
    ``cross_tol`` of it (orthogonal multisine).  A line excited by two inputs is an InputError."""
    mag = np.abs(U)
    peak = mag.max(axis=0)
    on = mag >= rel_tol * np.where(peak > 0, peak, np.inf)
    owner = np.full(U.shape[0], -1)
    for k in np.nonzero(on.any(axis=1))[0]:
        j = int(np.argmax(mag[k]))
        others = np.delete(mag[k], j)
        if others.size and others.max() > cross_tol * mag[k, j]:
            raise InputError(f"the inputs are not orthogonal multisines: line {k} is excited by several inputs "
                             "(use the Welch estimator)")
        owner[k] = j
    return owner


def harmonic_frf(u, y, fs_hz: float, start: int, period: int, *, skip_periods: int = 0,
                 confidence: float = 0.95) -> FRFEstimate:
    """Harmonic estimate at the excited lines of a periodic orthogonal multisine (module doc):
    ``u`` (N, m), ``y`` (N, p); the periods are ``period`` samples from sample ``start``, the
    first ``skip_periods`` dropped (transient)."""
    u, y = _check_arrays(u, y)
    n, m = u.shape
    start, period, skip_periods = int(start), int(period), int(skip_periods)
    if start < 0 or period < 4:
        raise InputError(f"harmonic estimator: window start {start} and period {period} samples must be >= 0 and >= 4")
    n_per = (n - start) // period - skip_periods
    if n_per < 1:
        raise InputError(f"harmonic estimator: the record holds {(n - start) // period} period(s) of {period} samples "
                         f"from sample {start}; {skip_periods} skipped leaves none")
    i0 = start + skip_periods * period
    segs_u = np.stack([u[i0 + k * period:i0 + (k + 1) * period] for k in range(n_per)])
    segs_y = np.stack([y[i0 + k * period:i0 + (k + 1) * period] for k in range(n_per)])
    segs_u = segs_u - segs_u.mean(axis=1, keepdims=True)
    segs_y = segs_y - segs_y.mean(axis=1, keepdims=True)
    Uk = np.fft.rfft(segs_u, axis=1)          # (P, nf, m)
    Yk = np.fft.rfft(segs_y, axis=1)          # (P, nf, p)
    Ub, Yb = Uk.mean(axis=0), Yk.mean(axis=0)
    owner = excited_lines(Ub)
    lines = np.nonzero(owner >= 0)[0]
    lines = lines[lines > 0]
    if lines.size == 0:
        raise InputError("harmonic estimator: no input harmonic in the window")
    f = lines * fs_hz / period
    p = y.shape[1]
    H = np.full((lines.size, p, m), np.nan, complex)
    radius = np.full((lines.size, p, m), np.nan)
    coh = np.full((lines.size, p, m), np.nan)
    mcoh = np.full((lines.size, p), np.nan)
    own = owner[lines]
    scale = 2.0 / (fs_hz * period)            # one-sided density of one period's DFT
    Syy = scale * np.mean(np.abs(Yk[:, lines, :]) ** 2, axis=0)
    Suu = np.zeros((lines.size, m, m), complex)
    for r, (k, j) in enumerate(zip(lines, own)):
        H[r, :, j] = Yb[k] / Ub[k, j]
        Suu[r, j, j] = scale * abs(Ub[k, j]) ** 2
        if n_per >= 2:
            s2 = np.sum(np.abs(Yk[:, k, :] - Yb[k]) ** 2, axis=0) / (n_per - 1)
            radius[r, :, j] = np.sqrt(f_quantile(2.0 * (n_per - 1), confidence) * s2 / (n_per * abs(Ub[k, j]) ** 2))
            c = np.abs(Yb[k]) ** 2 / np.mean(np.abs(Yk[:, k, :]) ** 2, axis=0)
            coh[r, :, j] = c
            mcoh[r] = c
    settings = {"window": "boxcar (one period per DFT)", "period_samples": period, "period_s": period / fs_hz,
                "start_sample": start, "skip_periods": skip_periods, "resolution_hz": fs_hz / period}
    return FRFEstimate("harmonic", f, H, radius, coh, mcoh, Syy, Suu, np.ones(lines.size), int(n_per),
                       float(n_per), float(confidence), settings, input_of_line=own)


def lpm_frf(u, y, fs_hz: float, start: int, period: int, *, skip_periods: int = 0, degree: int = 2,
            half_width: int | None = None, confidence: float = 0.95) -> FRFEstimate:
    """Local polynomial estimate at the excited lines of a multisine record (Pintelon, Schoukens,
    Vandersteen, Barbe 2010, "Estimation of nonparametric noise and FRF models for multivariable
    systems", MSSP 24): the DFT of the whole window (every whole period from ``start`` after
    ``skip_periods``) is, at the ``2R+1`` lines around an excited line ``k``,
    ``Y(l) = sum_j G_j(l) U_j(l) + T(l) + V(l)`` with ``G_j`` and the transient ``T`` polynomials of
    ``degree`` in ``l - k``; the complex least-squares fit gives ``G_j(k)``, the residual the noise
    variance (``dof = 2R+1 - (m+1)(degree+1)``) and the band ``r^2 = F_{2, 2 dof; P} s^2
    [(K^H K)^-1]_jj``.  So one period with a transient gives an estimate, a band and a coherence."""
    u, y = _check_arrays(u, y)
    n, m = u.shape
    start, period, skip_periods, degree = int(start), int(period), int(skip_periods), int(degree)
    n_per = (n - start) // period - skip_periods
    if start < 0 or period < 4 or n_per < 1:
        raise InputError(f"local polynomial estimator: the record holds {max((n - start) // period, 0)} period(s) of "
                         f"{period} samples from sample {start}; {skip_periods} skipped leaves none")
    i0 = start + skip_periods * period
    N = n_per * period
    us, ys = u[i0:i0 + N], y[i0:i0 + N]
    Uk, Yk = np.fft.rfft(us - us.mean(axis=0), axis=0), np.fft.rfft(ys - ys.mean(axis=0), axis=0)
    owner = excited_lines(Uk)
    nf = Uk.shape[0]
    lines = np.nonzero(owner >= 0)[0]
    lines = lines[(lines > 0) & (lines < nf - 1)]
    if lines.size == 0:
        raise InputError("local polynomial estimator: no input harmonic in the window")
    npar = (m + 1) * (degree + 1)
    R = int(half_width) if half_width is not None else max(int(math.ceil((npar + 6 - 1) / 2)),
                                                           int(math.ceil((n_per * m * (degree + 1) - 1) / 2)))
    if 2 * R + 1 - npar < 1 or 2 * R + 1 > nf - 2:
        raise InputError(f"local polynomial estimator: {2 * R + 1} lines for {npar} coefficients per line do not fit "
                         f"the record's {nf - 2} lines")
    p = y.shape[1]
    H = np.full((lines.size, p, m), np.nan, complex)
    radius = np.full((lines.size, p, m), np.nan)
    coh = np.full((lines.size, p, m), np.nan)
    mcoh = np.full((lines.size, p), np.nan)
    noise = np.full((lines.size, p), np.nan)
    Syy = np.empty((lines.size, p))
    Suu = np.zeros((lines.size, m, m), complex)
    scale = 2.0 / (fs_hz * N)
    own = owner[lines]
    dof_min = np.inf
    for r, k in enumerate(lines):
        lo = min(max(1, k - R), nf - 1 - (2 * R + 1))
        L = np.arange(lo, lo + 2 * R + 1)
        x = (L - k) / R
        powers = np.vander(x, degree + 1, increasing=True)                     # (2R+1, d+1)
        # an input with fewer than degree + 1 of its lines in the window gets a lower degree
        cols, first = [], {}
        for j in range(m):
            nj = int(np.sum(owner[L] == j))
            if nj == 0:
                continue
            first[j] = sum(c.shape[1] for c in cols)
            cols.append(Uk[L, j:j + 1] * powers[:, :min(degree + 1, nj)])
        K = np.concatenate(cols + [powers + 0j], axis=1)
        theta, _, rank, _ = np.linalg.lstsq(K, Yk[L], rcond=None)
        dof = L.size - rank
        if dof < 1:
            continue
        dof_min = min(dof_min, dof)
        E = Yk[L] - K @ theta
        s2 = np.sum(np.abs(E) ** 2, axis=0) / dof                             # (p,)
        cov = np.linalg.pinv(K.conj().T @ K)
        j = own[r]
        c0 = first[j]
        g = theta[c0]
        H[r, :, j] = g
        radius[r, :, j] = np.sqrt(f_quantile(2.0 * dof, confidence) * s2 * cov[c0, c0].real)
        sig = np.abs(g * Uk[k, j]) ** 2
        coh[r, :, j] = mcoh[r] = sig / (sig + s2)
        noise[r] = scale * s2
        Syy[r] = scale * np.abs(Yk[k]) ** 2
        Suu[r, j, j] = scale * abs(Uk[k, j]) ** 2
    settings = {"window": "boxcar (the whole periods as one DFT)", "period_samples": period,
                "period_s": period / fs_hz, "start_sample": start, "skip_periods": skip_periods,
                "resolution_hz": fs_hz / N, "degree": degree, "half_width_lines": R,
                "dof": None if not math.isfinite(dof_min) else int(dof_min)}
    return FRFEstimate("local-polynomial", lines * fs_hz / N, H, radius, coh, mcoh, Syy, Suu, np.ones(lines.size),
                       int(n_per), float(n_per), float(confidence), settings, input_of_line=own)


def lpm_frf_record(u, y, fs_hz: float, *, degree: int = 2, half_width: int | None = None,
                   confidence: float = 0.95) -> FRFEstimate:
    """The local polynomial estimate of :func:`lpm_frf` for **any** inputs over the whole record
    (no period, no excited lines): at every DFT line ``k`` the ``2R+1`` lines about it give
    ``G_j(k)`` of every input (the inputs need only differ locally: ``K`` of full rank), the
    transient and the noise variance; the band is ``r^2 = F_{2, 2 dof; P} s^2 [(K^H K)^-1]_jj``
    and the coherence ``|sum_j G_j U_j|^2 / (|sum_j G_j U_j|^2 + s^2)`` at the line."""
    u, y = _check_arrays(u, y)
    n, m = u.shape
    p = y.shape[1]
    degree = int(degree)
    Uk, Yk = np.fft.rfft(u - u.mean(axis=0), axis=0), np.fft.rfft(y - y.mean(axis=0), axis=0)
    nf = Uk.shape[0]
    npar = (m + 1) * (degree + 1)
    R = int(half_width) if half_width is not None else int(math.ceil((npar + 6 - 1) / 2))
    if 2 * R + 1 - npar < 1 or 2 * R + 1 > nf - 2:
        raise InputError(f"local polynomial estimator: {2 * R + 1} lines for {npar} coefficients per line do not fit "
                         f"the record's {nf - 2} lines")
    lines = np.arange(1, nf - 1)
    H = np.full((lines.size, p, m), np.nan, complex)
    radius = np.full((lines.size, p, m), np.nan)
    coh = np.full((lines.size, p, m), np.nan)
    mcoh = np.full((lines.size, p), np.nan)
    scale = 2.0 / (fs_hz * n)
    Syy = scale * np.abs(Yk[lines]) ** 2
    Suu = scale * np.einsum("fi,fj->fij", Uk[lines], np.conj(Uk[lines]))
    dof_min = np.inf
    for r, k in enumerate(lines):
        lo = min(max(1, k - R), nf - 1 - (2 * R + 1))
        L = np.arange(lo, lo + 2 * R + 1)
        powers = np.vander((L - k) / R, degree + 1, increasing=True)
        K = np.concatenate([Uk[L, j:j + 1] * powers for j in range(m)] + [powers + 0j], axis=1)
        theta, _, rank, sv = np.linalg.lstsq(K, Yk[L], rcond=None)
        dof = L.size - rank
        if rank < npar or dof < 1:
            continue
        dof_min = min(dof_min, dof)
        s2 = np.sum(np.abs(Yk[L] - K @ theta) ** 2, axis=0) / dof
        cov = np.linalg.inv(K.conj().T @ K)
        g = theta[[j * (degree + 1) for j in range(m)]]                  # (m, p)
        H[r] = g.T
        cj = np.array([cov[j * (degree + 1), j * (degree + 1)].real for j in range(m)])
        radius[r] = np.sqrt(f_quantile(2.0 * dof, confidence) * s2[:, None] * cj[None, :])
        sig = np.abs(g.T @ Uk[k]) ** 2
        mcoh[r] = sig / (sig + s2)
    settings = {"window": "boxcar (the whole record as one DFT)", "resolution_hz": fs_hz / n, "degree": degree,
                "half_width_lines": R, "dof": None if not math.isfinite(dof_min) else int(dof_min)}
    return FRFEstimate("local-polynomial", lines * fs_hz / n, H, radius, coh, mcoh, Syy, Suu, np.ones(lines.size),
                       1, 1.0, float(confidence), settings)
