"""Pictures of a flutter analysis (matplotlib, Agg backend): V-g-f, dynamic-pressure root locus,
flutter boundary versus altitude.  Every figure is written as PNG and SVG.

* ``vgf``: damping ``g = 2 Re(lambda) / |lambda|`` (positive = unstable; g = -2 zeta) and
  frequency (Hz) of every branch versus true airspeed, branches coloured and named by genesis
  mode, flutter crossings marked (Fig 11 style).
* ``root_locus``: eigenvalues in the upper half plane along the airspeed sweep (the dynamic
  pressure root locus of Figs 9-10), one line per branch labelled by its genesis mode, dots at
  evenly spaced speeds, flutter crossings marked.
* ``boundary``: flutter speed (KTAS solid, KEAS dashed) and frequency versus altitude, per branch.

A branch already unstable at the lower end of the speed range (``result.range_limits``) is drawn
as a ``<`` marker at the lower limit on the V-g-f and boundary figures, with its kind written
beside it: its onset is at or below that speed.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ffad_opt.units import FPS_TO_KT

COLORS = {"eta1": "tab:blue", "eta2": "tab:red", "eta3": "tab:green", "short-period": "tab:orange",
          "phugoid": "tab:gray"}
NAMES = {"eta1": "1st bending (eta1)", "eta2": "1st torsion (eta2)", "eta3": "2nd bending (eta3)",
         "short-period": "short period", "phugoid": "phugoid"}


_FFAD_NAMES = NAMES


def _names(solver) -> dict:
    """Legend names: the FFAD's (:data:`NAMES`) for a vehicle whose mode names are the FFAD's,
    otherwise ``"<the vehicle's mode name> (eta<i>)"`` (a family member such as Geri)."""
    bn = getattr(getattr(solver, "fm", None), "branch_names", None)
    if not bn or all(NAMES.get(k, "").startswith(v) for k, v in bn.items() if k in NAMES):
        return NAMES
    return {**{k: (f"{v} ({k})" if k.startswith("eta") else v) for k, v in bn.items()}}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, directory: Path, stem: str, writer=None) -> list[Path]:
    """PNG and SVG of ``fig`` in ``directory``; staged through ``writer`` (a stage of
    :class:`ffad_opt.output_files.OutputFiles`: no overwrite without --force, atomic) when given."""
    out = []
    for ext in ("png", "svg"):
        p = Path(directory) / f"{stem}.{ext}"

        def save(path, ext=ext):
            fig.savefig(path, format=ext, dpi=130 if ext == "png" else None, bbox_inches="tight")

        if writer is None:
            save(p)
        else:
            writer.add(p, save, "--plot", make_dirs=True)
        out.append(p)
    return out


def _divergence_at(result, h: float):
    return next((d for d in getattr(result, "divergence", []) if d["altitude_ft"] == h), None)


def _branches(sw):
    """Track indices to draw: the upper member of each pair (both members if real, e.g. a split SP)."""
    lam = sw.eigenvalues
    keep = []
    for j in range(lam.shape[1]):
        im = lam[:, j].imag
        if np.all(im >= -1e-9) or np.median(im) > 0:
            keep.append(j)
    return keep


def vgf_plot(sw, result, directory: Path, stem: str = "flutter-vgf", writer=None, names=None,
             warning: str | None = None) -> list[Path]:
    """V-g and V-f curves of the sweep ``sw`` with the flutter points of ``result``; ``warning``
    (e.g. the identification's adequacy line) is printed in red under the figure."""
    NAMES = names or _FFAD_NAMES  # noqa: N806 (legend names of this vehicle)
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 7.5), sharex=True)
    kt = sw.speeds * FPS_TO_KT
    lo, hi = result.speed_range_kt
    m = (kt >= lo - 1e-9) & (kt <= hi + 1e-9)
    seen = set()
    for j in _branches(sw):
        lab = sw.labels[j]
        lam = sw.eigenvalues[m, j]
        g = 2 * lam.real / np.maximum(np.abs(lam), 1e-12)
        c = COLORS.get(lab, "k")
        name = None if lab in seen else NAMES.get(lab, lab)
        seen.add(lab)
        ax1.plot(kt[m], g, color=c, label=name)
        ax2.plot(kt[m], np.abs(lam.imag) / (2 * np.pi), color=c)
    for p in [q for q in result.points if q.altitude_ft == sw.altitude_ft]:
        c = COLORS.get(p.genesis_mode, "k")
        ax1.plot(p.speed_ktas, 0.0, "o", mfc="none", mec=c, ms=9, mew=2)
        ax2.plot(p.speed_ktas, p.frequency_hz, "o", mfc="none", mec=c, ms=9, mew=2)
        ax1.annotate(f"{p.speed_ktas:.1f} kt", (p.speed_ktas, 0.0), textcoords="offset points", xytext=(4, 6),
                     fontsize=8, color=c)
        ax2.annotate(f"{p.frequency_hz:.2f} Hz", (p.speed_ktas, p.frequency_hz), textcoords="offset points",
                     xytext=(4, 6), fontsize=8, color=c)
    for p in [q for q in result.restabilizations if q.altitude_ft == sw.altitude_ft]:
        c = COLORS.get(p.genesis_mode, "k")
        ax1.plot(p.speed_ktas, 0.0, "s", mfc="none", mec=c, ms=7, mew=1.5)
    for r in [q for q in getattr(result, "range_limits", []) if q.altitude_ft == sw.altitude_ft]:
        c = COLORS.get(r.genesis_mode, "k")
        ax1.plot(r.speed_ktas, r.damping_g, "<", color=c, ms=10)
        ax2.plot(r.speed_ktas, r.frequency_hz, "<", color=c, ms=10)
        ax1.annotate(f"{r.kind} {r.speed_ktas:g} kt", (r.speed_ktas, r.damping_g), textcoords="offset points",
                     xytext=(8, 4), fontsize=8, color=c, fontweight="bold")
    div = _divergence_at(result, sw.altitude_ft)
    if div is not None and div["speed_ktas"] <= hi:
        for ax in (ax1, ax2):
            ax.axvspan(div["speed_ktas"], hi, color="0.85", alpha=0.5, lw=0,
                       label="beyond static divergence (trim unstable)" if ax is ax1 else None)
            ax.axvline(div["speed_ktas"], color="k", ls="-.", lw=1)
        ax1.annotate(f"static divergence {div['speed_ktas']:.1f} kt", (div["speed_ktas"], 0.0),
                     textcoords="offset points", xytext=(4, -14), fontsize=8)
    ax1.axhline(0.0, color="k", lw=0.8)
    ax1.set_ylabel("damping g = 2 Re(lambda)/|lambda|  (> 0 unstable)")
    lims = ax1.get_ylim()
    ax1.set_ylim(max(lims[0], -1.0), min(lims[1], 1.0))
    ax1.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, 1.32), ncol=3, frameon=False)
    ax1.grid(alpha=0.3)
    ax2.set_ylabel("frequency, Hz")
    right = ax2.secondary_yaxis("right", functions=(lambda f: f * 2 * np.pi, lambda w: w / (2 * np.pi)))
    right.set_ylabel("frequency, rad/s")
    ax2.set_xlabel("true airspeed, kt (o flutter onset, square restabilization, < unstable at the lower range "
                   "limit: onset at or below it)")
    ax2.grid(alpha=0.3)
    fig.suptitle(f"V-g-f: {result.vehicle}, {result.model}, {sw.altitude_ft:g} ft", y=1.04)
    if warning:
        import textwrap

        fig.text(0.02, -0.02, textwrap.fill("warning: " + warning, 120), fontsize=7, color="red", va="top",
                 ha="left")
    out = _save(fig, directory, stem, writer)
    plt.close(fig)
    return out


