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
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--plot", metavar="DIR", default=None,
                   help="write the prediction-against-number-of-logs plot (PNG and SVG) into DIR")
    p.add_argument("--force", action="store_true", help="overwrite existing --plot files")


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
    bar = StderrProgress("envelope", unit="identifications") if sys.stderr.isatty() and not args.json else None
    try:
        env = envelope(args.logs, vehicle, free, altitude_ft=args.altitude_ft, confidence=args.confidence,
                       covariance=args.covariance, speed_range_kt=speed,
                       identify_options={"max_iter": args.max_iter, "method": args.method}, progress=bar,
                       accept_unconverged=args.accept_unconverged, auto_structure=args.auto_structure,
                       modal_estimates=args.modal_estimates, classical_from=args.classical_from)
    finally:
        if bar is not None:
            bar.close()
    files = []
    if plot_dir is not None:
        with writes.writing() as w:   # staged, then moved into place: no partial files on failure
            files = plot_envelope(env, plot_dir, writer=w)
    if args.json:
        from ffad_opt.vehicle import load_vehicle
        from ffad_opt.vehicle_record import vehicle_record

        d = env.as_dict()
        d["vehicle_record"] = vehicle_record(load_vehicle(args.vehicle), args.vehicle)   # identified and predicted on
        if files:
            d["plots"] = [str(f) for f in files]
        print_json(d)
    else:
        print(format_envelope(env))
        if files:
            print(f"wrote {len(files)} plot files to {plot_dir}: {', '.join(f.name for f in files)}")
    return 0
