"""A problem file (:mod:`.problem`) for a model other than the FFAD, with command-line style
overrides applied, and its identification from a record: :func:`apply_overrides` (data file,
free set, outputs, biases, initial states, iteration settings), :func:`multistart_boxes` and
:func:`identify_problem`, which the ``identify`` command calls for ``--problem`` files."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Mapping, Sequence

from ffad_opt.errors import IdentificationError, InputError

__all__ = ["build_problem_model", "check_model_names", "apply_overrides", "multistart_boxes", "identify_problem"]


def build_problem_model(spec):
    """The :class:`~ffad_opt.identify.core.model.OutputErrorModel` of ``spec`` (its ``[model]`` table or model file, or
    a plug-in of the problem-file pipeline; :func:`~.problem.problem_model`), with the problem
    file's names checked against it (:func:`check_model_names`)."""
    from .problem import problem_model

    model = problem_model(spec)
    check_model_names(spec, model)
    return model


def check_model_names(spec, model) -> None:
    """One line naming the file and key of the first name the model does not have: a parameter,
    a data input (they must be exactly the model's inputs) or output, an initial state, a
    segment's states.  (The schema is model-agnostic, so this is checked once the model is known.)"""
    import difflib

    def unknown(key, name, valid, what):
        close = difflib.get_close_matches(name, list(valid), n=3, cutoff=0.6)
        hint = f"did you mean {', '.join(close)}?" if close else f"{what}s are {', '.join(valid)}"
        return InputError(f"{spec.path}: {key}: model {model.name!r} has no {what} {name!r}; {hint}")

    for p in spec.parameters:
        if p.name not in model.params:
            raise unknown(f"parameters.{p.name}", p.name, model.params, "parameter")
    for k in spec.data.inputs:
        if k not in model.inputs:
            raise unknown(f"data.inputs.{k}", k, model.inputs, "input")
    missing = [k for k in model.inputs if k not in spec.data.inputs]
    if missing:
        raise InputError(f"{spec.path}: data.inputs: no column for the model input(s) {', '.join(missing)} "
                         f"of model {model.name!r}")
    for k in spec.data.outputs:
        if k not in model.outputs:
            raise unknown(f"data.outputs.{k}", k, model.outputs, "output")
    for k in spec.x0:
        if k not in model.states:
            raise unknown(f"initial_state.values.{k}", k, model.states, "state")
    for k in spec.estimate_x0:
        if k not in model.states:
            raise unknown("initial_state.estimate", k, model.states, "state")
    for i, seg in enumerate(spec.segments, 1):
        for k in list(seg.x0_values or {}) + list(seg.estimate_x0 or ()):
            if k not in model.states:
                raise unknown(f"segments[{i}]", k, model.states, "state")
        for k in seg.bias or ():
            if k not in spec.outputs:
                raise InputError(f"{spec.path}: segments[{i}].bias: output {k!r} is not in outputs.fit")


