"""The equations of a model file (:mod:`.model_file`) as CasADi SX: a small translator over
Python's ``ast`` with an allow-list.  User text is never ``eval``-ed or compiled: it is parsed
(``ast.parse(mode="eval")``) and every node is checked against the allow-list before one of
the two walks below runs on it.

Allowed: numbers; names (states, inputs, parameters, constants, earlier variables, ``pi``);
``+ - * / **`` and unary ``-``/``+``; calls of the functions in :data:`FUNCTIONS` (positional
arguments only); a comparison ``< <= > >=`` as the first argument of ``if_else``.  Anything
else (attribute access, subscripts, lambdas, keywords, strings, ``__import__``, comprehensions,
conditional expressions, comments) is refused with its column.  Limits: 2000 characters, 40
levels of nesting, a constant exponent within +-16, no non-finite or complex constant.

Two walks over a checked tree:

* :func:`to_sx`: the value, names bound to ``SX`` symbols or floats (constants fold as floats,
  exactly as the same expression written in Python over CasADi would);
* :func:`infer_unit`: the unit (:mod:`.model_units`), raising at the first mismatch.

Errors are :class:`ExpressionError` with a message and a 1-based column; :mod:`.model_file`
adds the file, the table and the expression.
"""
from __future__ import annotations

import ast
import keyword
import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from .model_units import DIMENSIONLESS, Unit, format_unit, same_unit

__all__ = ["ExpressionError", "FUNCTIONS", "RESERVED", "MAX_EXPONENT", "parse", "symbols", "to_sx",
           "infer_unit", "Quantity", "valid_name"]

MAX_LENGTH = 2000
MAX_DEPTH = 40
MAX_EXPONENT = 16.0


class ExpressionError(Exception):
    """``msg`` at 1-based ``col`` of the expression (None: the whole expression)."""

    def __init__(self, msg: str, col: int | None = None):
        super().__init__(msg)
        self.msg, self.col = msg, col


def _ca():
    import casadi as ca

    return ca


#: name -> (number of arguments, CasADi function name, unit rule)
FUNCTIONS: dict[str, tuple[int, str, str]] = {
    "sin": (1, "sin", "angle"), "cos": (1, "cos", "angle"), "tan": (1, "tan", "angle"),
    "asin": (1, "asin", "pure"), "acos": (1, "acos", "pure"), "atan": (1, "atan", "pure"),
    "atan2": (2, "atan2", "same->pure"),
    "sinh": (1, "sinh", "pure"), "cosh": (1, "cosh", "pure"), "tanh": (1, "tanh", "pure"),
    "exp": (1, "exp", "pure"), "log": (1, "log", "pure"), "log10": (1, "log10", "pure"),
    "sqrt": (1, "sqrt", "sqrt"), "abs": (1, "fabs", "same"), "sign": (1, "sign", "any->pure"),
    "min": (2, "fmin", "same"), "max": (2, "fmax", "same"), "if_else": (3, "if_else", "if"),
}
#: names a model may not declare (functions, ``pi``, Python keywords)
RESERVED = frozenset(FUNCTIONS) | {"pi"} | frozenset(keyword.kwlist) | frozenset(keyword.softkwlist)
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">="}
_NODE_NAMES = {ast.Attribute: "attribute access", ast.Subscript: "subscripts", ast.Lambda: "lambda",
               ast.IfExp: "'a if c else b' (use if_else(c, a, b))", ast.BoolOp: "'and' / 'or'",
               ast.ListComp: "comprehensions", ast.GeneratorExp: "comprehensions",
               ast.DictComp: "comprehensions", ast.SetComp: "comprehensions", ast.List: "lists",
               ast.Tuple: "tuples", ast.Dict: "dicts", ast.Set: "sets", ast.Starred: "'*' unpacking",
               ast.NamedExpr: "':=' assignment", ast.JoinedStr: "strings", ast.Await: "await",
               ast.Yield: "yield", ast.YieldFrom: "yield", ast.Slice: "slices"}


def valid_name(name: str) -> bool:
    """An ASCII identifier, not reserved and not starting with ``__``."""
    return (isinstance(name, str) and name.isascii() and name.isidentifier() and not name.startswith("__")
            and name not in RESERVED)


def _col(node) -> int | None:
    c = getattr(node, "col_offset", None)
    return None if c is None else c + 1


def _text(node, limit: int = 40) -> str:
    s = ast.unparse(node)
    return s if len(s) <= limit else s[: limit - 3] + "..."


