"""The ``frf`` report of one flight log: channel choice, estimate (:mod:`ffad_opt.frequency_response`),
the model response (:mod:`ffad_opt.model_frf`) at the record's condition, power spectra, the JSON object and the text."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ffad_opt import frequency_response as fr
from ffad_opt import model_frf as mf
from ffad_opt.errors import InputError

__all__ = ["FRFRequest", "Record", "record_of_log", "record_of_problem", "record_report", "frf_report", "identified_estimates", "report_text", "COHERENCE_GOOD", "EOM_OUTPUT", "eom_output"]

COHERENCE_GOOD = 0.6
"""Lines with multiple coherence at least this are summarised in the text (estimate vs model)."""
EOM_OUTPUT = {"altitude": "h"}
"""Log channel -> model output name where they differ (every other channel has the model's name)."""


def eom_output(channel: str, vehicle) -> str:
    """The model output a log channel measures on ``vehicle``: :data:`EOM_OUTPUT`, and theta / q
    as the vehicle's IMU reads them (``[vehicle] imu``: mean axes, or the centre body's
    ``theta_cg`` / ``q_cg``; :data:`ffad_opt.vehicle.IMU_KINDS`)."""
    from ffad_opt.vehicle import IMU_KINDS

    imu = dict(zip(("theta", "q"), IMU_KINDS[getattr(vehicle, "imu", "mean-axes")]))
    return imu.get(channel, EOM_OUTPUT.get(channel, channel))


BAND_TEXT = {
    "welch-H1": ("circle |H^ - H| <= r, r^2 = F(2, 2(n-q); P) (1 - multiple coherence) S_yy [S_uu^-1]_jj / (n - q) "
                 "(Bendat & Piersol; n equivalent averages, q inputs)"),
    "harmonic": ("circle |H^ - H| <= r, r^2 = F(2, 2(P-1); P) s^2 / (P |U_j|^2), s^2 the period-to-period scatter "
                 "of the output DFT"),
    "local-polynomial": ("circle |H^ - H| <= r, r^2 = F(2, 2 dof; P) s^2 [(K^H K)^-1]_jj, s^2 the residual of the "
                         "local fit (dof = lines - coefficients)"),
}


@dataclass(frozen=True)
class FRFRequest:
    inputs: Sequence[str] | None = None
    outputs: Sequence[str] | None = None
    estimator: str = "welch"
    segment_s: float | None = None
    overlap: float = 0.5
    window: str = "hann"
    period_s: float | None = None
    window_start_s: float | None = None
    skip_periods: int = 0
    band_hz: tuple | None = None
    confidence: float = 0.95
    hold: str = "foh"
    altitude_ft: float | None = None
    airspeed_fps: float | None = None


@dataclass(frozen=True)
class Record:
    """The arrays of one record (internal units): ``U`` (N, m) of ``inputs``, ``Y`` (N, p) of
    ``outputs`` (log channel names), the sample rate, the model's condition (None: not known),
    whether the surface columns are commands, the multisine window (``detail``: the log's
    ``maneuver.detail``) and where it came from."""

    U: np.ndarray
    Y: np.ndarray
    inputs: tuple
    outputs: tuple
    fs_hz: float
    altitude_ft: float | None
    airspeed_fps: float | None
    commands: bool
    detail: Mapping
    source: str | None
    notes: tuple = ()


def record_of_log(log, vehicle, req: "FRFRequest") -> Record:
    """The :class:`Record` of a :class:`~ffad_opt.flightlog.FlightLog` (resampled when not uniform)."""
    from ffad_opt.flightlog import surface_columns

    notes = []
    if not log.is_uniform:
        log = log.resample((len(log) - 1) / log.duration_s)
        notes.append(f"log is not uniformly sampled: resampled linearly at {log.sample_rate_hz:.6g} Hz")
    inputs, outputs = _channels(log, vehicle, req)
    ch, dt = log.channels, log.dt_s
    return Record(np.column_stack([ch[i] for i in inputs]), np.column_stack([ch[o] for o in outputs]),
                  tuple(inputs), tuple(outputs), log.sample_rate_hz,
                  _initial(ch["altitude"], dt) if "altitude" in ch else None,
                  _initial(ch["airspeed"], dt) if "airspeed" in ch else None,
                  surface_columns(log) == "commands", _detail(log), str(log.source) if log.source else None,
                  tuple(notes))


def record_of_problem(path, req: "FRFRequest") -> tuple[Record, str]:
    """The :class:`Record` of a problem file's flight record (``identify --problem``: its columns,
    units and ``[conditioning]``; the model's condition from its ``[reference]``) and the
    reference vehicle's name."""
    from ffad_opt.identify.problem_files.conditioning import condition, describe
    from ffad_opt.identify.problem_files.problem import load_problem
    from ffad_opt.identify.problem_files.data import load_problem_data

    spec = load_problem(path)
    ref = dict(spec.reference)
    if "vehicle" not in ref:
        raise InputError(f"{spec.path}: no [reference] vehicle (frf --problem needs a problem of a vehicle of the "
                         "family, model = \"vehicle-linear\")")
    t, u, y = load_problem_data(spec)
    inputs, outputs = tuple(spec.data.inputs), tuple(spec.outputs)
    # every output the record names (the fitted ones and the others, e.g. theta)
    extra = [o for o in spec.data.outputs if o not in outputs]
    if extra:
        from dataclasses import replace

        t2, _, y2 = load_problem_data(replace(spec, outputs=tuple(extra)))
        y, outputs = np.column_stack([y, y2]), outputs + tuple(extra)
    notes = [f"record {spec.data_path()} of problem {spec.path}"]
    dt = float(t[1] - t[0])
    cond = spec.conditioning
    if cond is not None and cond.active:
        u = condition(u, dt, cond, str(spec.path))
        y = condition(y, dt, cond, str(spec.path))
        notes.append(f"conditioned as the problem file says: {describe(cond)}")
    sel_in = inputs if req.inputs is None else tuple(req.inputs)
    sel_out = outputs if req.outputs is None else tuple(req.outputs)
    for kind, sel, have in (("--inputs", sel_in, inputs), ("--outputs", sel_out, outputs)):
        bad = [c for c in sel if c not in have]
        if bad:
            raise InputError(f"{kind}: {', '.join(bad)} not in the problem's record ({', '.join(have)})")
    U = u[:, [inputs.index(i) for i in sel_in]]
    Y = y[:, [outputs.index(o) for o in sel_out]]
    return Record(U, Y, sel_in, sel_out, 1.0 / dt, float(ref["altitude_ft"]), float(ref["airspeed_fps"]),
                  str(ref.get("surface_columns", "measured")) == "commands", {}, str(spec.data_path()),
                  tuple(notes)), str(ref["vehicle"])


def identified_estimates(doc: Mapping, vehicle, where: str):
    """``(vehicle with the estimates of an identify --json object, timing values, {name: value}
    applied)``: the vehicle parameters and timing elements among ``parameters[]`` (initial-state,
    bias and thrust-offset quantities are not model parameters and are left out)."""
    from ffad_opt import timing

    params = doc.get("parameters")
    if not isinstance(params, list):
        raise InputError(f"{where}: no 'parameters' list (the estimates written by identify --json)")
    if doc.get("converged") is False:
        raise InputError(f"{where}: the identification did not converge; its estimates are not a model to compare with")
    tnames = set(timing.timing_names(vehicle.surfaces))
    veh, tim = {}, {}
    for p in params:
        if not isinstance(p, dict) or not isinstance(p.get("name"), str):
            continue
        n, v = p["name"], p.get("estimate")
        if n not in vehicle.params and n not in tnames:
            continue
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise InputError(f"{where}: no finite estimate of {n!r}")
        (tim if n in tnames else veh)[n] = float(v)
    if veh:
        vehicle = vehicle.with_params(veh, note=f"{where} (identification)")
    return vehicle, {**dict(vehicle.timing), **tim}, {**veh, **tim}


def _unit(channel: str) -> str:
    from ffad_opt.flightlog import CHANNEL_UNITS

    return CHANNEL_UNITS[channel]


def _detail(log) -> dict:
    try:
        d = json.loads(log.metadata.get("maneuver.detail", "{}"))
    except ValueError:
        return {}
    return d if isinstance(d, dict) else {}


def _channels(log, vehicle, req: FRFRequest) -> tuple[list, list]:
    from ffad_opt.eom import layout_of
    from ffad_opt.flightlog import INPUT_CHANNELS

    ch = log.channels
    surf = [s for s in vehicle.surfaces]
    if req.inputs is None:
        inputs = [s for s in surf if s in ch and np.ptp(ch[s]) > 0]
        if not inputs:
            raise InputError(f"the log has no moving surface of vehicle {vehicle.name} ({', '.join(surf)}); "
                             "nothing to compute a frequency response from")
    else:
        inputs = list(req.inputs)
        bad = [i for i in inputs if i not in surf]
        if bad:
            raise InputError(f"--inputs: {', '.join(bad)} not a surface of vehicle {vehicle.name} ({', '.join(surf)})")
        missing = [i for i in inputs if i not in ch]
        if missing:
            raise InputError(f"--inputs: {', '.join(missing)} not in the log")
        still = [i for i in inputs if np.ptp(ch[i]) == 0]
        if still:
            raise InputError(f"--inputs: {', '.join(still)} constant in the log (no excitation)")
    lay = layout_of(vehicle)
    model_out = set(lay.output_names)
    avail = [c for c in ch if c not in INPUT_CHANNELS and c not in surf and eom_output(c, vehicle) in model_out]
    if req.outputs is None:
        outputs = [c for c in avail if c != "altitude" and np.ptp(ch[c]) > 0]
        if not outputs:
            raise InputError("the log has no output channel that moves")
    else:
        outputs = list(req.outputs)
        bad = [o for o in outputs if o not in avail]
        if bad:
            raise InputError(f"--outputs: {', '.join(bad)} not an output channel of the log "
                             f"(it has {', '.join(avail) or 'none'})")
    return inputs, outputs


def _initial(values, dt, window_s=0.2) -> float:
    k = max(1, min(len(values), int(round(window_s / dt))))
    return float(np.mean(values[:k]))


def _nan_to_none(a) -> list:
    a = np.asarray(a, float)
    return [None if not math.isfinite(v) else float(v) for v in a.ravel()]


def frf_report(log, vehicle, req: FRFRequest, timing_values: Mapping[str, float] | None = None) -> dict:
    """Everything ``ffad-opt frf`` prints and plots for a flight log (``json``: the JSON object)."""
    return record_report(record_of_log(log, vehicle, req), vehicle, req, timing_values)


def record_report(rec: Record, vehicle, req: FRFRequest, timing_values: Mapping[str, float] | None = None) -> dict:
    """Everything ``ffad-opt frf`` prints and plots for a :class:`Record` (``json``: the JSON object)."""
    notes = list(rec.notes)
    inputs, outputs, U, Y, fs = list(rec.inputs), list(rec.outputs), rec.U, rec.Y, rec.fs_hz
    dt, n = 1.0 / fs, U.shape[0]
    det = dict(rec.detail)
    if req.estimator == "welch":
        seg = req.segment_s if req.segment_s is not None else 0.25 * n * dt
        est = fr.welch_frf(U, Y, fs, int(round(seg / dt)), overlap=req.overlap, window=req.window,
                           confidence=req.confidence)
        name = "H1 = S_yu S_uu^-1 (Welch cross-spectra, scipy.signal.csd)"
    else:
        per = req.period_s if req.period_s is not None else det.get("period_s")
        t0 = req.window_start_s if req.window_start_s is not None else det.get("start_s")
    if req.estimator == "lpm" and (per is None or t0 is None):
        est = fr.lpm_frf_record(U, Y, fs, confidence=req.confidence)
        name = ("local polynomial over the whole record (no multisine window known: every line, every input; "
                f"G_j and the transient polynomials of degree {est.settings['degree']} over "
                f"{2 * est.settings['half_width_lines'] + 1} lines, Pintelon et al. 2010)")
    elif req.estimator != "welch":
        if per is None or t0 is None:
            raise InputError(f"--estimator {req.estimator} needs --period-s and --window-start-s (the log records "
                             "no multisine window)")
        if not per > 0 or t0 < 0:
            raise InputError(f"--period-s {per:g} must be positive and --window-start-s {t0:g} non-negative")
        i0 = int(np.ceil(float(t0) * fs - 1e-6))
        if req.estimator == "lpm":
            est = fr.lpm_frf(U, Y, fs, i0, int(round(float(per) / dt)), skip_periods=req.skip_periods,
                             confidence=req.confidence)
            name = ("local polynomial (Pintelon et al. 2010): DFT of the whole periods, G_j and the transient local "
                    f"polynomials of degree {est.settings['degree']} over {2 * est.settings['half_width_lines'] + 1} "
                    "lines about each excited line")
        else:
            est = fr.harmonic_frf(U, Y, fs, i0, int(round(float(per) / dt)), skip_periods=req.skip_periods,
                                  confidence=req.confidence)
            name = "harmonic: DFT of each period at the lines each input excites, averaged over periods"
        if est.estimator == "harmonic" and est.n_averages < 2:
            notes.append("one period: no confidence band or coherence (they need two periods or more); the estimate "
                         "includes the transient response of the record (leakage into the excited lines)")
    band = req.band_hz
    if band is None and det.get("name") == "multisine" and "band_hz" in det:
        band = tuple(float(b) for b in det["band_hz"])
    if band is None:
        band = (0.0, 0.5 * fs)
    keep = (est.f_hz >= band[0] - 1e-9) & (est.f_hz <= band[1] + 1e-9)
    alt = req.altitude_ft if req.altitude_ft is not None else rec.altitude_ft
    V = req.airspeed_fps if req.airspeed_fps is not None else rec.airspeed_fps
    if alt is None or V is None:
        raise InputError("the log has no altitude / airspeed channel for the model's condition: give "
                         "--altitude-ft and --airspeed-fps")
    commands = rec.commands
    mdl = mf.model_frf(vehicle, alt, V, inputs, [eom_output(o, vehicle) for o in outputs], timing_values, commands)
    f = est.f_hz[keep]
    Hm = mf.sampled_frf(mdl.response, f, fs, req.hold)
    H, rad, coh, mcoh = est.H[keep], est.radius[keep], est.coherence[keep], est.multiple_coherence[keep]
    Suu = est.Suu[keep]
    psd_model = mf.model_output_psd(Hm, Suu)
    lo, hi = fr.magnitude_band(H, rad)
    ph_half = fr.phase_halfwidth_deg(H, rad)
    units_in = [_unit(i) for i in inputs]
    units_out = [_unit(o) for o in outputs]
    pairs = []
    for a, o in enumerate(outputs):
        for b, i in enumerate(inputs):
            sel = np.isfinite(H[:, a, b])
            h, hm = H[sel, a, b], Hm[sel, a, b]
            good = sel.copy()
            good[sel] = mcoh[sel, a] >= COHERENCE_GOOD
            gh, gm = H[good, a, b], Hm[good, a, b]
            inside = np.abs(H[:, a, b] - Hm[:, a, b]) <= rad[:, a, b]
            with_band = np.isfinite(rad[:, a, b])
            pairs.append({
                "output": o, "input": i, "unit": f"{units_out[a]} per {units_in[b]}",
                "frequency_hz": _nan_to_none(f[sel]),
                # the estimate's phase on the model's branch (a noisy estimate does not unwrap reliably)
                "magnitude": _nan_to_none(np.abs(h)),
                "phase_deg": _nan_to_none(fr.phase_deg(hm) + np.degrees(np.angle(h / hm)) if h.size else h.real),
                "magnitude_lo": _nan_to_none(lo[sel, a, b]), "magnitude_hi": _nan_to_none(hi[sel, a, b]),
                "phase_halfwidth_deg": _nan_to_none(ph_half[sel, a, b]),
                "ordinary_coherence": _nan_to_none(coh[sel, a, b]),
                "model_magnitude": _nan_to_none(np.abs(hm)),
                "model_phase_deg": _nan_to_none(fr.phase_deg(hm) if hm.size else hm.real),
                "summary": {
                    "lines": int(sel.sum()), "lines_coherent": int(good.sum()),
                    "median_abs_log10_ratio_coherent": (float(np.median(np.abs(np.log10(np.abs(gh) / np.abs(gm)))))
                                                        if gh.size else None),
                    "median_abs_phase_difference_deg_coherent": (float(np.median(np.abs(np.degrees(
                        np.angle(gh / gm)))))if gh.size else None),
                    "model_inside_band_fraction": (float(np.mean(inside[with_band])) if with_band.any() else None),
                    "peak_frequency_hz": float(f[sel][np.argmax(np.abs(h))]) if h.size else None,
                    "model_peak_frequency_hz": float(f[sel][np.argmax(np.abs(hm))]) if hm.size else None,
                }})
    settings = dict(est.settings)
    doc = {
        "log": rec.source,
        "vehicle": vehicle.name,
        "estimator": {"name": est.estimator, "description": name, **settings,
                      "averages": est.n_averages, "equivalent_independent_averages": est.n_effective,
                      "confidence": est.confidence,
                      "band": BAND_TEXT[est.estimator],
                      "sample_rate_hz": fs},
        "band_hz": [float(band[0]), float(band[1])],
        "inputs": inputs, "input_units": units_in, "outputs": outputs, "output_units": units_out,
        "frequency_hz": _nan_to_none(f),
        "multiple_coherence": {o: _nan_to_none(mcoh[:, a]) for a, o in enumerate(outputs)},
        "input_condition_number": _nan_to_none(est.condition[keep]),
        "frf": pairs,
        "psd": {o: {"unit": f"{units_out[a]}^2/Hz", "measured": _nan_to_none(est.Syy[keep, a]),
                    "model": _nan_to_none(psd_model[:, a])} for a, o in enumerate(outputs)},
        "psd_note": ("measured: Welch auto-spectrum of the output (same segments and window); model: "
                     "diag(H S_uu H^H) of the model response driven by the record's inputs (no noise, no turbulence)")
        if est.estimator == "welch-H1" else
        ("measured: one-sided density at the excited lines from the DFT; model: |H|^2 S_uu at the same lines"),
        "model": {"description": mdl.description, "timing": mdl.timing, "hold": req.hold,
                  "surface_columns": "commands" if commands else "measured",
                  "condition": dict(mdl.condition),
                  "input_delay_s": dict(zip(inputs, map(float, mdl.input_delay_s))),
                  "output_delay_s": dict(zip(outputs, map(float, mdl.output_delay_s)))},
        "notes": notes,
    }
    if f.size == 0:
        notes.append(f"no frequency line of the estimate falls in {band[0]:g}..{band[1]:g} Hz")
    return {"json": doc, "f": f, "H": H, "Hm": Hm, "radius": rad, "coherence": coh, "multiple_coherence": mcoh,
            "psd": est.Syy[keep], "psd_model": psd_model, "inputs": inputs, "outputs": outputs,
            "units_in": units_in, "units_out": units_out, "estimator": est.estimator}


def report_text(rep: dict) -> str:
    d = rep["json"]
    e, m = d["estimator"], d["model"]
    lines = []
    if e["name"] == "welch-H1":
        lines.append(f"estimator: {e['description']}; {e['window']} window, {e['segment_s']:.4g} s segments "
                     f"({e['nperseg']} samples, resolution {e['resolution_hz']:.4g} Hz), {e['overlap']:.0%} overlap, "
                     f"{e['detrend']} detrend per segment: {e['averages']} averages, "
                     f"{e['equivalent_independent_averages']:.2f} equivalent independent")
    elif "period_s" in e:
        lines.append(f"estimator: {e['description']}; period {e['period_s']:.5g} s, {e['averages']} period(s) "
                     f"after skipping {e['skip_periods']}, resolution {e['resolution_hz']:.4g} Hz"
                     + (f", {e['dof']} dof" if e.get("dof") else ""))
    else:
        lines.append(f"estimator: {e['description']}; resolution {e['resolution_hz']:.4g} Hz, {e['dof']} dof")
    lines.append(f"band: {e['confidence']:.0%} confidence circle, {e['band']}")
    lines.append(f"model: {m['description']}; timing elements: {m['timing']}; hold {m['hold']} "
                 f"(surface columns: {m['surface_columns']})")
    lines.append(f"{len(d['frequency_hz'])} lines in {d['band_hz'][0]:g}..{d['band_hz'][1]:g} Hz; "
                 f"'coherent': multiple coherence >= {COHERENCE_GOOD:g}")
    if not d["frequency_hz"]:
        lines.append("no frequency line in the band: nothing to report")
    else:
        lines.append(f"  {'output/input':28s} {'unit':22s} {'coherent':>9s} {'|log10 est/model|':>18s} "
                     f"{'|phase diff|':>13s} {'model in band':>14s}")
        for p in d["frf"]:
            s = p["summary"]
            r = "-" if s["median_abs_log10_ratio_coherent"] is None else f"{s['median_abs_log10_ratio_coherent']:.3f}"
            ph = "-" if s["median_abs_phase_difference_deg_coherent"] is None else \
                f"{s['median_abs_phase_difference_deg_coherent']:.1f} deg"
            ib = "-" if s["model_inside_band_fraction"] is None else f"{s['model_inside_band_fraction']:.0%}"
            lines.append(f"  {p['output'] + '/' + p['input']:28s} {p['unit']:22s} "
                         f"{s['lines_coherent']:>4d}/{s['lines']:<4d} {r:>18s} {ph:>13s} {ib:>14s}")
        lines.append("  (medians over the coherent lines; 'model in band': fraction of lines whose model response "
                     "lies in the estimate's confidence circle)")
    for note in d["notes"]:
        lines.append(f"note: {note}")
    return "\n".join(lines)
