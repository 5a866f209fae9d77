"""Rendering of an identification report (the ``identify`` command's output): the JSON
object (:func:`report_json`) and the text report (:func:`print_report`).

A *report* is the dict the command assembles: ``result`` (an
:class:`~.results.EstimationResult`), ``ms`` (a multistart result or None), ``t``, ``info``
(record and run facts, merged into the JSON), ``notes``, ``units`` (output -> (display factor,
display unit, internal unit)), optional ``param_units``, ``title``, ``plots``,
``residuals_file``.
"""
from __future__ import annotations

__all__ = ["clean", "unit_of", "status", "report_json", "print_report"]

_DEG = 57.29577951308232


def clean(obj):
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def unit_of(units, name: str) -> str:
    """Unit of an estimated name; per-segment names ``x0_V[log2]`` have their base name's."""
    return units.get(name) or units.get(name.split("[", 1)[0], "model units")


def status(result) -> str:
    """``converged`` / ``NOT converged``, or ``converged for a frozen R`` when the filter-error R
    relaxation diverged and R was frozen (optimal for that R only; the message says after which
    iteration)."""
    if not result.converged:
        return "NOT converged"
    return "converged" if getattr(result, "r_frozen_after", None) is None else "converged for a frozen R"


def report_json(report) -> dict:
    r = report["result"]
    units = report["units"]
    d = {
        "parameters": [
            {"name": p.name, "estimate": p.value, "stderr": p.stderr,
             "stderr_corrected": p.stderr_corrected, "initial": p.initial,
             "unit": unit_of(report.get("param_units", {}), p.name),
             "stderr_percent": p.stderr_percent, "kind": p.kind, "at_bound": p.at_bound}
            for p in r.params.values()],
        "stderr_corrected_window": r.correction_window,
        "diagnostics": r.diagnostics.as_dict() if r.diagnostics is not None else None,
        "covariance": {"names": list(r.names), "cramer_rao": r.covariance,
                       "corrected": r.covariance_corrected},
        "converged": bool(r.converged),
        "status": status(r),
        "r_frozen_after_iteration": getattr(r, "r_frozen_after", None),
        "cost": r.cost,
        "iterations": int(r.iterations),
        "residual_rms": dict(r.rms),
        "residual_rms_units": {o: units.get(o, (1.0, "", "model units"))[2] for o in r.outputs},
        "warnings": list(r.warnings),
        "correlation_warnings": [w for w in r.warnings if "correlation" in w or "ill-conditioned" in w
                                 or "singular" in w],
        "notes": list(report["notes"]),
        "message": r.message,
        "method": r.method,
        "optimizer": r.optimizer,
        "correlation": {"names": list(r.names), "matrix": r.correlation},
        "condition_number": r.condition,
        "history": [{"iteration": h.iteration, "cost": h.cost, "step_norm": h.step_norm,
                     "halvings": h.halvings, "damping": h.damping} for h in r.history],
        "evaluations": int(r.n_evaluations),
        "elapsed_s": r.elapsed,
        "initial_state": dict(r.x0),
        **report["info"],
    }
    if report.get("adequacy") is not None:
        d["adequacy"] = report["adequacy"].as_dict()
    if report.get("fit") is not None:   # R^2 and Theil U of the simulated output (fit_quality)
        d["fit_quality"] = report["fit"]
    ms = report["ms"]
    if ms is not None:
        d["multistart"] = {"starts": int(len(ms.costs)), "reached_best": int(ms.reached.sum()),
                           "fraction": ms.fraction, "costs": ms.costs}
    return clean(d)