def parse(text) -> ast.expr:
    """The checked tree of ``text`` (:class:`ExpressionError` for anything not allowed)."""
    if not isinstance(text, str):
        raise ExpressionError(f"an equation must be a string in quotes, got {type(text).__name__} {text!r}")
    if not text.strip():
        raise ExpressionError("empty equation")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"equation of {len(text)} characters (at most {MAX_LENGTH})")
    for i, ch in enumerate(text, 1):
        if ch in "\n\r\t":
            continue
        if not (ch.isascii() and ch.isprintable()):
            raise ExpressionError(f"character {ch!r} is not allowed (ASCII only)", i)
        if ch == "#":
            raise ExpressionError("'#' is not allowed (no comments inside an equation)", i)
        if ch in "'\"":
            raise ExpressionError("strings are not allowed", i)
    src = text.replace("\r", " ").replace("\n", " ").replace("\t", " ")
    try:
        tree = ast.parse(src, mode="eval")
    except SyntaxError as exc:
        msg = (exc.msg or "invalid syntax").replace("invalid syntax. Perhaps you forgot a comma?", "invalid syntax")
        raise ExpressionError(f"syntax error: {msg}", exc.offset) from None
    except (RecursionError, MemoryError, ValueError):
        raise ExpressionError("equation too deeply nested or too large") from None
    _check(tree.body, 0, in_if_else=False)
    return tree.body


def _check(n, depth: int, in_if_else: bool) -> None:
    if depth > MAX_DEPTH:
        raise ExpressionError(f"more than {MAX_DEPTH} levels of nesting", _col(n))
    if isinstance(n, ast.Constant):
        if type(n.value) not in (int, float):
            what = "strings" if isinstance(n.value, (str, bytes)) else f"the constant {n.value!r}"
            raise ExpressionError(f"{what} not allowed (numbers only)", _col(n))
        if isinstance(n.value, int) and abs(n.value) > 10**15:
            raise ExpressionError(f"integer {n.value} too large", _col(n))
        if not math.isfinite(float(n.value)):
            raise ExpressionError(f"number {_text(n)} is not finite", _col(n))
        return
    if isinstance(n, ast.Name):
        if n.id.startswith("__"):
            raise ExpressionError(f"name {n.id!r} is not allowed", _col(n))
        return
    if isinstance(n, ast.BinOp):
        if type(n.op) not in _BINOPS:
            raise ExpressionError(f"operator {type(n.op).__name__} is not allowed (use + - * / **)", _col(n.right))
        _check(n.left, depth + 1, False)
        _check(n.right, depth + 1, False)
        return
    if isinstance(n, ast.UnaryOp):
        if not isinstance(n.op, (ast.USub, ast.UAdd)):
            raise ExpressionError(f"operator {type(n.op).__name__} is not allowed", _col(n))
        _check(n.operand, depth + 1, False)
        return
    if isinstance(n, ast.Call):
        if not isinstance(n.func, ast.Name):
            raise ExpressionError(f"only calls of the functions {', '.join(FUNCTIONS)} are allowed, not "
                                  f"{_text(n.func)!r}", _col(n))
        name = n.func.id
        if name not in FUNCTIONS:
            raise ExpressionError(f"function {name!r} is not allowed; functions: {', '.join(FUNCTIONS)}", _col(n))
        if n.keywords:
            raise ExpressionError(f"{name}(): keyword arguments are not allowed", _col(n))
        nargs = FUNCTIONS[name][0]
        if len(n.args) != nargs:
            raise ExpressionError(f"{name}() takes {nargs} argument{'s' if nargs > 1 else ''}, "
                                  f"got {len(n.args)}", _col(n))
        for i, a in enumerate(n.args):
            _check(a, depth + 1, in_if_else=(name == "if_else" and i == 0))
        return
    if isinstance(n, ast.Compare):
        if not in_if_else:
            raise ExpressionError("a comparison is allowed only as the condition of if_else(c, a, b)", _col(n))
        if len(n.ops) != 1 or type(n.ops[0]) not in _CMPOPS:
            raise ExpressionError("the condition must be one comparison with < <= > >=", _col(n))
        _check(n.left, depth + 1, False)
        _check(n.comparators[0], depth + 1, False)
        return
    what = _NODE_NAMES.get(type(n), type(n).__name__)
    raise ExpressionError(f"{what} not allowed", _col(n))


def symbols(node) -> list[tuple[str, int]]:
    """``(name, column)`` of every symbol used (function names excluded), in order."""
    funcs = {id(n.func) for n in ast.walk(node) if isinstance(n, ast.Call)}
    out = [(n.id, n.col_offset + 1) for n in ast.walk(node) if isinstance(n, ast.Name) and id(n) not in funcs]
    return sorted(out, key=lambda t: t[1])


