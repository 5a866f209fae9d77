"""Output-error problem files (TOML): load, validate, run.

A problem file names a model (``model = "hfb320"``: a model file ``problems/models/hfb320.toml``,
a plug-in of the group ``ffad_opt.models`` such as ``"ffad"``; or its own ``[model]`` table of
equations, :mod:`.model_file`), where the flight
record is and which columns feed the model inputs and outputs, the parameters with start
values, free flags and bounds, the initial state, the fitted outputs and weights, and the
estimator settings.  The schema is model-agnostic: parameter, state, input and output names
are checked against the model only when the problem is run.  See ``docs/identification.md``.

Every unknown key raises :class:`~ffad_opt.errors.InputError` naming the file and the dotted
key; so do missing required keys and values of the wrong type.  Model ``"vehicle-linear"``
(:mod:`ffad_opt.identify.models.aeroelastic.linear`) adds ``[reference]``, ``[conditioning]`` and ``start = "vehicle"``.

Size: ~520 lines, one concept (the problem-file schema: every table is parsed and checked
here, so that one file gives one complete set of one-line messages); running is a few
functions at the end.
"""
from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from ffad_opt.errors import IdentificationError, InputError

from .data import load_problem_data

__all__ = [
    "ParameterSpec",
    "DataSpec",
    "OEProblemSpec",
    "load_problem",
    "problems_dir",
    "shared_dir",
    "default_model_factories",
    "problem_model",
    "load_problem_data",
    "run_problem",
]

_ROOTS = ("shared", "problem", "absolute")
_FORMATS = ("columns", "csv", "mat")
_OPTIMIZERS = ("gauss-newton", "levenberg-marquardt")
_STARTS = ("given", "equation-error", "robust")


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    start: float
    free: bool = True
    lower: float = -math.inf
    upper: float = math.inf
    unit: str = ""           # optional: the parameter's unit, reported with the estimate


@dataclass(frozen=True)
class DataSpec:
    file: str
    root: str = "shared"
    format: str = "columns"
    dt: float | None = None
    time_column: int | str | None = None
    #: signal -> 1-based column (columns / mat), header name (csv), or a
    #: :class:`~.fvsysid.Signal` (scaled column / linear combination of columns)
    inputs: Mapping[str, int | str] = field(default_factory=dict)
    outputs: Mapping[str, int | str] = field(default_factory=dict)
    #: MATLAB variable of a .mat record (format "mat"; default: named like the file)
    variable: str | None = None


