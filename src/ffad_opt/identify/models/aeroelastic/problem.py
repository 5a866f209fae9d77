"""An FFAD identification problem assembled from a flight log, a problem file and options.

:func:`assemble_ffad_problem` decides what :func:`~.family.identify_log` is
asked to do: the free set (given, else the problem file's, else :data:`DEFAULT_FREE`), start
values and fixed values (only from an *explicit* problem file; with the implicit default
problem the start values are the vehicle's), bounds, the fitted outputs (those of the problem
present in the log; the dropped ones are noted), weights, the estimated initial states (``V``
and ``h`` only when airspeed / altitude are fitted) and output biases.
:func:`identify_ffad` reads the log, assembles the problem and runs the identification; the
``identify`` command calls it and only formats the result.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

if TYPE_CHECKING:  # pragma: no cover
    from .family import FFADIdentification

__all__ = [
    "DEFAULT_FREE",
    "OUTPUT_UNITS",
    "JIT_AUTO_WORK",
    "FFADProblem",
    "assemble_ffad_problem",
    "use_jit",
    "parameter_units",
    "identify_ffad",
]

#: free parameters without ``--free`` and without a problem file
DEFAULT_FREE = ("CL_alpha", "Cm_alpha", "Cm_q", "CL_delta3", "Cm_delta3")

_DEG = 57.29577951308232
#: FFAD output -> (display factor, display unit, internal unit)
OUTPUT_UNITS = {
    "airspeed": (1.0, "ft/s", "ft/s"),
    "alpha": (_DEG, "deg", "rad"),
    "theta": (_DEG, "deg", "rad"),
    "q": (_DEG, "deg/s", "rad/s"),
    "az": (1.0, "ft/s^2", "ft/s^2"),
    "altitude": (1.0, "ft", "ft"),
    **{f"accel_{s}": (1.0, "ft/s^2", "ft/s^2") for s in ("cb_fwd", "cb_aft", "wing_fwd", "wing_aft")},
}

#: ``jit="auto"`` compiles the simulator when samples x sensitivity columns exceed this
JIT_AUTO_WORK = 15000

#: ``method="fem"``: its filter recursion is compiled when ``FEM_JIT_WEIGHT`` times the work
#: exceeds :data:`JIT_AUTO_WORK`: uncompiled, a filter run costs about 6x a compiled one (90 vs
#: 15 ms per sensitivity run of a 1001-sample log), and the compiled library does not depend on
#: the record length (one per model structure, cached on disk)
FEM_JIT_WEIGHT = 6

#: ``method="fem"`` on FFAD logs: the steady-state gain of the exactly sampled filter
#: (:mod:`ffad_opt.identify.methods.filter_error.discrete_riccati`); the book's first-order
#: continuous-discrete equation colours the innovations of az and the accelerometers (the third
#: elastic mode has omega dt = 2.9 at 50 Hz).  ``method_options={"riccati": ...}`` overrides it.
FEM_RICCATI = "discrete"

#: initial state -> the output that measures it (its x0 is estimated only when that is fitted)
_MEASURED_BY = {"V": "airspeed", "h": "altitude", "theta": "theta", "q": "q"}


@dataclass(frozen=True)
class FFADProblem:
    """The arguments of :func:`~.family.identify_log` that a problem file and
    options decide (names in internal units, see :mod:`.family`)."""

    free: tuple[str, ...]
    start: dict
    fixed: dict
    bounds: dict
    outputs: tuple[str, ...]
    weights: dict
    estimate_x0: tuple[str, ...]
    output_bias: tuple[str, ...]
    notes: tuple[str, ...] = ()

    @property
    def n_theta(self) -> int:
        """Estimated quantities (free parameters, initial states, biases)."""
        return len(self.free) + len(self.estimate_x0) + len(self.output_bias)


def check_problem_names(spec=None, free: Sequence[str] | None = None,
                        outputs: Sequence[str] | None = None) -> None:
    """Raise unless ``free``, ``outputs`` and the problem file's parameters are FFAD names."""
    from ffad_opt.timing import timing_names
    from ffad_opt.vehicle import PARAMETER_NAMES, SURFACES

    from ffad_opt.errors import InputError

    from .family import EXTRA_PARAMS, OUTPUTS, check_names

    for what, names in (("free parameter", free), ("output", outputs)):
        twice = sorted({n for n in names or () if list(names).count(n) > 1})
        if twice:
            raise InputError(f"{what} {', '.join(twice)} given twice")
    valid = PARAMETER_NAMES + EXTRA_PARAMS + timing_names(SURFACES)
    if free is not None:
        check_names(free, valid)
    if outputs is not None:
        check_names(outputs, OUTPUTS, "output")
    if spec is not None:
        check_names([p.name for p in spec.parameters], valid)


