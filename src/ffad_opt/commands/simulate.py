"""``ffad-opt simulate``: nonlinear simulation of a flight-test manoeuvre from trim -> CSV flight log."""
from __future__ import annotations

HELP = ("simulate a flight-test manoeuvre (doublet, 3211, multisine, chirp) from trim with the nonlinear "
        "model and write a CSV flight log")


def add_arguments(p) -> None:
    p.add_argument("--altitude-ft", type=float, required=True, help="altitude, ft")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--airspeed-fps", type=float, help="true airspeed, ft/s")
    g.add_argument("--airspeed-kt", type=float, help="true airspeed, knots")
    p.add_argument("--maneuver", default=None, metavar="NAME", help="doublet, 3211, multisine or chirp")
    p.add_argument("--excitation", default=None, metavar="EXC.json",
                   help="fly a designed excitation (ffad-opt design-input --out) instead of --maneuver; its "
                        "surfaces, amplitudes, record length and rate are the file's")
    p.add_argument("--surface", default=None, metavar="SURFACE[,SURFACE...]",
                   help="surface(s) to excite: delta1..delta4 (default: the vehicle's elevator, delta3); "
                        "a comma list for multisine (orthogonal signals)")
    p.add_argument("--amplitude-deg", type=float, default=None, help="peak perturbation of each surface, deg")
    p.add_argument("--duration-s", type=float, default=None, help="record length, s (default 20; an --excitation's)")
    p.add_argument("--rate-hz", type=float, default=None, help="log sample rate, Hz (default 50; an --excitation's)")
    p.add_argument("--start-s", type=float, default=1.0, help="quiet lead-in before the manoeuvre, s (default 1)")
    p.add_argument("--pulse-s", type=float, default=None,
                   help="doublet pulse width (default 0.2 s) or 3-2-1-1 unit time (default 0.16 s)")
    p.add_argument("--f0-hz", type=float, default=None, help="chirp start / multisine band low frequency (default 0.1)")
    p.add_argument("--f1-hz", type=float, default=None, help="chirp end / multisine band high frequency (default 8)")
    p.add_argument("--sweep", default="linear", metavar="linear|log", help="chirp frequency sweep (default linear)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a vehicle parameter (repeatable)")
    p.add_argument("--noise", action="store_true",
                   help="add white Gaussian sensor noise (std: airspeed 0.3 ft/s, alpha 0.2 deg, theta 0.1 deg, "
                        "q 0.3 deg/s, nz 0.02 g, altitude 1 ft)")
    p.add_argument("--noise-scale", type=float, default=1.0, help="multiply the noise stds (default 1)")
    p.add_argument("--seed", type=int, default=None,
                   help="noise and turbulence seed (default: drawn and recorded in the log)")
    p.add_argument("--turbulence", type=float, default=0.0, metavar="SIGMA_W_FPS",
                   help="Dryden vertical gust of this rms, ft/s (MIL-HDBK-1797 scale length: L_w = altitude from 10 to 1000 ft, linear to 1750 ft at 2000 ft, 1750 ft above; default 0: none)")
    p.add_argument("--structural-sensors", action="store_true",
                   help="also write the structural accelerometer columns accel_cb_fwd_fps2 ... accel_wing_aft_fps2")
    p.add_argument("--out", required=True, metavar="FILE.csv", help="output CSV flight log")
    p.add_argument("--sidecar", default=None, metavar="FILE.json",
                   help="also write a JSON record of how the log was made (command, truth values, noise, seed)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")


