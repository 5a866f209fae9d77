"""Output-error parameter estimation (model-generic).

Modules (one concept each):

* :mod:`.model` -- :class:`OutputErrorModel` and :func:`build_model`
* :mod:`.sensitivity` -- RK4 step, forward-sensitivity and output-sensitivity builders, the
  operation-count cost model that chooses the sensitivity formulation
* :mod:`.native` -- C source generation, the on-disk compile cache, ctypes record drivers
* :mod:`.simulator` -- :class:`Simulator`, :func:`build_simulator` (whole-record evaluators)
* :mod:`.oeproblem` -- :class:`OEProblem` and :func:`setup` (data, names, bounds, simulator)
* :mod:`.engine` -- :func:`estimate` (Gauss-Newton / Levenberg-Marquardt ML), :func:`multistart`
* :mod:`.statistics` -- residual statistics, normal equations, Cramer-Rao covariance, correlations
* :mod:`.results` -- :class:`EstimationResult`, :class:`ParameterEstimate`, :class:`MultiStartResult`
* :mod:`.equation_error` -- regression start values, :func:`robust_estimate`
* :mod:`.problem` -- problem TOML files: :func:`load_problem`, :func:`run_problem`
* :mod:`.model_file`, :mod:`.expressions`, :mod:`.model_units` -- models as data: the ``[model]``
  table (equations as text, translated to CasADi SX over an ``ast`` allow-list, units checked)
* :mod:`.model_registry`, :mod:`.vehicle_family` -- ``problem.model`` names: model files and the
  ``ffad_opt.models`` entry-point plug-ins (the aeroelastic vehicle family is one)
* :mod:`.records`, :mod:`.reference_cases` -- problem-file flight records (columns, .mat, the
  HFB-320 ``.asc``); the reference cases' initial states, gains and simulated records
* :mod:`.ffad` -- the FFAD model, its substepped simulator and :func:`identify_log`
* :mod:`.ffad_problem` -- :func:`identify_ffad`: an FFAD problem from a log, problem file and options
* :mod:`.problem_options` -- :func:`identify_problem`: a problem file with overrides, other models
* :mod:`.plots` -- measured-vs-model and residual figures

Names are re-exported lazily so that importing this package does not import CasADi.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "OutputErrorModel": "model",
    "build_model": "model",
    "build_simulator": "simulator",
    "Simulator": "simulator",
    "estimate": "engine",
    "multistart": "engine",
    "setup": "oeproblem",
    "OEProblem": "oeproblem",
    "evaluate_cost": "engine",
    "EstimationResult": "results",
    "ParameterEstimate": "results",
    "MultiStartResult": "results",
    "equation_error_start": "equation_error",
    "robust_estimate": "equation_error",
    "load_problem": "problem",
    "run_problem": "problem",
    "read_asc": "records",
    "load_model_file": "model_file",
    "parse_model_table": "model_file",
    "reference_model": "reference_cases",
    "ModelPlugin": "model_registry",
    "identify_log": "ffad",
    "identify_ffad": "ffad_problem",
    "assemble_ffad_problem": "ffad_problem",
    "identify_problem": "problem_options",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_EXPORTS)
