"""``ffad-opt identify DATA... [--method oem|fem|stabilized|multiple-shooting]``: maximum-likelihood
parameter estimation from one or several flight records.

Without ``--problem`` (or with a problem file whose model is ``"ffad"``, default
``problems/ffad-identify.toml``) LOG is an FFAD CSV flight log (docs/flight-logs.md) and the
FFAD nonlinear model is fitted (:mod:`ffad_opt.identify.models.aeroelastic.family`).  With a problem file for
another model (``model = "hfb320"``) LOG is that model's record (e.g. the HFB-320 ``.asc``
file) and the problem file's model, columns and settings are used.

Several DATA files are estimated together (common parameters, each record its own initial
state and biases, one noise covariance; :mod:`ffad_opt.identify.core.segments`): FFAD logs each at
their own trim condition, or the records of a problem file (one per ``[[segments]]`` entry,
or one segment per file).  ``--method`` selects the estimation method
(:mod:`ffad_opt.identify.methods`); every result has Cramer-Rao and colour-corrected
standard errors and residual diagnostics (:mod:`ffad_opt.identify.core.diagnostics`);
``--residuals-out`` writes time, measured, model and residual per output as CSV.

With a problem file of model ``"vehicle-linear"`` (``problems/geri/*.toml``) the record is fitted
by the linear model of a family vehicle with its timing elements
(:mod:`ffad_opt.identify.models.aeroelastic.linear`), and the report adds R^2 and Theil's U of the
simulated output per channel.

Size: ~650 lines, one concept (the identify command): its arguments, the three data paths (FFAD
logs, problem-file records, vehicle-linear records) and their reports share the option checks and the writer; the
estimation is in :mod:`ffad_opt.identify`, the report text in :mod:`ffad_opt.identify.core.report`.
"""
from __future__ import annotations

HELP = ("maximum-likelihood identification of model parameters from flight logs: output error, filter error, "
        "stabilized, multiple shooting (Cramer-Rao and colour-corrected errors, correlations)")

#: exit status of an estimate that did not converge (the report is still printed); 0: converged,
#: 2: bad input or an estimate that cannot be made (e.g. a singular information matrix)
NOT_CONVERGED_EXIT = 3
PLOT_FILES = ("identify_fit.png", "identify_residuals.png")

_FFAD_ONLY = ("altitude_ft", "airspeed_fps", "x0_mode", "substeps", "set", "start_s", "end_s", "decimate", "consider",
              "auto_structure")