def canonical_argv(args) -> list[str]:
    """The full command line that reproduces this run (every option explicit)."""
    out = ["ffad-opt", "simulate", "--vehicle", str(args.vehicle), "--altitude-ft", repr(args.altitude_ft)]
    out += ["--airspeed-fps", repr(args.airspeed_fps)] if args.airspeed_fps is not None else \
        ["--airspeed-kt", repr(args.airspeed_kt)]
    if args.excitation is not None:
        out += ["--excitation", str(args.excitation), "--duration-s", repr(args.duration_s),
                "--rate-hz", repr(args.rate_hz)]
    else:
        out += ["--maneuver", args.maneuver]
        if args.surface is not None:
            out += ["--surface", args.surface]
        out += ["--amplitude-deg", repr(args.amplitude_deg), "--duration-s", repr(args.duration_s),
                "--rate-hz", repr(args.rate_hz), "--start-s", repr(args.start_s)]
    for opt in ("pulse_s", "f0_hz", "f1_hz"):
        if getattr(args, opt) is not None:
            out += ["--" + opt.replace("_", "-"), repr(getattr(args, opt))]
    if args.maneuver == "chirp":
        out += ["--sweep", args.sweep]
    for item in args.set or []:
        out += ["--set", item]
    if args.noise:
        out += ["--noise", "--noise-scale", repr(args.noise_scale)]
    if args.turbulence:
        out += ["--turbulence", repr(args.turbulence)]
    if args.structural_sensors:
        out += ["--structural-sensors"]
    if args.seed is not None:
        out += ["--seed", str(args.seed)]
    out += ["--out", args.out]
    return out