def assemble_ffad_problem(channels, spec=None, *, explicit: bool = False,
                          free: Sequence[str] | None = None, outputs: Sequence[str] | None = None,
                          estimate_x0: Sequence[str] | None = None,
                          output_bias: Sequence[str] | None = None) -> FFADProblem:
    """The :class:`FFADProblem` for a log with the given ``channels`` (names present).

    ``spec``: a :class:`~ffad_opt.identify.problem_files.problem.ProblemSpec` (model ``"ffad"``) or None;
    ``explicit``: the user named it (its start values are used), else it is the default
    problem (start values from the vehicle; the file gives free set, bounds and outputs).
    ``free``, ``outputs``, ``estimate_x0``, ``output_bias`` override the file's (None: keep).
    """
    from .family import OUTPUTS

    check_problem_names(spec, free, outputs)
    channels = set(channels)
    pspecs = {p.name: p for p in spec.parameters} if spec is not None else {}
    if free is None:
        free = spec.free if spec is not None else DEFAULT_FREE
    free = tuple(free)
    start = {k: pspecs[k].start for k in free if k in pspecs} if explicit else {}
    fixed = {k: p.start for k, p in pspecs.items() if k not in free} if explicit else {}
    bounds = {k: (pspecs[k].lower, pspecs[k].upper) for k in free
              if k in pspecs and (pspecs[k].lower > -math.inf or pspecs[k].upper < math.inf)}
    notes = []
    if outputs is None:
        want = spec.outputs if spec is not None else OUTPUTS
        outputs = tuple(o for o in want if o in channels)
        # (structural accelerometers are optional: only named when the user's problem file asks)
        dropped = [o for o in want if o not in channels and (explicit or not o.startswith("accel_"))]
        if dropped:
            notes.append(f"not in the log, not fitted: {', '.join(dropped)}")
    outputs = tuple(outputs)
    weights = {k: v for k, v in (spec.weights if spec is not None else {}).items() if k in outputs}
    if estimate_x0 is None:
        # the problem's initial states; V and h only when airspeed / altitude are fitted
        est = spec.estimate_x0 if spec is not None else ("V", "h")
        estimate_x0 = tuple(s for s in est if _MEASURED_BY.get(s, s) in outputs or s not in _MEASURED_BY)
    if output_bias is None:
        output_bias = tuple(b for b in (spec.output_bias if spec else ()) if b in outputs)
    return FFADProblem(free, start, fixed, bounds, outputs, weights, tuple(estimate_x0),
                       tuple(output_bias), tuple(notes))


def use_jit(jit: str, n_samples: int, n_theta: int) -> bool:
    """``jit`` ``"on"`` / ``"off"`` / ``"auto"`` (compile when ``n_samples * n_theta`` exceeds
    :data:`JIT_AUTO_WORK`)."""
    return jit == "on" or (jit == "auto" and n_samples * max(1, n_theta) > JIT_AUTO_WORK)


def parameter_units(vehicle, gust: str | None = None) -> dict[str, str]:
    """Unit of every estimable name: vehicle parameters, ``x0_<state>``, ``bias_<output>``,
    process noise ``F<i><i>`` (filter error, :mod:`.noise`; ``F12_12`` in the unit of the
    ``gust`` form, default :data:`.noise.DEFAULT_GUST`)."""
    from ffad_opt.eom import STATE_NAMES, STATE_UNITS

    from .noise import DEFAULT_GUST, DRYDEN_STATE, GUST_STATE, gust_state_name, noise_units

    from ffad_opt.timing import timing_names, unit_of
    from ffad_opt.vehicle import SURFACES

    units = dict(vehicle.units.items())
    units.update({n: unit_of(n) for n in timing_names(SURFACES)})
    units.update({f"x0_{n}": u for n, u in zip(STATE_NAMES, STATE_UNITS)})
    units.update({f"x0_{GUST_STATE}": "ft/s", f"x0_{DRYDEN_STATE}": "ft/s^0.5",
                  **noise_units(STATE_NAMES + (gust_state_name(gust or DEFAULT_GUST),))})
    units.update({f"bias_{n}": OUTPUT_UNITS[n][2] for n in OUTPUT_UNITS})
    return units