def add_arguments(p) -> None:
    p.add_argument("logs", metavar="DATA", nargs="*",
                   help="flight record(s): FFAD CSV logs, or the record format of --problem's model; several "
                        "are estimated together (one segment each); none: the problem file's own records")
    p.add_argument("--problem", metavar="FILE.toml",
                   help="problem file (model, free parameters, start values, bounds, outputs, weights); "
                        "default: problems/ffad-identify.toml with the start values taken from --vehicle")
    p.add_argument("--free", metavar="NAMES",
                   help="comma-separated parameters to estimate (any vehicle parameter name, e.g. "
                        "CL_alpha,Cm_alpha,Cm_q,C_Q1_eta2,omega1); default: the problem file's free ones")
    p.add_argument("--altitude-ft", type=float, help="reference altitude of the initial state/trim, ft "
                   "(default: the log's first 0.2 s)")
    p.add_argument("--airspeed-fps", type=float, help="reference airspeed of the initial state/trim, ft/s "
                   "(default: the log's first 0.2 s)")
    p.add_argument("--outputs", metavar="NAMES", help="outputs to fit (default: the problem's, as present in the log)")
    p.add_argument("--estimate-x0", metavar="STATES", help="initial states to estimate too (FFAD: V,q,h,theta)")
    p.add_argument("--bias", metavar="OUTPUTS", help="outputs that get an estimated additive bias")
    p.add_argument("--x0-mode", choices=("equilibrium", "trim"), default=None,
                   help="FFAD initial state: equilibrium consistent with the parameters (default) or the "
                        "start vehicle's trim")
    p.add_argument("--start-s", type=float, default=None, metavar="S",
                   help="FFAD: fit only the samples with time_s >= S (log time); a long log's way under "
                        "the size limit")
    p.add_argument("--end-s", type=float, default=None, metavar="S",
                   help="FFAD: fit only the samples with time_s <= S (log time)")
    p.add_argument("--decimate", type=int, default=None, metavar="K",
                   help="FFAD: keep every K-th sample (after --start-s/--end-s; no filtering: inputs "
                        "between the kept samples are then interpolated linearly)")
    p.add_argument("--substeps", type=int, default=None,
                   help="RK4 steps per sample interval (default: from the fastest elastic mode)")
    p.add_argument("--method", metavar="METHOD", default=None,
                   help="estimation method: oem (output error), fem (filter error), stabilized, "
                        "multiple-shooting (default: the problem file's, oem); gauss-newton / "
                        "levenberg-marquardt mean oem with that optimizer")
    p.add_argument("--optimizer", choices=("gauss-newton", "levenberg-marquardt"), default=None,
                   help="iteration of oem/fem/stabilized (default: the problem file's, gauss-newton)")
    p.add_argument("--max-iter", type=int, default=None, help="maximum iterations (default: problem file, 50)")
    p.add_argument("--tol", type=float, default=None,
                   help="stop at this relative change of det(R) (default: problem file, 1e-4)")
    p.add_argument("--multistart", type=int, default=0, metavar="N",
                   help="run from N random starts drawn in the bounds (or +-30%% boxes) and keep the best")
    p.add_argument("--start", choices=("given", "equation-error", "robust"), default=None,
                   help="start values (problem-file models such as HFB-320): the problem's ('given'), an "
                        "equation-error regression estimate independent of the guess, or the better of both "
                        "('robust'); default: the problem file's setting")
    p.add_argument("--seed", type=int, default=0, help="random seed of --multistart (default 0)")
    p.add_argument("--jit", choices=("auto", "on", "off"), default="auto",
                   help="compile the FFAD simulator with the C compiler (auto: for long records)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a vehicle parameter (FFAD)")
    p.add_argument("--plot", metavar="DIR", help="write measured-vs-model and residual plots (PNG) to DIR")
    p.add_argument("--residuals-out", metavar="FILE.csv",
                   help="write time, measured, model and residual of every fitted output (internal units) as CSV")
    p.add_argument("--force", action="store_true", help="overwrite existing --plot / --residuals-out files")
    p.add_argument("--auto-structure", action="store_true",
                   help="FFAD: when the adequacy verdict fails, try the timing elements (servo_tau_s, "
                        "input_delay_s on logs of commands; output_delay_<group>_s, sensor_filter_<group>_hz) "
                        "and keep those the likelihood-ratio test supports (level 0.01 per round)")
    p.add_argument("--consider", action="store_true",
                   help="FFAD: also write the estimates' sensitivity to the vehicle parameters with a prior that are "
                        "held fixed (JSON 'consider') and the joint estimate with them updated by the data (JSON "
                        "'prior_update'); flutter-boundary --identified then includes them in its intervals; "
                        "docs/flutter-prediction.md)")
    p.add_argument("--json", action="store_true", help="print JSON")


# ------------------------------------------------------------------------------------------
def _names(text, option):
    from ffad_opt.commands._common import parse_names

    return parse_names(text, option)


def _check_args(args):
    import math

    from ffad_opt.errors import InputError

    if args.method is not None:
        from ffad_opt.identify.methods import parse_method

        parse_method(args.method, "--method")
    for data in args.logs:   # a problem file given as DATA failed with "unknown column '[problem]'"
        if str(data).lower().endswith(".toml"):
            raise InputError(f"{data}: a .toml file is a problem file, not a flight record; "
                             f"give it as --problem {data}")
    if args.max_iter is not None and args.max_iter < 1:
        raise InputError(f"--max-iter must be >= 1, got {args.max_iter}")
    if args.tol is not None and not (math.isfinite(args.tol) and args.tol > 0):
        raise InputError(f"--tol must be a positive number, got {args.tol}")
    if args.multistart < 0:
        raise InputError(f"--multistart must be >= 0, got {args.multistart}")
    for opt in ("start_s", "end_s"):
        v = getattr(args, opt, None)
        if v is not None and not math.isfinite(v):
            raise InputError(f"--{opt.replace('_', '-')}={v!r} must be a finite number")
    if args.start_s is not None and args.end_s is not None and not args.start_s < args.end_s:
        raise InputError(f"--start-s {args.start_s:g} must be before --end-s {args.end_s:g}")
    if args.decimate is not None and args.decimate < 1:
        raise InputError(f"--decimate must be >= 1, got {args.decimate}")
    if args.substeps is not None:
        from ffad_opt.identify.core.sensitivity import check_substeps

        check_substeps(args.substeps, "--substeps")
    for opt in ("altitude_ft", "airspeed_fps"):
        v = getattr(args, opt)
        if v is not None and not math.isfinite(v):
            raise InputError(f"--{opt.replace('_', '-')}={v!r} must be a finite number")
    if args.airspeed_fps is not None and args.airspeed_fps <= 0:
        raise InputError(f"--airspeed-fps must be positive, got {args.airspeed_fps}")


