"""Flight records of the problem files (docs/identification.md, ``[data]``): the whitespace
column tables (:func:`read_table`, Fortran ``D`` exponents, optional header), the uniform time
check, MATLAB ``.mat`` arrays (:func:`read_mat`), signals that are a scaled column or a linear
combination of columns (:class:`Signal`, :func:`extract_signals`), and the two records of the
reference cases with a layout of their own: the HFB-320 ``.asc`` (:func:`read_asc`, book test
case 4) and the simulated unstable aircraft (:func:`read_unstable_asc`, FVSysID TC8/TC9).

Every error is one :class:`~ffad_opt.errors.FlightLogError` line naming the file, row and column.
The models these records feed are data (``problems/models/*.toml``, :mod:`.model_file`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ffad_opt.errors import FlightLogError, InputError

__all__ = ["ASC_COLUMNS", "ASC_INPUTS", "ASC_OUTPUTS", "HFB320Record", "read_asc", "read_table", "check_time_column",
           "Signal", "signal_from_spec", "read_mat", "extract_signals", "column_values",
           "UNSTABLE_COLUMNS", "UnstableRecord", "read_unstable_asc"]

#: the HFB-320 model's inputs and outputs, in the order of HFB320Record.u / .y
ASC_INPUTS = ("delta_e", "F")
ASC_OUTPUTS = ("V", "alpha", "theta", "q", "qdot", "ax", "az")

#: 1-based column numbers of the record (file header names in comments)
ASC_COLUMNS = {
    "t": 1,         # T
    "delta_e": 2,   # DELV
    "pdyn": 3,      # PDYN (not used by the model)
    "F": 4,         # THRUST
    "V": 5,         # TASCG
    "alpha": 6,     # ALFCG
    "theta": 7,     # THE
    "q": 8,         # Q
    "qdot": 9,      # QDOT
    "ax": 10,       # AXCG
    "az": 11,       # AZCG (vertical; the package README swaps 11 and 12)
}



@dataclass(frozen=True)
class HFB320Record:
    """One HFB-320 record: time rebuilt as ``k*dt``, inputs ``(N, 2)``, outputs ``(N, 7)``."""

    path: Path
    dt: float
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    data: np.ndarray  # all columns as read
    header: tuple[str, ...]

    @property
    def n(self) -> int:
        return len(self.t)


def _is_number(tok: str) -> bool:
    try:
        float(tok.replace("D", "E").replace("d", "e"))
        return True
    except ValueError:
        return False


def read_table(path: str | Path, min_columns: int = 1) -> tuple[np.ndarray, tuple[str, ...], tuple[int, ...]]:
    """Whitespace-separated numeric table with an optional non-numeric header.

    Returns ``(data, header_lines, line_numbers)``; ``line_numbers[i]`` is the 1-based line of
    data row ``i`` in the file.  Fortran ``D`` exponents are accepted.  Raises
    :class:`~ffad_opt.errors.FlightLogError` naming the row and column of the first problem.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise FlightLogError(f"{path}: cannot read flight log ({getattr(exc, 'strerror', None) or exc})") from None
    header: list[str] = []
    rows: list[list[float]] = []
    linenos: list[int] = []
    ncol = None
    first_data_line = None
    for lineno, line in enumerate(text.splitlines(), start=1):
        toks = line.split()
        if not toks:
            continue
        if first_data_line is None and not all(_is_number(tk) for tk in toks):
            if len(header) >= 20:
                raise FlightLogError(f"{path}: no numeric data in the first {lineno} lines")
            header.append(line.rstrip())
            continue
        if first_data_line is None:
            first_data_line = lineno
            ncol = len(toks)
        if len(toks) != ncol:
            raise FlightLogError(
                f"{path}: row {lineno} has {len(toks)} columns, expected {ncol} (as on line {first_data_line})")
        vals = []
        for j, tk in enumerate(toks, start=1):
            try:
                vals.append(float(tk.replace("D", "E").replace("d", "e")))
            except ValueError:
                raise FlightLogError(f"{path}: row {lineno}, column {j}: not a number: {tk!r}") from None
        rows.append(vals)
        linenos.append(lineno)
    if not rows:
        raise FlightLogError(f"{path}: no data rows")
    data = np.asarray(rows)
    if data.shape[1] < min_columns:
        raise FlightLogError(f"{path}: {data.shape[1]} columns, need at least {min_columns}")
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        r, c = bad[0]
        raise FlightLogError(f"{path}: row {linenos[r]}, column {c + 1}: value is not finite")
    return data, tuple(header), tuple(linenos)


