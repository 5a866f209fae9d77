"""Issue 16: bad problem files through ``ffad-opt identify --problem``, in the style of the bad-log
cases of test_identify_ffad.py (test_cli_bad_log_one_line_exit_2): every one gives exactly one
line on stderr naming the file (or the record), exit status 2, nothing on stdout, no traceback,
and neither the problem file nor its record is changed.

The problem is a valid ATTAS short-period problem (it identifies, see the first test) on a
synthetic record in tmp_path; each case changes one thing: TOML syntax, wrong types, unknown
keys, unknown names, a missing or bad record, NaN / infinite / zero / negative numbers and
times, segments out of range.  A replacement that does not occur in the base text fails the
test (no case can pass by not changing anything).
"""
from __future__ import annotations

import hashlib
import re

import numpy as np
import pytest

from ffad_opt.cli import main

DT = 0.04
TRUE = {"Z0": -0.002, "Zalpha": -0.8, "Zq": 0.02, "Zde": -0.15, "M0": 0.05, "Malpha": -3.0, "Mq": -1.2, "Mde": -4.0}

PARAMS = """[parameters]
Z0 = { start = 0.0 }
Zalpha = { start = -0.5, bounds = [-5.0, 0.0] }
Zq = { start = 0.0 }
Zde = { start = -0.1 }
M0 = { start = 0.0 }
Malpha = { start = -2.0 }
Mq = { start = -1.0 }
Mde = { start = -3.0 }
"""

BASE = """[problem]
name = "sp"
model = "attas-short-period"

[data]
file = "m1.asc"
root = "problem"
format = "columns"
dt = 0.04
time_column = 1

[data.inputs]
delta_e = 2

[data.outputs]
alpha = 3
q = 4

[initial_state]
values = { alpha = 0.05, q = 0.0 }

""" + PARAMS + """
[outputs]
fit = ["alpha", "q"]
weights = { alpha = 1.0, q = 1.0 }

[estimation]
method = "oem"
optimizer = "gauss-newton"
max_iter = 50
tol = 1e-4
"""


def _record() -> np.ndarray:
    from ffad_opt.identify.models.reference_cases import reference_model

    def attas_short_period_model():
        return reference_model("attas-short-period")
    from ffad_opt.identify.core.simulator import build_simulator

    model = attas_short_period_model()
    n = 300
    t = np.arange(n) * DT
    u = np.zeros(n)
    for a, b, s in ((0.4, 1.0, 1), (1.0, 1.4, -1), (1.4, 1.6, 1), (1.6, 1.8, -1)):
        u[(t >= a) & (t < b)] = s * 0.02
    y = build_simulator(model, DT, n).simulate(np.array([0.05, 0.0]), u[:, None], model.param_vector(TRUE))
    y = y + np.random.default_rng(1).normal(0, (2e-4, 5e-4), size=y.shape)
    return np.column_stack([t, u, y])


def rep(old: str, new: str):
    def f(text: str) -> str:
        assert old in text, f"fuzz case does not apply: {old!r} not in the base problem"
        return text.replace(old, new, 1)
    return f


def both(*changes):
    def f(text: str) -> str:
        for c in changes:
            text = c(text)
        return text
    return f


def add(extra: str):
    return lambda text: text + extra


def _rows(fn):
    """A change of the record (a function of the 300 x 4 array, returning text)."""
    return ("record", fn)


SEG = '[[segments]]\nname = "s1"\nfile = "m1.asc"\n'