def root_locus_plot(sw, result, directory: Path, stem: str = "flutter-root-locus", n_dots: int = 7,
                    writer=None, names=None) -> list[Path]:
    NAMES = names or _FFAD_NAMES  # noqa: N806 (legend names of this vehicle)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 7))
    kt = sw.speeds * FPS_TO_KT
    lo, hi = result.speed_range_kt
    m = (kt >= lo - 1e-9) & (kt <= hi + 1e-9)
    dots = np.linspace(lo, hi, n_dots)
    seen = set()
    for j in _branches(sw):
        lab = sw.labels[j]
        lam = sw.eigenvalues[m, j]
        c = COLORS.get(lab, "k")
        name = None if lab in seen else NAMES.get(lab, lab)
        seen.add(lab)
        ax.plot(lam.real, np.abs(lam.imag), color=c, lw=1.2, label=name)
        below = sw.speeds * FPS_TO_KT <= lo + 1e-9       # from the genesis speed up to the range
        if below.sum() > 1:
            lg = sw.eigenvalues[below, j]
            ax.plot(lg.real, np.abs(lg.imag), ":", color=c, lw=1.0)
            ax.plot(lg.real[0], abs(lg.imag[0]), "s", mfc="none", mec=c, ms=6)   # genesis point
        re = np.interp(dots, kt[m], lam.real)
        im = np.interp(dots, kt[m], np.abs(lam.imag))
        ax.plot(re, im, "o", color=c, ms=3.5)
        ax.plot(lam.real[0], abs(lam.imag[0]), "x", color=c, ms=7)       # start of the range
        ax.annotate(NAMES.get(lab, lab).split(" (")[0], (lam.real[0], abs(lam.imag[0])), textcoords="offset points",
                    xytext=(5, 4), fontsize=8, color=c)
    for p in [q for q in result.points if q.altitude_ft == sw.altitude_ft]:
        c = COLORS.get(p.genesis_mode, "k")
        ax.plot(0.0, p.frequency_radps, "o", mfc="none", mec=c, ms=10, mew=2)
        ax.annotate(f"flutter {p.speed_ktas:.1f} kt, {p.frequency_radps:.1f} rad/s", (0.0, p.frequency_radps),
                    textcoords="offset points", xytext=(6, -10), fontsize=8, color=c)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("real part, 1/s")
    ax.set_ylabel("imaginary part, rad/s")
    right = ax.secondary_yaxis("right", functions=(lambda w: w / (2 * np.pi), lambda f: f * 2 * np.pi))
    right.set_ylabel("frequency, Hz")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(f"dynamic-pressure root locus, {lo:g}-{hi:g} kt (x: {lo:g} kt, dots every "
                 f"{(hi - lo) / (n_dots - 1):.3g} kt; dotted from the genesis point, square)\n"
                 f"{result.vehicle}, {result.model}, {sw.altitude_ft:g} ft", fontsize=10)
    re_all = np.concatenate([sw.eigenvalues[m, j].real for j in _branches(sw)])
    left = max(np.percentile(re_all, 2) * 1.1, -80.0) if re_all.size else -50.0
    ax.set_xlim(left, max(5.0, np.max(re_all) * 1.1 if re_all.size else 5.0))
    out = _save(fig, directory, stem, writer)
    plt.close(fig)
    return out