def identify_ffad(log, vehicle, spec=None, *, explicit: bool = False,
                  free: Sequence[str] | None = None, outputs: Sequence[str] | None = None,
                  estimate_x0: Sequence[str] | None = None, output_bias: Sequence[str] | None = None,
                  x0_mode: str | None = None, altitude_ft: float | None = None,
                  airspeed_fps: float | None = None, substeps: int | None = None,
                  max_iter: int | None = None, tol: float | None = None, method: str | None = None,
                  jit: str = "auto", multistart: int = 0, seed: int = 0, estimator: str | None = None,
                  progress=None) -> tuple[FFADIdentification, FFADProblem, bool]:
    """Read the FFAD flight log ``log`` (path, or a :class:`~ffad_opt.flightlog.FlightLog`),
    assemble the problem (:func:`assemble_ffad_problem`) and run
    :func:`~.family.identify_log`.

    Settings left at None come from ``spec`` (else the engine's defaults: 50 iterations, tol
    1e-4, Gauss-Newton; equilibrium initial state).  ``method`` is the optimizer,
    ``estimator`` the estimation method (:mod:`.methods`, default the problem file's, oem).
    Returns ``(identification, problem,
    compiled)``; the notes of a run are ``identification.notes`` followed by ``problem.notes``.
    """
    from ffad_opt.flightlog import FlightLog, read_log

    from .family import identify_log

    check_problem_names(None, free, outputs)
    log = log if isinstance(log, FlightLog) else read_log(log)
    prob = assemble_ffad_problem(log.channels, spec, explicit=explicit, free=free, outputs=outputs,
                                 estimate_x0=estimate_x0, output_bias=output_bias)
    check_units([log], [log.source.name if log.source is not None else "the log"], prob.outputs)
    compiled = use_jit(jit, len(log), prob.n_theta)
    res = identify_log(
        log, vehicle, prob.free, start=prob.start, fixed=prob.fixed, bounds=prob.bounds,
        outputs=prob.outputs, weights=prob.weights or None, estimate_x0=prob.estimate_x0,
        output_bias=prob.output_bias, x0_mode=x0_mode or "equilibrium", altitude_ft=altitude_ft,
        airspeed_fps=airspeed_fps, substeps=substeps,
        max_iter=max_iter or (spec.max_iter if spec else 50),
        tol=tol or (spec.tol if spec else 1e-4),
        method=method or (spec.optimizer if spec else "gauss-newton"),
        jit=compiled, multistart=multistart, seed=seed, progress=progress,
        estimator=estimator or (spec.method if spec else "oem"),
        method_options=(spec.method_options.get(estimator or spec.method, {}) if spec else {}))
    return res, prob, compiled


# ------------------------------------------------------------------------------------------
# several FFAD logs in one estimate (e.g. a campaign flown at several speeds)
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FFADLogsIdentification:
    """Joint estimate from several FFAD logs (:func:`identify_ffad_logs`)."""

    result: object                   # engine.EstimationResult (Cramer-Rao and colour-corrected covariance)
    data: tuple                      # ffad.LogData per log, in the order given
    segment_names: tuple[str, ...]   # per-log suffix of x0_<state>[<name>]
    substeps: int
    build_s: float
    problem: object                  # segments.SegmentedProblem (reusable)
    start: dict
    compiled: bool
    notes: tuple[str, ...] = ()
    #: the gust-state form (:data:`.noise.GUST_MODELS`) or None (no gust state), and the
    #: fixed scale length (ft) of a Dryden gust (None: L_w(h) of MIL-HDBK-1797)
    gust: str | None = None
    gust_scale_ft: float | None = None


def _segment_names(logs) -> tuple[str, ...]:
    import re

    names = []
    for i, lg in enumerate(logs):
        src = getattr(lg, "source", None)
        stem = re.sub(r"[^A-Za-z0-9_.\-]", "_", src.stem) if src is not None else ""
        names.append(stem or f"log{i + 1}")
    if len(set(names)) != len(names):
        names = [f"{n}_{i + 1}" for i, n in enumerate(names)]
    return tuple(names)


def check_units(logs, names, outputs) -> None:
    """InputError when a fitted output's magnitudes contradict its unit suffix
    (:func:`ffad_opt.flightlog.schema.unit_slips`): a fit to it would only report "poor fit"."""
    from ffad_opt.errors import InputError
    from ffad_opt.flightlog.schema import unit_slips

    for lg, nm in zip(logs, names):
        slips = unit_slips(lg, outputs)
        if slips:
            raise InputError(f"{lg.source if lg.source is not None else nm}: {slips[0]}")