# id -> change of the problem text, or ("raw", bytes) for the whole file, or ("record", fn)
CASES = {
    # TOML syntax
    "unclosed string": rep('name = "sp"', 'name = "sp'),
    "unclosed table header": rep("[data]\n", "[data\n"),
    "duplicate key": rep("dt = 0.04\n", "dt = 0.04\ndt = 0.05\n"),
    "duplicate table": add('[problem]\nname = "x"\n'),
    "missing value": rep("dt = 0.04", "dt = "),
    "empty file": ("raw", b""),
    "binary garbage": ("raw", b"\x00\xff\xfe\x13garbage\x89PNG"),
    "latin-1 text": ("raw", 'name = "\xe9"\n'.encode("latin-1")),
    "a CSV, not TOML": ("raw", b"time_s,alpha_deg\n0,1\n"),
    # wrong types
    "problem is a number": rep('[problem]\nname = "sp"\nmodel = "attas-short-period"\n', "problem = 3\n"),
    "name is a number": rep('name = "sp"', "name = 1"),
    "model is a list": rep('model = "attas-short-period"', 'model = ["attas-short-period"]'),
    "file is a number": rep('file = "m1.asc"', "file = 3"),
    "dt is a string": rep("dt = 0.04", 'dt = "0.04"'),
    "dt is a boolean": rep("dt = 0.04", "dt = true"),
    "inputs is a number": both(rep("[data.inputs]\ndelta_e = 2\n", ""), rep("[data]\n", "[data]\ninputs = 5\n")),
    "inputs empty": rep("[data.inputs]\ndelta_e = 2\n", "[data.inputs]\n"),
    "column is a string": rep("delta_e = 2", 'delta_e = "two"'),
    "column is a float": rep("delta_e = 2", "delta_e = 1.5"),
    "column is zero": rep("alpha = 3", "alpha = 0"),
    "column is negative": rep("alpha = 3", "alpha = -3"),
    "parameters is a number": both(rep(PARAMS, ""), rep("[problem]\n", "parameters = 3\n[problem]\n")),
    "parameter is a string": rep("Z0 = { start = 0.0 }", 'Z0 = "zero"'),
    "start is a string": rep("Z0 = { start = 0.0 }", 'Z0 = { start = "a" }'),
    "free is a string": rep("Z0 = { start = 0.0 }", 'Z0 = { start = 0.0, free = "yes" }'),
    "bounds of one number": rep("bounds = [-5.0, 0.0]", "bounds = [-5.0]"),
    "bounds of strings": rep("bounds = [-5.0, 0.0]", 'bounds = ["a", 0.0]'),
    "unit is a number": rep("Z0 = { start = 0.0 }", "Z0 = { start = 0.0, unit = 3 }"),
    "x0 value is a string": rep("alpha = 0.05, q = 0.0", 'alpha = "x", q = 0.0'),
    "fit is a string": rep('fit = ["alpha", "q"]', 'fit = "alpha"'),
    "weight is a string": rep("alpha = 1.0, q = 1.0", 'alpha = "one", q = 1.0'),
    "max_iter is a float": rep("max_iter = 50", "max_iter = 1.5"),
    "max_iter is a string": rep("max_iter = 50", 'max_iter = "50"'),
    "segments is a number": rep("[problem]\n", "segments = 3\n[problem]\n"),
    "fem is a number": rep("[problem]\n", "fem = 3\n[problem]\n"),
    # unknown keys and values
    "unknown top-level key": rep("[problem]\n", "colour = 1\n[problem]\n"),
    "unknown data key": rep("dt = 0.04", "dt = 0.04\ncolums = 3"),
    "unknown parameter key": rep("Z0 = { start = 0.0 }", "Z0 = { strat = 1.0, start = 0.0 }"),
    "unknown estimation key": rep("tol = 1e-4", "tol = 1e-4\ntolerance = 1"),
    "unknown segment key": add(SEG + "row = [1, 2]\n"),
    "unknown fem key": both(rep('method = "oem"', 'method = "fem"'), add("[fem]\nbogus = 1\n")),
    "unknown root": rep('root = "problem"', 'root = "cloud"'),
    "unknown format": rep('format = "columns"', 'format = "xls"'),
    "unknown method": rep('method = "oem"', 'method = "fast"'),
    "unknown optimizer": rep('optimizer = "gauss-newton"', 'optimizer = "newton"'),
    "unknown start mode": rep("tol = 1e-4", 'tol = 1e-4\nstart = "random"'),
    "unknown integration": rep("tol = 1e-4", 'tol = 1e-4\nintegration = "euler"'),
    "variable on a columns record": rep("dt = 0.04", 'dt = 0.04\nvariable = "x"'),
    # unknown names
    "unknown model": rep('model = "attas-short-period"', 'model = "boeing-747"'),
    "unknown parameter name": rep("Z0 = { start = 0.0 }", "Z0 = { start = 0.0 }\nZfoo = { start = 1.0 }"),
    "unknown input name": rep("delta_e = 2", "delta_x = 2"),
    "extra input name": rep("delta_e = 2", "delta_e = 2\ndelta_x = 2"),
    "unknown output name": rep("q = 4\n", "q = 4\nbeta = 4\n"),
    "fit names no column": rep('fit = ["alpha", "q"]', 'fit = ["alpha", "zz"]'),
    "unknown state in x0": rep("alpha = 0.05, q = 0.0", "alpha = 0.05, q = 0.0, zz = 1.0"),
    "estimated state without value": rep("values = { alpha = 0.05, q = 0.0 }", 'values = { alpha = 0.05 }\nestimate = ["q"]'),
    "bias of an unfitted output": rep("weights = { alpha = 1.0, q = 1.0 }", 'weights = { alpha = 1.0, q = 1.0 }\nbias = ["zz"]'),
    # missing keys / empty things
    "no [problem]": rep('[problem]\nname = "sp"\nmodel = "attas-short-period"\n', ""),
    "no model": rep('model = "attas-short-period"\n', ""),
    "no file, no segments": rep('file = "m1.asc"\n', ""),
    "no parameters": rep(PARAMS, ""),
    "empty fit": rep('fit = ["alpha", "q"]', "fit = []"),
    "nothing free": lambda t: re.sub(r"^(\w+ = \{ start = [^}]*) \}$", r"\1, free = false }", t, flags=re.M),
    "empty segments": rep("[problem]\n", "segments = []\n[problem]\n"),
    # numbers: NaN, infinite, zero, negative
    "NaN lower bound": rep("bounds = [-5.0, 0.0]", "bounds = [nan, 0.0]"),
    "NaN upper bound": rep("bounds = [-5.0, 0.0]", "bounds = [-5.0, nan]"),
    "infinite bounds": rep("bounds = [-5.0, 0.0]", "bounds = [inf, -inf]"),
    "reversed bounds": rep("bounds = [-5.0, 0.0]", "bounds = [0.0, -5.0]"),
    "start outside bounds": rep("Zalpha = { start = -0.5,", "Zalpha = { start = 5.0,"),
    "NaN start": rep("Z0 = { start = 0.0 }", "Z0 = { start = nan }"),
    "infinite start": rep("Z0 = { start = 0.0 }", "Z0 = { start = inf }"),
    "NaN x0": rep("alpha = 0.05, q = 0.0", "alpha = nan, q = 0.0"),
    "infinite x0": rep("alpha = 0.05, q = 0.0", "alpha = 0.05, q = -inf"),
    "NaN weight": rep("alpha = 1.0, q = 1.0", "alpha = nan, q = 1.0"),
    "infinite weight": rep("alpha = 1.0, q = 1.0", "alpha = inf, q = 1.0"),
    "negative weight": rep("alpha = 1.0, q = 1.0", "alpha = -1.0, q = 1.0"),
    "all weights zero": rep("alpha = 1.0, q = 1.0", "alpha = 0.0, q = 0.0"),
    "zero max_iter": rep("max_iter = 50", "max_iter = 0"),
    "negative tol": rep("tol = 1e-4", "tol = -1e-4"),
    "zero tol": rep("tol = 1e-4", "tol = 0.0"),
    "NaN tol": rep("tol = 1e-4", "tol = nan"),
    # times
    "zero dt": rep("dt = 0.04", "dt = 0.0"),
    "negative dt": rep("dt = 0.04", "dt = -0.04"),
    "NaN dt": rep("dt = 0.04", "dt = nan"),
    "infinite dt": rep("dt = 0.04", "dt = inf"),
    "dt disagrees with the time column": rep("dt = 0.04", "dt = 0.1"),
    "time column zero": rep("time_column = 1", "time_column = 0"),
    "time column beyond the record": rep("time_column = 1", "time_column = 9"),
    "time column not time": rep("time_column = 1", "time_column = 2"),
    "time runs backwards": _rows(lambda a: np.column_stack([a[::-1, 0], a[:, 1:]])),
    "time repeats": _rows(lambda a: np.column_stack([np.repeat(a[::2, 0], 2), a[:, 1:]])),
    "negative times, non-uniform": _rows(lambda a: np.column_stack([-(a[:, 0] ** 2), a[:, 1:]])),
    # the record
    "missing record": rep('file = "m1.asc"', 'file = "nope.asc"'),
    "record is a directory": rep('file = "m1.asc"', 'file = "."'),
    "absolute record missing": rep('file = "m1.asc"\nroot = "problem"', 'file = "/nonexistent/m1.asc"\nroot = "absolute"'),
    "column beyond the record": rep("q = 4", "q = 9"),
    "empty record": ("record", lambda a: ""),
    "garbage record": ("record", lambda a: "\x00\xff garbage\n" * 3),
    "record with a NaN": _rows(lambda a: np.where(np.arange(a.size).reshape(a.shape) == 41, np.nan, a)),
    "record with an infinity": _rows(lambda a: np.where(np.arange(a.size).reshape(a.shape) == 42, np.inf, a)),
    "record of one row": _rows(lambda a: a[:1]),
    "ragged record": ("record", lambda a: "0 1 2 3\n0.04 1 2\n"),
    "mat record that is text": rep('format = "columns"', 'format = "mat"'),
    # segments out of range
    "rows beyond the record": add(SEG + "rows = [1, 9999]\n"),
    "rows start beyond the record": add(SEG + "rows = [301, 400]\n"),
    "rows from zero": add(SEG + "rows = [0, 10]\n"),
    "rows reversed": add(SEG + "rows = [50, 10]\n"),
    "rows of one sample": add(SEG + "rows = [5, 5]\n"),
    "rows of floats": add(SEG + "rows = [1.5, 10]\n"),
    "rows of strings": add(SEG + 'rows = ["a", 10]\n'),
    "rows of three": add(SEG + "rows = [1, 10, 20]\n"),
    "segment file missing": add('[[segments]]\nname = "s1"\nfile = "nope.asc"\n'),
    "segment x0_from unknown": add(SEG + 'x0_from = "zz"\n'),
    "segment fixed x0 without values": add(SEG + 'x0 = "fixed"\n'),
    "segment x0 NaN": add(SEG + 'x0 = "fixed"\nx0_values = { alpha = nan, q = 0.0 }\n'),
    "segment name with brackets": add(SEG.replace('"s1"', '"s[1]"')),
    "segment rows overlap": add(SEG + "rows = [1, 200]\n" + SEG.replace("s1", "s2") + "rows = [100, 300]\n"),
}


