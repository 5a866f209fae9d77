"""``ffad-opt design-input``: the next test point's excitation, designed to shrink the flutter-speed interval."""
from __future__ import annotations

HELP = ("design the next test point's orthogonal multisine (harmonics, amplitudes, phases) to shrink the "
        "predicted flutter-speed interval, under deflection and wing-acceleration limits (docs/input-design.md)")


def add_arguments(p) -> None:
    from ffad_opt.commands._common import add_airspeed

    p.add_argument("--identified", required=True, metavar="ID.json", help="identify --json of the logs flown so far")
    add_airspeed(p)
    p.add_argument("--altitude-ft", type=float, required=True, help="altitude of the test point, ft")
    p.add_argument("--surfaces", default=None, metavar="S1,S2,...",
                   help="surfaces to excite (default: delta2,delta3,delta4 or the vehicle's surfaces)")
    p.add_argument("--duration-s", type=float, required=True, help="record length, s (1 s quiet lead-in)")
    p.add_argument("--rate-hz", type=float, default=50.0, help="log sample rate, Hz (default 50)")
    p.add_argument("--band-hz", default="0.1:8", metavar="F0:F1", help="harmonics allowed, Hz (default 0.1:8)")
    p.add_argument("--max-deflection-deg", type=float, default=1.5,
                   help="peak deflection of each surface about trim, deg (default 1.5)")
    p.add_argument("--max-accel-g", type=float, default=None,
                   help="limit of the wing accelerometers' response predicted by the linear model, g (default: none)")
    p.add_argument("--accel-limit", default="peak", metavar="peak|rms", help="--max-accel-g bounds the peak (default) or rms")
    p.add_argument("--objective", default="flutter-speed", metavar="flutter-speed|d-optimal|a-optimal",
                   help="criterion (default flutter-speed: the predicted variance of the BFF speed)")
    p.add_argument("--confidence", type=float, default=0.95, help="interval confidence level (default 0.95)")
    p.add_argument("--covariance", default="corrected", metavar="corrected|cramer-rao",
                   help="prior covariance of the ID file (default corrected)")
    p.add_argument("--accept-unconverged", action="store_true", help="design from an unconverged identification")
    p.add_argument("--seed", type=int, default=0, help="seed of the random phase starts (default 0)")
    p.add_argument("--out", default=None, metavar="EXC.json", help="write the excitation (simulate --excitation)")
    p.add_argument("--raptrs", default=None, metavar="FILE.json", help="write it as a RAPTRS Excitation section")
    p.add_argument("--json", action="store_true", help="print the design summary as JSON")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")


def parse_band(text: str):
    from ffad_opt.errors import InputError

    parts = str(text).split(":")
    try:
        f0, f1 = (float(x) for x in parts)
    except ValueError:
        raise InputError(f"--band-hz {text!r}: expected F0:F1 in Hz") from None
    return f0, f1


def format_report(res, spec) -> str:
    s = res.summary
    fl = s["flutter"]
    lines = [f"Next test point {spec.airspeed_fps * 0.5924838012958964:.2f} KTAS at {spec.altitude_ft:g} ft; "
             f"{fl['branch']} (BFF) predicted {fl['speed_ktas']:.3f} KTAS, {fl['frequency_radps']:.2f} rad/s",
             f"objective {s['objective']}, {', '.join(s['parameters'])}; limits: peak deflection "
             f"{spec.max_deflection_deg:g} deg per surface"
             + (f", {spec.accel_limit} wing acceleration {spec.max_accel_g:g} g ({', '.join(s['limits']['accelerometers'])})"
                if spec.max_accel_g is not None else ", no acceleration limit")
             + f"; {spec.duration_s:g} s at {spec.rate_hz:g} Hz"]
    z = f"{100 * spec.confidence:g} %"
    lines.append(f"{z} interval width of the BFF speed: now {res.width_before_kt:.4f} kt; after the designed log "
                 f"{res.width_after_kt:.4f} kt; after the default multisine {res.width_default_kt:.4f} kt "
                 f"(flat {spec.band_hz[0]:g}-{spec.band_hz[1]:g} Hz, {res.default_amplitude_deg:.3f} deg: the same limits)"
                 f"; ratio default/designed {res.width_default_kt / res.width_after_kt:.2f}")
    for srf in res.excitation.surfaces:
        k = res.excitation.harmonics[srf]
        if k.size == 0:
            lines.append(f"  {srf}: not excited")
            continue
        f = k / res.excitation.period_s
        import math

        amp = [math.degrees(a) for a in res.excitation.amplitudes_rad[srf]]
        lines.append(f"  {srf}: {k.size} harmonic(s), {f.min():.3f}-{f.max():.3f} Hz, peak "
                     f"{s['designed']['peak_deflection_deg'][srf]:.3f} deg; largest "
                     + ", ".join(f"{fi:.3f} Hz {ai:.3f} deg" for fi, ai in sorted(zip(f, amp), key=lambda q: -q[1])[:3]))
    lines.append("predicted wing acceleration, designed: " + ", ".join(
        f"{a} peak {v:.3f} g" for a, v in s["designed"]["peak_accel_g"].items()) + "; default: " + ", ".join(
        f"{a} peak {v:.3f} g" for a, v in s["default"]["peak_accel_g"].items()))
    lines.append(f"designed in {s['design_s']:.2f} s (criterion {s['criterion']['orthogonal']:.4g}, relaxed bound "
                 f"{s['criterion']['relaxed']:.4g})")
    return "\n".join(lines)


