"""Problem files with several records / time segments and an estimation method:
``[[segments]]`` parsing (:func:`parse_segments`), the method tables (``[fem]``,
``[stabilized]``, ``[multiple-shooting]``: :func:`parse_method_tables`), the segments' data
(:func:`load_segments`) and the run of such a problem (:func:`run_spec`).

Schema (see docs/identification.md)::

    [[segments]]
    name = "elv1"                      # default: the file stem (or seg<i>)
    file = "data/fvsysid/fAttasElv1.mat"   # default: data.file; same root/format/columns as [data]
    root = "shared"                    # default: data.root
    variable = "fAttasElv1"            # .mat only; default: data.variable / the file stem
    rows = [1, 626]                    # 1-based inclusive; default: all rows
    x0 = "first-sample"                # | "fixed" | "estimate"
    x0_values = { alpha = 0.0389, q = -0.0027 }   # fixed values / start values
    x0_from = "elv1"                   # x0 = first sample of another segment (TC11 book set-up)
    estimate_x0 = ["alpha"]            # x0 = "estimate": these states (default all)
    bias = ["q"]                       # per-segment output biases (default outputs.bias)

Without an ``x0`` key a segment takes ``[initial_state]``: ``estimate`` -> ``"estimate"`` of
those states, ``values`` -> ``"fixed"``, neither -> ``"first-sample"``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ffad_opt.errors import IdentificationError, InputError

__all__ = ["SegmentSpec", "SEGMENT_KEYS", "METHOD_TABLES", "parse_segments", "parse_method_tables",
           "segments_from_files", "check_distinct_data", "load_segments", "base_problem", "run_spec"]

SEGMENT_KEYS = ("name", "file", "root", "variable", "rows", "x0", "x0_values", "x0_from",
                "estimate_x0", "bias")
METHOD_TABLES = ("fem", "stabilized", "multiple-shooting")
_X0 = ("first-sample", "fixed", "estimate")


@dataclass(frozen=True)
class SegmentSpec:
    name: str
    file: str | None = None
    root: str | None = None
    variable: str | None = None
    rows: tuple[int, int] | None = None
    x0: str | None = None
    x0_values: Mapping[str, float] | None = None
    x0_from: str | None = None
    estimate_x0: tuple[str, ...] | None = None
    bias: tuple[str, ...] | None = None


def _fail(path, key, msg) -> InputError:
    return InputError(f"{path}: {key}: {msg}")


def _names(path, key, v) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v) or len(set(v)) != len(v):
        raise _fail(path, key, f"must be a list of distinct names, got {v!r}")
    return tuple(v)


def _str(path, key, v) -> str:
    if not isinstance(v, str) or not v:
        raise _fail(path, key, f"must be a non-empty string, got {v!r}")
    return v


def parse_segments(raw, path, roots: Sequence[str], data_file: str | None) -> tuple[SegmentSpec, ...]:
    """Validated ``[[segments]]`` (empty tuple when absent)."""
    if raw is None:
        return ()
    if not isinstance(raw, list) or not raw or not all(isinstance(s, Mapping) for s in raw):
        raise _fail(path, "segments", "must be a non-empty array of tables [[segments]]")
    out = []
    for i, s in enumerate(raw):
        key = f"segments[{i + 1}]"
        for k in s:
            if k not in SEGMENT_KEYS:
                raise InputError(f"{path}: unknown key {key}.{k!r}; valid keys: {', '.join(SEGMENT_KEYS)}")
        file = _str(path, f"{key}.file", s["file"]) if "file" in s else None
        if file is None and data_file is None:
            raise _fail(path, f"{key}.file", "missing (and no data.file to default to)")
        name = _str(path, f"{key}.name", s["name"]) if "name" in s else (
            Path(file).stem if file else f"seg{i + 1}")
        if any(c in name for c in "[] "):
            raise _fail(path, f"{key}.name", f"{name!r} must not contain spaces or brackets")
        root = s.get("root")
        if root is not None and root not in roots:
            raise _fail(path, f"{key}.root", f"must be one of {', '.join(roots)}; got {root!r}")
        rows = s.get("rows")
        if rows is not None:
            if (not isinstance(rows, list) or len(rows) != 2
                    or not all(isinstance(r, int) and not isinstance(r, bool) for r in rows)
                    or not 1 <= rows[0] <= rows[1]):
                raise _fail(path, f"{key}.rows", f"must be [first, last], 1-based, first <= last; got {rows!r}")
            rows = (int(rows[0]), int(rows[1]))
        x0 = s.get("x0")
        if x0 is not None and x0 not in _X0:
            raise _fail(path, f"{key}.x0", f"must be one of {', '.join(_X0)}; got {x0!r}")
        vals = s.get("x0_values")
        if vals is not None:
            if not isinstance(vals, Mapping) or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals.values()):
                raise _fail(path, f"{key}.x0_values", "must be a table state = number")
            bad = [k for k, v in vals.items() if not math.isfinite(v)]
            if bad:
                raise _fail(path, f"{key}.x0_values.{bad[0]}", f"must be a finite number, got {vals[bad[0]]}")
            vals = {k: float(v) for k, v in vals.items()}
        est = _names(path, f"{key}.estimate_x0", s["estimate_x0"]) if "estimate_x0" in s else None
        if est is not None and x0 not in (None, "estimate"):
            raise _fail(path, f"{key}.estimate_x0", f"needs x0 = 'estimate', not {x0!r}")
        x0_from = _str(path, f"{key}.x0_from", s["x0_from"]) if "x0_from" in s else None
        if x0_from is not None and (x0 not in (None, "first-sample") or vals is not None):
            raise _fail(path, f"{key}.x0_from", "goes with x0 = 'first-sample' and no x0_values")
        if x0 == "fixed" and vals is None:
            raise _fail(path, f"{key}.x0_values", "x0 = 'fixed' needs x0_values")
        out.append(SegmentSpec(name, file, root, _str(path, f"{key}.variable", s["variable"])
                               if "variable" in s else None, rows, x0, vals, x0_from, est,
                               _names(path, f"{key}.bias", s["bias"]) if "bias" in s else None))
    names = [s.name for s in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise _fail(path, "segments", f"duplicate segment names {', '.join(dup)} (give name = ...)")
    for i, s in enumerate(out):
        if s.x0_from is not None and s.x0_from not in names:
            raise _fail(path, f"segments[{i + 1}].x0_from", f"no segment {s.x0_from!r}; segments: {', '.join(names)}")
    return tuple(out)


def parse_method_tables(raw: Mapping, path) -> dict[str, dict]:
    """The method tables present (``{"fem": {...}}``), as plain dicts (each method's runner
    validates its own keys)."""
    out = {}
    for name in METHOD_TABLES:
        if name in raw:
            if not isinstance(raw[name], Mapping):
                raise _fail(path, name, "must be a table")
            out[name] = dict(raw[name])
    return out


def segments_from_files(spec, files: Sequence[str | Path]):
    """``spec`` with its data files replaced by ``files`` (the command line's DATA): one per
    ``[[segments]]`` entry in order, or, for a problem without segments, one segment per
    file (named by the file stems)."""
    files = [str(Path(f).resolve()) for f in files]
    if spec.segments:
        if len(files) != len(spec.segments):
            raise InputError(f"{len(files)} data files for the {len(spec.segments)} segments of "
                             f"{spec.path} ({', '.join(s.name for s in spec.segments)})")
        segs = tuple(dataclasses.replace(s, file=f, root="absolute") for s, f in zip(spec.segments, files))
    else:
        stems = [Path(f).stem for f in files]
        names = [st if stems.count(st) == 1 else f"{st}_{i + 1}" for i, st in enumerate(stems)]
        segs = tuple(SegmentSpec(n.replace(" ", "_").replace("[", "(").replace("]", ")"), f, "absolute")
                     for n, f in zip(names, files))
    return dataclasses.replace(spec, segments=segs)


def _segment_spec(spec, seg: SegmentSpec):
    """The one-record problem of segment ``seg`` (its file, root and variable)."""
    data = dataclasses.replace(spec.data, file=seg.file or spec.data.file, root=seg.root or spec.data.root,
                               variable=seg.variable if seg.variable is not None else spec.data.variable)
    return dataclasses.replace(spec, data=data, segments=())


def check_distinct_data(spec, shared=None) -> None:
    """Refuse (one line) two segments reading the same data: the same record (another
    spelling, a symlink, a hard link or a byte-identical copy; for a ``.mat`` file the same
    variable) with overlapping ``rows``.  Estimated as independent records such data would count
    twice and the standard errors come out too small by sqrt 2.  Disjoint rows of one record
    are legitimate segments."""
    from ffad_opt.output_files import same_data

    seen = []
    for seg in spec.segments:
        sub = _segment_spec(spec, seg)
        try:
            path = sub.data_path(shared)
        except InputError:
            continue   # no shared directory: load_problem_data says so
        variable = sub.data.variable if sub.data.format == "mat" else None   # None: the file's default
        first, last = seg.rows if seg.rows is not None else (1, math.inf)
        for name2, path2, var2, first2, last2 in seen:
            if var2 == variable and max(first, first2) <= min(last, last2) and same_data(path2, path):
                where = str(path2) if path2 == path else f"{path2} and {path}"
                rows = ("" if seg.rows is None and last2 == math.inf else
                        f", rows {max(first, first2)}-{min(last, last2) if min(last, last2) < math.inf else 'end'}")
                raise InputError(f"{spec.path}: segments {name2!r} and {seg.name!r} read the same data ({where}"
                                 f"{rows}): given twice, it would count twice and the standard errors come out "
                                 "too small by sqrt 2; give each record once (or disjoint rows of one record)")
        seen.append((seg.name, path, variable, first, last))


def load_segments(spec, model, shared=None):
    """``[(name, t, u, y, SegmentSpec)]`` of the segments (inputs in model order); the same data
    in two segments is refused (:func:`check_distinct_data`)."""
    from .data import load_problem_data

    check_distinct_data(spec, shared)
    inputs = tuple(spec.data.inputs)
    out = []
    for seg in spec.segments:
        sub = _segment_spec(spec, seg)
        t, u, y = load_problem_data(sub, shared)
        if seg.rows is not None:
            first, last = seg.rows
            if last > len(t):
                raise InputError(f"{spec.path}: segment {seg.name!r}: rows [{first}, {last}] beyond the "
                                 f"{len(t)} rows of {sub.data_path(shared)}")
            t, u, y = t[first - 1:last] - t[first - 1], u[first - 1:last], y[first - 1:last]
        out.append((seg.name, t, u[:, [inputs.index(n) for n in model.inputs]], y, seg))
    return out


def _segment(model, spec, name, t, u, y, seg: SegmentSpec, first_samples):
    from ..core.segments import Segment

    if seg.x0 is not None:
        x0 = seg.x0
    elif spec.estimate_x0:
        x0 = "estimate"
    elif spec.x0:
        x0 = "fixed"
    else:
        x0 = "first-sample"
    vals = seg.x0_values if seg.x0_values is not None else (dict(spec.x0) if spec.x0 else None)
    if seg.x0_from is not None:
        x0, vals = "fixed", dict(first_samples[seg.x0_from])
        missing = [s for s in model.states if s not in vals]
        if missing:
            raise IdentificationError(f"{spec.path}: segment {name!r}: x0_from {seg.x0_from!r} needs the "
                                      f"states {', '.join(missing)} as fitted outputs")
    est = seg.estimate_x0 if seg.estimate_x0 is not None else (spec.estimate_x0 if x0 == "estimate" else ())
    bias = seg.bias if seg.bias is not None else spec.output_bias
    return Segment(name, t, u, y, x0=x0, x0_values=vals, estimate_x0=tuple(est), output_bias=tuple(bias))


def base_problem(spec, model, shared=None, jit: bool = False):
    """The output-error problem of the spec's data: a :class:`~ffad_opt.identify.core.segments.SegmentedProblem`
    when it has segments, else the :class:`~ffad_opt.identify.core.oeproblem.OEProblem`.  Returns
    ``(problem, t)`` (``t``: the concatenated per-segment times)."""
    from ..core.oeproblem import setup
    from .data import load_problem_data
    from ..core.segments import build_segmented

    kw = spec.estimate_kwargs()
    if not spec.segments:
        t, u, y = load_problem_data(spec, shared)
        inputs = tuple(spec.data.inputs)
        u = u[:, [inputs.index(n) for n in model.inputs]]
        prob = setup(model, t, u, y, kw["free"], x0=kw["x0"], fixed=kw["fixed"], estimate_x0=kw["estimate_x0"],
                     output_bias=kw["output_bias"], outputs=kw["outputs"], weights=kw["weights"],
                     bounds=kw["bounds"], jit=jit)
        return prob, t
    loaded = load_segments(spec, model, shared)
    first = {nm: {o: float(y[0, i]) for i, o in enumerate(spec.outputs) if o in model.states}
             for nm, _, _, y, _ in loaded}
    segs = [_segment(model, spec, nm, t, u, y, sg, first) for nm, t, u, y, sg in loaded]
    prob = build_segmented(model, segs, kw["free"], fixed=kw["fixed"], outputs=kw["outputs"],
                           weights=kw["weights"], bounds=kw["bounds"], jit=jit)
    return prob, np.concatenate([s.t for s in segs])


def run_spec(spec, model, shared=None, *, start=None, jit: bool = False, **engine_kw):
    """Run the spec's method on its data (one record or several segments); returns
    ``(result, t)``."""
    from ..methods import run_method

    prob, t = base_problem(spec, model, shared, jit=jit)
    kw = dict(max_iter=spec.max_iter, tol=spec.tol, optimizer=spec.optimizer)
    kw.update(engine_kw)
    st = dict(spec.start)
    st.update(start or {})
    try:
        res = run_method(spec.method, prob, st, spec.method_options.get(spec.method, {}), **kw)
    except InputError as exc:   # a bad entry of the method's table: name the problem file
        if not str(exc).startswith(f"[{spec.method}]"):
            raise
        raise InputError(f"{spec.path}: {exc}") from None
    return res, t
