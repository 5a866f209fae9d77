"""``ffad-opt frf``: frequency responses, coherence and power spectra of a flight record beside the
(identified) model's (``docs/frequency-response.md``)."""
from __future__ import annotations

HELP = ("frequency response of every output to every input from a flight log (multiple-input H1 or harmonic "
        "estimate, coherence, confidence band) beside the model's, and the output power spectra")


def add_arguments(p) -> None:
    p.add_argument("log", metavar="LOG", nargs="?", help="flight log (CSV, docs/flight-logs.md)")
    p.add_argument("--problem", metavar="P.toml",
                   help="instead of LOG: the flight record of an identify problem file of a vehicle of the family "
                        "(its columns, units, [conditioning]; the model at its [reference] condition and vehicle, "
                        "e.g. problems/geri/raw-source-conditioning.toml)")
    p.add_argument("--identified", metavar="ID.json",
                   help="identify --json result: its estimates are applied to --vehicle for the model response")
    p.add_argument("--inputs", metavar="SURFACES",
                   help="input channels, comma list (default: the log's surfaces that move)")
    p.add_argument("--outputs", metavar="CHANNELS",
                   help="output channels, comma list (default: every output in the log but altitude)")
    p.add_argument("--estimator", choices=("welch", "harmonic", "lpm"), default="welch",
                   help="welch: H1 = S_yu S_uu^-1 from Welch cross-spectra (default); harmonic: DFT of each "
                        "period of a periodic orthogonal multisine at its excited lines; lpm: the same lines with "
                        "the transient and the noise from local polynomials (one period is enough)")
    p.add_argument("--segment-s", type=float, default=None,
                   help="Welch segment length, s (default: a quarter of the record, 7 segments at 50 %% overlap)")
    p.add_argument("--overlap", type=float, default=0.5, help="Welch segment overlap fraction (default 0.5)")
    p.add_argument("--window", default="hann", help="Welch window: hann (default), hamming, blackman, boxcar")
    p.add_argument("--period-s", type=float, default=None,
                   help="harmonic: multisine period, s (default: the log's maneuver.detail period_s)")
    p.add_argument("--window-start-s", type=float, default=None,
                   help="harmonic: time of the first period's first sample, s (default: the log's maneuver start_s)")
    p.add_argument("--skip-periods", type=int, default=0, help="harmonic: periods dropped at the start (transient)")
    p.add_argument("--band-hz", metavar="LO:HI", default=None,
                   help="frequency range reported (default: the log's multisine band, else 0 to Nyquist)")
    p.add_argument("--confidence", type=float, default=0.95, help="confidence of the FRF band (default 0.95)")
    p.add_argument("--hold", choices=("foh", "zoh", "none"), default="foh",
                   help="input hold between samples for the model's sampled response: foh = linear interpolation "
                        "(what simulate flies and identify assumes; default), zoh, none (continuous model)")
    p.add_argument("--altitude-ft", type=float, default=None, help="condition of the model (default: the log's first 0.2 s)")
    p.add_argument("--airspeed-fps", type=float, default=None, help="condition of the model (default: the log's first 0.2 s)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot-dir", metavar="DIR", help="write frf_OUTPUT_INPUT.png and psd_OUTPUT.png to DIR")
    p.add_argument("--force", action="store_true", help="overwrite existing plot files")


def _range(text: str, option: str) -> tuple[float, float]:
    from ffad_opt.commands._common import finite
    from ffad_opt.errors import InputError

    try:
        lo, hi = (float(t) for t in text.split(":"))
    except ValueError:
        raise InputError(f"{option} {text!r} is not LO:HI (Hz)") from None
    finite(lo, option), finite(hi, option)
    if not 0 <= lo < hi:
        raise InputError(f"{option} {text!r}: needs 0 <= LO < HI")
    return lo, hi


