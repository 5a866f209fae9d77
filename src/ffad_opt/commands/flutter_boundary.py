"""``ffad-opt flutter-boundary``: flutter speeds and frequencies versus altitude (root problem)."""
from __future__ import annotations

HELP = "flutter boundary: airspeeds where aeroelastic branches go unstable, and their frequencies, vs altitude"

CSV_COLUMNS = ("altitude_ft", "branch", "genesis_mode", "speed_fps", "speed_ktas", "speed_keas",
               "frequency_radps", "frequency_hz", "direction", "newton_iterations", "trim_alpha_deg",
               "trim_elevator_deg", "beyond_static_divergence", "trim_limits_exceeded")
PLOT_STEMS = ("flutter-vgf", "flutter-root-locus", "flutter-boundary")


def add_arguments(parser) -> None:
    alt = parser.add_mutually_exclusive_group()
    alt.add_argument("--altitudes-ft", metavar="LIST",
                     help="comma-separated altitudes in ft, e.g. 0,1000,3000 (default: 3000)")
    alt.add_argument("--altitude-range-ft", metavar="START:STOP:STEP",
                     help="altitude range in ft, inclusive, e.g. 0:10000:500")
    parser.add_argument("--speed-range-kt", metavar="LOW:HIGH", default=None,
                        help="true airspeed range searched, knots (default: 30:120)")
    parser.add_argument("--residualize", metavar="MODES", default=None,
                        help="elastic modes to residualize, e.g. 2,3 (static-elastic effect kept)")
    parser.add_argument("--truncate", metavar="MODES", default=None,
                        help="elastic modes to truncate, e.g. 2,3 (dynamics and static effect deleted)")
    parser.add_argument("--sweep-points", type=int, default=10, metavar="N",
                        help="speeds of the coarse bracketing sweep (default: 10; more are added where "
                             "branch tracking is ambiguous)")
    parser.add_argument("--resweep", choices=("auto", "always"), default="auto",
                        help="auto: sweep the first altitude and continue the crossings in altitude, "
                             "re-sweeping only where a check fails (default); always: sweep every altitude")
    parser.add_argument("--include-phugoid", action="store_true",
                        help="also report phugoid crossings (rigid-body, not flutter; left out by default)")
    parser.add_argument("--compare", metavar="VEHICLE", default=None,
                        help="also solve for another vehicle (e.g. ffad-as-printed) and report it beside")
    parser.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    parser.add_argument("--csv", metavar="FILE", default=None,
                        help="write the flutter points, the restabilizations and the branches unstable at the "
                             "lower range limit (column direction) as CSV")
    parser.add_argument("--plot", metavar="DIR", default=None,
                        help="write V-g-f, root-locus and boundary plots (PNG and SVG) into DIR")
    parser.add_argument("--plot-altitude-ft", type=float, default=None, metavar="FT",
                        help="with --plot: altitude of the V-g-f plot and root locus (default: 3000 if computed, "
                             "else the lowest altitude)")
    parser.add_argument("--force", action="store_true", help="overwrite existing --csv / --plot files")
    ident = parser.add_argument_group("identified parameters (docs/flutter-prediction.md)")
    ident.add_argument("--identified", metavar="ID.json", default=None,
                       help="identify --json result: solve with its estimates and give every point an interval "
                            "from their covariance (exact sensitivities, delta method)")
    ident.add_argument("--covariance", choices=("corrected", "cramer-rao"), default="corrected",
                       help="which covariance of the ID file (default: corrected)")
    ident.add_argument("--confidence", type=float, default=0.95, metavar="P",
                       help="confidence level of the intervals (default: 0.95)")
    ident.add_argument("--accept-unconverged", action="store_true",
                       help="predict from an identification that did not converge (refused otherwise; the output "
                            "then carries a warning)")
    ident.add_argument("--monte-carlo", type=int, default=None, metavar="N",
                       help="also re-solve the boundary at N parameter draws and report sample quantiles "
                            "(N >= 10 / (1 - confidence): 200 at 95 %%)")
    ident.add_argument("--no-consider", action="store_true",
                       help="intervals from the estimates' covariance only (default: they also include the vehicle "
                            "parameters with a prior that were not estimated; docs/flutter-prediction.md)")
    ident.add_argument("--consider-mode", choices=("auto", "update", "fixed"), default=None,
                       help="with the ID file's prior_update (identify --consider): predict from the joint estimate "
                            "with the considered parameters updated by the data (update) or hold them fixed with "
                            "Schmidt's consider covariance (fixed); auto (default): update, fixed when a delay is free")
    ident.add_argument("--accept-long-run", action="store_true",
                       help="run a Monte Carlo estimated above 1 h or 2 GB (refused otherwise)")
    ident.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo draws (default: 0)")
    ident.add_argument("--workers", type=int, default=None, metavar="N",
                       help="Monte Carlo on a local Dask cluster of N worker processes (default: the CPUs; "
                            "0: in this process)")
    ident.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="Monte Carlo on an existing Dask cluster, e.g. tcp://host:8786")