def _check_distinct_logs(logs) -> None:
    """FFAD logs are each a segment of their own: one given twice (another spelling, a symlink,
    a hard link or a byte-identical copy) would be estimated as two independent records and its
    standard errors come out too small by sqrt 2."""
    import os

    from ffad_opt.errors import InputError
    from ffad_opt.output_files import same_data

    for i, lg in enumerate(logs):
        first = next((a for a in logs[:i] if same_data(a, lg)), None)
        if first is not None:
            what = "" if os.path.abspath(first) == os.path.abspath(lg) else f" (the same flight log as {first})"
            raise InputError(f"{lg}: given twice{what}: its data would count twice and the standard errors come "
                             "out too small by sqrt 2; give each log once")


def _load_spec(args):
    from pathlib import Path

    from ffad_opt.identify.problem_files.problem import load_problem, problems_dir

    if args.problem:
        return load_problem(args.problem)
    default = Path(problems_dir()) / "ffad-identify.toml"
    return load_problem(default) if default.is_file() else None


def _outputs(args, spec):
    """The writer of this run (inputs, never overwritten: the logs, the problem file and every
    record it names, the vehicle files) and the --plot / --residuals-out files, checked before
    the estimation starts."""
    from pathlib import Path

    from ffad_opt.commands._common import outputs
    from ffad_opt.vehicle import load_vehicle

    records = spec.record_paths() if spec is not None else ()
    reads = [*args.logs, args.problem, spec.path if spec is not None else None, *records,
             *load_vehicle(args.vehicle).files]
    writes = outputs(args, *reads)
    for name in PLOT_FILES if args.plot else ():
        writes.check(Path(args.plot) / name, "--plot", make_dirs=True)
    if args.residuals_out:
        writes.check(Path(args.residuals_out), "--residuals-out")
    return writes


def _check_identifiable(result) -> None:
    """A singular information matrix: one line naming the parameters that cannot be told apart."""
    import math

    from ffad_opt.errors import IdentificationError
    from ffad_opt.identify.core.statistics import null_directions

    bad = [n for n, p in result.params.items() if math.isinf(p.stderr) and not p.at_bound]
    if not bad:
        return
    combos = null_directions(result.information, list(result.names)) if result.information is not None else []
    how = (f" (the combination {'; '.join(combos)} of the scaled parameters leaves the fitted outputs unchanged)"
           if combos else "")
    raise IdentificationError(
        f"information matrix is singular: {', '.join(bad)} cannot be identified separately from this record{how}; "
        "hold all but one of them fixed (leave them out of --free) or fit a record that excites them differently")


class _NativeStdoutToStderr:
    """With ``--json`` the JSON must be the only thing on stdout: while estimating, file
    descriptor 1 points at stderr, so anything native code prints (IPOPT, CasADi, a compiler)
    goes there.  No-op when stdout has no file descriptor (captured streams)."""

    def __init__(self, active: bool):
        self.active, self.saved, self.fd = active, None, None

    def __enter__(self):
        import os
        import sys

        if self.active:
            try:
                self.fd, err = sys.stdout.fileno(), sys.stderr.fileno()
            except (AttributeError, OSError, ValueError):
                return self
            sys.stdout.flush()
            self.saved = os.dup(self.fd)
            os.dup2(err, self.fd)
        return self

    def __exit__(self, *exc):
        import os
        import sys

        if self.saved is not None:
            sys.stdout.flush()
            os.dup2(self.saved, self.fd)
            os.close(self.saved)
            self.saved = None
        return False


def _vehicle_family(spec) -> bool:
    """True when the model is identified by the vehicle pipeline: no problem file, or a model
    name registered as a ``pipeline = "vehicle"`` plug-in (``ffad``, ffad_opt.identify.problem_files.model_registry)."""
    if spec is None:
        return True
    if spec.model_definition is not None:
        return False
    from ffad_opt.identify.problem_files.model_registry import pipeline_of

    return pipeline_of(spec.model) == "vehicle"


def run(args) -> int:
    import sys

    _check_args(args)
    spec = _load_spec(args)
    args.log = args.logs[0] if len(args.logs) == 1 else (", ".join(args.logs) or None)
    vehicle_family = _vehicle_family(spec)
    if vehicle_family:   # problem-file records: problem_segments.load_segments
        _check_distinct_logs(args.logs)
    writes = _outputs(args, spec)
    with _NativeStdoutToStderr(bool(args.json)):
        if vehicle_family:
            if args.start not in (None, "given"):
                from ffad_opt.errors import InputError

                raise InputError(f"--start {args.start} applies to problem-file models with an equation-error "
                                 "formulation (e.g. HFB-320), not to FFAD logs")
            report = _run_ffad(args, spec)
        else:
            report = _run_generic(args, spec)
    _check_identifiable(report["result"])
    _emit(args, report, writes)
    r = report["result"]
    from ffad_opt.identify.core.stability import STDERR_PREFIXES

    for wn in r.warnings:   # unstable-plant warnings also on stderr (issue 7)
        if wn.startswith(STDERR_PREFIXES):
            print(f"ffad-opt identify: warning: {wn}", file=sys.stderr)
    from ffad_opt.identify.models.aeroelastic.problem import UNCOMMON_NOTE

    for nt in report.get("notes") or ():   # a column of the log left unused: also on stderr (issue 16)
        if nt.startswith(UNCOMMON_NOTE) or "throttle_nd (no throttle-to-thrust map)" in nt:
            print(f"ffad-opt identify: warning: {nt}", file=sys.stderr)
    if not r.converged:
        print(f"ffad-opt identify: not converged ({r.message}); the estimates printed are the last iterate "
              f"(exit status {NOT_CONVERGED_EXIT})", file=sys.stderr)
        return NOT_CONVERGED_EXIT
    return 0