def apply_overrides(spec, model, log=None, *, free: Sequence[str] | None = None,
                    outputs: Sequence[str] | None = None, output_bias: Sequence[str] | None = None,
                    estimate_x0: Sequence[str] | None = None, max_iter: int | None = None,
                    tol: float | None = None, method: str | None = None,
                    optimizer: str | None = None, logs: Sequence[str] | None = None):
    """``spec`` with the record ``log`` (a path) as its data file and the given settings (None:
    the file's).  A free parameter the file does not list starts at the model default.
    ``method``: the estimation method (:data:`~.methods.METHODS`; a legacy optimizer name means
    ``oem`` with it); ``logs``: several records, one per segment
    (:func:`~.segments.segments_from_files`)."""
    from ..methods import parse_method
    from .segments import segments_from_files

    if logs is not None and (len(logs) > 1 or spec.segments):
        spec = segments_from_files(spec, logs)
        log = None
    if method is not None:
        method, legacy = parse_method(method, "--method")
        optimizer = optimizer or legacy
        spec = dataclasses.replace(spec, method=method)
    from ..models.aeroelastic.family import check_names
    from .problem import ParameterSpec

    if log is not None:
        spec = dataclasses.replace(spec, data=dataclasses.replace(spec.data, file=str(Path(log).resolve()),
                                                                  root="absolute"))
    if free is not None:
        check_names(free, model.params)
        have = {p.name: p for p in spec.parameters}
        params = [dataclasses.replace(p, free=p.name in free) for p in spec.parameters]
        for n in free:
            if n not in have:
                if n not in model.defaults:
                    raise IdentificationError(f"parameter {n!r} has no start value in {spec.path} "
                                              "or the model defaults")
                params.append(ParameterSpec(n, model.defaults[n], True))
        spec = dataclasses.replace(spec, parameters=tuple(params))
    if outputs is not None:
        check_names(outputs, spec.outputs, "output")
        spec = dataclasses.replace(spec, outputs=tuple(outputs),
                                   weights={k: v for k, v in spec.weights.items() if k in outputs},
                                   output_bias=tuple(b for b in spec.output_bias if b in outputs))
    if output_bias is not None:
        check_names(output_bias, spec.outputs, "output")
        spec = dataclasses.replace(spec, output_bias=tuple(output_bias))
    if estimate_x0 is not None:
        check_names(estimate_x0, model.states, "state")
        spec = dataclasses.replace(spec, estimate_x0=tuple(estimate_x0))
    overrides = {k: v for k, v in (("max_iter", max_iter), ("tol", tol), ("optimizer", optimizer))
                 if v is not None}
    return dataclasses.replace(spec, **overrides)


def multistart_boxes(free: Sequence[str], start: Mapping[str, float],
                     bounds: Mapping[str, tuple[float, float]] | None = None,
                     rel: float = 0.5) -> dict[str, tuple[float, float]]:
    """Start boxes ``start +- rel |start|`` (``+-0.1`` for a zero start), cut at the bounds."""
    boxes = {}
    for k in free:
        s0 = start[k]
        lo, hi = (bounds or {}).get(k, (-math.inf, math.inf))
        w = rel * abs(s0) if s0 != 0 else 0.1
        boxes[k] = (max(lo, s0 - w), min(hi, s0 + w))
    return boxes


def identify_problem(spec, model, *, multistart: int = 0, seed: int = 0, start_mode: str | None = None):
    """Estimate ``spec`` (overrides applied): :func:`~.problem.run_problem`, or with
    ``multistart`` random starts in :func:`multistart_boxes`.  Returns ``(result, multistart
    result or None, t)``."""
    from ..core.engine import multistart as run_multistart
    from .problem import load_problem_data, run_problem

    ms = None
    if spec.segments or spec.method != "oem":
        from ..core.engine import multistart_problem
        from .segments import base_problem, run_spec

        if start_mode not in (None, "given"):
            raise InputError(f"--start {start_mode} works for one record with --method oem")
        if not multistart:
            res, t = run_spec(spec, model)
            return res, None, t
        if spec.method != "oem":
            raise InputError(f"--multistart works with --method oem, not {spec.method!r}")
        prob, t = base_problem(spec, model)
        boxes = multistart_boxes(spec.free, spec.start, spec.bounds)
        ms = multistart_problem(prob, boxes, n=multistart, seed=seed, start=spec.start,
                                max_iter=spec.max_iter, tol=spec.tol, optimizer=spec.optimizer)
        return ms.best, ms, t
    t, u, y = load_problem_data(spec)
    if multistart:
        inputs = tuple(spec.data.inputs)
        u = u[:, [inputs.index(n) for n in model.inputs]]
        kw = spec.estimate_kwargs()
        fr, st = kw.pop("free"), kw.pop("start")
        boxes = multistart_boxes(fr, st, kw.get("bounds"))
        ms = run_multistart(model, t, u, y, fr, boxes, n=multistart, seed=seed, start=st, **kw)
        res = ms.best
    else:
        res = run_problem(spec, model=model, **({"start_mode": start_mode} if start_mode else {}))
    return res, ms, t
