"""Text and figure of the campaign view (:func:`ffad_opt.envelope.envelope`): the table of
predictions after each of the first k logs, the classical ones, the default model's and the
truth's (:func:`format_envelope`), and the prediction-against-number-of-logs plot
(:func:`plot_envelope`, matplotlib imported only when plotting)."""
from __future__ import annotations

import math

import numpy as np

from ffad_opt.envelope import BRANCHES, EnvelopeResult

__all__ = ["CLASSICAL", "format_envelope", "plot_envelope"]


def _kt(x) -> str:
    return f"{x:.2f}" if x is not None and math.isfinite(x) else "-"


CLASSICAL = ("damping_linear", "damping_quadratic", "flutter_margin")


def format_envelope(res: EnvelopeResult) -> str:
    """Text table: per k and branch the prediction with its interval, the classical ones, the
    default model's and (when known) the truth's."""
    pct = f"{100 * res.confidence:g} %"
    lines = [f"envelope: {len(res.test_points)} logs, free {', '.join(res.free)}; boundary at "
             f"{res.altitude_ft:g} ft; {pct} intervals ({res.covariance} covariance, delta method)"]
    lines.append("test points (each log's own model):")
    lines.append(f"  {'#':>2}  {'log':<32} {'KTAS':>7} {'q psf':>7} " + " ".join(
        f"{'zeta ' + BRANCHES[g]:>9} {'F ' + BRANCHES[g]:>11}" for g in BRANCHES))
    for i, t in enumerate(res.test_points, 1):
        lines.append(f"  {i:>2}  {t.log[-32:]:<32} {t.airspeed_ktas:7.2f} {t.qbar_psf:7.3f} " + " ".join(
            f"{t.damping[g]:9.4f} {t.margin[g]:11.4g}" for g in BRANCHES))
    cons = bool(res.considered)
    if cons:
        if getattr(res, "consider_mode", "update") == "update":
            lines.append(f"intervals include {len(res.considered)} considered parameters (vehicle priors, updated by the "
                         "data: joint estimate with the priors); 'estimated part': the interval of the estimates' "
                         "covariance alone, the considered parameters at their vehicle values")
        else:
            lines.append(f"intervals include {len(res.considered)} considered parameters (vehicle priors, not estimated: "
                         "consider covariance); 'estimated part': the interval of the estimates' covariance alone")
    if any(t.modal is not None for t in res.test_points):
        lines += _modal_lines(res)
    for g, short in BRANCHES.items():
        lines.append("")
        lines.append(f"  {'k':>2}  {short + ' KTAS':>9} {pct + ' interval':>20} {'rad/s':>7} {pct + ' rad/s':>16}"
                     f" {'damp lin':>9} {'damp quad':>9} {'ZW':>9}" + (f" {'estimated part':>20} {'consid.':>7}  largest considered" if cons else ""))
        for s in res.steps:
            p = s.points.get(g)
            c = s.classical[g]
            cl = " ".join(f"{_kt(c[n].speed_ktas):>9}" for n in CLASSICAL)
            if p is None:
                lines.append(f"  {s.k:>2}  {'none':>9} {'':>20} {'':>7} {'':>16} {cl}")
                continue
            lo, hi = p["speed_ktas_interval"]
            wl, wh = p["frequency_radps_interval"]
            extra = ""
            if cons and "speed_ktas_interval_estimated" in p:
                el, eh = p["speed_ktas_interval_estimated"]
                var = p["variance"]
                top = ", ".join(c["name"] for c in var["largest_considered"][:2])
                extra = f" {f'[{el:.3f}, {eh:.3f}]':>20} {100 * var['considered_fraction']:6.0f}%  {top}"
            lines.append(f"  {s.k:>2}  {p['speed_ktas']:9.3f} {f'[{lo:.3f}, {hi:.3f}]':>20} "
                         f"{p['frequency_radps']:7.3f} {f'[{wl:.2f}, {wh:.2f}]':>16} {cl}{extra}"
                         + ("  [!] model inadequate" if s.adequate is False else ""))
        last = next((s.points[g] for s in reversed(res.steps) if s.points.get(g) is not None), None)
        if cons and last is not None and last.get("variance", {}).get("if_known"):
            from ffad_opt.flutter.narrowing import if_known_line

            lines.append("      " + if_known_line(last))
        d = res.default.get(g)
        lines.append(f"      default model ({res.vehicle}): "
                     + (f"{d['speed_ktas']:.3f} KTAS, {d['frequency_radps']:.3f} rad/s" if d else "none in range"))
        t = (res.truth or {}).get(g)
        if t is not None:
            lines.append(f"      truth (sidecars): {t['speed_ktas']:.3f} KTAS, {t['frequency_radps']:.3f} rad/s")
    if res.truth and "eta1" in res.truth:
        lines.append("")
        lines.append("BFF errors against the truth, kt (model: prediction - truth; covers: truth inside the interval):")
        lines.append(f"  {'k':>2}  {'model':>8} {'covers':>6} " + " ".join(f"{n.replace('_', ' '):>17}" for n in CLASSICAL))
        for e in res.errors():
            m = e["model_kt"]
            lines.append(f"  {e['k']:>2}  {(f'{m:+.3f}' if m is not None else '-'):>8} "
                         f"{('yes' if e.get('model_interval_covers_truth') else 'no'):>6} "
                         + " ".join(f"{(f'{x:+.3f}' if x is not None else '-'):>17}"
                                    for x in (e.get(f'{n}_kt') for n in CLASSICAL)))
        de = res.as_dict()["default_error_kt"]
        if de is not None:
            lines.append(f"  default model: {de:+.3f}")
    if any(s.structure is not None for s in res.steps):
        lines.append("")
        lines.append("structure (--auto-structure; timing elements kept by the likelihood-ratio test):")
        for s in res.steps:
            if s.structure is not None:
                lines += [f"  k = {s.k}: {ln.strip()}" if i == 0 else "  " + ln for i, ln in
                          enumerate(s.structure.lines())]
    bad = [s for s in res.steps if s.adequate is False]
    if bad:
        from ffad_opt.identify.core.adequacy import adequacy_warning

        lines.append("")
        for s in bad:
            lines.append(f"warning: k = {s.k}: {adequacy_warning(s.adequacy)} (its intervals hold only for a model "
                         "that fits)")
    lines.append("")
    lines.append("classical: damping ratio of the branch linear in dynamic pressure through the two highest test "
                 "points (damp lin) and quadratic through all (damp quad); Zimmerman-Weissenburger margin of the "
                 "branch and its partner (BFF: short period, BT: 2nd bending), F = a q^2 + b q + c (ZW); '-': no "
                 "zero above the test points, or too few points")
    for nt in res.notes:
        if " warning: model inadequate: " not in nt:   # printed above
            lines.append(f"note: {nt}")
    return "\n".join(lines)