# ------------------------------------------------------------------------------------------
# FFAD
# ------------------------------------------------------------------------------------------
def _method(args):
    """``(estimation method or None, optimizer or None)`` from --method / --optimizer."""
    from ffad_opt.identify.methods import parse_method

    if args.method is None:
        return None, args.optimizer
    method, legacy = parse_method(args.method, "--method")
    return method, args.optimizer or legacy


def _run_ffad_logs(args, spec, logs=None):
    """Several FFAD logs in one estimate (each its own trim condition and initial state); also
    one log with ``--method fem`` (the gust-state model of identify_ffad_logs)."""
    from ffad_opt.commands._common import load
    from ffad_opt.errors import InputError
    from ffad_opt.flightlog import read_log
    from ffad_opt.identify.models.aeroelastic.problem import (OUTPUT_UNITS, assemble_ffad_problem, identify_ffad_logs,
                                                parameter_units)

    for opt, bad in (("--altitude-ft", args.altitude_ft), ("--airspeed-fps", args.airspeed_fps),
                     ("--multistart", args.multistart or None), ("--x0-mode trim", args.x0_mode == "trim" or None)):
        if bad is not None:
            raise InputError(f"{opt} applies to one FFAD log; with several logs each log's first 0.2 s "
                             "give its condition")
    method, optimizer = _method(args)
    method = method or (spec.method if spec is not None else "oem")
    if method not in ("oem", "fem"):
        raise InputError(f"several FFAD logs are estimated with --method oem or fem (got {method!r})")
    vehicle = load(args)
    logs = logs or [_read_ffad_log(args, p) for p in args.logs]
    common = set.intersection(*(set(lg.channels) for lg in logs))
    prob = assemble_ffad_problem(common, spec, explicit=bool(args.problem), free=_names(args.free, "--free"),
                                 outputs=_names(args.outputs, "--outputs"),
                                 estimate_x0=_names(args.estimate_x0, "--estimate-x0"),
                                 output_bias=_names(args.bias, "--bias"))
    sims: dict = {}

    def fit(free):
        return identify_ffad_logs(
            logs, vehicle, free=free, outputs=prob.outputs, weights=prob.weights or None, bounds=prob.bounds,
            start=prob.start, fixed=prob.fixed, estimate_x0=prob.estimate_x0, output_bias=prob.output_bias,
            substeps=args.substeps, max_iter=args.max_iter or (spec.max_iter if spec else 50),
            tol=args.tol or (spec.tol if spec else 1e-4),
            optimizer=optimizer or (spec.optimizer if spec else "gauss-newton"), jit=args.jit, method=method,
            method_options=(spec.method_options.get(method, {}) if spec else {}), simulators=sims)

    ident = fit(prob.free)
    structure = None
    if getattr(args, "auto_structure", False):
        from ffad_opt.flightlog import surface_columns
        from ffad_opt.identify.core.adequacy import ffad_adequacy
        from ffad_opt.identify.models.aeroelastic.structure_choice import candidates, choose_structure

        if getattr(args, "consider", False):
            raise InputError("--consider cannot be combined with --auto-structure yet (give the chosen elements "
                             "with --free and run --consider then)")

        noise = _sidecar_noise(args.logs)
        cands = candidates(all(surface_columns(lg) == "commands" for lg in logs), ident.result.outputs, prob.free,
                           getattr(vehicle, "timing", {}))
        ident, structure = choose_structure(fit, prob.free, cands, first=ident,
                                            adequacy_of=lambda r: ffad_adequacy(r, noise, reference=vehicle.params))
    import numpy as np

    d0 = ident.data
    info = {
        "model": "ffad", "vehicle": vehicle.name, "vehicle_record": _vehicle_record(args, spec, prob),
        "log": list(args.logs),
        "problem": str(spec.path) if spec is not None else None,
        "samples": int(sum(len(d.t) for d in d0)),
        "sample_rate_hz": float(1.0 / (d0[0].t[1] - d0[0].t[0])),
        "duration_s": float(sum(d.t[-1] for d in d0)),
        "segments": [{"name": nm, "log": str(p), "samples": int(len(d.t)),
                      "reference_altitude_ft": d.altitude_ft, "reference_airspeed_fps": d.airspeed_fps}
                     for nm, p, d in zip(ident.segment_names, args.logs, d0)],
        "substeps": ident.substeps, "jit": bool(ident.compiled), "build_s": ident.build_s,
        "initial_state": dict(ident.result.x0),
    }
    if method == "fem":   # which state equations carry process noise, and the unit of each F
        from ffad_opt.identify.models.aeroelastic.noise import noise_units
        from ffad_opt.identify.methods.filter_error.estimate import noise_name

        states = ident.problem.model.states
        fu = noise_units(states)
        info["process_noise"] = {noise_name(i): {"state_equation": f"{s_}_dot", "unit": fu[noise_name(i)]}
                                 for i, s_ in enumerate(states) if noise_name(i) in ident.result.names}
        if ident.gust is not None:
            info["gust"] = _gust_info(ident, d0)
    from ffad_opt.identify.core.adequacy import ffad_adequacy

    verdict = ffad_adequacy(ident, _sidecar_noise(args.logs), reference=vehicle.params)
    if structure is not None:
        info["structure"] = structure.as_dict()
    notes_extra: list = []
    if getattr(args, "consider", False):
        from ffad_opt.errors import IdentificationError
        from ffad_opt.identify.core.consider import consider_sensitivity, considered_names

        cnames = considered_names(vehicle, prob.free)
        if not cnames:
            raise InputError(f"--consider: vehicle {vehicle.name!r} has no prior on a parameter that is not free "
                             "(vehicle file: prior_sd / [priors])")
        from ffad_opt.identify.core.prior_update import update_considered

        copts = dict(outputs=prob.outputs, weights=prob.weights or None, bounds=prob.bounds, start=prob.start,
                     fixed=prob.fixed, estimate_x0=prob.estimate_x0, output_bias=prob.output_bias,
                     substeps=args.substeps, jit=args.jit, method=method,
                     method_options=(spec.method_options.get(method, {}) if spec else {}))
        cs = consider_sensitivity(ident, logs, vehicle, prob.free, cnames, copts, sims)
        info["consider"] = cs.as_dict()
        try:
            upd = update_considered(ident, logs, vehicle, prob.free, cnames, copts, sims)
        except IdentificationError as e:   # the fit stands; the update is left out, and said
            upd = None
            notes_extra.append(f"warning: --consider: the update of the considered parameters failed ({e}); the ID "
                               "file has no prior_update (flutter-boundary --identified then holds them fixed)")
        if upd is not None:
            if not upd.converged:
                notes_extra.append("warning: --consider: the update of the considered parameters did not converge"
                                   + (f" ({'; '.join(upd.notes)})" if upd.notes else ""))
            info["prior_update"] = upd.as_dict()
    return dict(result=ident.result, ms=None, t=np.concatenate([d.t for d in d0]), info=info,
                notes=list(prob.notes) + list(ident.notes) + notes_extra, units=OUTPUT_UNITS, adequacy=verdict,
                structure=structure,
                param_units=parameter_units(vehicle, ident.gust), title=f"FFAD ({vehicle.name}) from " + (f"{len(logs)} logs" if len(logs) > 1 else str(args.logs[0])))


