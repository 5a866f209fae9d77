"""Deprecated (one release): the reference tool's test-case models are the data files
``problems/models/{attas-short-period,unstable-aircraft,attas-lateral,attas-lateral-pr}.toml``
(:mod:`.problem_files.model_file`); the record readers are in :mod:`.problem_files.records` and the cases' other numbers
in :mod:`.models.reference_cases`.  The old names still work here with a :class:`DeprecationWarning`.
"""
from __future__ import annotations

from ._deprecated import deprecated_getattr

_MOVED = {n: "problem_files.records" for n in ("Signal", "signal_from_spec", "read_mat", "extract_signals", "column_values",
                                 "read_unstable_asc", "UnstableRecord", "UNSTABLE_COLUMNS")}
_MOVED.update({n: "models.reference_cases" for n in ("DEG", "TC11_X0_BOOK", "TC11_X0_SEG2", "UNSTABLE_S",
                                              "UNSTABLE_TRUTH", "UNSTABLE_FEEDBACK", "UNSTABLE_NOISE",
                                              "closed_loop_record")})
_FROM_MODEL = {"SHORT_PERIOD_PARAMS": ("attas-short-period", "params"),
               "TC11_START": ("attas-short-period", "defaults"),
               "UNSTABLE_PARAMS": ("unstable-aircraft", "params"),
               "UNSTABLE_START": ("unstable-aircraft", "defaults"),
               "LATERAL_PARAMS": ("attas-lateral", "params"), "TC1_START": ("attas-lateral", "defaults"),
               "LATERAL_PR_PARAMS": ("attas-lateral-pr", "params"), "TC3_START": ("attas-lateral-pr", "defaults"),
               "UNSTABLE_U0": ("unstable-aircraft", "constants.u0")}


def _factory(name):
    def build():
        from .models.reference_cases import reference_model

        return reference_model(name)

    return build


def _unstable_aircraft_model(u0=None):
    from .models.reference_cases import reference_model

    return reference_model("unstable-aircraft", None if u0 is None else {"u0": u0})


_FUNCS = {"attas_short_period_model": _factory("attas-short-period"), "unstable_aircraft_model": _unstable_aircraft_model,
          "attas_lateral_model": _factory("attas-lateral"), "attas_lateral_pr_model": _factory("attas-lateral-pr"),
          "MODEL_FACTORIES": {n: _factory(n) for n in ("attas-short-period", "unstable-aircraft", "attas-lateral",
                                                       "attas-lateral-pr")}}
__getattr__ = deprecated_getattr(__name__, _MOVED, {}, _FUNCS, _FROM_MODEL)
__all__ = sorted([*_MOVED, *_FROM_MODEL, *_FUNCS])