def _modal_lines(res: EnvelopeResult) -> list[str]:
    """The record's model-free estimates beside each test point's model-based values."""
    from ffad_opt.modal_estimation import BRANCHES as MODES

    pct = f"{100 * res.confidence:g} %"
    out = [f"model-free modal estimates (from the record; {pct} jackknife intervals) beside the test point's model:"]
    out.append(f"  {'#':>2}  {'mode':<12} {'rad/s':>8} {pct + ' interval':>18} {'model':>8}   {'zeta':>7} "
               f"{pct + ' interval':>18} {'model':>7}")
    for i, t in enumerate(res.test_points, 1):
        if t.modal is None:
            continue
        for g in MODES:
            m = t.modal.modes.get(g)
            r = t.roots.get(g)
            mw = abs(r.imag) if r is not None else None
            mz = -r.real / abs(r) if r is not None else None
            mws = f"{mw:8.3f}" if mw is not None else f"{'':>8}"
            mzs = f"{mz:7.4f}" if mz is not None else f"{'':>7}"
            if m is None or not m.found:
                out.append(f"  {i:>2}  {g:<12} {'-':>8} {'not found':>18} {mws}   {'-':>7} {'':>18} {mzs}")
                continue
            wi = (f"[{m.frequency_radps_interval[0]:.2f}, {m.frequency_radps_interval[1]:.2f}]"
                  if m.frequency_radps_interval else "no interval")
            zi = (f"[{m.damping_ratio_interval[0]:.3f}, {m.damping_ratio_interval[1]:.3f}]"
                  if m.damping_ratio_interval else "no interval")
            out.append(f"  {i:>2}  {g:<12} {m.frequency_radps:8.3f} {wi:>18} {mws}   {m.damping_ratio:7.4f} "
                       f"{zi:>18} {mzs}")
    if res.classical_from == "record":
        out.append("  (the classical extrapolations below use these record estimates)")
    return out


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.fill(line, width) for line in text.splitlines())


