"""Excitation files: a designed orthogonal multisine, its signal, its JSON form and the RAPTRS export.

``design-input --out EXC.json`` writes (units in the names)::

    {"format": "ffad-opt excitation", "version": 1, "vehicle": "ffad",
     "rate_hz": 50.0, "duration_s": 20.0, "start_s": 1.0, "period_s": 19.02,
     "surfaces": {"delta2": {"harmonics": [k, ...], "frequencies_hz": [k / period_s, ...],
                             "amplitudes_deg": [...], "phases_rad": [...]}, ...},
     "condition": {...}, "design": {...}}        # what it was designed for (informational)

The signal of surface ``s`` (deflection perturbation added to the trim, rad) is
``sum_i a_i sin(2 pi f_i (t - start_s) + phi_i)`` for ``start_s <= t < start_s + period_s``,
zero elsewhere (the convention of :func:`ffad_opt.maneuvers.multisine`).  Every harmonic
``k`` is on one surface only and ``period_s`` is the window's number of samples times the
sample step, so the surfaces' signals are orthogonal over the window.

RAPTRS (UMN UAV Lab flight software) export, :func:`raptrs_config`: its JSON ``Excitation``
section, an ``ExciteDef`` entry of ``Level: "Eff"`` whose ``Waveforms`` name a ``WaveDef``
of ``Type: "MultiSine"`` per surface (``Duration`` s, ``Frequency`` rad/s, ``Phase`` rad,
``Amplitude``) with a ``Start-Time`` (s) and ``Scale-Factor``.  Assumed (from the public
RAPTRS sources, ``config/thor.json`` and ``excitation-waveforms.cxx``): the waveform is
``sum(Amplitude .* sin(Frequency t + Phase))`` with ``t`` from the excitation's start, no
further scaling (older releases used ``cos`` with a ``sqrt(0.5/N)`` factor; there the phases
would be shifted by ``-pi/2`` and the amplitudes divided by it); the amplitudes in rad of
surface command, ``Scale-Factor`` 1; the signal names ``/Control/Test/cmd<Surface>_rad`` (the
FFAD's surfaces have no RAPTRS names in public sources: edit them to the aircraft's
configuration), the time source ``/Sensors/Fmu/Time_us``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from ffad_opt.errors import InputError
from ffad_opt.json_files import read_json_object

__all__ = ["FORMAT", "Excitation", "read_excitation", "raptrs_config", "window_samples"]

FORMAT = "ffad-opt excitation"
VERSION = 1


def window_samples(duration_s: float, rate_hz: float, start_s: float) -> int:
    """Samples of the excitation window of a record from 0 to ``duration_s`` at ``rate_hz``
    (``ffad_opt.simulate``'s grid) from the first sample at or after ``start_s``."""
    n = int(round(float(duration_s) * float(rate_hz))) + 1
    t = np.arange(n) / float(rate_hz)
    return int(n - np.searchsorted(t, float(start_s) - 1e-9))


@dataclass(frozen=True)
class Excitation:
    """An orthogonal multisine: per surface the harmonics ``k`` of ``1/period_s``, amplitudes (rad)
    and phases (rad)."""

    vehicle: str
    rate_hz: float
    duration_s: float
    start_s: float
    period_s: float
    harmonics: dict          # surface -> int array
    amplitudes_rad: dict     # surface -> array
    phases_rad: dict         # surface -> array
    info: dict = field(default_factory=dict)

    @property
    def surfaces(self) -> tuple:
        return tuple(self.harmonics)

    def signals(self, t) -> dict:
        """``{surface: perturbation (rad)}`` at the times ``t`` (s)."""
        t = np.asarray(t, float)
        tau = t - self.start_s
        on = (tau >= -1e-9) & (tau < self.period_s - 1e-9)
        out = {}
        for s in self.surfaces:
            k, a, ph = self.harmonics[s], self.amplitudes_rad[s], self.phases_rad[s]
            if k.size == 0:
                out[s] = np.zeros_like(t)
                continue
            sig = np.sin(2 * np.pi * np.outer(tau, k) / self.period_s + ph) @ a
            out[s] = np.where(on, sig, 0.0)
        return out

    def window_time(self) -> np.ndarray:
        n = int(round(self.period_s * self.rate_hz))
        return self.start_s + np.arange(n) / self.rate_hz

    def peak_deg(self) -> dict:
        tw = self.window_time()
        return {s: float(np.degrees(np.abs(v).max(initial=0.0))) for s, v in self.signals(tw).items()}

    def as_dict(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "vehicle": self.vehicle, "rate_hz": self.rate_hz,
                "duration_s": self.duration_s, "start_s": self.start_s, "period_s": self.period_s,
                "surfaces": {s: {"harmonics": [int(k) for k in self.harmonics[s]],
                                 "frequencies_hz": [float(k) / self.period_s for k in self.harmonics[s]],
                                 "amplitudes_deg": [math.degrees(float(a)) for a in self.amplitudes_rad[s]],
                                 "phases_rad": [float(p) for p in self.phases_rad[s]]}
                             for s in self.surfaces},
                **self.info}

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), indent=2, allow_nan=False) + "\n"


