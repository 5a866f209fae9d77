"""``--method oem``: the runner of output error (the engine on the problem of the data as it is)."""
from __future__ import annotations

from typing import Mapping

from ffad_opt.errors import InputError

__all__ = ["run_oem"]


def run_oem(base, start=None, options: Mapping | None = None, **engine_kw):
    """Output error: the engine on the problem of the data as it is, plus the unstable-plant
    warnings (:func:`~ffad_opt.identify.core.stability.with_stability_warnings`: unstable root /
    growing sensitivities at the start values and at the estimate)."""
    from ...core.engine import estimate_problem
    from ...core.stability import with_stability_warnings

    if options:
        raise InputError(f"method oem takes no options, got {', '.join(options)}")
    return with_stability_warnings(base, estimate_problem(base, start, **engine_kw))
