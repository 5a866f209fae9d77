"""Issue 15: bad model files.  Each variant changes one thing in the ``[model]`` table of
problems/examples/lateral-nonlinear.toml (a replacement that does not occur fails the test)
and runs ``ffad-opt identify --problem``: exactly one line on stderr naming the file, the table
and (for an equation) the expression and its column, exit status 2, nothing on stdout, no
traceback, the file unchanged, and no user code run (a marker file a call would create stays
absent)."""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from ffad_opt.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "problems" / "examples" / "lateral-nonlinear.toml"
BASE = EXAMPLE.read_text()
P = '"Lb*beta + Lp*p + Lr*r + Lda*delta_a + Lpp*p*abs(p)"'
R = '"Nb*beta + Nr*r + Ndr*delta_r"'


def _p(expr):
    return ("p = " + P, "p = " + expr)


# (name, (old, new), needles that must be in the one line)
CASES = [
    ("syntax open paren", _p('"Lb*(beta + Lp*p"'), ["[model.derivatives] p =", "syntax error"]),
    ("syntax double op", _p('"Lb*beta + * Lp"'), ["[model.derivatives] p =", "column", "syntax error"]),
    ("syntax trailing op", _p('"Lb*beta +"'), ["syntax error"]),
    ("syntax empty", _p('""'), ["empty equation"]),
    ("syntax blank", _p('"   "'), ["empty equation"]),
    ("syntax assignment", _p('"x = Lb*beta"'), ["syntax error"]),
    ("syntax statement", _p('"import os"'), ["syntax error"]),
    ("syntax semicolon", _p('"Lb*beta; Lp"'), ["syntax error"]),
    ("unknown symbol close", _p('"Lbb*beta + Lp*p"'), ["unknown symbol 'Lbb'", "did you mean", "column 1"]),
    ("unknown symbol", _p('"Lb*beta + zzz"'), ["unknown symbol 'zzz'", "column 11"]),
    ("unknown state typo", _p('"Lb*betta + Lp*p"'), ["unknown symbol 'betta'; did you mean beta"]),
    ("output name used", _p('"Lb*beta + ay"'), ["unknown symbol 'ay'"]),
    ("variable defined later", ("[model.variables]\nY = ", "[model.variables]\nZ = \"Y\"\nY = "),
     ["[model.variables] Z =", "defined later"]),
    ("variable self", ("[model.variables]\nY = \"Yb*beta + Ydr*delta_r\"", "[model.variables]\nY = \"Y + Yb*beta + Ydr*delta_r\""),
     ["refers to itself"]),
    ("dunder import", _p("\"__import__('os').system('touch MARKER')\""), ["[model.derivatives] p =", "not allowed"]),
    ("dunder name", _p('"__builtins__"'), ["'__builtins__' is not allowed"]),
    ("eval", _p('"eval(Lb)"'), ["function 'eval' is not allowed"]),
    ("exec", _p('"exec(Lb)"'), ["function 'exec' is not allowed"]),
    ("open", _p('"open(Lb)"'), ["function 'open' is not allowed"]),
    ("getattr", _p('"getattr(Lb, Lp)"'), ["function 'getattr' is not allowed"]),
    ("attribute", _p('"Lb.real"'), ["attribute access not allowed", "column 1"]),
    ("attribute call", _p('"ca.sin(beta)"'), ["only calls of the functions"]),
    ("subscript", _p('"Lb[0]"'), ["subscripts not allowed"]),
    ("lambda", _p('"(lambda: 1)()"'), ["only calls of the functions", "not 'lambda: 1'"]),
    ("lambda plain", _p('"lambda x: x"'), ["lambda not allowed"]),
    ("comprehension", _p('"[x for x in beta]"'), ["comprehensions not allowed"]),
    ("string", _p("\"'abc'\""), ["strings are not allowed"]),
    ("conditional", _p('"Lb if beta > 0 else Lp"'), ["use if_else"]),
    ("boolean", _p('"Lb and Lp"'), ["'and' / 'or'"]),
    ("walrus", _p('"(x := Lb)"'), ["':=' assignment"]),
    ("keyword arg", _p('"sin(x=beta)"'), ["keyword arguments"]),
    ("wrong arity", _p('"sin(beta, p)"'), ["sin() takes 1 argument, got 2"]),
    ("comparison outside if_else", _p('"Lb*(beta > 0)"'), ["comparison is allowed only"]),
    ("chained comparison", _p('"if_else(0 < beta < 1, Lb, Lp)"'), ["one comparison"]),
    ("bitwise op", _p('"Lb ^ Lp"'), ["operator BitXor is not allowed"]),
    ("modulo", _p('"Lb % Lp"'), ["operator Mod is not allowed"]),
    ("floor div", _p('"Lb // Lp"'), ["operator FloorDiv is not allowed"]),
    ("not", _p('"not Lb"'), ["operator Not is not allowed"]),
    ("comment", _p('"Lb*beta # + Lp*p"'), ["'#' is not allowed"]),
    ("non-ascii", _p('"Lb*beta + \u03b1"'), ["ASCII only"]),
    ("huge exponent", _p('"Lb*beta**1000"'), ["exponent 1000 is too large"]),
    ("tower of exponents", _p('"2**2**2**2**2"'), ["exponent"]),
    ("overflow literal", _p('"1e400*Lb"'), ["not finite"]),
    ("overflow product", _p('"1e300*1e300*Lb*beta + Lp*p + Lr*r + Lda*delta_a + Lpp*p*abs(p)"'), ["non-finite"]),
    ("huge integer", _p('"' + "9" * 40 + '*Lb"'), ["too large"]),
    ("division by literal zero", _p('"Lb*beta/0 + Lp*p + Lr*r + Lda*delta_a + Lpp*p*abs(p)"'), ["division by zero"]),
    ("division by zero start", ("Lpp = { start = -0.5 }", "Lpp = { start = 0.0 }"),
     None),   # set below: the equation divides by Lpp
    ("deep nesting", _p('"' + "sin(" * 60 + "beta" + ")" * 60 + '"'), ["nest"]),
    ("too long", _p('"' + "+".join(["Lb*beta"] * 400) + '"'), ["characters (at most 2000)"]),
    ("not a string", _p("3"), ["must be a string"]),
    ("unit mismatch add", _p('"Lb*beta + Lp"'), ["unit mismatch: adding", "column 11"]),
    ("unit mismatch derivative", ("phi = \"p\"", "phi = \"p*p\""), ["[model.derivatives] phi", "d" "phi/dt must be"]),
    ("unit mismatch sin", _p('"Lb*beta + Lp*p + Lr*r + Lda*delta_a + Lpp*p*abs(p) + Lp*sin(p)"'),
     ["sin() of 'p'", "must be an angle"]),
    ("unit mismatch output", ('ay = { equation = "V*Y", unit = "m/s^2" }', 'ay = { equation = "V*Y", unit = "m/s" }'),
     ["[model.outputs] ay", "declared in m/s"]),
    ("unknown unit", ('Yb  = "1/s"', 'Yb  = "1/fortnight"'), ["[model.parameters] Yb", "unknown unit 'fortnight'"]),
    ("bad unit syntax", ('Yb  = "1/s"', 'Yb  = "1//s"'), ["cannot be read"]),
    ("problem unit disagrees", ("Yb  = { start = -0.10 }", 'Yb  = { start = -0.10, unit = "1/s^2" }'),
     ["parameters.Yb.unit", "disagrees with the model's '1/s'"]),
    ("state with no derivative", ('phi = "p"\n', ""), ["[model.derivatives]", "phi has no derivative", "3 equations for 4 states"]),
    ("derivative of a non-state", ('phi = "p"\n', 'phi = "p"\nphii = "p"\n'), ["'phii' is not a state", "did you mean phi"]),
    ("derivatives list wrong count", None, None),   # derivatives = [three equations] (_write)
    ("parameter unused", ('Ndr = "1/s^2"', 'Ndr = "1/s^2"\nNxx = "1/s"'), ["parameter 'Nxx' appears in no equation"]),
    ("reserved name", ('Yb  = "1/s"', 'sin = "1/s"'), ["'sin' is reserved"]),
    ("keyword name", ('Yb  = "1/s"', 'lambda = "1/s"'), ["'lambda' is reserved"]),
    ("duplicate across kinds", ('Yb  = "1/s"', 'Yb  = "1/s"\nbeta = "1/s"'), ["'beta' is already declared as a state"]),
    ("unknown model key", ("[model.variables]", "[model.equations]\nx = \"1\"\n\n[model.variables]"),
     ["unknown key 'equations'"]),
    ("missing derivatives", None, ["missing 'derivatives'"]),
    ("problem.model disagrees", ('description = "beta, p', 'model = "hfb320"\ndescription = "beta, p'),
     ["problem.model", "'hfb320' but the file's [model] table is 'lateral-nonlinear'"]),
    ("problem parameter not in model", ("Ndr = { start = -1.8 }", "Ndr = { start = -1.8 }\nNdrr = { start = 1.0 }"),
     ["parameters.Ndrr: model 'lateral-nonlinear' has no parameter 'Ndrr'"]),
    ("constant without unit", ('V = { value = 60.0, unit = "m/s" }', "V = { value = 60.0 }"),
     ["[model.constants] V", "must be { value"]),
    ("default not a number", ('Yb  = "1/s"', 'Yb  = { unit = "1/s", default = "x" }'), ["default must be a finite number"]),
]


