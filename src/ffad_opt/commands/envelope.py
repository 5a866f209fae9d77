"""``ffad-opt envelope``: the campaign view — flutter predictions from the first k logs, for each k."""
from __future__ import annotations

HELP = ("campaign view: predicted BFF/BT speed and frequency with intervals after each of the first k logs, "
        "beside the classical damping and flutter-margin extrapolations")


def add_arguments(p) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="FFAD CSV flight logs, in flight order")
    p.add_argument("--free", required=True, metavar="NAMES",
                   help="comma-separated vehicle parameters to estimate jointly, e.g. C_Q1_alpha,zeta1,omega1")
    p.add_argument("--altitude-ft", type=float, default=None,
                   help="altitude of the predictions, ft (default: the logs' altitude)")
    p.add_argument("--confidence", type=float, default=0.95, metavar="P",
                   help="confidence level of the intervals (default: 0.95)")
    p.add_argument("--covariance", choices=("corrected", "cramer-rao"), default="corrected",
                   help="covariance of the estimates used for the intervals (default: corrected)")
    p.add_argument("--speed-range-kt", metavar="LOW:HIGH", default=None,
                   help="true airspeed range searched for flutter, knots (default: 30:120)")
    p.add_argument("--max-iter", type=int, default=50, help="identification iterations (default 50)")
    p.add_argument("--accept-unconverged", action="store_true",
                   help="predict from identifications that did not converge in --max-iter (refused otherwise; "
                        "each is then noted as a warning)")
    p.add_argument("--method", choices=("auto", "oem", "fem"), default="auto",
                   help="identification method: output error, filter error (process noise: the gust as a "
                        "state), or auto (default: fem when the logs' sidecars record turbulence, else oem)")
    p.add_argument("--auto-structure", action="store_true",
                   help="when a step's identification is inadequate, try the timing elements (servo_tau_s, "
                        "input_delay_s on logs of commands; output_delay_<group>_s, sensor_filter_<group>_hz) "
                        "and keep those the likelihood-ratio test supports (level 0.01 per round)")
    p.add_argument("--modal-estimates", action="store_true",
                   help="also estimate frequency and damping of the flutter-relevant modes straight from each "
                        "record (subspace identification, jackknife intervals) and print them beside the model's")
    p.add_argument("--classical-from", choices=("model", "record"), default="model",
                   help="roots the classical damping / flutter-margin extrapolations use: each log's identified "
                        "model (default) or the record's model-free estimates (implies --modal-estimates)")
    p.add_argument("--no-consider", action="store_true",
                   help="intervals from the estimates' covariance only (default: they also include the vehicle "
                        "parameters with a prior in the vehicle file that are not free)")
    p.add_argument("--consider-mode", choices=("auto", "update", "fixed"), default="auto",
                   help="how the parameters with a prior enter: estimated with the free ones, the prior as a "
                        "pseudo-measurement (update), or held at the vehicle values with Schmidt's consider "
                        "covariance (fixed); auto (default): update, fixed when a delay is free; "
                        "docs/flutter-prediction.md")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--plot", metavar="DIR", default=None,
                   help="write the prediction-against-number-of-logs plot (PNG and SVG) into DIR")
    p.add_argument("--force", action="store_true", help="overwrite existing --plot and --design-out files")
    d = p.add_argument_group("the next test point (docs/input-design.md)")
    d.add_argument("--design-next", action="store_true",
                   help="design the next test point's excitation from the joint identification of all the logs")
    d.add_argument("--next-airspeed-kt", type=float, default=None,
                   help="its airspeed, KTAS (default: the last log's plus the last step between logs, 3 kt for one log)")
    d.add_argument("--next-duration-s", type=float, default=None, help="its record length, s (default: the last log's)")
    d.add_argument("--surfaces", default=None, metavar="S1,S2,...", help="surfaces to excite (default delta2,delta3,delta4)")
    d.add_argument("--band-hz", default="0.1:8", metavar="F0:F1", help="harmonics allowed, Hz (default 0.1:8)")
    d.add_argument("--max-deflection-deg", type=float, default=1.5, help="peak deflection per surface, deg (default 1.5)")
    d.add_argument("--max-accel-g", type=float, default=None, help="peak wing acceleration, g (default: none)")
    d.add_argument("--objective", default="flutter-speed", metavar="flutter-speed|d-optimal|a-optimal")
    d.add_argument("--design-out", default=None, metavar="EXC.json", help="write the designed excitation")