# --------------------------------------------------------------------------------------------
# value: SX (symbols) or float (constants, folded)
# --------------------------------------------------------------------------------------------
def _fold(value, node):
    if isinstance(value, complex):
        raise ExpressionError(f"{_text(node)} is a complex number", _col(node))
    if isinstance(value, (int, float)) and not math.isfinite(value):
        raise ExpressionError(f"{_text(node)} evaluates to a non-finite constant ({value})", _col(node))
    return value


def _exponent_ok(e, node) -> None:
    if isinstance(e, (int, float)) and abs(e) > MAX_EXPONENT:
        raise ExpressionError(f"exponent {e:g} is too large (at most {MAX_EXPONENT:g} in magnitude)",
                              _col(node.right))


def to_sx(node, env: Mapping[str, Any]):
    """The value of the checked tree ``node``; ``env``: name -> ``SX`` or float.  Constants fold
    as Python floats (the same operations, in the same order, as Python over CasADi)."""
    if isinstance(node, ast.Constant):
        return float(node.value)
    if isinstance(node, ast.Name):
        if node.id == "pi":
            return math.pi
        return env[node.id]
    if isinstance(node, ast.UnaryOp):
        v = to_sx(node.operand, env)
        return -v if isinstance(node.op, ast.USub) else +v
    if isinstance(node, ast.BinOp):
        a, b = to_sx(node.left, env), to_sx(node.right, env)
        try:
            if isinstance(node.op, ast.Add):
                r = a + b
            elif isinstance(node.op, ast.Sub):
                r = a - b
            elif isinstance(node.op, ast.Mult):
                r = a * b
            elif isinstance(node.op, ast.Div):
                if (b == 0.0) if isinstance(b, float) else (hasattr(b, "is_zero") and b.is_zero()):
                    raise ExpressionError(f"division by zero ({_text(node.right)} is 0)", _col(node.right))
                r = a / b
            else:
                _exponent_ok(b, node)
                r = a ** b
        except (OverflowError, ZeroDivisionError):
            raise ExpressionError(f"{_text(node)} overflows or divides by zero", _col(node)) from None
        return _fold(r, node)
    if isinstance(node, ast.Call):
        name = node.func.id
        ca = _ca()
        if name == "if_else":
            c = node.args[0]
            lhs, rhs = to_sx(c.left, env), to_sx(c.comparators[0], env)
            cond = {ast.Lt: lambda a, b: a < b, ast.LtE: lambda a, b: a <= b, ast.Gt: lambda a, b: a > b,
                    ast.GtE: lambda a, b: a >= b}[type(c.ops[0])](lhs, rhs)
            a, b = to_sx(node.args[1], env), to_sx(node.args[2], env)
            if isinstance(cond, bool):
                return a if cond else b
            return ca.if_else(cond, a, b)
        args = [to_sx(a, env) for a in node.args]
        fn = getattr(ca, FUNCTIONS[name][1])
        r = fn(*args)
        if all(isinstance(a, float) for a in args):
            r = float(r)
            if not math.isfinite(r):
                raise ExpressionError(f"{_text(node)} is not finite (argument outside the domain of {name})",
                                      _col(node))
        return r
    raise ExpressionError(f"{type(node).__name__} not allowed", _col(node))   # unreachable after parse


# --------------------------------------------------------------------------------------------
# units
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Quantity:
    """The unit of a sub-expression (None: a literal 0, which fits any unit) and its value when
    it is a constant (literals, named constants and what folds from them)."""

    unit: Unit | None
    value: float | None = None


def _fmt(q: Quantity) -> str:
    return "any (0)" if q.unit is None else format_unit(q.unit)


def _mismatch(what: str, a_node, a: Quantity, b_node, b: Quantity, col) -> ExpressionError:
    return ExpressionError(f"unit mismatch: {what} {_text(a_node)!r} [{_fmt(a)}] and {_text(b_node)!r} "
                           f"[{_fmt(b)}]", col)


def _same(a: Quantity, b: Quantity) -> bool:
    return a.unit is None or b.unit is None or same_unit(a.unit, b.unit)


def _val(op: Callable, *vals):
    if any(v is None for v in vals):
        return None
    try:
        r = op(*vals)
    except (OverflowError, ZeroDivisionError, ValueError):
        return None
    return r if isinstance(r, (int, float)) and math.isfinite(r) else None


