"""Units of a model file's quantities (``[model]`` tables, :mod:`.model_file`): parsing a unit
string (``"m/s^2"``, ``"1/(m s)"``, ``"kg/m^3"``, ``"-"``) into a :class:`Unit` (scale to SI
and exponents of metre, kilogram, second, kelvin) and the algebra the expression checker
(:mod:`.expressions`) uses to find a unit mismatch (adding m/s to rad/s, a derivative that is
not the state's unit per second, the sine of a quantity in degrees).

Angles are dimensionless (SI): ``rad`` is ``1``, ``deg`` is ``pi/180``; so a moment equation
giving ``1/s^2`` matches ``q_dot`` in ``rad/s^2``, while ``alpha[rad] + beta[deg]`` is a
mismatch (scales 1 and 0.01745).  Unit strings are parsed by the same allow-listed ``ast``
walk as the expressions (names of units, ``*``, ``/``, ``^`` or ``**`` with a number, a space
as product); nothing is evaluated.
"""
from __future__ import annotations

import ast
import math
import re
from dataclasses import dataclass
from fractions import Fraction

__all__ = ["Unit", "UnitError", "DIMENSIONLESS", "UNITS", "parse_unit", "format_unit", "same_unit"]

_BASE = ("m", "kg", "s", "K")


class UnitError(ValueError):
    """A unit string that cannot be read (the message says why)."""


@dataclass(frozen=True)
class Unit:
    """``scale`` (value in SI of one of this unit) and exponents of m, kg, s, K."""

    scale: float
    dims: tuple[Fraction, ...]

    def __mul__(self, o: "Unit") -> "Unit":
        return Unit(self.scale * o.scale, tuple(a + b for a, b in zip(self.dims, o.dims)))

    def __truediv__(self, o: "Unit") -> "Unit":
        return Unit(self.scale / o.scale, tuple(a - b for a, b in zip(self.dims, o.dims)))

    def power(self, n: float) -> "Unit":
        f = Fraction(n).limit_denominator(1000)
        return Unit(self.scale ** float(n), tuple(a * f for a in self.dims))

    @property
    def dimensionless(self) -> bool:
        return all(d == 0 for d in self.dims)


def _u(scale: float, m=0, kg=0, s=0, K=0) -> Unit:
    return Unit(float(scale), tuple(Fraction(v) for v in (m, kg, s, K)))


DIMENSIONLESS = _u(1.0)
_FT, _LBF = 0.3048, 4.4482216152605
#: unit symbols a model file may use
UNITS: dict[str, Unit] = {
    "m": _u(1, m=1), "km": _u(1e3, m=1), "cm": _u(1e-2, m=1), "mm": _u(1e-3, m=1),
    "ft": _u(_FT, m=1), "in": _u(0.0254, m=1), "nmi": _u(1852.0, m=1),
    "kg": _u(1, kg=1), "slug": _u(_LBF / _FT, kg=1), "lbm": _u(0.45359237, kg=1),
    "s": _u(1, s=1), "min": _u(60, s=1), "h": _u(3600, s=1),
    "N": _u(1, m=1, kg=1, s=-2), "lbf": _u(_LBF, m=1, kg=1, s=-2),
    "Pa": _u(1, m=-1, kg=1, s=-2), "kPa": _u(1e3, m=-1, kg=1, s=-2), "psf": _u(_LBF / _FT**2, m=-1, kg=1, s=-2),
    "J": _u(1, m=2, kg=1, s=-2), "W": _u(1, m=2, kg=1, s=-3), "Hz": _u(1, s=-1),
    "kt": _u(1852.0 / 3600.0, m=1, s=-1), "K": _u(1, K=1),
    "rad": DIMENSIONLESS, "deg": _u(math.pi / 180.0),
}
_ALIASES = {"-": "1", "": "1", "1": "1"}


def parse_unit(text: str) -> Unit:
    """The :class:`Unit` of ``text``; :class:`UnitError` naming the first thing not understood."""
    if not isinstance(text, str):
        raise UnitError(f"a unit must be a string, got {text!r}")
    src = text.strip()
    if src in _ALIASES:
        return DIMENSIONLESS
    if len(src) > 100 or not re.fullmatch(r"[A-Za-z0-9_ */^().+-]+", src):
        raise UnitError(f"unit {text!r}: use unit names, '*', '/', '^' and parentheses")
    expr = re.sub(r"(?<=[\w)])\s+(?=[\w(])", "*", src).replace("^", "**")
    try:
        tree = ast.parse(expr, mode="eval")
    except SyntaxError:
        raise UnitError(f"unit {text!r} cannot be read (write e.g. 'm/s^2', '1/(m s)', 'kg/m^3')") from None

    def walk(n):
        if isinstance(n, ast.Name):
            if n.id not in UNITS:
                raise UnitError(f"unknown unit {n.id!r} in {text!r}; known: {', '.join(UNITS)}")
            return UNITS[n.id]
        if isinstance(n, ast.Constant) and type(n.value) is int and n.value == 1:
            return DIMENSIONLESS
        if isinstance(n, ast.BinOp) and isinstance(n.op, (ast.Mult, ast.Div)):
            a, b = walk(n.left), walk(n.right)
            return a * b if isinstance(n.op, ast.Mult) else a / b
        if isinstance(n, ast.BinOp) and isinstance(n.op, ast.Pow):
            e = n.right
            sign = 1
            if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub):
                sign, e = -1, e.operand
            if not (isinstance(e, ast.Constant) and type(e.value) in (int, float) and 0 < abs(e.value) <= 8):
                raise UnitError(f"unit {text!r}: an exponent must be a number between -8 and 8")
            return walk(n.left).power(sign * e.value)
        raise UnitError(f"unit {text!r} cannot be read (write e.g. 'm/s^2', '1/(m s)', 'kg/m^3')")

    return walk(tree.body)


def same_unit(a: Unit, b: Unit) -> bool:
    """Equal dimensions and scale (to 1e-9 relative)."""
    return a.dims == b.dims and math.isclose(a.scale, b.scale, rel_tol=1e-9)


def format_unit(u: Unit) -> str:
    """A readable form: ``m/s^2``, ``1/s``, ``- (dimensionless)``, ``0.3048 m`` for a scaled unit."""
    def part(sym, e):
        return sym if e == 1 else f"{sym}^{e}"

    num = [part(s, e) for s, e in zip(_BASE, u.dims) if e > 0]
    den = [part(s, -e) for s, e in zip(_BASE, u.dims) if e < 0]
    body = " ".join(num) or ("1" if den else "")
    if den:
        body += "/" + (den[0] if len(den) == 1 else "(" + " ".join(den) + ")")
    if math.isclose(u.scale, 1.0, rel_tol=1e-9):
        return body or "- (dimensionless)"
    if math.isclose(u.scale, math.pi / 180.0, rel_tol=1e-9) and not body:
        return "deg"
    return f"{u.scale:.6g} {body}".rstrip() if body else f"{u.scale:.6g} (a scaled dimensionless unit)"
