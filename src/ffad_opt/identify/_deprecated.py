"""Old import paths kept for one release: a module ``__getattr__`` that returns a name from its
new home with a :class:`DeprecationWarning` naming that home (used by the shims
:mod:`.hfb320` and :mod:`.fvsysid`, whose models became data files)."""
from __future__ import annotations

import importlib
import warnings
from typing import Any, Callable, Mapping

__all__ = ["deprecated_getattr"]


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
            where, value = "the model files (problems/models/, ffad_opt.identify.model_file)", functions[name]
        elif name in from_model:
            from .reference_cases import reference_model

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