#: the part of the one line that names what is wrong (after "ffad-opt identify: error: ")
NEEDLES = {
    "unclosed string": "p.toml: invalid TOML",
    "unclosed table header": "p.toml: invalid TOML: Expected ']'",
    "duplicate key": "p.toml: invalid TOML: Cannot overwrite a value (at line 10",
    "duplicate table": "p.toml: invalid TOML: Cannot declare ('problem',) twice",
    "missing value": "p.toml: invalid TOML: Invalid value (at line 9",
    "empty file": "p.toml: missing required key 'problem'",
    "binary garbage": "p.toml: not a text (UTF-8) TOML problem file",
    "latin-1 text": "p.toml: not a text (UTF-8) TOML problem file",
    "a CSV, not TOML": "p.toml: invalid TOML",
    "problem is a number": "p.toml: problem: must be a table, got int",
    "name is a number": "p.toml: problem.name: must be a string",
    "model is a list": "p.toml: problem.model: must be a string",
    "file is a number": "p.toml: data.file: must be a string",
    "dt is a string": "p.toml: data.dt: must be a number, got '0.04'",
    "dt is a boolean": "p.toml: data.dt: must be a number, got True",
    "inputs is a number": "p.toml: data.inputs: must be a non-empty table",
    "inputs empty": "p.toml: data.inputs: must be a non-empty table",
    "column is a string": "p.toml: data.inputs.delta_e: must be an integer, got 'two'",
    "column is a float": "p.toml: data.inputs.delta_e: must be an integer, got 1.5",
    "column is zero": "p.toml: data.outputs.alpha: must be >= 1, got 0",
    "column is negative": "p.toml: data.outputs.alpha: must be >= 1, got -3",
    "parameters is a number": "p.toml: parameters: must be a non-empty table",
    "parameter is a string": "p.toml: parameters.Z0: must be a table, got str",
    "start is a string": "p.toml: parameters.Z0.start: must be a number, got 'a'",
    "free is a string": "p.toml: parameters.Z0.free: must be true or false",
    "bounds of one number": "p.toml: parameters.Zalpha.bounds: must be [lower, upper]",
    "bounds of strings": "p.toml: parameters.Zalpha.bounds[0]: must be a number",
    "unit is a number": "p.toml: parameters.Z0.unit: must be a string",
    "x0 value is a string": "p.toml: initial_state.values.alpha: must be a number",
    "fit is a string": "p.toml: outputs.fit: must be a list of names",
    "weight is a string": "p.toml: outputs.weights.alpha: must be a number",
    "max_iter is a float": "p.toml: estimation.max_iter: must be an integer, got 1.5",
    "max_iter is a string": "p.toml: estimation.max_iter: must be an integer, got '50'",
    "segments is a number": "p.toml: segments: must be a non-empty array of tables",
    "fem is a number": "p.toml: fem: must be a table",
    "unknown top-level key": "p.toml: unknown key 'colour'",
    "unknown data key": "p.toml: unknown key 'data.colums'",
    "unknown parameter key": "p.toml: unknown key 'parameters.Z0.strat'",
    "unknown estimation key": "p.toml: unknown key 'estimation.tolerance'",
    "unknown segment key": "p.toml: unknown key segments[1].'row'",
    "unknown fem key": "[fem]: unknown key 'bogus'",
    "unknown root": "p.toml: data.root: must be one of shared, problem, absolute; got 'cloud'",
    "unknown format": "p.toml: data.format: must be one of columns, csv, mat; got 'xls'",
    "unknown method": "p.toml: estimation.method: unknown method 'fast'",
    "unknown optimizer": "p.toml: estimation.optimizer: must be one of gauss-newton, levenberg-marquardt",
    "unknown start mode": "p.toml: estimation.start: must be one of given, equation-error, robust",
    "unknown integration": "p.toml: estimation.integration: must be one of rk4; got 'euler'",
    "variable on a columns record": "p.toml: data.variable: only for data.format = 'mat'",
    "unknown model": "p.toml: problem.model: unknown model 'boeing-747'",
    "unknown parameter name": "p.toml: parameters.Zfoo: model 'attas-short-period' has no parameter 'Zfoo'",
    "unknown input name": "p.toml: data.inputs.delta_x: model 'attas-short-period' has no input 'delta_x'; "
                          "did you mean delta_e?",
    "extra input name": "p.toml: data.inputs.delta_x: model 'attas-short-period' has no input 'delta_x'",
    "unknown output name": "p.toml: data.outputs.beta: model 'attas-short-period' has no output 'beta'",
    "fit names no column": "p.toml: outputs.fit: output 'zz' has no column in data.outputs",
    "unknown state in x0": "p.toml: initial_state.values.zz: model 'attas-short-period' has no state 'zz'",
    "estimated state without value": "p.toml: initial_state.estimate: state 'q' has no entry",
    "bias of an unfitted output": "p.toml: outputs.bias: output 'zz' is not in outputs.fit",
    "no [problem]": "p.toml: missing required key 'problem'",
    "no model": "p.toml: missing required key 'problem.model'",
    "no file, no segments": "p.toml: missing required key 'data.file'",
    "no parameters": "p.toml: missing required key 'parameters'",
    "empty fit": "p.toml: outputs.fit: empty list",
    "nothing free": "p.toml: parameters: no parameter is free",
    "empty segments": "p.toml: segments: must be a non-empty array of tables",
    "NaN lower bound": "p.toml: parameters.Zalpha.bounds[0]: must be a finite number, got nan",
    "NaN upper bound": "p.toml: parameters.Zalpha.bounds[1]: must be a finite number, got nan",
    "infinite bounds": "p.toml: parameters.Zalpha.bounds: lower inf must be below upper -inf",
    "reversed bounds": "p.toml: parameters.Zalpha.bounds: lower 0.0 must be below upper -5.0",
    "start outside bounds": "p.toml: parameters.Zalpha.start: start 5.0 lies outside bounds [-5.0, 0.0]",
    "NaN start": "p.toml: parameters.Z0.start: must be a finite number, got nan",
    "infinite start": "p.toml: parameters.Z0.start: must be a finite number, got inf",
    "NaN x0": "p.toml: initial_state.values.alpha: must be a finite number, got nan",
    "infinite x0": "p.toml: initial_state.values.q: must be a finite number, got -inf",
    "NaN weight": "p.toml: outputs.weights.alpha: must be a finite number, got nan",
    "infinite weight": "p.toml: outputs.weights.alpha: must be a finite number, got inf",
    "negative weight": "p.toml: outputs.weights.alpha: must be >= 0, got -1.0",
    "all weights zero": "p.toml: outputs.weights: every fitted output has weight 0",
    "zero max_iter": "p.toml: estimation.max_iter: must be >= 1, got 0",
    "negative tol": "p.toml: estimation.tol: must be positive, got -0.0001",
    "zero tol": "p.toml: estimation.tol: must be positive, got 0.0",
    "NaN tol": "p.toml: estimation.tol: must be a finite number, got nan",
    "zero dt": "p.toml: data.dt: must be positive, got 0.0",
    "negative dt": "p.toml: data.dt: must be positive, got -0.04",
    "NaN dt": "p.toml: data.dt: must be a finite number, got nan",
    "infinite dt": "p.toml: data.dt: must be a finite number, got inf",
    "dt disagrees with the time column": "m1.asc: row 117, column 1 (t): time step 0.04 s, expected 0.1 s",
    "time column zero": "p.toml: data.time_column: must be >= 1, got 0",
    "time column beyond the record": "m1.asc: column 9 (time) does not exist; the file has 4 columns",
    "time column not time": "m1.asc: row 26, column 2 (t): time step -0.04 s, expected 0.04 s",
    "time runs backwards": "m1.asc: row 2, column 1 (t): time step -0.04 s",
    "time repeats": "m1.asc: row 15, column 1 (t): time step 0.08 s, expected 0.04 s",
    "negative times, non-uniform": "m1.asc: row 300, column 1 (t): time step -0.9552 s",
    "missing record": "p.toml: flight record {tmp}/nope.asc not found",
    "record is a directory": "p.toml: flight record {tmp} is a directory",
    "absolute record missing": "p.toml: flight record /nonexistent/m1.asc not found",
    "column beyond the record": "m1.asc: column 9 (q) does not exist; the file has 4 columns",
    "empty record": "m1.asc: no data rows",
    "garbage record": "m1.asc: no data rows",
    "record with a NaN": "m1.asc: row 11, column 2: value is not finite",
    "record with an infinity": "m1.asc: row 11, column 3: value is not finite",
    "record of one row": "m1.asc: need at least 2 data rows, got 1",
    "ragged record": "m1.asc: row 2 has 3 columns, expected 4",
    "mat record that is text": "m1.asc: cannot read as a MATLAB .mat file",
    "rows beyond the record": "p.toml: segment 's1': rows [1, 9999] beyond the 300 rows of",
    "rows start beyond the record": "p.toml: segment 's1': rows [301, 400] beyond the 300 rows of",
    "rows from zero": "p.toml: segments[1].rows: must be [first, last], 1-based, first <= last; got [0, 10]",
    "rows reversed": "p.toml: segments[1].rows: must be [first, last], 1-based, first <= last; got [50, 10]",
    "rows of one sample": "segment 's1' has 1 samples, not more than the 2 states",
    "rows of floats": "p.toml: segments[1].rows: must be [first, last]",
    "rows of strings": "p.toml: segments[1].rows: must be [first, last]",
    "rows of three": "p.toml: segments[1].rows: must be [first, last]",
    "segment file missing": "p.toml: flight record {tmp}/nope.asc not found",
    "segment x0_from unknown": "p.toml: segments[1].x0_from: no segment 'zz'",
    "segment fixed x0 without values": "p.toml: segments[1].x0_values: x0 = 'fixed' needs x0_values",
    "segment x0 NaN": "p.toml: segments[1].x0_values.alpha: must be a finite number, got nan",
    "segment name with brackets": "p.toml: segments[1].name: 's[1]' must not contain spaces or brackets",
    "segment rows overlap": "p.toml: segments 's1' and 's2' read the same data (",
}