@dataclass(frozen=True)
class OEProblemSpec:
    """A validated problem file."""

    path: Path
    name: str
    model: str
    description: str
    data: DataSpec
    parameters: tuple[ParameterSpec, ...]
    x0: Mapping[str, float]
    estimate_x0: tuple[str, ...]
    outputs: tuple[str, ...]
    weights: Mapping[str, float]
    output_bias: tuple[str, ...]
    #: estimation method (:data:`~.methods.METHODS`) and the optimizer of its loop
    method: str = "oem"
    optimizer: str = "gauss-newton"
    #: ``[[segments]]`` (:class:`~.segments.SegmentSpec`); empty: one record (data.file)
    segments: tuple = ()
    #: the method tables ``[fem]`` / ``[stabilized]`` / ``[multiple-shooting]`` as dicts
    method_options: Mapping[str, Any] = field(default_factory=dict)
    max_iter: int = 50
    tol: float = 1e-4
    start_mode: str = "given"
    integration: str = "rk4"
    input_interpolation: str = "mean"
    noise_covariance: str = "diagonal"
    #: ``[outputs] units = { V = "m/s", ... }`` (optional): the unit of each output in the
    #: record, printed with the residual RMS
    output_units: Mapping[str, str] = field(default_factory=dict)
    #: ``[reference]`` (model ``"vehicle-linear"``: vehicle, airspeed_fps, altitude_ft;
    #: :mod:`ffad_opt.identify.models.aeroelastic.linear`) as given, checked when the problem is run
    reference: Mapping[str, Any] = field(default_factory=dict)
    #: ``[conditioning]`` (:class:`~.conditioning.Conditioning`; default: none)
    conditioning: Any = None
    #: the model as data (``[model]`` table / model file, :class:`~.model_file.ModelDefinition`); None: a plug-in
    model_definition: Any = None

    @property
    def free(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters if p.free)

    @property
    def start(self) -> dict[str, float]:
        return {p.name: p.start for p in self.parameters if p.free}

    @property
    def fixed(self) -> dict[str, float]:
        return {p.name: p.start for p in self.parameters if not p.free}

    @property
    def bounds(self) -> dict[str, tuple[float, float]]:
        return {p.name: (p.lower, p.upper) for p in self.parameters
                if p.free and (p.lower > -math.inf or p.upper < math.inf)}

    def estimate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for :func:`ffad_opt.identify.core.engine.estimate` (besides the data)."""
        return dict(free=self.free, start=self.start, bounds=self.bounds or None,
                    x0=dict(self.x0) if self.x0 else None, fixed=self.fixed,
                    estimate_x0=self.estimate_x0, output_bias=self.output_bias,
                    max_iter=self.max_iter, tol=self.tol, method=self.optimizer,
                    outputs=self.outputs, weights=dict(self.weights) or None)

    def data_path(self, shared: str | Path | None = None) -> Path:
        """Absolute path of the flight record (``shared`` overrides the shared directory)."""
        f = Path(self.data.file)
        if self.data.root == "absolute" or f.is_absolute():
            return f
        if self.data.root == "problem":
            return (self.path.parent / f).resolve()
        base = Path(shared) if shared is not None else shared_dir(self.path)
        if base is None:
            raise InputError(f"{self.path}: data.root = 'shared' but no shared directory found "
                             "(set FFAD_SHARED or place 'shared' next to the repository)")
        return base / f

    def record_paths(self, shared: str | Path | None = None) -> tuple[Path, ...]:
        """Every flight record the file names (``data.file`` and each ``[[segments]]`` file), as
        paths; one whose shared directory cannot be found is left out (reading it fails later
        with its own message).  The ``identify`` command never overwrites any of them."""
        entries = [(self.data.file, self.data.root)]
        entries += [(s.file or self.data.file, s.root or self.data.root) for s in self.segments]
        out: list[Path] = []
        for file, root in entries:
            if not file:
                continue
            one = dataclasses.replace(self, data=dataclasses.replace(self.data, file=file, root=root), segments=())
            try:
                p = one.data_path(shared)
            except InputError:
                continue
            if p not in out:
                out.append(p)
        return tuple(out)


# --------------------------------------------------------------------------------------------
# locating files
# --------------------------------------------------------------------------------------------
def problems_dir() -> Path:
    """Directory of the installed problem files (``problems/`` of the repository)."""
    import ffad_opt.problems as _p

    return Path(_p.__file__).resolve().parent


def shared_dir(near: str | Path | None = None) -> Path | None:
    """``$FFAD_SHARED`` if set, else the first directory ``shared`` beside a parent of ``near``
    (default: the repository), i.e. ``<repo>/../shared``; None when there is none."""
    env = os.environ.get("FFAD_SHARED")
    if env:
        return Path(env)
    start = Path(near).resolve() if near is not None else problems_dir()
    for parent in [start, *start.parents]:
        cand = parent / "shared"
        if cand.is_dir():
            return cand
    return None


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------
class _Checker:
    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, msg: str) -> InputError:
        return InputError(f"{self.path}: {key}: {msg}")

    def keys(self, table: Mapping, prefix: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()):
        if not isinstance(table, Mapping):
            raise self.fail(prefix, f"must be a table, got {type(table).__name__}")
        for k in table:
            if k not in allowed:
                dotted = f"{prefix}.{k}" if prefix else k
                raise InputError(f"{self.path}: unknown key {dotted!r}; valid keys"
                                 f"{' in [' + prefix + ']' if prefix else ''}: {', '.join(allowed)}")
        for k in required:
            if k not in table:
                raise InputError(f"{self.path}: missing required key "
                                 f"{(prefix + '.' if prefix else '') + k!r}")

    def num(self, v, key: str, finite: bool = True) -> float:
        """A number; ``finite``: not NaN or infinite (else: not NaN, e.g. a bound)."""
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(key, f"must be a number, got {v!r}")
        v = float(v)
        if math.isnan(v) or (finite and math.isinf(v)):
            raise self.fail(key, f"must be a finite number, got {v}")
        return v

    def int_(self, v, key: str, minimum: int | None = None) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"must be an integer, got {v!r}")
        if minimum is not None and v < minimum:
            raise self.fail(key, f"must be >= {minimum}, got {v}")
        return int(v)

    def str_(self, v, key: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(v, str):
            raise self.fail(key, f"must be a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.fail(key, f"must be one of {', '.join(choices)}; got {v!r}")
        return v

    def names(self, v, key: str) -> tuple[str, ...]:
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise self.fail(key, f"must be a list of names, got {v!r}")
        if len(set(v)) != len(v):
            raise self.fail(key, f"duplicate names in {v}")
        return tuple(v)


def load_problem(source: str | Path) -> OEProblemSpec:
    """Load a problem TOML: a path, or a name under ``problems/`` such as ``"hfb320/oem"``."""
    path = Path(source)
    if not path.suffix and not path.exists():
        path = problems_dir() / f"{source}.toml"
    if not path.is_file():
        raise InputError(f"problem file {source!s} not found (looked for {path})")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: invalid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text (UTF-8) TOML problem file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if isinstance(raw, dict) and "vehicle" in raw and "problem" not in raw:
        raise InputError(f"{path}: a vehicle data file, not a problem file; give it as --vehicle {source}")
    c = _Checker(path)
    from .segments import METHOD_TABLES, parse_method_tables, parse_segments

    c.keys(raw, "", ("problem", "data", "initial_state", "parameters", "outputs", "estimation",
                     "segments", "model", "reference", "conditioning") + METHOD_TABLES,
           ("problem", "data", "parameters"))

    pr = raw["problem"]
    c.keys(pr, "problem", ("name", "model", "description"), ("name",) if "model" in raw else ("name", "model"))
    name = c.str_(pr["name"], "problem.name")
    from .model_file import check_problem_parameters, problem_model_definition
    definition = problem_model_definition(raw, path, c.fail)
    model = c.str_(pr["model"], "problem.model") if "model" in pr else definition.name
    description = c.str_(pr.get("description", ""), "problem.description")

    d = raw["data"]
    c.keys(d, "data", ("file", "root", "format", "dt", "time_column", "inputs", "outputs", "variable"),
           ("inputs", "outputs") if "segments" in raw else ("file", "inputs", "outputs"))
    fmt = c.str_(d.get("format", "columns"), "data.format", _FORMATS)

    def _col(v, key):
        if fmt in ("columns", "mat"):
            if isinstance(v, Mapping) and not key.endswith("time_column"):
                from .records import signal_from_spec

                return signal_from_spec(v, f"{path}: {key}")
            return c.int_(v, key, 1)
        if isinstance(v, Mapping):   # {column = "q_radps", unit = "rad/s"}: converted on reading
            from .record_units import column_from_spec

            return column_from_spec(v, f"{path}: {key}")
        return c.str_(v, key)

    for sub in ("inputs", "outputs"):
        if not isinstance(d[sub], Mapping) or not d[sub]:
            raise c.fail(f"data.{sub}", "must be a non-empty table name = column")
    data = DataSpec(
        file=c.str_(d["file"], "data.file") if "file" in d else "",
        root=c.str_(d.get("root", "shared"), "data.root", _ROOTS),
        format=fmt,
        dt=None if "dt" not in d else c.num(d["dt"], "data.dt"),
        time_column=None if "time_column" not in d else _col(d["time_column"], "data.time_column"),
        inputs=types.MappingProxyType({k: _col(v, f"data.inputs.{k}") for k, v in d["inputs"].items()}),
        outputs=types.MappingProxyType({k: _col(v, f"data.outputs.{k}") for k, v in d["outputs"].items()}),
        variable=None if "variable" not in d else c.str_(d["variable"], "data.variable"),
    )
    if data.variable is not None and fmt != "mat":
        raise c.fail("data.variable", f"only for data.format = 'mat', not {fmt!r}")
    if data.dt is not None and not data.dt > 0:
        raise c.fail("data.dt", f"must be positive, got {data.dt}")

    ini = raw.get("initial_state", {})
    c.keys(ini, "initial_state", ("values", "estimate"))
    vals = ini.get("values", {})
    if not isinstance(vals, Mapping):
        raise c.fail("initial_state.values", "must be a table state = value")
    x0 = {k: c.num(v, f"initial_state.values.{k}") for k, v in vals.items()}
    est_x0 = c.names(ini.get("estimate", []), "initial_state.estimate")
    for s in est_x0:
        if x0 and s not in x0:
            raise c.fail("initial_state.estimate", f"state {s!r} has no entry in initial_state.values")

    params_raw = raw["parameters"]
    if not isinstance(params_raw, Mapping) or not params_raw:
        raise c.fail("parameters", "must be a non-empty table name = {start = ...}")
    params = []
    for pname, spec in params_raw.items():
        key = f"parameters.{pname}"
        if isinstance(spec, (int, float)) and not isinstance(spec, bool):
            spec = {"start": spec}
        c.keys(spec, key, ("start", "free", "bounds", "unit"), ("start",))
        free = spec.get("free", True)
        if not isinstance(free, bool):
            raise c.fail(f"{key}.free", f"must be true or false, got {free!r}")
        lo, hi = -math.inf, math.inf
        if "bounds" in spec:
            b = spec["bounds"]
            if not isinstance(b, list) or len(b) != 2:
                raise c.fail(f"{key}.bounds", f"must be [lower, upper], got {b!r}")
            lo = c.num(b[0], f"{key}.bounds[0]", finite=False)   # -inf / inf: unbounded
            hi = c.num(b[1], f"{key}.bounds[1]", finite=False)
            if not lo < hi:
                raise c.fail(f"{key}.bounds", f"lower {lo} must be below upper {hi}")
        if spec["start"] == "vehicle":   # model vehicle-linear: the vehicle file's value (nan here)
            if model != "vehicle-linear":
                raise c.fail(f"{key}.start", "'vehicle' is a start value of problem.model = 'vehicle-linear' only")
            start = math.nan
        else:
            start = c.num(spec["start"], f"{key}.start")
        if not (math.isnan(start) or lo <= start <= hi):
            raise c.fail(f"{key}.start", f"start {start} lies outside bounds [{lo}, {hi}]")
        unit = c.str_(spec["unit"], f"{key}.unit") if "unit" in spec else ""
        params.append(ParameterSpec(pname, start, free, lo, hi, unit))
    if not any(p.free for p in params) and not est_x0:
        raise c.fail("parameters", "no parameter is free")
    if definition is not None:
        check_problem_parameters(definition, params, path, c.fail)

    out = raw.get("outputs", {})
    c.keys(out, "outputs", ("fit", "weights", "bias", "units"))
    fit = c.names(out["fit"], "outputs.fit") if "fit" in out else tuple(data.outputs)
    if not fit:
        raise c.fail("outputs.fit", "empty list: name at least one output of data.outputs to fit")
    for o in fit:
        if o not in data.outputs:
            raise c.fail("outputs.fit", f"output {o!r} has no column in data.outputs")
    w = out.get("weights", {})
    if not isinstance(w, Mapping):
        raise c.fail("outputs.weights", "must be a table output = weight")
    weights = {}
    for k, v in w.items():
        if k not in fit:
            raise c.fail(f"outputs.weights.{k}", f"output {k!r} is not in outputs.fit {list(fit)}")
        weights[k] = c.num(v, f"outputs.weights.{k}")
        if weights[k] < 0:
            raise c.fail(f"outputs.weights.{k}", f"must be >= 0, got {weights[k]}")
    if set(weights) >= set(fit) and not any(weights[o] > 0 for o in fit):
        raise c.fail("outputs.weights", "every fitted output has weight 0: nothing would be fitted")
    bias = c.names(out.get("bias", []), "outputs.bias")
    for o in bias:
        if o not in fit:
            raise c.fail("outputs.bias", f"output {o!r} is not in outputs.fit")
    units_in = out.get("units", {})
    if not isinstance(units_in, Mapping):
        raise c.fail("outputs.units", "must be a table output = \"unit\"")
    units = {}
    for k, v in units_in.items():
        if k not in data.outputs:
            raise c.fail(f"outputs.units.{k}", f"output {k!r} has no column in data.outputs")
        units[k] = c.str_(v, f"outputs.units.{k}")

    segments = parse_segments(raw.get("segments"), path, _ROOTS, data.file or None)
    est = raw.get("estimation", {})
    c.keys(est, "estimation", ("method", "optimizer", "integration", "input_interpolation",
                               "noise_covariance", "max_iter", "tol", "start"))
    from ..methods import parse_method

    method, legacy = parse_method(c.str_(est.get("method", "oem"), "estimation.method"),
                                  f"{path}: estimation.method")
    optimizer = c.str_(est.get("optimizer", legacy or "gauss-newton"), "estimation.optimizer", _OPTIMIZERS)
    if legacy and "optimizer" in est and optimizer != legacy:
        raise c.fail("estimation.optimizer", f"{optimizer!r} contradicts estimation.method = {legacy!r}")
    from .conditioning import parse_conditioning

    ref = raw.get("reference", {})
    if not isinstance(ref, Mapping):
        raise c.fail("reference", "must be a table")
    conditioning = parse_conditioning(raw.get("conditioning"), str(path))
    tol = c.num(est.get("tol", 1e-4), "estimation.tol")
    if not tol > 0:
        raise c.fail("estimation.tol", f"must be positive, got {tol}")
    return OEProblemSpec(
        reference=types.MappingProxyType(dict(ref)), conditioning=conditioning,
        path=path.resolve(), name=name, model=model, description=description, data=data,
        parameters=tuple(params), x0=types.MappingProxyType(x0), estimate_x0=est_x0,
        outputs=fit, weights=types.MappingProxyType(weights), output_bias=bias,
        output_units=types.MappingProxyType(units),
        method=method, optimizer=optimizer, segments=segments,
        method_options=types.MappingProxyType(parse_method_tables(raw, path)),
        max_iter=c.int_(est.get("max_iter", 50), "estimation.max_iter", 1),
        tol=tol,
        start_mode=c.str_(est.get("start", "given"), "estimation.start", _STARTS),
        integration=c.str_(est.get("integration", "rk4"), "estimation.integration", ("rk4",)),
        input_interpolation=c.str_(est.get("input_interpolation", "mean"),
                                   "estimation.input_interpolation", ("mean",)),
        noise_covariance=c.str_(est.get("noise_covariance", "diagonal"),
                                "estimation.noise_covariance", ("diagonal",)),
        model_definition=definition,
    )


# --------------------------------------------------------------------------------------------
# running
# --------------------------------------------------------------------------------------------
def default_model_factories() -> dict[str, Callable[[], Any]]:
    """Model name -> zero-argument factory returning an ``OutputErrorModel``: the built-in model
    files (``problems/models/``) and the plug-ins of the problem-file pipeline
    (:mod:`.model_registry`; the vehicle family has its own pipeline and is not listed)."""
    from .model_file import builtin_model_names, load_model_file
    from .model_registry import load_plugin, plugin_names

    out: dict[str, Callable[[], Any]] = {}
    for name in plugin_names():
        plugin = load_plugin(name)
        if plugin is not None and plugin.pipeline == "problem":
            out[name] = plugin.build
    for name in builtin_model_names():   # a built-in model file wins over a plug-in of its name
        out[name] = (lambda n: lambda: load_model_file(n).build())(name)
    return out


def problem_model(spec: OEProblemSpec, factories: Mapping[str, Callable[[], Any]] | None = None):
    """The ``OutputErrorModel`` of ``spec``: ``factories`` (by name) first, then its model
    definition (``[model]`` table or model file), then the plug-ins; InputError naming the known
    models when there is none."""
    if factories and spec.model in factories:
        return factories[spec.model]()
    if spec.model_definition is not None:
        return spec.model_definition.build()
    from .model_registry import known_model_names, load_plugin

    plugin = load_plugin(spec.model)
    if plugin is None or plugin.pipeline != "problem":
        what = ("is the aeroelastic vehicle family, identified from its flight logs (ffad-opt identify LOG.csv)"
                if plugin is not None else None)
        if what is None:
            raise InputError(f"{spec.path}: problem.model: unknown model {spec.model!r}; "
                             f"known: {', '.join(known_model_names())}")
        raise InputError(f"{spec.path}: problem.model: model {spec.model!r} {what}")
    return plugin.build()


def run_problem(spec: OEProblemSpec | str | Path, shared: str | Path | None = None,
                factories: Mapping[str, Callable[[], Any]] | None = None, **overrides):
    """Load the record, build the model and run the estimator; returns an ``EstimationResult``.

    ``overrides`` replace :meth:`OEProblemSpec.estimate_kwargs` entries (e.g. ``tol=1e-10``,
    ``jit=True``, ``simulator=...``).
    """
    from ..core.engine import estimate
    from ..methods.equation_error.estimate import equation_error_start, robust_estimate

    if not isinstance(spec, OEProblemSpec):
        spec = load_problem(spec)
    if spec.segments or spec.method != "oem":
        from .segments import run_spec

        model = overrides.pop("model", None)
        if model is None:
            model = problem_model(spec, factories)
        if "method" in overrides:
            overrides["optimizer"] = overrides.pop("method")
        return run_spec(spec, model, shared, **overrides)[0]
    model = overrides.pop("model", None) or problem_model(spec, factories)
    inputs = tuple(spec.data.inputs)
    if set(inputs) != set(model.inputs):
        raise IdentificationError(f"{spec.path}: data.inputs {list(inputs)} must name exactly the model "
                                  f"inputs {list(model.inputs)}")
    t, u, y = load_problem_data(spec, shared)
    u = u[:, [inputs.index(n) for n in model.inputs]]
    kw = spec.estimate_kwargs()
    start_mode = overrides.pop("start_mode", spec.start_mode)
    kw.update(overrides)
    if start_mode == "robust":
        return robust_estimate(model, t, u, y, **kw)
    if start_mode == "equation-error":
        ee = equation_error_start(model, u, y, kw.get("outputs"))
        kw["start"] = {**(kw.get("start") or {}), **{k: v for k, v in ee.items() if k in kw["free"]}}
    # the problem is built here (as estimate would) so that the unstable-plant warnings of
    # output error (stability.with_stability_warnings) can be checked on it
    from ..core.oeproblem import setup
    from ..core.stability import with_stability_warnings

    if kw.get("problem") is None:
        keys = ("x0", "fixed", "estimate_x0", "output_bias", "outputs", "weights", "bounds", "simulator", "jit")
        kw["problem"] = setup(model, t, u, y, kw["free"], **{k: kw.pop(k) for k in keys if k in kw})
    return with_stability_warnings(kw["problem"], estimate(model, t, u, y, **kw))