def _gust_info(ident, data) -> dict:
    """The gust model of a filter-error FFAD fit: its form, sigma_w (Dryden) and per log the
    scale length and time constant at the log's reference condition."""
    from ffad_opt.identify.models.aeroelastic.noise import GUST_NOISE
    from ffad_opt.turbulence import length_scale_w_ft

    out = {"model": ident.gust}
    if ident.gust == "dryden" and GUST_NOISE in ident.result.names:
        p = ident.result[GUST_NOISE]
        out.update({"sigma_w_fps": p.value, "sigma_w_fps_stderr": p.stderr,
                    "scale_length": "fixed" if ident.gust_scale_ft else "mil-hdbk-1797 L_w(h)"})
        out["segments"] = {}
        for nm, d in zip(ident.segment_names, data):
            L = ident.gust_scale_ft or length_scale_w_ft(max(d.altitude_ft, 0.0))
            out["segments"][nm] = {"scale_length_ft": L, "time_constant_s": L / d.airspeed_fps}
    return out


def _sidecar_noise(paths) -> dict:
    from ffad_opt.identify.core.adequacy import sidecar_noise

    return sidecar_noise(paths)


def _vehicle_record(args, spec, prob) -> dict:
    """The record of the vehicle identified (ffad_opt.vehicle_record): the --vehicle file as
    loaded, then --set, then the fixed values of an explicit problem file (identify_log's order)."""
    from ffad_opt.commands._common import parse_assignments
    from ffad_opt.vehicle import load_vehicle
    from ffad_opt.vehicle_record import vehicle_record

    groups = [("--set", parse_assignments(args.set, "--set"))] if getattr(args, "set", None) else []
    if prob.fixed:
        groups.append((f"problem {spec.path}", prob.fixed))
    return vehicle_record(load_vehicle(args.vehicle), args.vehicle, groups)


