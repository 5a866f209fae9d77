"""Figures of the ``frf`` report (:mod:`ffad_opt.frf_report`): magnitude / phase / coherence of one
output-input pair with the model overlay and the confidence band, and the measured and model
power spectra of one output (PNG, matplotlib Agg)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ffad_opt import frequency_response as fr


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def frf_figure(rep: dict, output: str, input: str, path) -> Path:
    """Magnitude (dB, with the band), phase (deg, with the band) and coherence (ordinary of the
    pair, multiple of the output) of the estimate, and the model response."""
    plt = _plt()
    a, b = rep["outputs"].index(output), rep["inputs"].index(input)
    f, H, Hm, r = rep["f"], rep["H"][:, a, b], rep["Hm"][:, a, b], rep["radius"][:, a, b]
    ok = np.isfinite(H)
    f, H, Hm, r = f[ok], H[ok], Hm[ok], r[ok]
    coh, mcoh = rep["coherence"][ok, a, b], rep["multiple_coherence"][ok, a]
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(7, 8), sharex=True,
                                        gridspec_kw={"height_ratios": [3, 2, 1.3]})
    est = rep["estimator"]
    db = lambda x: 20 * np.log10(np.maximum(x, 1e-300))  # noqa: E731
    lo, hi = fr.magnitude_band(H, r)
    style = dict(marker=".", ls="none", ms=3) if est != "welch-H1" else dict(lw=1.2)
    ax1.semilogx(f, db(np.abs(H)), color="C0", label=f"estimate ({est})", **style)
    if np.isfinite(r).any():
        conf = rep["json"]["estimator"]["confidence"]
        ax1.fill_between(f, db(lo), db(hi), color="C0", alpha=0.25, lw=0, label=f"{conf:.0%} band")
    ax1.semilogx(f, db(np.abs(Hm)), color="C3", lw=1.2, label="model")
    top = max(db(np.abs(H)).max(), db(np.abs(Hm)).max()) if H.size else 0.0
    bottom = min(db(np.abs(H)).min(), db(np.abs(Hm)).min()) if H.size else -1.0
    ax1.set_ylim(bottom - 20.0, top + 10.0)
    ax1.set_ylabel(f"|{output}/{input}| (dB re 1 {rep['units_out'][a]}/{rep['units_in'][b]})")
    ax1.legend(fontsize=8)
    # the estimate's phase on the model's branch (a noisy estimate does not unwrap reliably)
    phm = fr.phase_deg(Hm)
    ph = phm + np.degrees(np.angle(H / Hm))
    ax2.semilogx(f, ph, color="C0", **style)
    half = fr.phase_halfwidth_deg(H, r)
    if np.isfinite(half).any():
        ax2.fill_between(f, ph - half, ph + half, color="C0", alpha=0.25, lw=0)
    ax2.semilogx(f, phm, color="C3", lw=1.2)
    ax2.set_ylabel("phase (deg)")
    ax3.semilogx(f, coh, color="C2", label="ordinary", **style)
    ax3.semilogx(f, mcoh, color="k", lw=0.8, label="multiple", **({} if est == "welch-H1" else dict(marker=".", ls="none", ms=2)))
    ax3.set_ylim(0, 1.05)
    ax3.set_ylabel("coherence")
    ax3.set_xlabel("frequency (Hz)")
    ax3.legend(fontsize=7, loc="lower left")
    from matplotlib.ticker import NullFormatter

    for ax in (ax1, ax2, ax3):
        ax.grid(True, which="both", alpha=0.3)
        ax.xaxis.set_minor_formatter(NullFormatter())
    fig.suptitle(f"{output} / {input}: {rep['json']['model']['description']}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def psd_figure(rep: dict, output: str, path) -> Path:
    """Measured and model auto-spectra of ``output``."""
    plt = _plt()
    a = rep["outputs"].index(output)
    f = rep["f"]
    fig, ax = plt.subplots(figsize=(7, 4))
    style = dict(marker=".", ls="none", ms=3) if rep["estimator"] != "welch-H1" else dict(lw=1.2)
    ax.loglog(f, rep["psd"][:, a], color="C0", label="measured", **style)
    ax.loglog(f, np.maximum(rep["psd_model"][:, a], 1e-300), color="C3", lw=1.0, label="model (record's inputs)")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(f"PSD of {output} ({rep['units_out'][a]}^2/Hz)")
    from matplotlib.ticker import NullFormatter

    ax.grid(True, which="both", alpha=0.3)
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.legend(fontsize=8)
    ax.set_title(f"{output}: {rep['json']['model']['description']}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return Path(path)
