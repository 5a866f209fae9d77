"""Figures of an input design: the designed spectrum beside the default multisine's, and the
predicted against the achieved interval widths of a study (``bench/input_design.py --json``).
matplotlib is imported only when plotting."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["plot_spectrum", "plot_widths"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_spectrum(exc, default, path, bff_hz=None) -> Path:
    """Amplitude (deg) against frequency (Hz) per surface: the designed harmonics (stems) and the
    default multisine's (dots), the predicted BFF frequency dashed."""
    plt = _plt()
    fig, axes = plt.subplots(len(exc.surfaces), 1, figsize=(7.5, 1.9 * len(exc.surfaces) + 0.6), sharex=True,
                             squeeze=False)
    for ax, s in zip(axes[:, 0], exc.surfaces):
        if default is not None and s in default.harmonics:
            ax.plot(default.harmonics[s] / default.period_s, np.degrees(default.amplitudes_rad[s]), ".", ms=3,
                    color="C7", label="default multisine (same limits)")
        k = exc.harmonics[s]
        if k.size:
            a = np.degrees(exc.amplitudes_rad[s])
            ax.vlines(k / exc.period_s, 1e-3, a, color="C0")
            ax.plot(k / exc.period_s, a, "o", color="C0", label="designed")
        if bff_hz is not None:
            ax.axvline(bff_hz, ls="--", color="C3", lw=0.8, label="predicted BFF frequency")
        ax.set_ylabel(f"{s}, deg")
        ax.set_yscale("log")
        ax.set_ylim(1e-3, 3.0)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="upper left")
    axes[-1, 0].set_xlabel("frequency, Hz")
    fig.suptitle("harmonic amplitudes: designed vs default multisine", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_widths(rows, path) -> Path:
    """Achieved against predicted 95 % width of the BFF interval per campaign (designed and default
    third logs), the 1:1 line and +-20 %."""
    plt = _plt()
    ok = [r for r in rows if "failed" not in r]
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    for kind, c, m in (("designed", "C0", "o"), ("default", "C7", "s")):
        p = np.array([r["predicted"][kind] for r in ok])
        a = np.array([r[kind]["width_kt"] for r in ok])
        ax.plot(p, a, m, color=c, ms=4, label=f"third log {kind}")
    allv = [r["predicted"][k] for r in ok for k in ("designed", "default")] + [r[k]["width_kt"] for r in ok
                                                                                for k in ("designed", "default")]
    lo, hi = 0.8 * min(allv), 1.2 * max(allv)
    x = np.linspace(lo, hi, 2)
    ax.plot(x, x, "k-", lw=0.8, label="achieved = predicted")
    ax.fill_between(x, x / 1.2, x * 1.2, color="k", alpha=0.07, label="+-20 %")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("predicted 95 % width before flying, kt")
    ax.set_ylabel("achieved 95 % width after identification, kt")
    ax.set_title(f"BFF speed interval, {len(ok)} campaigns", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def bff_frequency_hz(exc) -> float | None:
    fl = (exc.info.get("design") or {}).get("flutter") or {}
    w = fl.get("frequency_radps")
    return None if w is None else float(w) / (2 * math.pi)
