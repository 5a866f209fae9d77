"""The aeroelastic vehicle family (FFAD, Geri/mAEWing1: rigid body plus N elastic modes, the
layout of ``--vehicle``) as a model plug-in of the group ``ffad_opt.models``, registered as
``ffad`` in ffad-opt's ``pyproject.toml``.  Its identification needs code a model file cannot
hold (trim at the log's condition, equilibrium initial states, substeps, the gust state, the
vehicle record), so the plug-in names the vehicle pipeline (:mod:`.problem`) and gives the
default vehicle's :class:`~ffad_opt.identify.core.model.OutputErrorModel` for library use (:func:`build`)."""
from __future__ import annotations

from ...problem_files.model_registry import ModelPlugin

__all__ = ["VEHICLE_FAMILY", "build"]


def build(vehicle=None):
    """The output-error model of ``vehicle`` (default the built-in ``ffad``; :func:`~.family.ffad_model`)."""
    from .family import ffad_model

    return ffad_model(vehicle)


VEHICLE_FAMILY = ModelPlugin("ffad", build, pipeline="vehicle",
                             description="aeroelastic vehicle family (rigid + N elastic modes, --vehicle)")