def design_from_file(args, spec):
    """(DesignResult, vehicle) of ``args.identified`` for ``spec``."""
    import json
    from pathlib import Path

    from ffad_opt.design.plan import design_input
    from ffad_opt.errors import InputError
    from ffad_opt.flutter.uncertainty import read_identified
    from ffad_opt.vehicle import load_vehicle
    from ffad_opt.vehicle_record import read_identified_vehicle

    base = load_vehicle(args.vehicle)
    ident = read_identified(args.identified, base.name, args.covariance, accept_unconverged=args.accept_unconverged)
    id_vehicle, _ = read_identified_vehicle(args.identified, base, args.vehicle)
    doc = json.loads(Path(args.identified).read_text())
    rms = doc.get("residual_rms")
    if not isinstance(rms, dict) or not rms or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                       for v in rms.values()):
        raise InputError(f"--identified {args.identified}: no 'residual_rms' per output (written by identify --json)")
    gust = doc.get("gust") if isinstance(doc.get("gust"), dict) else {}
    sigma = gust.get("sigma_w_fps", 0.0)
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or sigma < 0:
        raise InputError(f"--identified {args.identified}: gust.sigma_w_fps {sigma!r} is not a non-negative number")
    veh = id_vehicle.with_params(dict(zip(ident.names, ident.estimates)), note=f"--identified {args.identified}")
    return design_input(spec, veh, ident, rms, float(sigma)), veh


def spec_of(args):
    from ffad_opt.commands._common import airspeed_fps, finite, parse_names
    from ffad_opt.design.plan import DesignSpec
    from ffad_opt.vehicle import load_vehicle

    finite(args.altitude_ft, "--altitude-ft")
    V = airspeed_fps(args)
    veh = load_vehicle(args.vehicle)
    surfaces = parse_names(args.surfaces, "--surfaces") if args.surfaces else tuple(
        s for s in ("delta2", "delta3", "delta4") if s in veh.surfaces) or tuple(veh.surfaces)
    return DesignSpec(airspeed_fps=V, altitude_ft=float(args.altitude_ft), surfaces=tuple(surfaces),
                      duration_s=float(args.duration_s), rate_hz=float(args.rate_hz), band_hz=parse_band(args.band_hz),
                      max_deflection_deg=float(args.max_deflection_deg), max_accel_g=args.max_accel_g,
                      accel_limit=args.accel_limit, objective=args.objective, confidence=float(args.confidence),
                      seed=int(args.seed))


def run(args) -> int:
    import json

    from ffad_opt.commands._common import outputs, print_json
    from ffad_opt.design.excitation import raptrs_config
    from ffad_opt.vehicle import load_vehicle

    spec = spec_of(args)
    writes = outputs(args, *load_vehicle(args.vehicle).files, args.identified)
    out = writes.check(args.out, "--out") if args.out else None
    rap = writes.check(args.raptrs, "--raptrs") if args.raptrs else None
    if out is not None and rap is not None and out.resolve() == rap.resolve():
        from ffad_opt.errors import InputError

        raise InputError("--out and --raptrs name the same file")
    res, _ = design_from_file(args, spec)
    with writes.writing() as w:
        if out is not None:
            w.add(out, res.excitation.to_json(), "--out")
        if rap is not None:
            w.add(rap, json.dumps(raptrs_config(res.excitation), indent=2) + "\n", "--raptrs")
    if args.json:
        print_json({"excitation": res.excitation.as_dict(), "files": {"out": str(out) if out else None,
                                                                      "raptrs": str(rap) if rap else None}})
    else:
        print(format_report(res, spec))
        if out is not None or rap is not None:
            print("Wrote " + " and ".join(str(f) for f in (out, rap) if f is not None) + ".")
    return 0