def run(args) -> int:
    import json
    from pathlib import Path

    from ffad_opt.commands._common import finite, load, outputs, parse_names, print_json
    from ffad_opt.errors import InputError
    from ffad_opt.flightlog import read_log
    from ffad_opt.frf_report import FRFRequest, frf_report, report_text

    for opt in ("segment_s", "overlap", "period_s", "window_start_s", "confidence", "altitude_ft", "airspeed_fps"):
        if getattr(args, opt) is not None:
            finite(getattr(args, opt), "--" + opt.replace("_", "-"))
    if not 0.5 <= args.confidence < 1:
        raise InputError(f"--confidence={args.confidence:g} must be in [0.5, 1)")
    if args.skip_periods < 0:
        raise InputError(f"--skip-periods={args.skip_periods} must be non-negative")
    if args.estimator == "welch" and (args.period_s is not None or args.window_start_s is not None or args.skip_periods):
        raise InputError("--period-s, --window-start-s and --skip-periods apply to --estimator harmonic or lpm")
    if args.estimator != "welch" and args.segment_s is not None:
        raise InputError("--segment-s applies to --estimator welch")
    if (args.log is None) == (args.problem is None):
        raise InputError("give a flight log LOG or --problem P.toml (one of them)")
    spec_vehicle = None
    if args.problem:
        from ffad_opt.identify.problem_files.problem import load_problem

        spec = load_problem(args.problem)
        spec_vehicle = dict(spec.reference).get("vehicle")
        if args.vehicle == "ffad" and spec_vehicle is not None:
            args.vehicle = str(spec_vehicle)    # the problem's vehicle unless another is given
    vehicle = load(args)
    reads = (args.log,) if args.log else (args.problem, str(spec.data_path()))
    files = outputs(args, *vehicle.files, *reads, args.identified)
    summary = None
    if args.identified:
        from ffad_opt.vehicle_record import read_identified_vehicle

        from ffad_opt.frf_report import identified_estimates

        vehicle, summary = read_identified_vehicle(args.identified, vehicle, args.vehicle)
        doc = json.loads(Path(args.identified).read_text())
        vehicle, timing_values, applied = identified_estimates(doc, vehicle, f"--identified {args.identified}")
        summary = {**summary, "estimates_applied": applied}
    else:
        timing_values = None
    req = FRFRequest(
        inputs=parse_names(args.inputs, "--inputs"), outputs=parse_names(args.outputs, "--outputs"),
        estimator=args.estimator, segment_s=args.segment_s, overlap=args.overlap, window=args.window,
        period_s=args.period_s, window_start_s=args.window_start_s, skip_periods=args.skip_periods,
        band_hz=_range(args.band_hz, "--band-hz") if args.band_hz else None, confidence=args.confidence,
        hold=args.hold, altitude_ft=args.altitude_ft, airspeed_fps=args.airspeed_fps)
    plot_files = []
    if args.plot_dir:
        pdir = Path(args.plot_dir)
        if pdir.exists() and not pdir.is_dir():
            raise InputError(f"--plot-dir {args.plot_dir!r}: cannot create the directory (a file of that name exists)")
    if args.log:
        rep = frf_report(read_log(args.log), vehicle, req, timing_values=timing_values)
    else:
        from ffad_opt.frf_report import record_of_problem, record_report

        rec, _ = record_of_problem(args.problem, req)
        rep = record_report(rec, vehicle, req, timing_values=timing_values)
    rep["json"]["identified"] = summary
    if args.plot_dir:
        for o in rep["outputs"]:
            for i in rep["inputs"]:
                plot_files.append(("frf", o, i, files.check(pdir / f"frf_{o}_{i}.png", "--plot-dir", make_dirs=True)))
            plot_files.append(("psd", o, None, files.check(pdir / f"psd_{o}.png", "--plot-dir", make_dirs=True)))
    if plot_files:
        from ffad_opt import frf_plots

        with files.writing() as w:
            for kind, o, i, path in plot_files:
                fn = (lambda tmp, o=o, i=i: frf_plots.frf_figure(rep, o, i, tmp)) if kind == "frf" else \
                    (lambda tmp, o=o: frf_plots.psd_figure(rep, o, tmp))
                w.add(path, fn, "--plot-dir", make_dirs=True)
    if args.json:
        print_json(rep["json"])
    else:
        if summary is not None:
            from ffad_opt.vehicle_record import record_summary_line

            print(record_summary_line(summary))
            print("estimates applied to the model: " + (", ".join(f"{k} = {v:.6g}" for k, v in
                                                                 summary["estimates_applied"].items()) or "none"))
        print(report_text(rep))
        if plot_files:
            print(f"wrote {len(plot_files)} plots to {args.plot_dir}/")
    return 0