@pytest.fixture(scope="module")
def record_text():
    import io

    buf = io.StringIO()
    np.savetxt(buf, _record())
    return buf.getvalue()


def _sha(p):
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None


def _setup(tmp_path, record_text, case):
    rec = tmp_path / "m1.asc"
    rec.write_text(record_text)
    p = tmp_path / "p.toml"
    if isinstance(case, tuple) and case[0] == "raw":
        p.write_bytes(case[1])
    elif isinstance(case, tuple):   # a changed record
        a = np.loadtxt(rec)
        out = case[1](a)
        if isinstance(out, str):
            rec.write_text(out)
        else:
            np.savetxt(rec, out)
        p.write_text(BASE)
    else:
        text = case(BASE)
        assert text != BASE
        p.write_text(text)
    return p, rec


def test_base_problem_identifies(tmp_path, capsys, record_text):
    """The unchanged problem is valid: it converges to the truth within 4 Cramer-Rao errors."""
    import json

    p, _ = _setup(tmp_path, record_text, lambda t: t + "\n")
    rc = main(["identify", "--problem", str(p), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    est = {q["name"]: q for q in json.loads(out)["parameters"]}
    for k, v in TRUE.items():
        assert abs(est[k]["estimate"] - v) < 4 * est[k]["stderr"], k


@pytest.mark.parametrize("case", list(CASES))
def test_bad_problem_file_one_line_exit_2(tmp_path, capsys, record_text, case):
    p, rec = _setup(tmp_path, record_text, CASES[case])
    before = (_sha(p), _sha(rec))
    rc = main(["identify", "--problem", str(p)])
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, (rc, err[-2000:])
    assert len(lines) == 1 and lines[0].startswith("ffad-opt identify: error: ") and "Traceback" not in err, err
    assert out == ""
    assert NEEDLES[case].format(tmp=tmp_path) in lines[0]
    assert (_sha(p), _sha(rec)) == before


def test_every_case_has_its_message():
    assert set(NEEDLES) == set(CASES)
