"""Old import paths kept for one release.

* :data:`MOVED_MODULES` and :class:`MovedModuleFinder`: the flat modules of ``identify/`` before
  it was arranged by concept (issue 15).  ``import ffad_opt.identify.engine`` finds no file any
  more; the finder (installed by the package ``__init__``, after the ordinary finders, so it
  only answers names that exist nowhere else) warns with a :class:`DeprecationWarning` naming
  the new home and hands out *the new module itself* (``ffad_opt.identify.engine is
  ffad_opt.identify.core.engine``), so a monkeypatch on the old name patches the real module.
* :func:`deprecated_getattr`: a module ``__getattr__`` that returns a name from its new home
  with a :class:`DeprecationWarning` (used by the shims :mod:`.hfb320` and :mod:`.fvsysid`,
  whose models became data files).

Both go in the release after this one."""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings
from typing import Any, Callable, Mapping

__all__ = ["MOVED_MODULES", "MovedModuleFinder", "deprecated_getattr", "install"]


#: old module (under ``ffad_opt.identify``) -> its new home (under ``ffad_opt.identify``)
MOVED_MODULES: Mapping[str, str] = {
    "model": "core.model", "sensitivity": "core.sensitivity", "simulator": "core.simulator",
    "native": "core.native", "oeproblem": "core.oeproblem", "engine": "core.engine",
    "statistics": "core.statistics", "diagnostics": "core.diagnostics", "results": "core.results",
    "protocol": "core.protocol", "segments": "core.segments", "stability": "core.stability",
    "adequacy": "core.adequacy", "report": "core.report", "plots": "core.plots",
    "consider": "core.consider", "fit_quality": "core.fit_quality",
    "linear_simulator": "core.linear_simulator", "filter_error": "methods.filter_error.estimate",
    "filter_setup": "methods.filter_error.setup", "filter_problem": "methods.filter_error.problem",
    "filter_relaxation": "methods.filter_error.relaxation",
    "filter_native": "methods.filter_error.native",
    "filter_recursion": "methods.filter_error.recursion", "riccati": "methods.filter_error.riccati",
    "filter_segments": "methods.filter_error.segments", "stabilized": "methods.stabilized.estimate",
    "multiple_shooting": "methods.multiple_shooting.estimate",
    "shooting_nlp": "methods.multiple_shooting.nlp",
    "equation_error": "methods.equation_error.estimate", "problem": "problem_files.problem",
    "problem_data": "problem_files.data", "problem_segments": "problem_files.segments",
    "problem_options": "problem_files.options", "records": "problem_files.records",
    "model_file": "problem_files.model_file", "expressions": "problem_files.expressions",
    "model_units": "problem_files.model_units", "model_registry": "problem_files.model_registry",
    "record_units": "problem_files.record_units", "conditioning": "problem_files.conditioning",
    "ffad": "models.aeroelastic.family", "ffad_problem": "models.aeroelastic.problem",
    "ffad_noise": "models.aeroelastic.noise", "ffad_timing": "models.aeroelastic.timing",
    "vehicle_family": "models.aeroelastic.plugin", "vehicle_linear": "models.aeroelastic.linear",
    "reference_cases": "models.reference_cases", "information": "core.information",
    "structure_choice": "models.aeroelastic.structure_choice",
}


class MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Resolves ``<package>.<old>`` for every ``old`` of :data:`MOVED_MODULES` to the module at its
    new path, with a :class:`DeprecationWarning`."""

    def __init__(self, package: str, moved: Mapping[str, str]):
        self.package, self.moved = package, dict(moved)

    def target(self, fullname: str) -> str | None:
        head, _, old = fullname.rpartition(".")
        return f"{self.package}.{self.moved[old]}" if head == self.package and old in self.moved else None

    def find_spec(self, fullname, path=None, target=None):
        return importlib.util.spec_from_loader(fullname, self) if self.target(fullname) else None

    def create_module(self, spec):
        return None   # the default module; exec_module replaces it by the new one

    def exec_module(self, module) -> None:
        new = self.target(module.__name__)
        warnings.warn(f"{module.__name__} is deprecated (moved in the identify/ rearrangement): "
                      f"use {new}", DeprecationWarning, stacklevel=2)
        # the import system returns what sys.modules holds under the name after exec_module
        sys.modules[module.__name__] = importlib.import_module(new)


def install(package: str) -> None:
    """Append the finder of ``package``'s moved modules to :data:`sys.meta_path` (once)."""
    if not any(isinstance(f, MovedModuleFinder) and f.package == package for f in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder(package, MOVED_MODULES))


def deprecated_getattr(module: str, moved: Mapping[str, str], renamed: Mapping[str, tuple[str, str]],
                       functions: Mapping[str, Any], from_model: Mapping[str, tuple[str, str]]) -> Callable:
    """``moved``: name -> new module (same name); ``renamed``: name -> (module, new name);
    ``functions``: name -> the object itself; ``from_model``: name -> (model file, attribute of
    its OutputErrorModel, ``constants.NAME`` for one constant)."""
    package = module.rpartition(".")[0]

    def __getattr__(name: str):
        if name in moved or name in renamed:
            mod, new = (moved[name], name) if name in moved else renamed[name]
            where = f"{package}.{mod}.{new}"
            value = getattr(importlib.import_module(f"{package}.{mod}"), new)
        elif name in functions:
            where, value = "the model files (problems/models/, ffad_opt.identify.problem_files.model_file)", functions[name]
        elif name in from_model:
            from .models.reference_cases import reference_model

            model_name, attr = from_model[name]
            m = reference_model(model_name)
            if attr.startswith("constants."):
                value = m.constants[attr.partition(".")[2]]
            else:
                value = getattr(m, attr)
                value = dict(value) if attr in ("defaults", "constants") else value
            where = f"the model file problems/models/{model_name}.toml (OutputErrorModel.{attr})"
        else:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        warnings.warn(f"{module}.{name} is deprecated: use {where}", DeprecationWarning, stacklevel=2)
        return value

    return __getattr__
