"""Parameter estimation from flight records (model-generic), arranged by concept.

Sub-packages (each ``__init__`` says its job; ``docs/architecture.md`` has a row per module):

* :mod:`.core` -- the estimation core: the model (:class:`OutputErrorModel`), sensitivities,
  simulators and their compiled drivers, the estimation-problem protocol, the Gauss-Newton /
  Levenberg-Marquardt engine, statistics, diagnostics, adequacy, results, report and plots
* :mod:`.methods` -- ``--method`` dispatch (:data:`~.methods.METHODS`, :func:`~.methods.run_method`)
  and one sub-package per method: ``output_error``, ``filter_error``, ``stabilized``,
  ``multiple_shooting``, ``equation_error`` (regression start values, :func:`robust_estimate`)
* :mod:`.problem_files` -- the problem-file reader: ``[problem]`` / ``[model]`` tables, the
  equation translator, units, records, segments, the ``problem.model`` registry (model files and
  ``ffad_opt.models`` entry-point plug-ins)
* :mod:`.models` -- models that need code: the aeroelastic vehicle family (:mod:`.models.aeroelastic`,
  the plug-in ``ffad``) and the reference cases' numbers

The public names below are re-exported here once, lazily (importing this package does not import
CasADi).  The module paths of the flat layout before issue 15 (``ffad_opt.identify.engine``,
``ffad_opt.identify.filter_error``, ...) still import for one release, with a
:class:`DeprecationWarning` naming the new path (:mod:`._deprecated`).
"""
from __future__ import annotations

import importlib

from ._deprecated import install as _install_moved_module_finder

_EXPORTS = {
    "OutputErrorModel": "core.model",
    "build_model": "core.model",
    "build_simulator": "core.simulator",
    "Simulator": "core.simulator",
    "estimate": "core.engine",
    "multistart": "core.engine",
    "setup": "core.oeproblem",
    "OEProblem": "core.oeproblem",
    "evaluate_cost": "core.engine",
    "EstimationResult": "core.results",
    "ParameterEstimate": "core.results",
    "MultiStartResult": "core.results",
    "equation_error_start": "methods.equation_error.estimate",
    "robust_estimate": "methods.equation_error.estimate",
    "load_problem": "problem_files.problem",
    "run_problem": "problem_files.problem",
    "read_asc": "problem_files.records",
    "load_model_file": "problem_files.model_file",
    "parse_model_table": "problem_files.model_file",
    "reference_model": "models.reference_cases",
    "ModelPlugin": "problem_files.model_registry",
    "identify_log": "models.aeroelastic.family",
    "identify_ffad": "models.aeroelastic.problem",
    "assemble_ffad_problem": "models.aeroelastic.problem",
    "identify_problem": "problem_files.options",
    "METHODS": "methods",
    "run_method": "methods",
}


_install_moved_module_finder(__name__)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_EXPORTS)