def check_time_column(path, tcol: np.ndarray, dt: float, linenos: Sequence[int], column: int = 1) -> None:
    """FlightLogError unless ``tcol`` advances by ``dt`` (within 1 %) on every row."""
    if len(tcol) < 2:
        raise FlightLogError(f"{path}: need at least 2 data rows, got {len(tcol)}")
    steps = np.diff(tcol)
    if np.any(np.abs(steps - dt) > 0.01 * dt):
        k = int(np.argmax(np.abs(steps - dt)))
        raise FlightLogError(
            f"{path}: row {linenos[k + 1]}, column {column} (t): time step {steps[k]:.6g} s, expected {dt} s")


def read_asc(path: str | Path, dt: float = 0.1) -> HFB320Record:
    """Read ``hfb320_1_10.asc`` (plain) or ``hfb320_1_10_withHeader.asc`` (6-line header).

    Leading lines that are not all-numeric are taken as header.  The time axis is rebuilt as
    ``t = k*dt`` (the stored values jitter by about 1e-5 s).  Raises
    :class:`~ffad_opt.errors.FlightLogError` naming the row (1-based line number in the file)
    and column when the file is missing, empty, ragged, non-numeric or too narrow.
    """
    path = Path(path)
    data, header, linenos = read_table(path)
    need = max(ASC_COLUMNS.values())
    if data.shape[1] < need:
        missing = [k for k, c in ASC_COLUMNS.items() if c > data.shape[1]]
        raise FlightLogError(
            f"{path}: {data.shape[1]} columns, need at least {need}; missing column(s) "
            + ", ".join(f"{ASC_COLUMNS[k]} ({k})" for k in missing))
    check_time_column(path, data[:, 0], dt, linenos)
    n = len(data)
    t = np.arange(n) * dt
    u = data[:, [ASC_COLUMNS[k] - 1 for k in ASC_INPUTS]]
    y = data[:, [ASC_COLUMNS[k] - 1 for k in ASC_OUTPUTS]]
    return HFB320Record(path, float(dt), t, u, y, data, tuple(header))


@dataclass(frozen=True)
class Signal:
    """``scale * sum_j coefficients[j] * data[:, columns[j] - 1]`` (1-based columns)."""

    columns: tuple[int, ...]
    coefficients: tuple[float, ...]
    scale: float = 1.0

    def describe(self) -> str:
        if len(self.columns) == 1 and self.coefficients == (1.0,):
            return f"column {self.columns[0]}"
        return "columns " + ", ".join(str(c) for c in self.columns)


def signal_from_spec(value, where: str) -> Signal:
    """A :class:`Signal` from a problem-file entry: an integer column (1-based), or a table
    ``{column = 13, scale = 0.0174...}`` / ``{columns = [29, 28], coefficients = [0.5, -0.5],
    scale = ...}``.  Raises :class:`InputError` naming ``where`` (``file: key``)."""

    def fail(msg):
        return InputError(f"{where}: {msg}")

    def col(v, key):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise fail(f"{key} must be a 1-based column number, got {v!r}")
        return int(v)

    def num(v, key):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise fail(f"{key} must be a finite number, got {v!r}")
        return float(v)

    if not isinstance(value, Mapping):
        return Signal((col(value, "column"),), (1.0,))
    allowed = ("column", "columns", "coefficients", "scale")
    for k in value:
        if k not in allowed:
            raise fail(f"unknown key {k!r}; valid keys: {', '.join(allowed)}")
    if ("column" in value) == ("columns" in value):
        raise fail("give exactly one of 'column' or 'columns'")
    scale = num(value.get("scale", 1.0), "scale")
    if "column" in value:
        if "coefficients" in value:
            raise fail("'coefficients' goes with 'columns', not 'column'")
        return Signal((col(value["column"], "column"),), (1.0,), scale)
    cols = value["columns"]
    if not isinstance(cols, list) or not cols:
        raise fail(f"columns must be a non-empty list of column numbers, got {cols!r}")
    cols = tuple(col(c, "columns") for c in cols)
    coef = value.get("coefficients", [1.0] * len(cols))
    if not isinstance(coef, list) or len(coef) != len(cols):
        raise fail(f"coefficients must be a list of {len(cols)} numbers (one per column), got {coef!r}")
    return Signal(cols, tuple(num(c, "coefficients") for c in coef), scale)