def _read_ffad_log(args, path):
    """The FFAD log, windowed by --start-s/--end-s (log time) and decimated by --decimate
    (ways under the identification size limit, ffad_opt.identify.core.engine.MAX_SENSITIVITY_VALUES)."""
    from ffad_opt.flightlog import read_log
    from ffad_opt.progress import Progress

    from ffad_opt.errors import FlightLogError

    try:
        with Progress("identify: reading") as progress:
            log = read_log(path, progress=progress)
    except FlightLogError:
        _refuse_other_record(path)
        raise
    if args.start_s is not None or args.end_s is not None:
        log = log.window(args.start_s, args.end_s)
    if args.decimate is not None and args.decimate > 1:
        log = log.decimate(args.decimate)
    return log


def _refuse_other_record(path):
    """InputError naming the problem file when ``path`` (not a CSV flight log) is a record of
    the HFB-320 or FVSysID cases, which are read through their problem files."""
    from pathlib import Path

    from ffad_opt.errors import FfadError, InputError

    p = Path(path)
    if p.suffix.lower() == ".asc":
        from ffad_opt.identify.problem_files.records import read_asc

        try:
            rec = read_asc(p)
        except (FfadError, OSError, ValueError):
            return
        raise InputError(f"{path}: this looks like an HFB-320 record ({rec.data.shape[1]} whitespace-separated "
                         f"columns, {len(rec.t)} rows), not an FFAD CSV flight log; identify it with "
                         "--problem problems/hfb320/oem.toml (or fem.toml)")
    if p.suffix.lower() == ".mat":
        raise InputError(f"{path}: a MATLAB .mat record, not an FFAD CSV flight log; the FVSysID cases read it "
                         "through their problem file, e.g. --problem problems/fvsysid/attas-short-period.toml")


def _run_ffad(args, spec):
    from ffad_opt.commands._common import load
    from ffad_opt.errors import InputError
    from ffad_opt.identify.models.aeroelastic.problem import OUTPUT_UNITS, identify_ffad, parameter_units
    from ffad_opt.progress import Progress

    if not args.logs:
        raise InputError("give the FFAD flight log(s) to identify from (DATA)")
    if len(args.logs) > 1:
        return _run_ffad_logs(args, spec)
    if getattr(args, "auto_structure", False):   # the several-log estimate (one segment) chooses the structure
        for opt, bad in (("--altitude-ft", args.altitude_ft), ("--airspeed-fps", args.airspeed_fps),
                         ("--multistart", args.multistart or None), ("--x0-mode trim", args.x0_mode == "trim" or None)):
            if bad is not None:
                raise InputError(f"{opt} cannot be combined with --auto-structure (the log's first 0.2 s give "
                                 "its condition)")
        return _run_ffad_logs(args, spec, [_read_ffad_log(args, args.log)])
    vehicle = load(args)
    method, optimizer = _method(args)
    log = _read_ffad_log(args, args.log)
    single_only = (args.altitude_ft, args.airspeed_fps, args.multistart or None, args.x0_mode == "trim" or None)
    if getattr(args, "consider", False) and not ("thrust" in log.channels and all(v is None for v in single_only)):
        raise InputError("--consider uses the several-log estimate: the log needs a thrust channel, and "
                         "--altitude-ft / --airspeed-fps / --multistart / --x0-mode trim do not apply")
    if ((method or (spec.method if spec is not None else "oem")) == "fem" or getattr(args, "consider", False)) \
            and "thrust" in log.channels and all(v is None for v in single_only):
        return _run_ffad_logs(args, spec, [log])   # filter error with the gust as a state
    with Progress("identify", unit="sensitivity runs") as progress:   # stderr, terminal only
        res_all, prob, jit = identify_ffad(
            log, vehicle, spec, explicit=bool(args.problem), free=_names(args.free, "--free"),
            outputs=_names(args.outputs, "--outputs"), estimate_x0=_names(args.estimate_x0, "--estimate-x0"),
            output_bias=_names(args.bias, "--bias"), x0_mode=args.x0_mode, altitude_ft=args.altitude_ft,
            airspeed_fps=args.airspeed_fps, substeps=args.substeps, max_iter=args.max_iter, tol=args.tol,
            method=optimizer, estimator=method, jit=args.jit, multistart=args.multistart, seed=args.seed,
            progress=progress)
    d = res_all.data
    notes = list(res_all.notes) + list(prob.notes)
    info = {
        "model": "ffad",
        "vehicle": vehicle.name,
        "vehicle_record": _vehicle_record(args, spec, prob),
        "log": str(args.log),
        "problem": str(spec.path) if spec is not None else None,
        "samples": int(len(d.t)),
        "sample_rate_hz": float(1.0 / (d.t[1] - d.t[0])),
        "duration_s": float(d.t[-1]),
        "reference_altitude_ft": d.altitude_ft,
        "reference_airspeed_fps": d.airspeed_fps,
        "x0_mode": res_all.x0_mode,
        "substeps": res_all.substeps,
        "jit": bool(jit),
        "build_s": res_all.build_s,
        # the initial state actually simulated (equilibrium mode: consistent with the estimates)
        "initial_state": dict(zip(res_all.result.x0.keys(), map(float, res_all.x0))),
    }
    from ffad_opt.identify.core.adequacy import adequacy

    names = res_all.problem.model.inputs
    surf = [j for j, n in enumerate(names) if n.startswith("delta")]
    verdict = adequacy(res_all.result, d.U[:, surf], [names[j] for j in surf], _sidecar_noise([args.log]),
                       reference=vehicle.params)
    return dict(result=res_all.result, ms=res_all.multistart, t=d.t, info=info, notes=notes, adequacy=verdict,
                units=OUTPUT_UNITS, param_units=parameter_units(vehicle),
                title=f"FFAD ({vehicle.name}) from {args.log}")