def infer_unit(node, env: Mapping[str, Quantity]) -> Quantity:
    """The unit of the checked tree ``node`` (``env``: name -> :class:`Quantity`); raises
    :class:`ExpressionError` at the first unit mismatch."""
    if isinstance(node, ast.Constant):
        v = float(node.value)
        return Quantity(None if v == 0.0 else DIMENSIONLESS, v)
    if isinstance(node, ast.Name):
        return Quantity(DIMENSIONLESS, math.pi) if node.id == "pi" else env[node.id]
    if isinstance(node, ast.UnaryOp):
        q = infer_unit(node.operand, env)
        return Quantity(q.unit, _val(lambda x: -x if isinstance(node.op, ast.USub) else x, q.value))
    if isinstance(node, ast.BinOp):
        a, b = infer_unit(node.left, env), infer_unit(node.right, env)
        op = type(node.op)
        if op in (ast.Add, ast.Sub):
            if not _same(a, b):
                raise _mismatch("adding" if op is ast.Add else "subtracting", node.left, a, node.right, b,
                                _col(node.right))
            unit = a.unit if a.unit is not None else b.unit
            return Quantity(unit, _val((lambda x, y: x + y) if op is ast.Add else (lambda x, y: x - y),
                                       a.value, b.value))
        ua, ub = (a.unit or DIMENSIONLESS), (b.unit or DIMENSIONLESS)
        if op is ast.Mult:
            zero = a.unit is None or b.unit is None
            return Quantity(None if zero else ua * ub, _val(lambda x, y: x * y, a.value, b.value))
        if op is ast.Div:
            return Quantity(None if a.unit is None else ua / ub, _val(lambda x, y: x / y, a.value, b.value))
        # power
        if b.unit is not None and not (b.unit.dimensionless and math.isclose(b.unit.scale, 1.0)):
            raise ExpressionError(f"unit mismatch: the exponent {_text(node.right)!r} must be dimensionless, "
                                  f"is [{_fmt(b)}]", _col(node.right))
        if b.value is None:
            if not (ua.dimensionless and math.isclose(ua.scale, 1.0)):
                raise ExpressionError(f"unit mismatch: {_text(node.left)!r} [{_fmt(a)}] raised to the non-constant "
                                      f"power {_text(node.right)!r}: the base must be dimensionless",
                                      _col(node.left))
            return Quantity(DIMENSIONLESS)
        if abs(b.value) > MAX_EXPONENT:
            raise ExpressionError(f"exponent {b.value:g} is too large (at most {MAX_EXPONENT:g} in magnitude)",
                                  _col(node.right))
        return Quantity(None if a.unit is None else ua.power(b.value), _val(lambda x, y: x ** y, a.value, b.value))
    if isinstance(node, ast.Call):
        name = node.func.id
        rule = FUNCTIONS[name][2]
        if name == "if_else":
            c = node.args[0]
            l, r = infer_unit(c.left, env), infer_unit(c.comparators[0], env)
            if not _same(l, r):
                raise _mismatch("comparing", c.left, l, c.comparators[0], r, _col(c.comparators[0]))
            a, b = infer_unit(node.args[1], env), infer_unit(node.args[2], env)
            if not _same(a, b):
                raise _mismatch("if_else branches", node.args[1], a, node.args[2], b, _col(node.args[2]))
            return Quantity(a.unit if a.unit is not None else b.unit)
        qs = [infer_unit(a, env) for a in node.args]
        q = qs[0]
        u = q.unit or DIMENSIONLESS
        if rule in ("angle", "pure"):
            if not (u.dimensionless and math.isclose(u.scale, 1.0)):
                need = "an angle in rad or a dimensionless number" if rule == "angle" else "dimensionless"
                raise ExpressionError(f"unit mismatch: {name}() of {_text(node.args[0])!r} [{_fmt(q)}]: the "
                                      f"argument must be {need}", _col(node.args[0]))
            return Quantity(DIMENSIONLESS)
        if rule == "sqrt":
            return Quantity(None if q.unit is None else u.power(0.5))
        if rule == "any->pure":
            return Quantity(DIMENSIONLESS)
        if len(qs) == 2 and not _same(qs[0], qs[1]):
            raise _mismatch(f"{name}() of", node.args[0], qs[0], node.args[1], qs[1], _col(node.args[1]))
        if rule == "same->pure":
            return Quantity(DIMENSIONLESS)
        return Quantity(next((x.unit for x in qs if x.unit is not None), None))
    raise ExpressionError(f"{type(node).__name__} not allowed", _col(node))
