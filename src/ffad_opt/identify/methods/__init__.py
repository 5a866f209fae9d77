"""Estimation-method dispatch: ``oem`` | ``fem`` | ``stabilized`` | ``multiple-shooting``.

Every method starts from the *output-error problem of the data*
(:class:`~ffad_opt.identify.core.oeproblem.OEProblem` for one record, :class:`~ffad_opt.identify.core.segments.SegmentedProblem` for
several) and returns an :class:`~ffad_opt.identify.core.results.EstimationResult`, so the command line, JSON and
problem files are method-agnostic.  A method is a *runner*

    run(base, start, options, *, max_iter, tol, optimizer) -> EstimationResult

``base`` the output-error problem, ``start`` start values by name, ``options`` the method's
own table of the problem file (``[fem]``, ``[stabilized]``, ``[multiple-shooting]``; ``{}``
from the command line).  Methods that only change the simulation (filter error, stabilized
output error) build an :class:`~ffad_opt.identify.core.protocol.EstimationProblem` from ``base`` and call
:func:`~ffad_opt.identify.core.engine.estimate_problem`; multiple shooting runs its own NLP and assembles the
result with :func:`~ffad_opt.identify.core.engine.finish`.

One sub-package per method: :mod:`.output_error`, :mod:`.filter_error`, :mod:`.stabilized`,
:mod:`.multiple_shooting`, and :mod:`.equation_error` (start values, not a ``--method``).  A new
method goes in ``methods/NAME/`` with its runner in ``estimate.py`` and a row in :data:`RUNNERS`.

The runners of the other modules are found by name (:data:`RUNNERS`); a method whose module
or runner does not exist yet raises a one-line :class:`~ffad_opt.errors.IdentificationError`.
The legacy method names ``gauss-newton`` / ``levenberg-marquardt`` mean ``oem`` with that
optimizer.
"""
from __future__ import annotations

import importlib
from typing import Mapping

from ffad_opt.errors import IdentificationError, InputError

from .output_error.estimate import run_oem

__all__ = ["METHODS", "OPTIMIZERS", "RUNNERS", "parse_method", "runner", "run_method", "run_oem"]

METHODS = ("oem", "fem", "stabilized", "multiple-shooting")
OPTIMIZERS = ("gauss-newton", "levenberg-marquardt")
#: method -> (module, runner function) of the methods implemented outside this module
RUNNERS = {
    "fem": ("ffad_opt.identify.methods.filter_error.estimate", "run_fem"),
    "stabilized": ("ffad_opt.identify.methods.stabilized.estimate", "run_stabilized"),
    "multiple-shooting": ("ffad_opt.identify.methods.multiple_shooting.estimate", "run_multiple_shooting"),
}


def parse_method(name: str, where: str = "method") -> tuple[str, str | None]:
    """``(method, optimizer or None)`` of a method name (legacy optimizer names: ``oem``);
    an unknown name is an :class:`InputError` listing the valid ones."""
    if name in METHODS:
        return name, None
    if name in OPTIMIZERS:
        return "oem", name
    raise InputError(f"{where}: unknown method {name!r}; valid: {', '.join(METHODS)} "
                     f"(or the optimizers {', '.join(OPTIMIZERS)}, meaning oem)")


def runner(method: str):
    """The runner of ``method`` (see the module docstring)."""
    method, _ = parse_method(method)
    if method == "oem":
        return run_oem
    mod_name, fn_name = RUNNERS[method]
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        if exc.name != mod_name:
            raise
        mod = None
    fn = getattr(mod, fn_name, None) if mod is not None else None
    if fn is None:
        raise IdentificationError(f"method {method!r} is not available yet ({mod_name}.{fn_name} "
                                  "does not exist); use --method oem")
    return fn


def run_method(method: str, base, start: Mapping[str, float] | None = None,
               options: Mapping | None = None, *, max_iter: int = 50, tol: float = 1e-4,
               optimizer: str = "gauss-newton"):
    """Estimate with ``method`` from the output-error problem ``base``."""
    method, legacy = parse_method(method)
    return runner(method)(base, start, dict(options or {}), max_iter=max_iter, tol=tol,
                          optimizer=legacy or optimizer)