def read_mat(path: str | Path, variable: str | None = None) -> np.ndarray:
    """The 2-D float array ``variable`` of a MATLAB ``.mat`` file (scipy.io.loadmat).

    ``variable=None``: the variable named like the file stem, else the only 2-D numeric
    variable.  Raises :class:`FlightLogError` (one line) when the file cannot be read, the
    variable is missing (naming the variables there are), or it is not a 2-D numeric array.
    """
    import scipy.io as sio

    path = Path(path)
    if not path.is_file():
        raise FlightLogError(f"{path}: flight record not found")
    try:
        contents = sio.loadmat(path)
    except Exception as exc:  # scipy raises ValueError, TypeError, MatReadError, OSError ...
        raise FlightLogError(f"{path}: cannot read as a MATLAB .mat file ({exc})") from None
    names = [k for k in contents if not k.startswith("__")]
    if variable is None:
        arrays = [k for k in names if isinstance(contents[k], np.ndarray) and contents[k].ndim == 2
                  and np.issubdtype(contents[k].dtype, np.number)]
        if path.stem in names:
            variable = path.stem
        elif len(arrays) == 1:
            variable = arrays[0]
        else:
            raise FlightLogError(f"{path}: give data.variable; the file holds "
                                 f"{', '.join(names) or 'no variables'}")
    if variable not in contents or variable.startswith("__"):
        raise FlightLogError(f"{path}: no variable {variable!r} in the file (it holds "
                             f"{', '.join(names) or 'no variables'})")
    a = contents[variable]
    if not isinstance(a, np.ndarray) or a.ndim != 2 or not np.issubdtype(a.dtype, np.number) \
            or np.iscomplexobj(a):
        raise FlightLogError(f"{path}: variable {variable!r} is not a 2-D real numeric array "
                             f"(got {getattr(a, 'shape', type(a).__name__)})")
    return np.asarray(a, dtype=float)


def extract_signals(path, data: np.ndarray, signals: Mapping[str, Signal],
                    rows: tuple[int, int] | None = None) -> np.ndarray:
    """``(N, len(signals))`` array of the given signals (in mapping order) from ``data``.

    ``rows = (first, last)``: 1-based inclusive row range.  Raises :class:`FlightLogError`
    naming the file, signal and column for a column beyond the array, and the row for NaN /
    infinite values in a used column.
    """
    nrow, ncol = data.shape
    if rows is not None:
        first, last = rows
        if not 1 <= first <= last <= nrow:
            raise FlightLogError(f"{path}: rows [{first}, {last}] outside the record's 1..{nrow}")
        sl = slice(first - 1, last)
    else:
        first, sl = 1, slice(None)
    out = []
    for name, sig in signals.items():
        for c in sig.columns:
            if c > ncol:
                raise FlightLogError(f"{path}: column {c} ({name}) does not exist; the file has "
                                     f"{ncol} columns")
        block = data[sl][:, [c - 1 for c in sig.columns]]
        bad = np.argwhere(~np.isfinite(block))
        if bad.size:
            r, j = bad[0]
            raise FlightLogError(f"{path}: row {first + r}, column {sig.columns[j]} ({name}): "
                                 "value is not finite (NaN or inf)")
        out.append(sig.scale * (block @ np.asarray(sig.coefficients)))
    return np.column_stack(out) if out else np.empty((len(data[sl]), 0))


def column_values(path, data: np.ndarray, name: str, spec) -> np.ndarray:
    """One signal (``spec``: a 1-based column number or a :class:`Signal`) of ``data``."""
    sig = spec if isinstance(spec, Signal) else Signal((int(spec),), (1.0,))
    return extract_signals(path, data, {name: sig})[:, 0]


#: 1-based columns of unStabAC_sim.asc
UNSTABLE_COLUMNS = {"t": 1, "DPlt": 2, "w": 3, "q": 4, "delta_e": 5, "az": 6}


@dataclass(frozen=True)
class UnstableRecord:
    """``unStabAC_sim.asc``: t rebuilt as k*dt, ``u = delta_e`` (N, 1), ``y = (az, w, q)``."""

    path: Path
    dt: float
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray


def read_unstable_asc(path: str | Path, dt: float = 0.05) -> UnstableRecord:
    """Read ``unStabAC_sim.asc`` (or the ``_header`` variant): one-line errors naming the row
    and column of a malformed, non-finite or missing entry."""
    path = Path(path)
    if not path.is_file():
        raise FlightLogError(f"{path}: flight record not found")
    data, _, linenos = read_table(path)
    if data.shape[1] < len(UNSTABLE_COLUMNS):
        raise FlightLogError(f"{path}: {data.shape[1]} columns, the unstable-aircraft record "
                             f"has {len(UNSTABLE_COLUMNS)} (T, DPlt, W, Q, DE, AZ)")
    check_time_column(path, data[:, 0], dt, linenos)
    col = {k: data[:, c - 1] for k, c in UNSTABLE_COLUMNS.items()}
    return UnstableRecord(path, float(dt), np.arange(len(data)) * dt, col["delta_e"][:, None],
                          np.column_stack([col["az"], col["w"], col["q"]]))
