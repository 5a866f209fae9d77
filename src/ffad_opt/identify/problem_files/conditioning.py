"""Explicit data conditioning of a record before identification: the ``[conditioning]`` table
of a problem file.  Nothing is conditioned unless the table asks for it (never silently).

Steps, in this order, each optional, applied alike to every input and output column:

1. ``bandpass_hz = [LO, HI]``: zero-phase Butterworth band-pass of order ``bandpass_order``
   (default 5; the filter is run forwards and backwards, :func:`scipy.signal.filtfilt` with odd
   padding, so the amplitude response is squared and the phase zero);
2. ``detrend = "none" | "mean" | "linear"`` (default ``"none"``);
3. ``taper_fraction = F``: a Tukey (cosine-tapered) window with ``F`` the total tapered fraction
   of the record (``F/2`` at each end; 0 = none).

The Geri source's own conditioning (``../shared/data/geri/README.md``) is
``bandpass_hz = [0.5, 74.0]``, ``bandpass_order = 5``, ``detrend = "linear"``,
``taper_fraction = 0.1`` (its ``tfr = 0.05`` per end); ``problems/geri/raw-source-conditioning.toml``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ffad_opt.errors import InputError

__all__ = ["DETREND", "Conditioning", "parse_conditioning", "condition", "describe"]

DETREND = ("none", "mean", "linear")
_KEYS = ("bandpass_hz", "bandpass_order", "detrend", "taper_fraction")


@dataclass(frozen=True)
class Conditioning:
    """The conditioning of one record (default: none)."""

    bandpass_hz: tuple[float, float] | None = None
    bandpass_order: int = 5
    detrend: str = "none"
    taper_fraction: float = 0.0

    @property
    def active(self) -> bool:
        return self.bandpass_hz is not None or self.detrend != "none" or self.taper_fraction > 0


def parse_conditioning(table: Mapping | None, where: str) -> Conditioning:
    """A :class:`Conditioning` from a ``[conditioning]`` table (None: none); one-line
    :class:`InputError` naming ``where`` and the key for anything unknown or out of range."""
    if table is None:
        return Conditioning()
    if not isinstance(table, Mapping):
        raise InputError(f"{where}: conditioning: must be a table")
    for k in table:
        if k not in _KEYS:
            raise InputError(f"{where}: unknown key 'conditioning.{k}'; valid keys in [conditioning]: "
                             f"{', '.join(_KEYS)}")
    band = table.get("bandpass_hz")
    if band is not None:
        if (not isinstance(band, list) or len(band) != 2
                or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in band)):
            raise InputError(f"{where}: conditioning.bandpass_hz: must be [low, high] in Hz, got {band!r}")
        lo, hi = float(band[0]), float(band[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            raise InputError(f"{where}: conditioning.bandpass_hz: need 0 < low < high, got [{lo:g}, {hi:g}]")
        band = (lo, hi)
    order = table.get("bandpass_order", 5)
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= 10:
        raise InputError(f"{where}: conditioning.bandpass_order: must be an integer 1..10, got {order!r}")
    det = table.get("detrend", "none")
    if det not in DETREND:
        raise InputError(f"{where}: conditioning.detrend: must be one of {', '.join(DETREND)}; got {det!r}")
    taper = table.get("taper_fraction", 0.0)
    if isinstance(taper, bool) or not isinstance(taper, (int, float)) or not 0 <= taper <= 1:
        raise InputError(f"{where}: conditioning.taper_fraction: must be a number in [0, 1], got {taper!r}")
    return Conditioning(band, int(order), det, float(taper))


def condition(values: np.ndarray, dt_s: float, cond: Conditioning, where: str = "record") -> np.ndarray:
    """``values`` (samples x columns) conditioned by ``cond`` (a new array; the input unchanged)."""
    from scipy import signal

    y = np.array(values, dtype=float, copy=True)
    if y.ndim == 1:
        y = y[:, None]
    n = y.shape[0]
    if cond.bandpass_hz is not None:
        nyq = 0.5 / dt_s
        lo, hi = cond.bandpass_hz
        if not hi < nyq:
            raise InputError(f"{where}: conditioning.bandpass_hz: upper edge {hi:g} Hz must be below the "
                             f"Nyquist frequency {nyq:.4g} Hz")
        b, a = signal.butter(cond.bandpass_order, [lo, hi], btype="band", fs=1.0 / dt_s)
        pad = 3 * (max(len(a), len(b)) - 1)
        if n <= pad:
            raise InputError(f"{where}: conditioning.bandpass_hz: record of {n} samples too short for the "
                             f"order-{cond.bandpass_order} filter (needs more than {pad})")
        y = signal.filtfilt(b, a, y, axis=0, padtype="odd", padlen=pad)
    if cond.detrend == "mean":
        y = y - y.mean(axis=0)
    elif cond.detrend == "linear":
        y = signal.detrend(y, axis=0, type="linear")
    if cond.taper_fraction > 0:
        y = y * signal.windows.tukey(n, cond.taper_fraction)[:, None]
    return y


def describe(cond: Conditioning) -> str:
    """One line naming every step (``"none"`` when inactive)."""
    if not cond.active:
        return "none"
    parts = []
    if cond.bandpass_hz is not None:
        parts.append(f"zero-phase Butterworth band-pass order {cond.bandpass_order}, "
                     f"{cond.bandpass_hz[0]:g}-{cond.bandpass_hz[1]:g} Hz")
    if cond.detrend != "none":
        parts.append(f"{cond.detrend} detrend")
    if cond.taper_fraction > 0:
        parts.append(f"Tukey taper {100 * cond.taper_fraction:g} % of the record")
    return "; ".join(parts)