def boundary_plot(result, directory: Path, stem: str = "flutter-boundary", intervals=None,
                  writer=None, names=None) -> list[Path]:
    """``intervals``: per point of ``result.points`` (``flutter.uncertainty.PointInterval``): the
    delta-method bands are shaded, Monte Carlo quantiles (if any) drawn as dotted lines."""
    NAMES = names or _FFAD_NAMES  # noqa: N806 (legend names of this vehicle)
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 5.5), sharey=True)
    band = dict(zip(map(id, result.points), intervals)) if intervals is not None else {}
    for nlab, lab in enumerate(sorted({p.genesis_mode for p in result.points})):
        pts = sorted((p for p in result.points if p.genesis_mode == lab), key=lambda p: (p.altitude_ft, p.speed_fps))
        c = COLORS.get(lab, "k")
        h = [p.altitude_ft for p in pts]
        ivs = [band[id(p)] for p in pts if id(p) in band]
        if len(ivs) == len(pts) and pts:
            for ax, key in ((ax1, "speed_ktas_interval"), (ax2, "frequency_radps_interval")):
                lo, hi = np.array([getattr(iv, key) for iv in ivs]).T
                ax.fill_betweenx(h, lo, hi, color=c, alpha=0.2, lw=0,
                                 label="interval (delta method)" if nlab == 0 else None)
                if all(iv.monte_carlo and iv.monte_carlo.get(key) for iv in ivs):
                    mlo, mhi = np.array([iv.monte_carlo[key] for iv in ivs]).T
                    ax.plot(mlo, h, ":", color=c, lw=1, label="interval (Monte Carlo)" if nlab == 0 else None)
                    ax.plot(mhi, h, ":", color=c, lw=1)
        ax1.plot([p.speed_ktas for p in pts], h, "-o", color=c, ms=3, label=f"{NAMES.get(lab, lab)} KTAS")
        ax1.plot([p.speed_keas for p in pts], h, "--", color=c, label=f"{NAMES.get(lab, lab)} KEAS")
        ax2.plot([p.frequency_radps for p in pts], h, "-o", color=c, ms=3, label=NAMES.get(lab, lab))
    limits = getattr(result, "range_limits", [])
    for nlab, lab in enumerate(sorted({r.genesis_mode for r in limits})):
        rs = sorted((r for r in limits if r.genesis_mode == lab), key=lambda r: r.altitude_ft)
        c = COLORS.get(lab, "k")
        ax1.plot([r.speed_ktas for r in rs], [r.altitude_ft for r in rs], "<", color=c, ms=8,
                 label=f"{NAMES.get(lab, lab)} unstable at {rs[0].speed_ktas:g} kt (range limit)")
        ax2.plot([r.frequency_radps for r in rs], [r.altitude_ft for r in rs], "<", color=c, ms=8)
    divs = sorted(getattr(result, "divergence", []), key=lambda d: d["altitude_ft"])
    if divs:
        ax1.plot([d["speed_ktas"] for d in divs], [d["altitude_ft"] for d in divs], "-.", color="k", lw=1.2,
                 label="static divergence KTAS (trim unstable above)")
    if not result.points:
        ax1.text(0.5, 0.5, result.message(), transform=ax1.transAxes, ha="center", fontsize=9, wrap=True)
    for nlab, lab in enumerate(sorted({r.genesis_mode for r in limits})):
        rs = [r for r in limits if r.genesis_mode == lab]
        hs = sorted(r.altitude_ft for r in rs)
        where = (", ".join(f"{h:g}" for h in hs) + " ft") if len(hs) <= 6 else \
            f"{hs[0]:g}-{hs[-1]:g} ft ({len(hs)} altitudes)"
        fig.text(0.5, 0.965 - 0.03 * nlab, f"{rs[0].branch}: {rs[0].kind} {rs[0].speed_ktas:g} kt at {where} "
                 "(flutter onset at or below it, not in the range)",
                 ha="center", fontsize=9, color="tab:red")
    ax1.set_xlabel("flutter speed, kt (solid KTAS, dashed KEAS)")
    ax1.set_ylabel("altitude, ft")
    ax2.set_xlabel("flutter frequency, rad/s")
    top = ax2.secondary_xaxis("top", functions=(lambda w: w / (2 * np.pi), lambda f: f * 2 * np.pi))
    top.set_xlabel("flutter frequency, Hz")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    if result.points or divs or limits:   # below the axes: a legend inside covered the lines
        for ax in (ax1, ax2):
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    fig.suptitle(f"flutter boundary: {result.vehicle}, {result.model}", y=1.03)
    out = _save(fig, directory, stem, writer)
    plt.close(fig)
    return out


def write_plots(solver, result, directory, altitude_ft: float | None = None, n_speeds: int = 121,
                intervals=None, writer=None, warning: str | None = None) -> list[Path]:
    """All three figures (PNG + SVG) into ``directory`` (created); returns the files written.
    ``intervals`` (per point, optional): bands on the boundary figure.  ``writer``: stage them
    through an ffad_opt.output_files stage instead of writing directly."""
    directory = Path(directory)
    if writer is None:
        directory.mkdir(parents=True, exist_ok=True)
    h = result.altitudes_ft[0] if altitude_ft is None else float(altitude_ft)
    sw = solver.curves(h, result.speed_range_kt, n=n_speeds)
    names = _names(solver)
    files = []
    files += vgf_plot(sw, result, directory, writer=writer, names=names, warning=warning)
    files += root_locus_plot(sw, result, directory, writer=writer, names=names)
    files += boundary_plot(result, directory, intervals=intervals, writer=writer, names=names)
    return files
