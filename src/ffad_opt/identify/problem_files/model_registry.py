"""Which model a problem file's ``problem.model = NAME`` means, and the plug-in group
``ffad_opt.models`` through which another package adds a model that needs code.

Order of look-up (:func:`resolve_model`): the problem file's own ``[model]`` table; a model file
(``NAME.toml`` beside the problem file, or ``problems/models/NAME.toml``); an entry point NAME in
the group ``ffad_opt.models`` (``importlib.metadata``).  An entry point may load:

* an :class:`~ffad_opt.identify.core.model.OutputErrorModel`, or a zero-argument callable returning one;
* a :class:`ModelPlugin` (``build`` as above, or ``pipeline = "vehicle"``: the aeroelastic
  vehicle family, identified from its flight logs with trim, ``--vehicle`` and the gust model by
  :mod:`ffad_opt.identify.models.aeroelastic.problem`; ffad-opt registers it as ``ffad`` in its own ``pyproject.toml``);
* a path to a model file (``.toml``).

A package registers one in its ``pyproject.toml``::

    [project.entry-points."ffad_opt.models"]
    my-aircraft = "my_package.model:build"

(docs/identification.md, "Writing a model plug-in").
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

from ffad_opt.errors import InputError

__all__ = ["GROUP", "ModelPlugin", "entry_points", "load_plugin", "plugin_names", "pipeline_of",
           "known_model_names"]

GROUP = "ffad_opt.models"
#: this package's own registrations, used when its installed metadata predates them (an
#: editable install made before the entry point was added); pyproject.toml is the source
_OWN = {"ffad": "ffad_opt.identify.models.aeroelastic.plugin:VEHICLE_FAMILY"}


@dataclass(frozen=True)
class ModelPlugin:
    """A model provided by code: ``build()`` returns its :class:`~ffad_opt.identify.core.model.OutputErrorModel`
    (the problem-file pipeline: records, methods, statistics as for any model); ``pipeline =
    "vehicle"``: identified by the vehicle family's own pipeline (logs, trim, ``--vehicle``)."""

    name: str
    build: Callable[[], Any] | None = None
    pipeline: str = "problem"
    description: str = ""

    def __post_init__(self) -> None:
        if self.pipeline not in ("problem", "vehicle"):
            raise InputError(f"model plug-in {self.name!r}: pipeline must be 'problem' or 'vehicle', "
                             f"got {self.pipeline!r}")
        if self.pipeline == "problem" and not callable(self.build):
            raise InputError(f"model plug-in {self.name!r}: build must be a callable returning an OutputErrorModel")


def entry_points() -> dict[str, metadata.EntryPoint]:
    """Name -> entry point of the group (this package's own ones included)."""
    eps = {ep.name: ep for ep in metadata.entry_points(group=GROUP)}
    for name, value in _OWN.items():
        eps.setdefault(name, metadata.EntryPoint(name, value, GROUP))
    return eps


def plugin_names() -> tuple[str, ...]:
    return tuple(sorted(entry_points()))


def _describe(ep) -> str:
    dist = getattr(ep, "dist", None)
    return f"entry point {ep.name} = {ep.value!r}" + (f" of {dist.name}" if dist is not None else "")


def load_plugin(name: str) -> ModelPlugin | None:
    """The plug-in registered as ``name`` (None: none is)."""
    ep = entry_points().get(name)
    if ep is None:
        return None
    try:
        obj = ep.load()
    except Exception as exc:   # an installed package's import error: one line, exit 2
        raise InputError(f"model plug-in {name!r} ({_describe(ep)}) failed to load: "
                         f"{type(exc).__name__}: {exc}") from None
    from ..core.model import OutputErrorModel

    if isinstance(obj, ModelPlugin):
        return obj
    if isinstance(obj, OutputErrorModel):
        return ModelPlugin(name, lambda: obj)
    if isinstance(obj, (str, Path)) and str(obj).endswith(".toml"):
        from .model_file import load_model_file

        return ModelPlugin(name, lambda: load_model_file(Path(obj)).build())
    if callable(obj):
        return ModelPlugin(name, _checked(name, ep, obj))
    raise InputError(f"model plug-in {name!r} ({_describe(ep)}) is a {type(obj).__name__}, not a model, "
                     "a callable returning one, a ModelPlugin or a model file path")


def _checked(name, ep, factory):
    def build():
        from ..core.model import OutputErrorModel

        try:
            m = factory()
        except InputError:
            raise
        except Exception as exc:
            raise InputError(f"model plug-in {name!r} ({_describe(ep)}) failed: {type(exc).__name__}: {exc}") from None
        if not isinstance(m, OutputErrorModel):
            raise InputError(f"model plug-in {name!r} ({_describe(ep)}) returned a {type(m).__name__}, "
                             "not an OutputErrorModel")
        return m

    return build


def pipeline_of(name: str) -> str | None:
    """``"vehicle"`` / ``"problem"`` for a registered plug-in, None otherwise (no import of a
    plug-in other than this package's own ones is needed to tell the vehicle family)."""
    if name not in entry_points():
        return None
    plugin = load_plugin(name)
    return plugin.pipeline if plugin is not None else None


def known_model_names() -> tuple[str, ...]:
    """Built-in model files and registered plug-ins (for messages)."""
    from .model_file import builtin_model_names

    return tuple(sorted(set(builtin_model_names()) | set(plugin_names())))