# ------------------------------------------------------------------------------------------
# other models (HFB-320, ...): the problem file's own data layout
# ------------------------------------------------------------------------------------------
def _run_vehicle_linear(args, spec):
    """A problem file of model ``vehicle-linear`` (:mod:`ffad_opt.identify.models.aeroelastic.linear`): the
    linear model of a vehicle of the family, with its timing elements, from a record such as Geri's."""
    import dataclasses
    from types import SimpleNamespace

    from ffad_opt import timing as T
    from ffad_opt.errors import InputError
    from ffad_opt.eom import layout_of
    from ffad_opt.identify.problem_files.options import apply_overrides
    from ffad_opt.identify.models.aeroelastic.linear import identify_linear, output_units, parse_reference
    from ffad_opt.vehicle import load_vehicle

    for opt in _FFAD_ONLY + ("multistart",):
        if getattr(args, opt, None) not in (None, False, 0):
            raise InputError(f"--{opt.replace('_', '-')} does not apply to problem model 'vehicle-linear'")
    if args.start not in (None, "given"):
        raise InputError(f"--start {args.start}: problem model 'vehicle-linear' starts from its given values")
    ref = parse_reference(spec.reference, str(spec.path))
    vehicle = load_vehicle(ref.vehicle)
    lay = layout_of(vehicle)
    tnames = T.timing_names(vehicle.surfaces)
    defaults = {**dict(vehicle.params), **{n: float(vehicle.timing.get(n, 0.0)) for n in tnames}}
    stub = SimpleNamespace(params=tuple(lay.parameter_names) + tuple(tnames), defaults=defaults,
                           states=tuple(lay.state_names))
    method, optimizer = _method(args)
    outputs = _names(args.outputs, "--outputs")
    spec = apply_overrides(spec, stub, args.logs[0] if len(args.logs) == 1 else None,
                           free=_names(args.free, "--free"), output_bias=_names(args.bias, "--bias"),
                           estimate_x0=_names(args.estimate_x0, "--estimate-x0"), max_iter=args.max_iter,
                           tol=args.tol, method=method, optimizer=optimizer)
    if len(args.logs) > 1:
        raise InputError("problem model 'vehicle-linear' fits one record; give one DATA file")
    if outputs is not None:
        from ffad_opt.identify.models.aeroelastic.family import check_names

        check_names(outputs, tuple(spec.data.outputs), "output")
        spec = dataclasses.replace(spec, outputs=tuple(outputs),
                                   weights={k: v for k, v in spec.weights.items() if k in outputs},
                                   output_bias=tuple(b for b in spec.output_bias if b in outputs))
    li = identify_linear(spec, vehicle)
    res, t = li.result, li.t
    source = args.log or str(spec.data_path())
    info = {"model": spec.model, "log": source, "problem": str(spec.path), "vehicle": vehicle.name,
            "samples": int(len(t)), "sample_rate_hz": float(1.0 / (t[1] - t[0])),
            "duration_s": float(len(t) - 1) * float(t[1] - t[0]),
            "reference_altitude_ft": ref.altitude_ft, "reference_airspeed_fps": ref.airspeed_fps,
            "surface_columns": ref.surface_columns, "build_s": li.build_s, "identify_s": li.identify_s}
    from ffad_opt.vehicle_record import vehicle_record

    import math

    fixed = {n: v for n, v in spec.fixed.items()
             if n in vehicle.params and not math.isnan(v) and v != vehicle.params[n]}
    info["vehicle_record"] = vehicle_record(vehicle, ref.vehicle, [(f"problem {spec.path}", fixed)] if fixed else [])
    from ffad_opt.identify.models.aeroelastic.problem import parameter_units

    punits = {**parameter_units(vehicle), **{n: T.unit_of(n) for n in tnames},
              **{p.name: p.unit for p in spec.parameters if p.unit}}
    return dict(result=res, ms=None, t=t, info=info, notes=list(li.notes), units=output_units(vehicle),
                param_units=punits, fit=li.fit,
                title=f"{vehicle.name} linear model from {args.log or spec.data_path().name}")