def print_report(report) -> None:
    import math

    r = report["result"]
    units = report["units"]
    info = report["info"]
    kind = {"oem": "Output-error", "fem": "Filter-error", "stabilized": "Stabilized output-error",
            "multiple-shooting": "Multiple-shooting output-error"}.get(r.method, r.method)
    print(f"{kind} identification: {report['title']}")
    line = f"  {info['samples']} samples, {info['duration_s']:.4g} s at {info['sample_rate_hz']:.4g} Hz"
    if "x0_mode" in info:
        line += (f"; x0 {info['x0_mode']} at {info['reference_altitude_ft']:.1f} ft, "
                 f"{info['reference_airspeed_fps']:.3f} ft/s; RK4 substeps {info['substeps']}"
                 f"{', compiled' if info['jit'] else ''}")
    print(line)
    vr = info.get("vehicle_record")
    if vr:   # which vehicle was identified (ffad_opt.vehicle_record)
        ov = "; overrides " + ", ".join(f"{o['name']} = {o['value']:g} ({o['from']})" for o in vr["overrides"]) \
            if vr["overrides"] else ""
        print(f"  vehicle {vr['name']} ({vr['file']}; parameters sha256 {vr['parameters_sha256'][:12]}){ov}")
    for sg in info.get("segments", ()):
        cond = (f", {sg['reference_altitude_ft']:.1f} ft, {sg['reference_airspeed_fps']:.3f} ft/s"
                if "reference_altitude_ft" in sg else "")
        print(f"  segment {sg['name']}: {sg['samples']} samples{cond}")
    x0 = info.get("initial_state")
    if x0 and "eta1" in x0:
        print(f"  initial state: V {x0['V']:.3f} ft/s, alpha {x0['alpha'] * _DEG:.4f} deg, theta "
              f"{x0['theta'] * _DEG:.4f} deg, h {x0['h']:.1f} ft, eta "
              + ", ".join(f"{x0[f'eta{i}']:.3e}" for i in range(1, 100) if f"eta{i}" in x0))
    print(f"  {r.method}: {status(r)} after {r.iterations} iterations "
          f"({r.message}); cost det(R) {r.cost:.6e}; {r.n_evaluations} evaluations, {r.elapsed:.3f} s")
    w = max([len(n) for n in r.names] + [9])
    print()
    punits = report.get("param_units", {})
    print(f"  {'parameter':<{w}}  {'estimate':>13}  {'CR stderr':>11}  {'stderr %':>9}  {'corrected':>11}"
          f"  {'initial':>12}  unit")
    for p in r.params.values():
        pct = f"{p.stderr_percent:9.2f}" if math.isfinite(p.stderr_percent) else f"{'inf':>9}"
        mark = "  [at bound]" if p.at_bound else ""
        print(f"  {p.name:<{w}}  {p.value:13.6g}  {p.stderr:11.4g}  {pct}  {p.stderr_corrected:11.4g}"
              f"  {p.initial:12.6g}  {unit_of(punits, p.name)}{mark}")
    if r.correction_window:
        print(f"  (CR: Cramer-Rao; corrected: colour-corrected sandwich, {r.correction_window})")
    print()
    print("  residual RMS per output:")
    for o, v in r.rms.items():
        f, du, _ = units.get(o, (1.0, "", ""))
        print(f"    {o:<10} {v * f:.5g} {du}")
    if report.get("fit") is not None:
        from .fit_quality import report_lines as fit_lines

        print()
        for ln in fit_lines(report["fit"]):
            print("  " + ln)
    if r.diagnostics is not None:
        print()
        for ln in r.diagnostics.report_lines():
            print("  " + ln.replace("[[Residual diagnostics]]", "residual diagnostics (model units):").strip()
                  if ln.startswith("[[") else "  " + ln)
    print()
    print(f"  information-matrix condition number (scaled): {r.condition:.3g}")
    m = len(r.names)
    if m > 1:
        print("  correlation matrix:")
        print("    " + " " * w + "".join(f"{i + 1:>7d}" for i in range(m)))
        for i in range(m):
            print(f"    {r.names[i]:<{w}}" + "".join(f"{r.correlation[i, j]:7.3f}" for j in range(i + 1))
                  + f"   ({i + 1})")
    print()
    print("  convergence history:")
    print(f"    {'iter':>4}  {'det(R)':>13}  {'step norm':>10}  {'halvings':>8}")
    for h in r.history:
        print(f"    {h.iteration:4d}  {h.cost:13.6e}  {h.step_norm:10.3e}  {h.halvings:8d}")
    ms = report["ms"]
    if ms is not None:
        print()
        print(f"  multistart: {int(ms.reached.sum())} of {len(ms.costs)} starts reached the best cost "
              f"({100 * ms.fraction:.0f} %)")
    adequacy_line = report["adequacy"].warning() if report.get("adequacy") is not None else None
    if r.warnings or report["notes"] or adequacy_line:
        print()
    for wn in r.warnings:
        print(f"  warning: {wn}")
    if adequacy_line:
        print(f"  warning: {adequacy_line}")
    for nt in report["notes"]:
        print(f"  note: {nt}")
    if report.get("structure") is not None:
        print()
        for ln in report["structure"].lines():
            print(f"  {ln}")
    if report.get("plots"):
        print()
        for pth in report["plots"]:
            print(f"  plot: {pth}")
    if report.get("residuals_file"):
        print(f"  residuals: {report['residuals_file']}")