class _Progress:
    """``\\r`` progress bar on stderr (only when stderr is a terminal)."""

    def __init__(self, stream, label: str):
        self.stream, self.label, self.shown = stream, label, False

    def __call__(self, k: int, n: int) -> None:
        width = 30
        fill = int(round(width * k / n))
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {k}/{n} altitudes")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\r" + " " * 72 + "\r")
            self.stream.flush()


def _solve(vehicle_name, alts, speed, residualize, truncate, args, progress, ident=None, vehicle=None):
    from ffad_opt.eom import build_model
    from ffad_opt.errors import FfadError, InputError
    from ffad_opt.flutter import FlutterSolver
    from ffad_opt.vehicle import load_vehicle

    vehicle = vehicle if vehicle is not None else load_vehicle(vehicle_name)
    if ident is not None:
        vehicle = vehicle.with_params(dict(zip(ident.names, map(float, ident.estimates))),
                                      note=f"--identified {ident.path}: estimate")
    try:
        solver = FlutterSolver(build_model(vehicle), residualize, truncate, include_phugoid=args.include_phugoid)
        result = solver.boundary(alts, speed, sweep_points=args.sweep_points, resweep=args.resweep, progress=progress)
    except FfadError as exc:
        if ident is None:
            raise
        est = ", ".join(f"{n} = {v:.6g}" for n, v in zip(ident.names, ident.estimates))
        raise InputError(f"--identified {ident.path}: the vehicle with its estimates ({est}) cannot be solved: "
                         f"{exc}") from None
    return solver, result


def format_table(result) -> str:
    lines = [f"Flutter boundary: {result.vehicle}, {result.model}, "
             f"{result.speed_range_kt[0]:g}-{result.speed_range_kt[1]:g} KTAS, level trim at every speed"]
    if result.points:
        head = (f"{'altitude_ft':>11}  {'branch':<13} {'genesis':<12} {'KTAS':>9} {'KEAS':>9} {'ft/s':>9} "
                f"{'rad/s':>8} {'Hz':>7}")
        lines.append(head)
        for p in result.points:
            lines.append(f"{p.altitude_ft:>11g}  {p.branch:<13} {p.genesis_mode:<12} {p.speed_ktas:>9.3f} "
                         f"{p.speed_keas:>9.3f} {p.speed_fps:>9.3f} {p.frequency_radps:>8.3f} {p.frequency_hz:>7.3f}"
                         + _marks(p))
    if result.range_limits:
        lo = result.speed_range_kt[0]
        lines.append(f"unstable at the lower range limit {lo:g} KTAS (flutter onset at or below it, outside the range; "
                     "speed, frequency at the limit):")
        for r in result.range_limits:
            lines.append(f"{r.altitude_ft:>11g}  {r.branch:<13} {r.genesis_mode:<12} {r.speed_ktas:>9.3f} "
                         f"{r.speed_keas:>9.3f} {r.speed_fps:>9.3f} {r.frequency_radps:>8.3f} {r.frequency_hz:>7.3f}  "
                         f"{r.kind}" + _marks(r))
    missing = [h for h in result.altitudes_ft
               if not any(p.altitude_ft == h for p in result.points + result.range_limits)]
    if not result.points:
        lines.append(result.message())
    elif missing:
        lo, hi = result.speed_range_kt
        lines.append(f"no flutter between {lo:g} and {hi:g} KTAS at {', '.join(f'{h:g}' for h in missing)} ft")
    if result.restabilizations:
        lines.append("crossings back into stability (not flutter onsets):")
        for p in result.restabilizations:
            lines.append(f"{p.altitude_ft:>11g}  {p.branch:<13} {p.genesis_mode:<12} {p.speed_ktas:>9.3f} "
                         f"{p.speed_keas:>9.3f} {p.speed_fps:>9.3f} {p.frequency_radps:>8.3f} {p.frequency_hz:>7.3f}"
                         + _marks(p))
    divs = [d for d in result.divergence if d["speed_ktas"] <= result.speed_range_kt[1]]
    if divs:
        lines.append("static aeroelastic divergence (level trim statically unstable above; 'trim' refuses it; "
                     f"dynamic pressure {divs[0]['dynamic_pressure_psf']:.3f} psf):")
        for d in divs:
            lines.append(f"{d['altitude_ft']:>11g}  {'divergence':<26} {d['speed_ktas']:>9.3f} {d['speed_keas']:>9.3f} "
                         f"{d['speed_fps']:>9.3f}")
    if any(p.beyond_static_divergence or p.trim_limits_exceeded for p in result.points + result.restabilizations
           + result.range_limits):
        lines.append("  [D] beyond static divergence, [T] trim limits exceeded: outside the model's valid range")
    for s in result.singularities:
        lines.append(f"note: at {s['altitude_ft']:g} ft, {s['speed_ktas']:.3f} KTAS ({s['speed_keas']:.3f} KEAS) the "
                     f"residualized modes {','.join(map(str, s['modes']))} diverge statically (their stiffness "
                     "matrix is singular, a pole passes through infinity): the reduced model is not valid there")
    for w in result.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def _marks(p) -> str:
    return ("  [D]" if p.beyond_static_divergence else "") + ("  [T]" if p.trim_limits_exceeded else "")