def _run_generic(args, spec):
    from ffad_opt.errors import InputError
    from ffad_opt.identify.problem_files.options import apply_overrides, build_problem_model, identify_problem

    if spec.model == "vehicle-linear":
        return _run_vehicle_linear(args, spec)
    for opt in _FFAD_ONLY:
        if getattr(args, opt, None) not in (None, False):
            raise InputError(f"--{opt.replace('_', '-')} applies to FFAD logs only "
                             f"(problem model is {spec.model!r})")
    model = build_problem_model(spec)
    method, optimizer = _method(args)
    spec = apply_overrides(spec, model, args.logs[0] if len(args.logs) == 1 else None,
                           free=_names(args.free, "--free"),
                           outputs=_names(args.outputs, "--outputs"), output_bias=_names(args.bias, "--bias"),
                           estimate_x0=_names(args.estimate_x0, "--estimate-x0"), max_iter=args.max_iter,
                           tol=args.tol, method=method, optimizer=optimizer, logs=args.logs or None)
    res, ms, t = identify_problem(spec, model, multistart=args.multistart, seed=args.seed, start_mode=args.start)
    source = (list(args.logs) if len(args.logs) > 1 else args.log) or (
        [str(sg.file) for sg in spec.segments] if spec.segments else str(spec.data_path()))
    info = {"model": spec.model, "log": source,
            "problem": str(spec.path),
            "samples": int(len(t)), "sample_rate_hz": float(1.0 / (t[1] - t[0])),
            "duration_s": float(len(t) - 1) * float(t[1] - t[0])}
    if res.segment_names:
        info["segments"] = [{"name": nm, "samples": int(n)} for nm, n in zip(res.segment_names, res.lengths)]
    # the problem file's [outputs] units (optional), shown as they are (no conversion)
    out_units = dict(getattr(spec, "output_units", {}))
    defn = spec.model_definition   # a model as data: its parameter units where the problem file has none
    units = {o: (1.0, u, u) for o, u in out_units.items()}
    # parameter units from the problem file ([parameters] name = {unit = ...}), else the model's;
    # an initial state or output bias has the unit of the output of the same name
    param_units = {p.name: p.unit or (defn.unit_of(p.name) if defn is not None else "") for p in spec.parameters}
    param_units = {k: u for k, u in param_units.items() if u}
    param_units.update({f"x0_{o}": u for o, u in out_units.items()})
    param_units.update({f"bias_{o}": u for o, u in out_units.items()})
    return dict(result=res, ms=ms, t=t, info=info, notes=[], units=units, param_units=param_units,
                title=f"{spec.model} ({spec.name}) from {args.log or spec.path.name + ' records'}")


# ------------------------------------------------------------------------------------------
# output (rendering: ffad_opt.identify.core.report)
# ------------------------------------------------------------------------------------------
def _emit(args, report, writes) -> None:
    from ffad_opt.commands._common import print_json

    if args.plot:
        from ffad_opt.identify.core.plots import write_fit_plots

        with writes.writing() as w:
            report["plots"] = write_fit_plots(report["result"], report["t"], report["units"], report["title"],
                                              args.plot, writer=w)
    if args.residuals_out:
        from ffad_opt.identify.core.diagnostics import residuals_csv

        text = residuals_csv(report["result"], report["t"],
                             {o: u[2] for o, u in report["units"].items()})
        with writes.writing() as w:
            w.add(args.residuals_out, text, "--residuals-out")
        report["residuals_file"] = str(args.residuals_out)
    if args.json:
        from ffad_opt.identify.core.report import report_json

        d = report_json(report)
        if report.get("plots"):
            d["plots"] = report["plots"]
        if report.get("residuals_file"):
            d["residuals_file"] = report["residuals_file"]
        print_json(d)
    else:
        from ffad_opt.identify.core.report import print_report

        print_report(report)