def run(args) -> int:
    import json

    from ffad_opt.commands._common import airspeed_fps, finite, outputs, parse_assignments
    from ffad_opt.errors import InputError

    finite(args.altitude_ft, "--altitude-ft")
    V = airspeed_fps(args)
    exc = None
    if args.excitation is not None:
        from ffad_opt.design.excitation import read_excitation

        if args.maneuver is not None or args.amplitude_deg is not None or args.surface is not None:
            raise InputError("--excitation gives the surfaces and amplitudes: no --maneuver, --amplitude-deg or "
                             "--surface with it")
        for opt in ("pulse_s", "f0_hz", "f1_hz"):
            if getattr(args, opt) is not None:
                raise InputError(f"--{opt.replace('_', '-')} does not apply to --excitation")
        exc = read_excitation(args.excitation)
        for opt, val, unit in (("duration_s", exc.duration_s, "s"), ("rate_hz", exc.rate_hz, "Hz")):
            given = getattr(args, opt)
            if given is not None and abs(given - val) > 1e-9 * max(1.0, abs(val)):
                raise InputError(f"--{opt.replace('_', '-')} {given:g}: the excitation {args.excitation} was designed "
                                 f"for {val:g} {unit}; leave it out or design again")
        args.duration_s, args.rate_hz, args.start_s = exc.duration_s, exc.rate_hz, exc.start_s
        args.amplitude_deg = 0.0
    else:
        if args.maneuver is None:
            raise InputError("give --maneuver NAME (doublet, 3211, multisine, chirp) or --excitation EXC.json")
        if args.amplitude_deg is None:
            raise InputError("--amplitude-deg is required with --maneuver")
        args.duration_s = 20.0 if args.duration_s is None else args.duration_s
        args.rate_hz = 50.0 if args.rate_hz is None else args.rate_hz
    for opt in ("amplitude_deg", "duration_s", "rate_hz", "start_s", "noise_scale", "turbulence"):
        finite(getattr(args, opt), "--" + opt.replace("_", "-"))
    if args.duration_s <= 0:
        raise InputError(f"--duration-s={args.duration_s:g} must be positive")
    if args.start_s < 0:
        raise InputError(f"--start-s={args.start_s:g} must be non-negative")
    if args.noise_scale < 0:
        raise InputError(f"--noise-scale={args.noise_scale:g} must be non-negative")
    if args.turbulence < 0:
        raise InputError(f"--turbulence={args.turbulence:g} must be non-negative (gust rms, ft/s)")
    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed={args.seed} must be a non-negative integer")
    if (args.noise_scale != 1.0) and not args.noise:
        raise InputError("--noise-scale needs --noise")
    if args.sweep != "linear" and args.maneuver != "chirp":
        raise InputError("--sweep applies to --maneuver chirp only")
    overrides = parse_assignments(args.set, "--set")

    from ffad_opt.simulate import simulate
    from ffad_opt.vehicle import load_vehicle

    vehicle = load_vehicle(args.vehicle)
    files = outputs(args, *vehicle.files, *((args.excitation,) if args.excitation else ()))
    out = files.check(args.out, "--out")
    side = files.check(args.sidecar, "--sidecar") if args.sidecar else None
    surfaces = args.surface if args.surface is not None else vehicle.elevator
    if exc is not None and exc.vehicle and exc.vehicle != vehicle.name:
        raise InputError(f"--excitation {args.excitation}: designed for vehicle {exc.vehicle!r}, not {vehicle.name!r}")
    from ffad_opt.progress import Progress

    with Progress("simulate") as progress:   # stderr, terminal only, erased at the end
        res = simulate(args.altitude_ft, V, args.maneuver, surfaces, args.amplitude_deg, args.duration_s,
                       args.rate_hz, vehicle=vehicle, overrides=overrides, start_s=args.start_s,
                       pulse_s=args.pulse_s, f0_hz=args.f0_hz, f1_hz=args.f1_hz, sweep=args.sweep,
                       noise=args.noise, noise_scale=args.noise_scale, seed=args.seed,
                       structural_sensors=args.structural_sensors, turbulence_sigma_fps=args.turbulence,
                       progress=progress, excitation=exc)
    if exc is not None:
        args.amplitude_deg = float(res.info["maneuver"]["amplitude_deg"])
    argv = canonical_argv(args)
    if args.seed is None and res.seed is not None:
        argv[-2:-2] = ["--seed", str(res.seed)]
    with files.writing() as w:
        log_tmp = w.add(out, res.write, "--out")
        if side is not None:
            import hashlib

            rec = {"log": out.name, "command": argv, "command_line": " ".join(argv),
                   "log_sha256": hashlib.sha256(log_tmp.read_bytes()).hexdigest(), **res.provenance()}
            w.add(side, json.dumps(rec, indent=2, allow_nan=False) + "\n", "--sidecar")

    c, t = res.clean_log, res.time_s
    d = res.op.as_dict()
    surf = res.info["maneuver"]["surfaces"]
    q, nz, a = c["q_degps"], c["nz_g"], c["alpha_deg"]
    noise = (f"sensor noise on (seed {res.seed}, scale {res.info['noise_scale']:g})" if res.noise_std
             else "no sensor noise")
    if res.gust_fps is not None:
        tb = res.info["turbulence"]
        noise += (f"; Dryden turbulence sigma_w {tb['sigma_w_fps']:g} ft/s, L_w {tb['L_w_ft']:g} ft "
                  f"(rms {tb['rms_fps']:.2f} ft/s, seed {res.seed})")
    sets = f" with {', '.join(f'{k}={v:g}' for k, v in res.overrides.items())}" if res.overrides else ""
    print(f"Simulated {res.info['maneuver']['name']} on {', '.join(surf)} ({args.amplitude_deg:g} deg, from "
          f"{args.start_s:g} s) from level trim at {d['altitude_ft']:g} ft, {d['airspeed_fps']:g} ft/s "
          f"(alpha {d['alpha_deg']:.3f} deg, {vehicle.elevator} {d['controls_deg'][vehicle.elevator]:.3f} deg, "
          f"thrust {d['thrust_lbf']:.4f} lbf) on vehicle {vehicle.name}{sets}: {t[-1]:g} s at {args.rate_hz:g} Hz "
          f"({t.size} samples; RK4 step {res.step_s:g} s, {res.wall_s:.2f} s wall). Response: alpha "
          f"{a.min():.2f}..{a.max():.2f} deg, q {q.min():.2f}..{q.max():.2f} deg/s, nz {nz.min():.3f}..{nz.max():.3f} g, "
          f"airspeed {c['airspeed_fps'].min():.2f}..{c['airspeed_fps'].max():.2f} ft/s; {noise}. "
          f"Wrote {out}" + (f" and {side}" if side is not None else "") + ".")
    return 0