def run(args) -> int:
    import sys
    from pathlib import Path

    from ffad_opt.commands._common import load, outputs, parse_names, print_json
    from ffad_opt.distributed import StderrProgress
    from ffad_opt.envelope import envelope
    from ffad_opt.envelope_report import PLOT_STEM, format_envelope, plot_envelope
    from ffad_opt.errors import InputError
    from ffad_opt.flutter import parse_speed_range
    from ffad_opt.output_files import same_data

    free = parse_names(args.free, "--free")
    design_opts = [o for o in ("next_airspeed_kt", "next_duration_s", "surfaces", "max_accel_g", "design_out")
                   if getattr(args, o) is not None]
    if args.design_next and args.auto_structure:
        raise InputError("--design-next cannot be combined with --auto-structure (the design's model has no timing "
                         "elements)")
    if design_opts and not args.design_next:
        raise InputError(f"--{design_opts[0].replace('_', '-')} applies to --design-next only")
    if args.max_iter < 1:
        raise InputError(f"--max-iter {args.max_iter}: must be at least 1")
    speed = parse_speed_range(args.speed_range_kt)
    plot_dir = Path(args.plot) if args.plot else None
    if plot_dir is not None and plot_dir.exists() and not plot_dir.is_dir():
        raise InputError(f"--plot {plot_dir}: exists and is not a directory")
    for i, lg in enumerate(args.logs):
        p = Path(lg)
        if p.is_dir():
            raise InputError(f"{lg}: is a directory, not a flight log")
        if not p.is_file():
            raise InputError(f"{lg}: no such flight log")
        first = next((a for a in args.logs[:i] if same_data(a, lg)), None)
        if first is not None:   # the same file (any spelling, symlink, hard link) or a copy
            raise InputError(f"{lg}: the same flight log as {first} (given twice, it would count "
                             "its data twice and make the intervals too narrow)")
    vehicle = load(args)
    sidecars = [Path(lg).with_suffix(".json") for lg in args.logs]   # read for the truth and turbulence
    writes = outputs(args, *vehicle.files, *args.logs, *sidecars)
    if plot_dir is not None:
        for ext in ("png", "svg"):
            writes.check(plot_dir / f"{PLOT_STEM}.{ext}", "--plot", make_dirs=True)
    design_out = writes.check(args.design_out, "--design-out") if args.design_out else None
    spec_next = _next_spec(args, vehicle) if args.design_next else None
    bar = StderrProgress("envelope", unit="identifications") if sys.stderr.isatty() and not args.json else None
    try:
        env = envelope(args.logs, vehicle, free, altitude_ft=args.altitude_ft, confidence=args.confidence,
                       covariance=args.covariance, speed_range_kt=speed,
                       identify_options={"max_iter": args.max_iter, "method": args.method}, progress=bar,
                       accept_unconverged=args.accept_unconverged, consider=not args.no_consider, consider_mode=args.consider_mode,
                       auto_structure=args.auto_structure, modal_estimates=args.modal_estimates,
                       classical_from=args.classical_from)
    finally:
        if bar is not None:
            bar.close()
    nxt = None
    if spec_next is not None:
        from dataclasses import replace

        spec_next = replace(spec_next, altitude_ft=env.altitude_ft)
        nxt = _design_next(env, vehicle, spec_next, args)
    files = []
    if plot_dir is not None or design_out is not None:
        with writes.writing() as w:   # staged, then moved into place: no partial files on failure
            if plot_dir is not None:
                files = plot_envelope(env, plot_dir, writer=w)
            if design_out is not None:
                w.add(design_out, nxt.excitation.to_json(), "--design-out")
    if args.json:
        from ffad_opt.vehicle import load_vehicle
        from ffad_opt.vehicle_record import vehicle_record

        d = env.as_dict()
        d["vehicle_record"] = vehicle_record(load_vehicle(args.vehicle), args.vehicle)   # identified and predicted on
        if files:
            d["plots"] = [str(f) for f in files]
        if nxt is not None:
            d["design_next"] = {**nxt.excitation.as_dict(), "file": str(design_out) if design_out else None}
        print_json(d)
    else:
        print(format_envelope(env))
        if nxt is not None:
            from ffad_opt.commands.design_input import format_report

            print()
            print(format_report(nxt, spec_next))
            if design_out is not None:
                print(f"Wrote {design_out}.")
        if files:
            print(f"wrote {len(files)} plot files to {plot_dir}: {', '.join(f.name for f in files)}")
    return 0


def _next_spec(args, vehicle):
    """The :class:`~ffad_opt.design.plan.DesignSpec` of the next test point (before the logs are identified,
    so that a bad option is refused at once); the altitude is filled in from the envelope."""
    from ffad_opt.commands._common import finite, parse_names
    from ffad_opt.commands.design_input import parse_band
    from ffad_opt.design.plan import DesignSpec
    from ffad_opt.flightlog import read_log
    from ffad_opt.units import FPS_TO_KT, KT_TO_FPS
    import numpy as np

    logs = [read_log(p) for p in args.logs]
    speeds = [float(np.mean(lg.channels["airspeed"])) * FPS_TO_KT for lg in logs]
    t = logs[-1].time_s
    rate = 1.0 / float(t[1] - t[0])
    dur = float(t[-1] - t[0]) if args.next_duration_s is None else finite(args.next_duration_s, "--next-duration-s")
    if args.next_airspeed_kt is not None:
        v_kt = finite(args.next_airspeed_kt, "--next-airspeed-kt")
    else:
        v_kt = speeds[-1] + (speeds[-1] - speeds[-2] if len(speeds) > 1 else 3.0)
    surfaces = parse_names(args.surfaces, "--surfaces") if args.surfaces else tuple(
        s for s in ("delta2", "delta3", "delta4") if s in vehicle.surfaces) or tuple(vehicle.surfaces)
    return DesignSpec(airspeed_fps=v_kt * KT_TO_FPS, altitude_ft=float("nan"), surfaces=tuple(surfaces),
                      duration_s=round(dur * rate) / rate, rate_hz=round(rate, 9), band_hz=parse_band(args.band_hz),
                      max_deflection_deg=float(args.max_deflection_deg), max_accel_g=args.max_accel_g,
                      objective=args.objective, confidence=float(args.confidence))


def _design_next(env, vehicle, spec, args):
    from ffad_opt.design.plan import design_input
    from ffad_opt.flutter.uncertainty import identified_from_result
    from ffad_opt.identify.models.aeroelastic.noise import GUST_NOISE

    r = env.final.result
    ident = identified_from_result(r, vehicle.name, args.covariance)
    veh = vehicle.with_params(dict(zip(ident.names, ident.estimates)), note="identified (all logs)")
    sigma = r.params[GUST_NOISE].value if GUST_NOISE in r.params else 0.0
    return design_input(spec, veh, ident, dict(r.rms), float(sigma))
