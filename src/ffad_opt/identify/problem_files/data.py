"""The record of a problem file: :func:`load_problem_data` reads ``(t, u, y)`` from the file named
by ``[data]`` (whitespace columns, MATLAB .mat or CSV) in ``data.inputs`` / ``outputs.fit`` order.

Its own module so that :mod:`.problem` (parsing, running) and :mod:`.segments` (one
record per ``[[segments]]`` entry) both use it without importing each other (no import cycle)."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ffad_opt.errors import FlightLogError, InputError

if TYPE_CHECKING:   # annotation only: problem.py imports this module
    from .problem import OEProblemSpec

__all__ = ["load_problem_data"]


def load_problem_data(spec: OEProblemSpec, shared: str | Path | None = None):
    """``(t, u, y)`` of the problem's record, columns in ``data.inputs`` / ``outputs.fit`` order."""
    from .records import check_time_column, read_table

    path = spec.data_path(shared)
    if path.is_dir():
        raise FlightLogError(f"{spec.path}: flight record {path} is a directory")
    if not path.is_file():
        raise FlightLogError(f"{spec.path}: flight record {path} not found")
    if spec.data.format in ("columns", "mat"):
        from .records import column_values, read_mat

        if spec.data.format == "mat":
            data = read_mat(path, spec.data.variable)
            linenos = tuple(range(1, len(data) + 1))
        else:
            data, _, linenos = read_table(path)
        cols = {**spec.data.inputs, **spec.data.outputs}
        if spec.data.time_column is not None:
            cols["time"] = spec.data.time_column
        for k, col in cols.items():
            column_values(path, data, k, col)  # one-line error naming the signal
        get = lambda col: column_values(path, data, "", col)  # noqa: E731
    else:
        import pandas as pd

        try:
            frame = pd.read_csv(path)
        except Exception as exc:  # pandas raises many types
            raise FlightLogError(f"{path}: cannot read CSV ({exc})") from None
        linenos = tuple(range(2, len(frame) + 2))
        from .record_units import UnitColumn, to_internal

        tc = {} if spec.data.time_column is None else {"time": spec.data.time_column}
        for k, col in {**spec.data.inputs, **spec.data.outputs, **tc}.items():
            if str(col) not in frame.columns:
                raise FlightLogError(f"{path}: column {str(col)!r} ({k}) not in the header")

        def get(col):
            try:
                v = frame[str(col)].to_numpy(float)
            except (TypeError, ValueError):
                raise FlightLogError(f"{path}: column {str(col)!r} is not numeric") from None
            # a {column, unit} entry: converted to the tool's units (record_units)
            return v * to_internal(col.unit)[0] if isinstance(col, UnitColumn) else v
    n = len(get(next(iter(spec.data.inputs.values()))))
    if spec.data.time_column is not None:
        tcol = get(spec.data.time_column)
        dt = spec.data.dt if spec.data.dt is not None else float(np.median(np.diff(tcol)))
        check_time_column(path, tcol, dt, linenos, spec.data.time_column)
    elif spec.data.dt is not None:
        dt = spec.data.dt
    else:
        raise InputError(f"{spec.path}: give data.dt or data.time_column")
    t = np.arange(n) * dt
    u = np.column_stack([get(c) for c in spec.data.inputs.values()])
    y = np.column_stack([get(spec.data.outputs[o]) for o in spec.outputs])
    return t, u, y