PLOT_STEM = "envelope"
"""File stem of :func:`plot_envelope`'s PNG and SVG."""


def plot_envelope(res: EnvelopeResult, directory, writer=None) -> list:
    """``envelope.png`` / ``envelope.svg`` in ``directory``: per branch, the predicted flutter
    speed with its interval against the number of logs, the classical predictions, the default
    model (dashed) and the truth (dotted, when known).  ``writer``: a stage of
    :class:`ffad_opt.output_files.OutputFiles` (no overwrite without --force, atomic); without
    one the files are written directly."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    if writer is None:
        directory.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(BRANCHES), figsize=(5.2 * len(BRANCHES), 4.2), squeeze=False)
    ks = np.array([s.k for s in res.steps])
    marks = {"damping_linear": ("s", "damping, linear"), "damping_quadratic": ("^", "damping, quadratic"),
             "flutter_margin": ("D", "Zimmerman-Weissenburger")}
    for ax, (g, short) in zip(axes[0], BRANCHES.items()):
        v = np.array([s.points[g]["speed_ktas"] if g in s.points else np.nan for s in res.steps])
        lo = np.array([s.points[g]["speed_ktas_interval"][0] if g in s.points else np.nan for s in res.steps])
        hi = np.array([s.points[g]["speed_ktas_interval"][1] if g in s.points else np.nan for s in res.steps])
        ax.errorbar(ks, v, yerr=[v - lo, hi - v], fmt="o-", color="C0", capsize=4,
                    label=f"model, {100 * res.confidence:g} % interval")
        bad = np.array([s.adequate is False for s in res.steps])
        if bad.any():
            ax.plot(ks[bad], v[bad], "x", color="red", ms=12, mew=2, label="model inadequate (see warning)")
        d, t = res.default.get(g), (res.truth or {}).get(g)
        ref = [x for x in np.concatenate([lo, hi]) if np.isfinite(x)]
        ref += [x["speed_ktas"] for x in (d, t) if x is not None]
        # the window shows the model, default and truth; classical points beyond it sit on its
        # edge, labelled with their value
        y0, y1 = (min(ref) - 3.0, max(ref) + 3.0) if ref else (None, None)
        for j, (n, (mk, lab)) in enumerate(marks.items()):
            c = [s.classical[g][n].speed_ktas for s in res.steps]
            c = np.array([x if x is not None else np.nan for x in c], float)
            if not np.any(np.isfinite(c)):
                continue
            x = ks + 0.08 * (j + 1)
            shown = np.clip(c, y0, y1) if y0 is not None else c
            ax.plot(x, shown, mk, color=f"C{j + 1}", label=lab)
            for xi, ci, si in zip(x, c, shown):
                if np.isfinite(ci) and ci != si:
                    ax.annotate(f"{ci:.0f}", (xi, si), textcoords="offset points", xytext=(4, -10 if si == y1 else 4),
                                fontsize=7, color=f"C{j + 1}")
        if y0 is not None:
            ax.set_ylim(y0, y1)
        if d is not None:
            ax.axhline(d["speed_ktas"], color="0.4", ls="--", lw=1, label=f"default model ({res.vehicle})")
        if t is not None:
            ax.axhline(t["speed_ktas"], color="k", ls=":", lw=1.2, label="truth (sidecars)")
        ax.set_xticks(ks)
        ax.set_xlabel("number of logs k (flight order)")
        ax.set_ylabel("flutter speed, KTAS")
        ax.set_title(f"{short} ({g}) at {res.altitude_ft:g} ft")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    bad = [s for s in res.steps if s.adequate is False]
    if bad:
        from ffad_opt.identify.core.adequacy import adequacy_warning

        text = _wrap("\n".join(f"warning k = {s.k}: {adequacy_warning(s.adequacy)}" for s in bad), 170)
        fig.text(0.01, 0.005, text, fontsize=7, color="red", va="bottom", ha="left")
        fig.tight_layout(rect=(0, min(0.5, 0.02 + 0.032 * (text.count("\n") + 1)), 1, 1))
    else:
        fig.tight_layout()
    out = []
    for ext in ("png", "svg"):
        f = directory / f"{PLOT_STEM}.{ext}"

        def save(path, ext=ext):
            fig.savefig(path, format=ext, dpi=120)

        if writer is None:
            save(f)
        else:
            writer.add(f, save, "--plot", make_dirs=True)
        out.append(f)
    plt.close(fig)
    return out