def csv_text(result) -> str:
    """The flutter points, restabilizations and branches unstable at the lower range limit (column
    ``direction``: destabilizing, restabilizing, or the ``kind`` of the range-limit record, whose
    speed is the lower limit), by altitude and speed."""
    import csv
    import io

    fh = io.StringIO()
    w = csv.writer(fh, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    rows = result.points + result.restabilizations + result.range_limits
    for p in sorted(rows, key=lambda p: (p.altitude_ft, p.speed_fps)):
        d = p.as_dict()
        d["trim_limits_exceeded"] = "; ".join(d["trim_limits_exceeded"])
        w.writerow([repr(d[c]) if isinstance(d.get(c), float) else d.get(c, "") for c in CSV_COLUMNS])
    return fh.getvalue()


def run(args) -> int:
    import json
    import sys
    from pathlib import Path

    from ffad_opt.errors import InputError
    from ffad_opt.flutter import parse_altitudes, parse_modes, parse_speed_range

    alts = parse_altitudes(args.altitudes_ft, args.altitude_range_ft)
    speed = parse_speed_range(args.speed_range_kt)
    from ffad_opt.vehicle import load_vehicle

    n_modes = load_vehicle(args.vehicle).n_modes
    residualize = parse_modes(args.residualize, "--residualize", n_modes)
    truncate = parse_modes(args.truncate, "--truncate", n_modes)
    both = set(residualize) & set(truncate)
    if both:
        raise InputError(f"mode(s) {','.join(map(str, sorted(both)))} cannot be both residualized and truncated")
    if args.sweep_points < 2 or args.sweep_points > 1000:
        raise InputError(f"--sweep-points {args.sweep_points}: must be between 2 and 1000")
    if args.plot_altitude_ft is not None and not args.plot:
        raise InputError("--plot-altitude-ft applies to the plots only; add --plot DIR")
    if args.plot_altitude_ft is not None and args.plot_altitude_ft not in alts:
        raise InputError(f"--plot-altitude-ft {args.plot_altitude_ft:g} is not one of the computed altitudes "
                         f"({', '.join(f'{h:g}' for h in alts)})")
    from ffad_opt.commands._common import outputs
    from ffad_opt.vehicle import load_vehicle

    reads = list(load_vehicle(args.vehicle).files) + (list(load_vehicle(args.compare).files) if args.compare else [])
    writes = outputs(args, *reads, args.identified)
    csv_path = writes.check(args.csv, "--csv") if args.csv else None
    plot_dir = Path(args.plot) if args.plot else None
    if plot_dir is not None and plot_dir.exists() and not plot_dir.is_dir():
        raise InputError(f"--plot {plot_dir}: exists and is not a directory")
    if plot_dir is not None:
        for stem in PLOT_STEMS:
            for ext in ("png", "svg"):
                writes.check(plot_dir / f"{stem}.{ext}", "--plot", make_dirs=True)

    ident = id_vehicle = id_check = update = ident0 = None
    mode = "fixed"
    if args.identified is not None:
        from ffad_opt.flutter.uncertainty import read_identified
        from ffad_opt.vehicle import load_vehicle
        from ffad_opt.vehicle_record import read_identified_vehicle

        base = load_vehicle(args.vehicle)
        ident = read_identified(args.identified, base.name, args.covariance,
                                accept_unconverged=args.accept_unconverged)
        # the vehicle identified: --vehicle checked against the ID file's record, its overrides applied
        id_vehicle, id_check = read_identified_vehicle(args.identified, base, args.vehicle)
        from ffad_opt.envelope import resolve_consider_mode

        mode = resolve_consider_mode(args.consider_mode or "auto", ident.method, ident.names)
        if not args.no_consider and mode == "update":
            from ffad_opt.flutter.uncertainty import updated_identified

            ident0 = ident
            ident, update = updated_identified(ident, id_vehicle)
    elif args.monte_carlo is not None or args.workers is not None or args.scheduler is not None:
        raise InputError("--monte-carlo / --workers / --scheduler need --identified ID.json")
    elif args.accept_unconverged or args.accept_long_run or args.no_consider or args.consider_mode is not None:
        raise InputError("--accept-unconverged / --accept-long-run / --no-consider / --consider-mode apply to "
                         "--identified ID.json only")
    if args.identified is not None and args.monte_carlo is not None:
        from ffad_opt.flutter.uncertainty import check_draws

        check_draws(args.monte_carlo, args.confidence)   # before the boundary is solved
    elif args.accept_long_run:
        raise InputError("--accept-long-run applies to --monte-carlo N only")

    show = (not args.json) and len(alts) > 1 and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    bar = _Progress(sys.stderr, "flutter-boundary") if show else None
    try:
        solver, result = _solve(args.vehicle, alts, speed, residualize, truncate, args, bar, ident, id_vehicle)
        other = None
        if args.compare:
            if bar is not None:
                bar.label = f"flutter-boundary ({args.compare})"
            other = _solve(args.compare, alts, speed, residualize, truncate, args, bar)[1]
    finally:
        if bar is not None:
            bar.close()
    uncertain = None
    if ident is not None:
        from ffad_opt.distributed import StderrProgress
        from ffad_opt.flutter.uncertainty import identified_intervals

        mc_bar = StderrProgress("flutter-boundary --monte-carlo") if args.monte_carlo and sys.stderr.isatty() else None

        def notify(line):
            print(f"ffad-opt flutter-boundary: {line}", file=sys.stderr, flush=True)

        try:
            units = dict(solver.fm.model.vehicle.units)
            uncertain = identified_intervals(solver, result, ident, args.confidence, args.monte_carlo, args.seed,
                                             args.workers, args.scheduler, mc_bar, units=units,
                                             accept_long_run=args.accept_long_run, notify=notify)
            if update is not None:
                from ffad_opt.flutter.uncertainty import apply_update, uncertain_boundary

                # the estimates alone (the considered parameters at the vehicle values): the estimated part
                s0, r0 = _solve(args.vehicle, alts, speed, residualize, truncate, args, None, ident0, id_vehicle)
                apply_update(uncertain, update, uncertain_boundary(s0, r0, ident0, args.confidence), id_vehicle)
            elif not args.no_consider:
                from ffad_opt.flutter.uncertainty import apply_consider

                apply_consider(uncertain, solver, id_vehicle)
                if mode == "update" and uncertain.consider:
                    uncertain.consider["note_mode"] = ("the ID file has no prior_update (identify --consider writes "
                                                       "it): the considered parameters are held fixed (Schmidt)")
        finally:
            if mc_bar is not None:
                mc_bar.close()

    files = []
    with writes.writing() as w:   # all files staged, then moved into place together
        if csv_path is not None:
            w.add(csv_path, csv_text(result), "--csv")
        if plot_dir is not None:
            from ffad_opt.flutter.plots import write_plots

            href = args.plot_altitude_ft if args.plot_altitude_ft is not None else (3000.0 if 3000.0 in alts else alts[0])
            files = write_plots(solver, result, plot_dir, altitude_ft=href,
                                intervals=uncertain.intervals if uncertain is not None else None, writer=w,
                                warning=uncertain.adequacy_line() if uncertain is not None else None)

    if args.json:
        out = uncertain.as_dict() if uncertain is not None else result.as_dict()
        if id_check is not None:
            out["identified"]["vehicle_record"] = id_check
        if other is not None:
            out["compare"] = other.as_dict()
        if csv_path is not None:
            out["csv"] = str(csv_path)
        if files:
            out["plots"] = [str(f) for f in files]
        print(json.dumps(out, indent=2))
    else:
        print(format_table(result))
        if uncertain is not None:
            from ffad_opt.flutter.uncertainty import format_intervals
            from ffad_opt.vehicle_record import record_summary_line

            print(format_intervals(uncertain))
            print(record_summary_line(id_check))
        if other is not None:
            print()
            print(format_table(other))
        if csv_path is not None:
            extra = (f", {len(result.range_limits)} unstable at the lower range limit" if result.range_limits else "")
            print(f"wrote {csv_path} ({len(result.points)} flutter points, {len(result.restabilizations)} "
                  f"restabilizations{extra})")
        if files:
            print(f"wrote {len(files)} plot files to {plot_dir}: {', '.join(f.name for f in files)}")
    if id_check is not None and not id_check["verified"]:   # (after the run: an error stays one line)
        print(f"ffad-opt flutter-boundary: warning: {id_check['warning']}", file=sys.stderr)
    return 0