UNCOMMON_NOTE = "not in every log, not fitted"


def uncommon_channel_notes(logs, names, outputs) -> list[str]:
    """One note per set of output channels that some logs have and others lack (so they are
    not fitted): which channels, in which logs, missing from which."""
    from .family import OUTPUTS

    groups: dict[tuple, list[str]] = {}
    for o in OUTPUTS:
        have = tuple(nm for lg, nm in zip(logs, names) if o in lg.channels)
        if o not in outputs and have and len(have) < len(logs):
            groups.setdefault(have, []).append(o)
    out = []
    for have, chans in groups.items():
        lack = [nm for nm in names if nm not in have]
        out.append(f"{UNCOMMON_NOTE}: {', '.join(chans)} (in {', '.join(have)}; dropped because "
                   f"{', '.join(lack)} {'lacks' if len(lack) == 1 else 'lack'} {'it' if len(chans) == 1 else 'them'})")
    return out


def identify_ffad_logs(logs, vehicle, *, free: Sequence[str], outputs: Sequence[str] | None = None,
                       weights: dict | None = None, bounds: dict | None = None, start: dict | None = None,
                       fixed: dict | None = None, estimate_x0: Sequence[str] = ("V", "h"),
                       output_bias: Sequence[str] = (), substeps: int | None = None, max_iter: int = 50,
                       tol: float = 1e-4, optimizer: str = "gauss-newton", jit: str = "auto",
                       simulators: dict | None = None, method: str = "oem",
                       method_options: dict | None = None, gust_state: bool | None = None,
                       gust: str | None = None, information_at: dict | None = None,
                       information_R=None, information_point: bool = False) -> FFADLogsIdentification:
    """Output-error estimate of the common vehicle parameters ``free`` from several FFAD logs
    (paths or :class:`~ffad_opt.flightlog.FlightLog` s), each flown at its own condition.

    Every log is a segment of one :class:`~ffad_opt.identify.core.segments.SegmentedProblem`: its own
    parameter-consistent equilibrium initial state at its first sample (:mod:`.family`), its own
    estimated initial airspeed and altitude (``x0_V[<log>]``, ``x0_h[<log>]``) and biases,
    one noise covariance ``R`` for all.  The logs must have a thrust channel (a held thrust
    would be a per-log unknown).  ``simulators`` (a dict, filled and reused) caches the
    segment simulators by ``(dt, samples)``.  The result has the Cramer-Rao and the
    colour-corrected covariance (:func:`~ffad_opt.identify.core.engine.estimate_problem`).

    ``method``: ``"oem"`` (output error) or any method of :mod:`.methods` with its
    ``method_options`` table.  ``"fem"`` (filter error, for turbulent logs): common parameters,
    process noise ``F`` and ``R``, per log its equilibrium initial state (exact sensitivities)
    and its own steady-state gain.  ``gust_state`` (default: with ``"fem"``) adds the vertical
    gust as a state (:func:`.noise.ffad_gust_model`), its initial value estimated per log
    (``x0_w_gn[<log>]``) and its process noise ``F12_12`` free (unless ``method_options`` give
    ``F`` entries); ``gust`` (or ``method_options["gust"]``; default ``"dryden"``) its form:
    ``"dryden"`` (first order, time constant ``L_w / V``, ``F12_12`` = sigma_w in ft/s; the
    initial pitch attitude ``x0_theta[<log>]`` estimated too; ``method_options["gust_scale_ft"]``
    fixes ``L_w``) or ``"random-walk"`` (``x0_w_g``, ``F12_12`` in ft/s^2/sqrt(Hz), the
    model before issue 14).  Without a gust state the ``F`` defaults are
    :func:`.noise.default_ffad_noise` (``F22`` on alpha_dot, ``F44`` on q_dot).

    ``information_at`` (every estimated quantity by name, e.g. an estimate's values with some
    more ``free`` parameters at their vehicle values): no estimate; the problem is built and
    ``(names, M)`` returned, the information matrix at that point with the noise covariance
    ``information_R`` (:func:`ffad_opt.identify.core.consider.information_matrix`; what the consider covariance uses);
    with ``information_point`` the problem frozen there instead
    (:class:`~ffad_opt.identify.core.information.LinearisationPoint`; what the prior update uses).
    """
    import time

    import numpy as np

    from ffad_opt.eom import STATE_NAMES, build_model
    from ffad_opt.errors import IdentificationError, InputError
    from ffad_opt.flightlog import FlightLog, read_log
    from ffad_opt.trim import Trimmer
    from ffad_opt.vehicle import PARAMETER_NAMES

    from ...core.engine import estimate_problem
    from .family import OUTPUTS, build_ffad_simulator, check_names, default_substeps, ffad_model, log_data
    from ...core.segments import Segment, build_segmented

    t0 = time.perf_counter()
    logs = [lg if isinstance(lg, FlightLog) else read_log(lg) for lg in logs]
    if not logs:
        raise InputError("no flight logs given")
    free = tuple(free)
    if not free:
        raise IdentificationError("nothing to estimate: no free parameters")
    check_problem_names(None, free, outputs)
    from ffad_opt.timing import timing_names
    from ffad_opt.vehicle import SURFACES

    common = PARAMETER_NAMES + timing_names(SURFACES)   # vehicle parameters and timing elements
    bad = [n for n in free if n not in common]
    if bad:
        raise IdentificationError(f"{', '.join(bad)}: only vehicle parameters and timing elements are common "
                                  "to several logs")
    check_names(list(start or {}) + list(fixed or {}) + list(bounds or {}), common)
    estimate_x0 = tuple(estimate_x0)
    check_names(estimate_x0, STATE_NAMES, "state")
    bad = [s for s in estimate_x0 if s not in ("V", "q", "h")]
    if bad:
        raise IdentificationError(f"initial state(s) {', '.join(bad)} come from the equilibrium; estimate only V, q, h")
    vals = {k: v for k, v in {**dict(fixed or {}), **dict(start or {})}.items() if k in PARAMETER_NAMES}
    v_start = vehicle.with_params(vals, note="identification start") if vals else vehicle
    names = _segment_names(logs)
    notes = []
    if outputs is None:
        outputs = tuple(o for o in OUTPUTS if all(o in lg.channels for lg in logs))
    notes.extend(uncommon_channel_notes(logs, names, outputs))
    check_units(logs, names, outputs)
    trimmer = Trimmer(build_model(v_start), v_start.elevator)
    data = []
    for lg, nm in zip(logs, names):
        try:
            d = log_data(lg, v_start, outputs, trimmer=trimmer)
        except (InputError, IdentificationError) as exc:
            raise type(exc)(f"log {nm!r}: {exc}") from None
        if not d.thrust_logged:
            raise IdentificationError(f"log {nm!r} has no thrust channel: several-log estimation needs the "
                                      "thrust of every log (a held thrust would be a per-log unknown)")
        data.append(d)
    sims = {} if simulators is None else simulators
    gust_state = (method == "fem") if gust_state is None else bool(gust_state)
    method_options = dict(method_options or {})
    gust_opt, scale_ft = method_options.pop("gust", None), method_options.pop("gust_scale_ft", None)
    if method == "fem":   # the exactly sampled filter: the elastic modes are fast against the log rate
        method_options.setdefault("riccati", FEM_RICCATI)
    gust = (gust or gust_opt or "dryden") if gust_state else None
    if gust_state:
        from .noise import check_gust

        check_gust(gust, scale_ft)
    mkey = ("model", tuple(sorted(v_start.params.items())), gust_state, gust, scale_ft)
    if mkey not in sims:
        if gust_state:
            from .noise import ffad_gust_model

            sims[mkey] = ffad_gust_model(v_start, gust=gust, scale_ft=scale_ft)
        else:
            sims[mkey] = ffad_model(v_start, "lbf")  # every log has its thrust (checked above)
    model = sims[mkey]
    from ffad_opt.flightlog import surface_columns

    from .timing import timing_setup, with_timing

    kinds = {surface_columns(lg) for lg in logs}
    if len(kinds) > 1:
        raise IdentificationError("the logs disagree on their surface columns (some commands, some measured "
                                  "deflections: '# surface_columns:'); give logs of one kind")
    dt_min = min(float(d.t[1] - d.t[0]) for d in data)
    tsetup = timing_setup(v_start, SURFACES, outputs or data[0].outputs, free, dt_min, kinds == {"commands"},
                          start, fixed, bounds)
    notes += list(tsetup.notes)
    steady = None
    if not tsetup.empty:
        tkey = ("timing", mkey, tsetup.plan, tuple(sorted(tsetup.values.items())))
        if tkey not in sims:
            sims[tkey] = with_timing(model, tsetup)
        model, steady = sims[tkey]
        mkey = tkey
    x0_extra = {}
    if gust_state:
        from .noise import DRYDEN_X0, gust_state_name

        gs = gust_state_name(gust)
        estimate_x0 = estimate_x0 + (gs,) + (tuple(s for s in DRYDEN_X0 if s not in estimate_x0)
                                             if gust == "dryden" else ())
        x0_extra = {gs: 0.0}
    keep_theta = "theta" in estimate_x0
    n_theta = len(free) + len(logs) * (len(estimate_x0) + len(tuple(output_bias)))
    compiled = use_jit(jit, sum(len(d.t) for d in data), n_theta)
    nsub = None
    segments = []
    for d, nm in zip(data, names):
        dt = float(d.t[1] - d.t[0])
        ns = max(default_substeps(v_start.params, dt), tsetup.substeps(dt)) if substeps is None else int(substeps)
        nsub = ns if nsub is None else max(nsub, ns)
        key = (mkey, round(dt, 12), len(d.t), ns, free, estimate_x0, compiled)
        if key not in sims:
            sims[key] = build_ffad_simulator(model, dt, len(d.t), free, len(estimate_x0), substeps=ns,
                                             jit=compiled, notes=notes, steady=steady, keep_theta=keep_theta)
        sim = sims[key]
        segments.append(Segment(nm, d.t, d.U, d.Z, x0="estimate" if estimate_x0 else "fixed",
                                x0_values={**dict(zip(STATE_NAMES, map(float, d.trim.x))), **x0_extra,
                                           **{n: 0.0 for n in tsetup.plan.state_names}},   # from the equilibrium
                                estimate_x0=estimate_x0, output_bias=tuple(output_bias), simulator=sim))
    bnds = {**{k: tuple(v) for k, v in tsetup.bounds.items()},
            **{k: tuple(v) for k, v in (bounds or {}).items() if k in free and k not in tsetup.bounds}}
    prob = build_segmented(model, segments, free, outputs=outputs, weights=weights, bounds=bnds or None)
    build_s = time.perf_counter() - t0
    st = {k: float(v_start.params[k] if k in v_start.params else tsetup.values[k]) for k in free}
    if information_at is not None:
        from ...core.information import information_matrix

        fem_opts = None
        if method == "fem":
            fem_opts = dict(method_options)
            if not any(k.startswith("F") for k in fem_opts):
                from .noise import GUST_NOISE, default_ffad_noise, gust_noise_start

                fem_opts.update({GUST_NOISE: gust_noise_start(gust)} if gust_state else default_ffad_noise(
                    model.states, prob.outputs, [d.Z for d in data], [float(d.t[1] - d.t[0]) for d in data]))
        elif method != "oem":
            raise IdentificationError(f"information at a point: method {method!r} (oem or fem only)")
        if information_point:
            from ...core.information import linearisation_point

            return linearisation_point(prob, method, information_at, information_R, fem_opts)
        return information_matrix(prob, method, information_at, information_R, fem_opts)
    if method == "oem":
        res = estimate_problem(prob, st, max_iter=max_iter, tol=tol, optimizer=optimizer)
    else:
        from .noise import default_ffad_noise
        from ...methods import run_method

        opts = dict(method_options)
        if method == "fem" and not any(k.startswith("F") for k in opts):
            from .noise import GUST_NOISE, gust_noise_start

            opts.update({GUST_NOISE: gust_noise_start(gust)} if gust_state else default_ffad_noise(
                model.states, prob.outputs, [d.Z for d in data], [float(d.t[1] - d.t[0]) for d in data]))
        if method == "fem" and "jit" not in opts:   # the filter recursion's own compile decision
            opts["jit"] = use_jit(jit, sum(len(d.t) for d in data), n_theta * FEM_JIT_WEIGHT)
        from .noise import GUST_NOISE, calm_fem_message, calm_fem_note

        try:
            res = run_method(method, prob, st, opts, max_iter=max_iter, tol=tol, optimizer=optimizer)
        except IdentificationError as exc:
            if method != "fem" or "Riccati" not in str(exc):
                raise
            raise IdentificationError(calm_fem_message(logs, exc)) from None

        if method == "fem" and GUST_NOISE in res.names and res.values[res.names.index(GUST_NOISE)] == 0.0:
            notes.append(calm_fem_note(logs))
    return FFADLogsIdentification(res, tuple(data), names, int(nsub), build_s, prob, st, compiled, tuple(notes),
                                  gust, float(scale_ft) if scale_ft is not None else None)
