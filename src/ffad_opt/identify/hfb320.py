"""Deprecated (one release): the HFB-320 model is the data file ``problems/models/hfb320.toml``
(:mod:`.problem_files.model_file`) and its record reader is :func:`.problem_files.records.read_asc`.  The old names still
work here with a :class:`DeprecationWarning`; ``hfb320_model()`` builds the model from the file.
"""
from __future__ import annotations

from ._deprecated import deprecated_getattr

_MODEL = "hfb320"
_MOVED = {"HFB320Record": "problem_files.records", "read_asc": "problem_files.records", "read_table": "problem_files.records",
          "check_time_column": "problem_files.records", "ASC_COLUMNS": "problem_files.records"}
_FROM_MODEL = {"CONSTANTS": "constants", "PARAMS": "params", "BOOK_START": "defaults", "STATES": "states",
               "INPUTS": "inputs", "OUTPUTS": "outputs"}
_RENAMED = {"BOOK_X0": ("models.reference_cases", "HFB320_X0")}


def _hfb320_model(constants=None):
    from .models.reference_cases import reference_model

    return reference_model(_MODEL, constants)


__getattr__ = deprecated_getattr(__name__, _MOVED, _RENAMED, {"hfb320_model": _hfb320_model},
                                 {n: (_MODEL, a) for n, a in _FROM_MODEL.items()})
__all__ = sorted([*_MOVED, *_FROM_MODEL, *_RENAMED, "hfb320_model"])