def _variant(case):
    name, rep, needles = case
    text = BASE
    if name == "division by zero start":
        text = text.replace(_p(P)[0], "p = " + P[:-1] + ' + Lr*r*Lpp/Lpp"')
        return text.replace(*rep), ["division by zero at the parameters' start values", "Lpp = 0", "column"]
    if name == "derivatives list wrong count":
        return None, ["3 equations for the 4 states"]
    if name == "missing derivatives":
        i, j = text.index("[model.derivatives]"), text.index("[model.outputs]")
        return text[:i] + text[j:], needles
    assert rep[0] in text, f"{name}: {rep[0]!r} not in the base file"
    return text.replace(rep[0], rep[1], 1), needles


def _write(tmp_path, name):
    case = next(c for c in CASES if c[0] == name)
    text, needles = _variant(case)
    if name == "derivatives list wrong count":
        base = BASE
        i, j = base.index("[model.derivatives]"), base.index("[model.outputs]")
        base = base[:i] + base[j:]
        k = base.index("[model.parameters]")
        text = base[:k] + 'derivatives = ["Y + g*sin(phi)/V - r", ' + P + ", " + R + "]\n\n" + base[k:]
    assert text != BASE, name
    p = tmp_path / "lat.toml"
    p.write_text(text)
    shutil.copy(EXAMPLE.with_suffix(".csv"), tmp_path / "lateral-nonlinear.csv")
    return p, needles


def test_there_are_at_least_50_variants():
    assert len(CASES) >= 50


@pytest.mark.parametrize("name", [c[0] for c in CASES])
def test_bad_model_file_one_line_exit_2(tmp_path, name, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    p, needles = _write(tmp_path, name)
    before = p.read_bytes()
    rc = main(["identify", "--problem", str(p)])
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, (rc, err[-1500:])
    assert len(lines) == 1 and lines[0].startswith("ffad-opt identify: error: ") and "Traceback" not in err, err
    assert out == ""
    assert str(p) in lines[0]
    for nd in needles:
        assert nd in lines[0], (nd, lines[0])
    if ": column " in lines[0] and "[model." in lines[0]:
        assert re.search(r"lat\.toml:\d+: \[model\.", lines[0]), lines[0]   # the file's line too
    assert p.read_bytes() == before
    assert not (tmp_path / "MARKER").exists()