def _num(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def read_excitation(path, valid_surfaces=None) -> Excitation:
    """Read an excitation file (module doc); anything malformed is one :class:`InputError` line."""
    where = f"--excitation {path}"
    doc = read_json_object(path, where, f"an excitation file (\"format\": \"{FORMAT}\"; written by design-input)")
    if doc.get("format") != FORMAT:
        raise InputError(f"{where}: not an excitation file (no \"format\": \"{FORMAT}\"; written by design-input)")
    if doc.get("version") != VERSION:
        raise InputError(f"{where}: excitation file version {doc.get('version')!r}, this tool reads {VERSION}")
    rate = _num(doc.get("rate_hz"), f"{where}: rate_hz")
    dur = _num(doc.get("duration_s"), f"{where}: duration_s")
    start = _num(doc.get("start_s"), f"{where}: start_s")
    period = _num(doc.get("period_s"), f"{where}: period_s")
    if rate <= 0 or dur <= 0 or start < 0 or period <= 0:
        raise InputError(f"{where}: rate_hz, duration_s, period_s must be positive and start_s non-negative")
    n = window_samples(dur, rate, start)
    if abs(period - n / rate) > 1e-9 * period:
        raise InputError(f"{where}: period_s {period:g} is not the window of a {dur:g} s record at {rate:g} Hz from "
                         f"{start:g} s ({n / rate:g} s)")
    surf = doc.get("surfaces")
    if not isinstance(surf, dict) or not surf:
        raise InputError(f"{where}: no 'surfaces' object")
    H, A, P, seen = {}, {}, {}, {}
    for s, d in surf.items():
        if valid_surfaces is not None and s not in valid_surfaces:
            raise InputError(f"{where}: unknown surface {s!r}; surfaces are {', '.join(valid_surfaces)}")
        if not isinstance(d, dict):
            raise InputError(f"{where}: surfaces.{s} must be an object")
        try:
            k = np.array(d.get("harmonics"), dtype=float)
            a = np.radians(np.array(d.get("amplitudes_deg"), dtype=float))
            ph = np.array(d.get("phases_rad"), dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{where}: surfaces.{s}: harmonics, amplitudes_deg, phases_rad must be number lists") from None
        if not (k.ndim == a.ndim == ph.ndim == 1 and k.size == a.size == ph.size):
            raise InputError(f"{where}: surfaces.{s}: harmonics, amplitudes_deg, phases_rad differ in length")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(ph)) and np.all(k == np.round(k)) and np.all(k >= 1)):
            raise InputError(f"{where}: surfaces.{s}: harmonics must be positive integers, amplitudes and phases finite")
        if np.any(a < 0):
            raise InputError(f"{where}: surfaces.{s}: negative amplitude")
        k = k.astype(int)
        if np.any(k >= n / 2):
            raise InputError(f"{where}: surfaces.{s}: harmonic {int(k.max())} at {k.max() / period:g} Hz is at or "
                             f"above the Nyquist frequency {rate / 2:g} Hz")
        for kk in k:
            if kk in seen:
                raise InputError(f"{where}: harmonic {kk} is on {seen[kk]} and {s}: the signals would not be orthogonal")
            seen[kk] = s
        H[s], A[s], P[s] = k, a, ph
    info = {key: doc[key] for key in ("condition", "design") if key in doc}
    return Excitation(str(doc.get("vehicle", "")), rate, dur, start, period, H, A, P, info)


def raptrs_signal(surface: str) -> str:
    return f"/Control/Test/cmd{surface[:1].upper()}{surface[1:]}_rad"


def raptrs_config(exc: Excitation, name: str = "FlutterDesign") -> dict:
    """The RAPTRS ``Excitation`` JSON section of ``exc`` (module doc for the assumptions)."""
    waves, defs = [], {}
    for s in exc.surfaces:
        w = f"{name}_{s}"
        waves.append({"Wave": w, "Signal": raptrs_signal(s), "Start-Time": exc.start_s, "Scale-Factor": 1.0})
        defs[w] = {"Type": "MultiSine", "Duration": exc.period_s,
                   "Frequency": [2 * math.pi * float(k) / exc.period_s for k in exc.harmonics[s]],
                   "Phase": [float(p) for p in exc.phases_rad[s]],
                   "Amplitude": [float(a) for a in exc.amplitudes_rad[s]]}
    return {"Excitation": {"Time": "/Sensors/Fmu/Time_us",
                           "ExciteDef": {name: {"Level": "Eff", "Waveforms": waves}},
                           "WaveDef": defs}}


def from_raptrs(doc: dict, vehicle: str, rate_hz: float, duration_s: float, name: str = "FlutterDesign") -> Excitation:
    """The :class:`Excitation` of a RAPTRS section written by :func:`raptrs_config` (round trip)."""
    ex = doc["Excitation"]
    waves = ex["ExciteDef"][name]["Waveforms"]
    H, A, P = {}, {}, {}
    start = period = None
    for w in waves:
        d = ex["WaveDef"][w["Wave"]]
        s = w["Wave"][len(name) + 1:]
        period = float(d["Duration"])
        start = float(w["Start-Time"])
        H[s] = np.rint(np.array(d["Frequency"]) * period / (2 * math.pi)).astype(int)
        A[s] = np.array(d["Amplitude"], float) * float(w["Scale-Factor"])
        P[s] = np.array(d["Phase"], float)
    return Excitation(vehicle, rate_hz, duration_s, start, period, H, A, P)
