"""Flight-test input signals: doublet, 3-2-1-1, orthogonal multisines and chirps (pure numpy).

Every generator takes a time vector ``t`` (s; uniform sampling for the multisine) and returns
the surface deflection *perturbation* in **rad** (the caller adds it to the trim deflection).
Amplitudes are given in **degrees**.  Every signal is zero during a quiet lead-in
(``start_s``, default 1 s) so that a log starts in steady trimmed flight.

* :func:`doublet` — ``+A`` for ``pulse_s``, then ``-A`` for ``pulse_s``, then zero.
* :func:`three_two_one_one` — the 3-2-1-1 of the DLR (Koehler/Plaetschke): with the unit time
  ``dt_s``, ``+A`` for ``3 dt``, ``-A`` for ``2 dt``, ``+A`` for ``dt``, ``-A`` for ``dt``.
* :func:`multisine` — Morelli's orthogonal phase-optimised multisines
  (E. A. Morelli, "Multiple input design for real-time parameter estimation in the frequency
  domain", IFAC SYSID 2003; Klein & Morelli, *Aircraft System Identification*, Sec. 9.4):
  the harmonics ``k / T`` (``T`` the excitation window) inside a frequency band are dealt out
  in turn to the surfaces (surface ``j`` of ``m`` gets harmonics ``k_j, k_j + m, ...``), so
  every surface is excited over the whole band at once with signals that are **mutually
  orthogonal** over the window (and over the record: the lead-in is zero).  Orthogonality is
  exact on the sample grid: ``T`` is the window's number of samples times the sample step, so
  distinct harmonics are orthogonal sums of sines.  Phases are Schroeder's (low peak factor,
  flat power spectrum), and each signal is time-shifted along its own period to start at a
  zero crossing (Morelli's shift, so the input begins without a jump); the shift changes only
  the phases, never the harmonics, so orthogonality is kept.  Each surface's signal is scaled
  to peak amplitude ``A``.
* :func:`chirp` — a constant-amplitude linear or logarithmic frequency sweep from ``f0_hz``
  to ``f1_hz`` over the window, starting at zero.

:func:`generate` dispatches by name (:data:`MANEUVERS`) for a set of surfaces; an unknown
name or surface, an empty or too-short window, or a bad option is an
:class:`~ffad_opt.errors.InputError`.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ffad_opt.errors import InputError
from ffad_opt.vehicle import SURFACES

MANEUVERS = ("doublet", "3211", "multisine", "chirp")
"""Names accepted by :func:`generate` (and ``ffad-opt simulate --maneuver``)."""


DEFAULT_START_S = 1.0
DEFAULT_DOUBLET_PULSE_S = 0.2
"""Doublet pulse width: about 2.3/omega for the short period (~15-18 rad/s at 60-70 ft/s)."""
DEFAULT_3211_DT_S = 0.16
"""3-2-1-1 unit time: its useful band, roughly 0.3/dt .. 3/dt rad/s (2-19 rad/s), covers the
FFAD short period."""
DEFAULT_MULTISINE_BAND_HZ = (0.1, 8.0)
"""Multisine band: phugoid (0.1 Hz) to beyond the body-freedom-flutter mode (~4.5-5 Hz)."""
DEFAULT_CHIRP_BAND_HZ = (0.1, 8.0)
CHIRP_SWEEPS = ("linear", "log")

_EPS = 1e-9


def _time(t) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise InputError("time vector must be 1-D with at least 2 samples")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InputError("time vector must be finite and strictly increasing")
    return t


def _amplitude_rad(amplitude_deg: float) -> float:
    if not (isinstance(amplitude_deg, (int, float)) and math.isfinite(amplitude_deg)):
        raise InputError(f"amplitude {amplitude_deg!r} deg must be a finite number")
    return math.radians(float(amplitude_deg))


def _positive(value: float, what: str) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise InputError(f"{what}={value!r} must be a positive finite number")
    return float(value)


def _start(t: np.ndarray, start_s: float) -> float:
    if not (math.isfinite(start_s) and start_s >= 0):
        raise InputError(f"start_s={start_s!r} must be a non-negative finite number")
    if start_s >= t[-1]:
        raise InputError(f"the manoeuvre start {start_s:g} s is at or after the end of the record ({t[-1]:g} s)")
    return float(start_s)


def _pulses(t: np.ndarray, start_s: float, widths, signs, amp: float, what: str) -> np.ndarray:
    end = start_s + float(sum(widths))
    if end > t[-1] + _EPS:
        raise InputError(f"the {what} ends at {end:g} s, after the end of the record ({t[-1]:g} s); "
                         "lengthen --duration-s or shorten the pulses")
    out = np.zeros_like(t)
    edge = start_s
    for w, s in zip(widths, signs):
        # sample t belongs to the pulse [edge, edge + w) (small tolerance for grid round-off)
        mask = (t >= edge - _EPS) & (t < edge + w - _EPS)
        out[mask] = s * amp
        edge += w
    return out


def doublet(t, amplitude_deg: float, pulse_s: float = DEFAULT_DOUBLET_PULSE_S,
            start_s: float = DEFAULT_START_S) -> np.ndarray:
    """Doublet: ``+A`` on ``[start, start+pulse)``, ``-A`` on ``[start+pulse, start+2 pulse)`` (rad)."""
    t = _time(t)
    pulse_s = _positive(pulse_s, "pulse_s")
    return _pulses(t, _start(t, start_s), (pulse_s, pulse_s), (1, -1), _amplitude_rad(amplitude_deg), "doublet")


def three_two_one_one(t, amplitude_deg: float, dt_s: float = DEFAULT_3211_DT_S,
                      start_s: float = DEFAULT_START_S) -> np.ndarray:
    """3-2-1-1: ``+A`` for ``3 dt``, ``-A`` for ``2 dt``, ``+A`` for ``dt``, ``-A`` for ``dt`` (rad)."""
    t = _time(t)
    dt_s = _positive(dt_s, "dt_s")
    return _pulses(t, _start(t, start_s), (3 * dt_s, 2 * dt_s, dt_s, dt_s), (1, -1, 1, -1),
                   _amplitude_rad(amplitude_deg), "3-2-1-1")


def _window(t: np.ndarray, start_s: float, window_s: float | None):
    """Indices of the excitation window and its sample step (uniform grid required)."""
    steps = np.diff(t)
    dt = float(np.median(steps))
    if np.max(np.abs(steps - dt)) > 1e-6 * dt:
        raise InputError("multisine needs a uniformly sampled time vector")
    i0 = int(np.searchsorted(t, start_s - _EPS))
    n = t.size - i0
    if window_s is not None:
        n = min(n, int(math.floor(_positive(window_s, "window_s") / dt + 1e-6)))
    return i0, n, dt


def multisine_harmonics(n_surfaces: int, period_s: float, band_hz=DEFAULT_MULTISINE_BAND_HZ,
                        nyquist_hz: float | None = None) -> list[np.ndarray]:
    """Harmonic numbers ``k`` (frequency ``k / period_s``) given to each of ``n_surfaces``.

    All harmonics with ``f_lo <= k/T <= f_hi`` (and below Nyquist) are dealt out in turn:
    surface ``j`` gets the ``j``-th, ``(j+m)``-th, ... of them.  Each surface needs at least two.
    """
    if n_surfaces < 1:
        raise InputError("multisine needs at least one surface")
    f_lo, f_hi = (float(f) for f in band_hz)
    if not (math.isfinite(f_lo) and math.isfinite(f_hi) and 0 <= f_lo < f_hi):
        raise InputError(f"multisine band {f_lo:g}..{f_hi:g} Hz must satisfy 0 <= f0 < f1")
    if nyquist_hz is not None and f_hi >= nyquist_hz:   # a band cut at Nyquist would be recorded as asked
        raise InputError(f"multisine band {f_lo:g}..{f_hi:g} Hz reaches the Nyquist frequency {nyquist_hz:g} Hz of "
                         f"a {2 * nyquist_hz:g} Hz record; lower f1 (--f1-hz) below {nyquist_hz:g} Hz or raise the "
                         f"rate (--rate-hz) above {2 * f_hi:g} Hz")
    k_lo = max(1, int(math.ceil(f_lo * period_s - 1e-9)))
    k_hi = int(math.floor(f_hi * period_s + 1e-9))
    if nyquist_hz is not None:
        k_hi = min(k_hi, int(math.ceil(nyquist_hz * period_s)) - 1)   # strictly below Nyquist
    ks = np.arange(k_lo, k_hi + 1)
    if ks.size < 2 * n_surfaces:
        raise InputError(
            f"multisine: only {ks.size} harmonic(s) of 1/{period_s:g} s fall in {f_lo:g}..{f_hi:g} Hz for "
            f"{n_surfaces} surface(s) (need at least 2 each); lengthen the record or widen the band")
    return [ks[j::n_surfaces] for j in range(n_surfaces)]


def _schroeder_phases(n: int) -> np.ndarray:
    """Schroeder phases for ``n`` equal-power harmonics: ``phi_k = -pi k (k-1) / n`` (k = 1..n)."""
    k = np.arange(1, n + 1)
    return -np.pi * k * (k - 1) / n


def _sum_of_sines(tau: np.ndarray, ks: np.ndarray, period_s: float, phases: np.ndarray) -> np.ndarray:
    """``sum_k sin(2 pi k tau / T + phi_k)`` at arbitrary ``tau`` (cost ``len(tau) * len(ks)``)."""
    return np.sin(2 * np.pi * np.outer(tau, ks) / period_s + phases).sum(axis=1)


def _sum_of_sines_grid(n: int, ks: np.ndarray, phases: np.ndarray, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """``sum_k w_k sin(2 pi k i / n + phi_k)`` and the same with ``cos``, ``i = 0..n-1`` (one FFT).

    On a grid of ``n`` points over one period the sum of harmonics ``k < n/2`` is an inverse
    DFT, so its cost is ``O(n log n)`` instead of ``n * len(ks)`` (that product grows with the
    square of the record length: a 2000 s multisine at 50 Hz needed tens of GB).
    """
    c = np.zeros(n, dtype=complex)
    w = 1.0 if weights is None else weights
    np.add.at(c, np.asarray(ks, dtype=int) % n, w * np.exp(1j * np.asarray(phases, dtype=float)))
    z = n * np.fft.ifft(c)
    return z.imag, z.real


#: crossings examined exactly by :func:`_zero_start_shift` (the gentlest on the FFT grid)
_SHIFT_CANDIDATES = 64


def _zero_start_shift(ks: np.ndarray, period_s: float, phases: np.ndarray) -> float:
    """Shift ``s`` (0 <= s < T) where the sum of sines crosses zero upward and its slope is the
    gentlest among crossings (Morelli: start the input at zero without a jump).

    The signal on a grid of 8 points per period of the highest harmonic (FFT) brackets the
    upward crossings; the :data:`_SHIFT_CANDIDATES` crossings with the gentlest interpolated
    slope are then bisected and their slopes evaluated exactly, so the cost is linear in the
    number of harmonics (up to the FFT's log).
    """
    m = 8 * int(ks.max()) + 1
    tau = np.linspace(0.0, period_s, m)
    y, _ = _sum_of_sines_grid(m - 1, ks, phases)
    _, dy = _sum_of_sines_grid(m - 1, ks, phases, weights=ks)  # sum_k k cos(...): the slope measure below
    y = np.append(y, y[0])      # tau[m-1] = T is tau[0] one period on
    dy = np.append(dy, dy[0])
    idx = np.nonzero((y[:-1] <= 0) & (y[1:] > 0))[0]
    if idx.size == 0:  # pragma: no cover - a zero-mean periodic signal always crosses zero
        return 0.0
    if idx.size > _SHIFT_CANDIDATES:
        frac = -y[idx] / (y[idx + 1] - y[idx])
        slope_est = np.abs(dy[idx] + frac * (dy[idx + 1] - dy[idx]))
        idx = np.sort(idx[np.argsort(slope_est, kind="stable")[:_SHIFT_CANDIDATES]])
    a, b = tau[idx], tau[idx + 1]
    for _ in range(40):  # bisection on every upward crossing at once
        c = 0.5 * (a + b)
        neg = _sum_of_sines(c, ks, period_s, phases) <= 0
        a = np.where(neg, c, a)
        b = np.where(neg, b, c)
    c = 0.5 * (a + b)
    slope = np.abs((np.cos(2 * np.pi * np.outer(c, ks) / period_s + phases) * ks).sum(axis=1))
    return float(c[int(np.argmin(slope))])


def multisine(t, amplitude_deg: float, n_surfaces: int = 1, band_hz=DEFAULT_MULTISINE_BAND_HZ,
              start_s: float = DEFAULT_START_S, window_s: float | None = None) -> np.ndarray:
    """Orthogonal phase-optimised multisines, shape ``(n_surfaces, len(t))`` (rad).

    The window starts at the first sample at or after ``start_s`` and runs ``window_s``
    (default: to the end of the record); its period ``T`` = number of window samples times
    the sample step.  Zero outside the window.
    """
    t = _time(t)
    amp = _amplitude_rad(amplitude_deg)
    i0, n, dt = _window(t, _start(t, start_s), window_s)
    if n < 4:
        raise InputError("multisine window has fewer than 4 samples")
    period = n * dt
    harmonics = multisine_harmonics(int(n_surfaces), period, band_hz, nyquist_hz=0.5 / dt)
    out = np.zeros((int(n_surfaces), t.size))
    for j, ks in enumerate(harmonics):
        phases = _schroeder_phases(ks.size)
        shift = _zero_start_shift(ks, period, phases)
        phases = phases + 2 * np.pi * ks * shift / period
        s, _ = _sum_of_sines_grid(n, ks, phases)   # = _sum_of_sines(arange(n) * dt, ks, n * dt, phases)
        peak = np.max(np.abs(s))
        out[j, i0:i0 + n] = amp * s / peak
    return out


def chirp(t, amplitude_deg: float, f0_hz: float = DEFAULT_CHIRP_BAND_HZ[0], f1_hz: float = DEFAULT_CHIRP_BAND_HZ[1],
          sweep: str = "linear", start_s: float = DEFAULT_START_S, window_s: float | None = None) -> np.ndarray:
    """Frequency sweep ``A sin(phi(tau))`` from ``f0_hz`` to ``f1_hz`` over the window (rad).

    ``linear``: ``f = f0 + (f1 - f0) tau / T``; ``log``: ``f = f0 (f1/f0)^(tau/T)``.
    The window runs from ``start_s`` for ``window_s`` (default: to the end of the record).
    """
    t = _time(t)
    amp = _amplitude_rad(amplitude_deg)
    start = _start(t, start_s)
    if sweep not in CHIRP_SWEEPS:
        raise InputError(f"unknown chirp sweep {sweep!r}; choose one of {', '.join(CHIRP_SWEEPS)}")
    f0, f1 = float(f0_hz), float(f1_hz)
    if not (math.isfinite(f0) and math.isfinite(f1) and f0 > 0 and f1 > 0 and f0 != f1):
        raise InputError(f"chirp frequencies f0={f0_hz!r} Hz, f1={f1_hz!r} Hz must be positive, finite and different")
    nyquist = 0.5 / float(np.median(np.diff(t)))
    if max(f0, f1) >= nyquist:
        raise InputError(f"chirp frequency {max(f0, f1):g} Hz is at or above the Nyquist frequency {nyquist:g} Hz")
    T = t[-1] - start if window_s is None else _positive(window_s, "window_s")
    if start + T > t[-1] + _EPS:
        raise InputError(f"the chirp ends at {start + T:g} s, after the end of the record ({t[-1]:g} s)")
    tau = t - start
    mask = (tau >= -_EPS) & (tau <= T + _EPS)
    tau = np.clip(tau, 0.0, T)
    if sweep == "linear":
        phi = 2 * np.pi * (f0 * tau + 0.5 * (f1 - f0) * tau**2 / T)
    else:
        r = math.log(f1 / f0)
        phi = 2 * np.pi * f0 * T / r * np.expm1(tau * r / T)
    return np.where(mask, amp * np.sin(phi), 0.0)


def generate(name: str, t, surfaces, amplitude_deg: float, *, start_s: float = DEFAULT_START_S,
             pulse_s: float | None = None, f0_hz: float | None = None, f1_hz: float | None = None,
             sweep: str = "linear", valid_surfaces: Sequence[str] = SURFACES) -> dict[str, np.ndarray]:
    """Perturbation signals (rad) for manoeuvre ``name`` on ``surfaces``: ``{surface: array}``.

    ``pulse_s`` is the doublet pulse width or the 3-2-1-1 unit time (defaults 0.2 s / 0.16 s);
    ``f0_hz``/``f1_hz`` the chirp sweep or the multisine band (default 0.1..8 Hz).  Only the
    multisine may drive several surfaces at once (orthogonal signals); the others take one.
    """
    if name not in MANEUVERS:
        raise InputError(f"unknown maneuver {name!r}; valid maneuvers are {', '.join(MANEUVERS)}")
    SURFACES = tuple(valid_surfaces)  # noqa: N806 (the vehicle's surfaces; the FFAD's by default)
    surfaces = tuple(surfaces)
    if not surfaces:
        raise InputError(f"no surface given; surfaces are {', '.join(SURFACES)}")
    bad = [s for s in surfaces if s not in SURFACES]
    if bad:
        raise InputError(f"unknown surface(s) {', '.join(map(repr, bad))}; surfaces are {', '.join(SURFACES)}")
    dup = sorted({s for s in surfaces if surfaces.count(s) > 1})
    if dup:
        raise InputError(f"surface {dup[0]} given twice")
    if name != "multisine" and len(surfaces) > 1:
        raise InputError(f"maneuver {name} drives one surface (got {', '.join(surfaces)}); "
                         "use multisine to excite several surfaces at once with orthogonal signals")
    if name not in ("doublet", "3211") and pulse_s is not None:
        raise InputError(f"pulse width applies to doublet and 3211, not {name}")
    if name in ("doublet", "3211") and (f0_hz is not None or f1_hz is not None):
        raise InputError(f"frequencies apply to chirp and multisine, not {name}")
    if name == "doublet":
        sig = [doublet(t, amplitude_deg, DEFAULT_DOUBLET_PULSE_S if pulse_s is None else pulse_s, start_s)]
    elif name == "3211":
        sig = [three_two_one_one(t, amplitude_deg, DEFAULT_3211_DT_S if pulse_s is None else pulse_s, start_s)]
    elif name == "multisine":
        band = (DEFAULT_MULTISINE_BAND_HZ[0] if f0_hz is None else f0_hz,
                DEFAULT_MULTISINE_BAND_HZ[1] if f1_hz is None else f1_hz)
        sig = list(multisine(t, amplitude_deg, len(surfaces), band, start_s))
    else:
        sig = [chirp(t, amplitude_deg, DEFAULT_CHIRP_BAND_HZ[0] if f0_hz is None else f0_hz,
                     DEFAULT_CHIRP_BAND_HZ[1] if f1_hz is None else f1_hz, sweep, start_s)]
    return dict(zip(surfaces, sig))
