"""Models as data: the ``[model]`` table of a problem file or of a model file
(``problems/models/NAME.toml``), read into a :class:`ModelDefinition` (names, units, equations
as text, all checked) and built into an :class:`~ffad_opt.identify.core.model.OutputErrorModel` (CasADi SX through
:mod:`.expressions`; never ``eval``).  Schema (docs/identification.md, "Writing a model")::

    [model]
    name = "attas-short-period"
    states = { alpha = "rad", q = "rad/s" }            # name = unit, in state-vector order
    inputs = { delta_e = "rad" }
    parameters = { Zalpha = "1/s", Zq = { unit = "-", default = 0.03 }, ... }
    constants = { u0 = { value = 44.5695, unit = "m/s" } }

    [model.variables]        # optional intermediate quantities, in order
    qbar = "0.5*rho*V**2"

    [model.derivatives]      # d/dt of every state (or a list in state order)
    alpha = "Z0 + Zalpha*alpha + (1 + Zq)*q + Zde*delta_e"

    [model.outputs]          # output = equation, or { equation = "...", unit = "..." }
    alpha = "alpha"

Every error is one :class:`~ffad_opt.errors.InputError` line naming the file (and line), the
table, the key and expression, and the column: an unknown symbol (with the closest names), a
syntax error or a construct outside the allow-list, a wrong count of equations, a state with
no derivative, a unit mismatch (:mod:`.model_units`), a parameter in no equation, a
division by a parameter expression that is zero at the start values
(:func:`check_start_values`).
"""
from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from ffad_opt.errors import InputError

from . import expressions as ex
from .model_units import UnitError, format_unit, parse_unit, same_unit

__all__ = ["ModelDefinition", "MODEL_KEYS", "parse_model_table", "load_model_file", "model_file_path",
           "problem_model_definition", "check_problem_parameters",
           "builtin_model_names", "check_start_values", "parameter_unit_conflict"]

MODEL_KEYS = ("name", "description", "states", "inputs", "parameters", "constants", "variables",
              "derivatives", "outputs")
_SECONDS = parse_unit("s")


@dataclass(frozen=True)
class ModelDefinition:
    """A checked ``[model]`` table (pure data; :meth:`build` makes the CasADi model)."""

    path: str
    name: str
    description: str
    states: tuple[tuple[str, str], ...]                 # (name, unit)
    inputs: tuple[tuple[str, str], ...]
    parameters: tuple[tuple[str, str, float | None], ...]   # (name, unit, default or None)
    constants: tuple[tuple[str, float, str], ...]       # (name, value, unit)
    variables: tuple[tuple[str, str], ...]              # (name, equation)
    derivatives: tuple[tuple[str, str], ...]            # (state, equation), state order
    outputs: tuple[tuple[str, str, str], ...]           # (name, equation, unit as declared or inferred)
    table: str = "model"

    @property
    def params(self) -> tuple[str, ...]:
        return tuple(p for p, _, _ in self.parameters)

    @property
    def defaults(self) -> dict[str, float]:
        return {p: d for p, _, d in self.parameters if d is not None}

    def unit_of(self, name: str) -> str | None:
        """The declared unit of a state, input, parameter or constant (an output's: declared or inferred)."""
        for group in (self.states, self.inputs):
            for n, u in group:
                if n == name:
                    return u
        for n, u, _ in self.parameters:
            if n == name:
                return u
        for n, _, u in self.constants:
            if n == name:
                return u
        return None

    def output_unit(self, name: str) -> str | None:
        return next((u for n, _, u in self.outputs if n == name), None)

    def build(self, constants: Mapping[str, float] | None = None, parameter_values: Mapping[str, float] | None = None):
        """The :class:`~ffad_opt.identify.core.model.OutputErrorModel` (``constants`` override values by name).

        ``parameter_values``: parameters taken as these numbers instead of symbols (only the
        start-value check uses it, :func:`check_start_values`)."""
        from ..core.model import build_model

        cvals = {n: v for n, v, _ in self.constants}
        for k, v in (constants or {}).items():
            if k not in cvals:
                raise InputError(f"model {self.name!r}: no constant {k!r}; constants: {', '.join(cvals) or 'none'}")
            cvals[k] = float(v)
        fixed = dict(parameter_values or {})
        trees = {key: ex.parse(eq) for key, eq in self._equations()}

        def env_of(xs, us, ps):
            env: dict[str, Any] = {**xs, **us, **{k: fixed.get(k, v) for k, v in ps.items()}, **cvals}
            for name, _ in self.variables:
                env[name] = self._sx(trees[("variables", name)], env, ("variables", name))
            return env

        def dynamics(xs, us, ps):
            env = env_of(xs, us, ps)
            return [self._sx(trees[("derivatives", s)], env, ("derivatives", s)) for s, _ in self.derivatives]

        def observations(xs, us, ps):
            env = env_of(xs, us, ps)
            return [self._sx(trees[("outputs", o)], env, ("outputs", o)) for o, _, _ in self.outputs]

        return build_model(self.name, [s for s, _ in self.states], [i for i, _ in self.inputs],
                           [o for o, _, _ in self.outputs], self.params, dynamics, observations,
                           constants=cvals, defaults=self.defaults)

    # -------------------------------------------------------------------------------------
    def _equations(self):
        yield from ((("variables", n), e) for n, e in self.variables)
        yield from ((("derivatives", s), e) for s, e in self.derivatives)
        yield from ((("outputs", o), e) for o, e, _ in self.outputs)

    def equation(self, sub: str, key: str) -> str:
        return dict((k[1], e) for k, e in self._equations() if k[0] == sub)[key]

    def _sx(self, tree, env, where):
        try:
            return ex.to_sx(tree, env)
        except ex.ExpressionError as err:
            raise _error(self.path, self.table, where[0], where[1], self.equation(*where), err.msg, err.col) from None


def _line_of(path: str, key: str, text: str | None) -> str:
    """``":LINE"`` of the first line of the file starting ``key =`` and holding the start of
    ``text`` (best effort; "" when not found)."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return ""
    head = (text or "").strip().splitlines()[0][:20] if text and text.strip() else None
    for i, line in enumerate(lines, 1):
        s = line.strip()
        if s.startswith(key) and s[len(key):].lstrip().startswith("=") and (head is None or head in line):
            return f":{i}"
    if head:
        for i, line in enumerate(lines, 1):
            if head in line:
                return f":{i}"
    return ""


def _error(path, table, sub, key, equation, msg, col=None) -> InputError:
    where = f"[{table}.{sub}]" if sub else f"[{table}]"
    shown = equation if isinstance(equation, str) else repr(equation)
    if isinstance(shown, str) and len(shown) > 80:
        shown = shown[:77] + "..."
    expr = f" {key} = {shown!r}" if key is not None and equation is not None else (f" {key}" if key else "")
    pos = f": column {col}" if col else ""
    return InputError(f"{path}{_line_of(str(path), key, equation if isinstance(equation, str) else None) if key else ''}: "
                      f"{where}{expr}{pos}: {msg}")


def _closest(name: str, valid) -> str:
    close = difflib.get_close_matches(name, list(valid), n=3, cutoff=0.5)
    return f"; did you mean {', '.join(close)}?" if close else ""


def parse_model_table(raw, path: str | Path, table: str = "model") -> ModelDefinition:
    """A checked :class:`ModelDefinition` from the parsed TOML table ``raw``."""
    path = str(path)

    def fail(sub, key, msg, equation=None, col=None):
        return _error(path, table, sub, key, equation, msg, col)

    if not isinstance(raw, Mapping):
        raise fail(None, None, f"must be a table, got {type(raw).__name__}")
    for k in raw:
        if k not in MODEL_KEYS:
            raise fail(None, None, f"unknown key {k!r}{_closest(k, MODEL_KEYS)}; valid keys: {', '.join(MODEL_KEYS)}")
    for k in ("states", "parameters", "derivatives", "outputs"):
        if k not in raw:
            raise fail(None, None, f"missing {k!r} (a model needs states, parameters, derivatives and outputs)")
    name = raw.get("name", Path(path).stem)
    if not isinstance(name, str) or not name.strip():
        raise fail(None, "name", f"must be a non-empty string, got {name!r}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise fail(None, "description", f"must be a string, got {description!r}")
    declared: dict[str, str] = {}    # symbol -> kind

    def declare(sub, n):
        if not ex.valid_name(n):
            why = ("is reserved (a function, pi or a Python keyword)" if n in ex.RESERVED else
                   "is not a name (letters, digits, _; ASCII; not starting with a digit or __)")
            raise fail(sub, n, f"{n!r} {why}")
        if n in declared:
            raise fail(sub, n, f"{n!r} is already declared as a {declared[n]}")
        declared[n] = sub.rstrip("s") if sub != "variables" else "variable"

    def unit(sub, key, u):
        try:
            return parse_unit(u), u.strip() if isinstance(u, str) else u
        except UnitError as exc:
            raise fail(sub, key, str(exc)) from None

    def names_units(sub, required):
        v = raw.get(sub, {})
        if not isinstance(v, Mapping) or (required and not v):
            raise fail(sub, None, f"must be a {'non-empty ' if required else ''}table name = \"unit\" "
                                  f"(e.g. {{ alpha = \"rad\", q = \"rad/s\" }}), got {v!r}")
        out = []
        for n, u in v.items():
            declare(sub, n)
            if not isinstance(u, str):
                raise fail(sub, n, f"the unit must be a string such as \"rad/s\" or \"-\", got {u!r}")
            out.append((n, unit(sub, n, u)))
        return out

    states = names_units("states", True)
    inputs = names_units("inputs", False)
    pr = raw["parameters"]
    if not isinstance(pr, Mapping) or not pr:
        raise fail("parameters", None, "must be a non-empty table name = \"unit\" or { unit = ..., default = ... }")
    params = []
    for n, spec in pr.items():
        declare("parameters", n)
        if isinstance(spec, str):
            spec = {"unit": spec}
        if not isinstance(spec, Mapping) or "unit" not in spec or any(k not in ("unit", "default") for k in spec):
            raise fail("parameters", n, f"must be \"unit\" or {{ unit = \"...\", default = number }}, got {spec!r}")
        d = spec.get("default")
        if d is not None and (isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d)):
            raise fail("parameters", n, f"default must be a finite number, got {d!r}")
        params.append((n, unit("parameters", n, spec["unit"]), None if d is None else float(d)))
    consts = []
    cr = raw.get("constants", {})
    if not isinstance(cr, Mapping):
        raise fail("constants", None, "must be a table name = { value = number, unit = \"...\" }")
    for n, spec in cr.items():
        declare("constants", n)
        if (not isinstance(spec, Mapping) or set(spec) != {"value", "unit"} or isinstance(spec["value"], bool)
                or not isinstance(spec["value"], (int, float)) or not math.isfinite(spec["value"])):
            raise fail("constants", n, f"must be {{ value = finite number, unit = \"...\" }}, got {spec!r}")
        consts.append((n, float(spec["value"]), unit("constants", n, spec["unit"])))

    env: dict[str, ex.Quantity] = {}
    for n, (u, _) in states + inputs:
        env[n] = ex.Quantity(u)
    for n, (u, _), _ in params:
        env[n] = ex.Quantity(u)
    for n, v, (u, _) in consts:
        env[n] = ex.Quantity(u, v)
    used: set[str] = set()
    later: set[str] = set()

    def check(sub, key, equation):
        try:
            tree = ex.parse(equation)
        except ex.ExpressionError as err:
            raise fail(sub, key, err.msg, equation, err.col) from None
        for sym, col in ex.symbols(tree):
            if sym not in env:
                if sym in later:
                    msg = f"variable {sym!r} is defined later in [{table}.variables]; define it before it is used"
                elif sub == "variables" and sym == key:
                    msg = f"variable {sym!r} refers to itself"
                else:
                    msg = f"unknown symbol {sym!r}{_closest(sym, list(env) + ['pi'])}"
                raise fail(sub, key, msg, equation, col)
            used.add(sym)
        try:
            return ex.infer_unit(tree, env)
        except ex.ExpressionError as err:
            raise fail(sub, key, err.msg, equation, err.col) from None

    vr = raw.get("variables", {})
    if not isinstance(vr, Mapping):
        raise fail("variables", None, "must be a table name = \"equation\", in order of use")
    later = set(vr)
    variables = []
    for n, eq in vr.items():
        declare("variables", n)
        later.discard(n)
        env[n] = ex.Quantity(check("variables", n, eq).unit)
        variables.append((n, eq))

    snames = [s for s, _ in states]
    dr = raw["derivatives"]
    if isinstance(dr, list):
        if len(dr) != len(snames):
            raise fail("derivatives", None, f"{len(dr)} equation{'s' if len(dr) != 1 else ''} for the "
                                            f"{len(snames)} states {', '.join(snames)} (one per state, in order)")
        dr = dict(zip(snames, dr))
    if not isinstance(dr, Mapping):
        raise fail("derivatives", None, "must be a table state = \"equation\" (or a list in state order)")
    for k in dr:
        if k not in snames:
            raise fail("derivatives", k, f"{k!r} is not a state{_closest(k, snames)}; states: {', '.join(snames)}",
                       dr[k])
    missing = [s for s in snames if s not in dr]
    if missing:
        raise fail("derivatives", None, f"state{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                                        f"{'have' if len(missing) > 1 else 'has'} no derivative "
                                        f"({len(dr)} equations for {len(snames)} states)")
    derivatives = []
    for s, (u, ustr) in states:
        q = check("derivatives", s, dr[s])
        want = u / _SECONDS
        if q.unit is not None and not same_unit(q.unit, want):
            raise fail("derivatives", s, f"unit mismatch: the equation gives [{format_unit(q.unit)}], d{s}/dt must "
                                         f"be [{format_unit(want)}] (state {s} in {ustr}, per second)", dr[s])
        derivatives.append((s, dr[s]))

    orw = raw["outputs"]
    if isinstance(orw, list) or not isinstance(orw, Mapping) or not orw:
        raise fail("outputs", None, "must be a non-empty table output = \"equation\" "
                                    "(or output = { equation = \"...\", unit = \"...\" })")
    outputs = []
    for o, spec in orw.items():
        if not ex.valid_name(o):
            raise fail("outputs", o, f"{o!r} is not a valid output name")
        ounit = None
        if isinstance(spec, Mapping):
            if "equation" not in spec or any(k not in ("equation", "unit") for k in spec):
                raise fail("outputs", o, f"must be \"equation\" or {{ equation = \"...\", unit = \"...\" }}, got {spec!r}")
            if "unit" in spec:
                ounit = unit("outputs", o, spec["unit"])
            eq = spec["equation"]
        else:
            eq = spec
        q = check("outputs", o, eq)
        if ounit is not None and q.unit is not None and not same_unit(q.unit, ounit[0]):
            raise fail("outputs", o, f"unit mismatch: the equation gives [{format_unit(q.unit)}], the output is "
                                     f"declared in {ounit[1]}", eq)
        shown = ounit[1] if ounit is not None else (format_unit(q.unit) if q.unit is not None else "")
        outputs.append((o, eq, shown))
    unused = [n for n, _, _ in params if n not in used]
    if unused:
        raise fail("parameters", unused[0], f"parameter {unused[0]!r} appears in no equation (it could not be "
                                            "identified); remove it or use it")
    return ModelDefinition(
        path=path, name=name.strip(), description=description,
        states=tuple((n, s) for n, (_, s) in states), inputs=tuple((n, s) for n, (_, s) in inputs),
        parameters=tuple((n, s, d) for n, (_, s), d in params), constants=tuple((n, v, s) for n, v, (_, s) in consts),
        variables=tuple(variables), derivatives=tuple(derivatives), outputs=tuple(outputs), table=table)


def check_start_values(defn: ModelDefinition, starts: Mapping[str, float], where: str) -> None:
    """InputError when an equation divides by something that is zero at the parameters' start
    values (``starts``, else the model defaults), e.g. ``x/Zq`` with ``Zq`` starting at 0:
    the first simulation would give inf/NaN.  ``where`` names the start values' source."""
    values = {**defn.defaults, **{k: float(v) for k, v in starts.items() if k in defn.params}}
    try:
        defn.build(parameter_values=values)
    except InputError as err:
        msg = str(err)
        if "division by zero" in msg:
            zeros = [k for k, v in values.items() if v == 0.0 and f"{k}" in msg]
            hint = f" ({', '.join(f'{k} = 0' for k in zeros)} in {where})" if zeros else f" (start values in {where})"
            raise InputError(msg.replace("division by zero", "division by zero at the parameters' start values", 1)
                             + hint + "; start it away from zero") from None
        raise


def parameter_unit_conflict(defn: ModelDefinition, name: str, unit: str) -> str | None:
    """Why ``unit`` (a problem file's ``[parameters]`` unit) disagrees with the model's unit of
    parameter ``name``; None when they agree, or the problem file's unit is not readable."""
    mine = defn.unit_of(name)
    if mine is None or not unit:
        return None
    try:
        a, b = parse_unit(unit), parse_unit(mine)
    except UnitError as exc:
        return str(exc)
    if same_unit(a, b):
        return None
    return f"unit {unit!r} disagrees with the model's {mine!r} ([{format_unit(a)}] vs [{format_unit(b)}])"


# --------------------------------------------------------------------------------------------
# the model of a problem file (problem.py's reader calls these)
# --------------------------------------------------------------------------------------------
def problem_model_definition(raw, path: Path, fail):
    """The :class:`~.model_file.ModelDefinition` of the file's ``[model]`` table, or of the model
    file ``problem.model`` names (``NAME.toml`` beside the file, ``problems/models/NAME.toml``);
    None when the name is not a model file (a plug-in, resolved when the problem runs)."""
    if "model" in raw:
        defn = parse_model_table(raw["model"], path)
        named = raw["problem"].get("model") if isinstance(raw.get("problem"), Mapping) else None
        if named is not None and named != defn.name:
            raise fail("problem.model", f"{named!r} but the file's [model] table is {defn.name!r} "
                                          "(leave problem.model out, or give the same name)")
        return defn
    named = raw["problem"].get("model") if isinstance(raw.get("problem"), Mapping) else None
    if not isinstance(named, str):
        return None
    mp = model_file_path(named, path.parent)
    if mp is None:
        return None
    if not mp.is_file():
        raise fail("problem.model", f"model file {mp} not found")
    return load_model_file(mp)


def check_problem_parameters(defn, params, path: Path, fail) -> None:
    """The problem's parameters against the model's: a parameter it does not have (with the
    closest names), a unit that disagrees, a division by zero at the start values."""
    import difflib

    for p in params:
        if p.name not in defn.params:
            close = difflib.get_close_matches(p.name, list(defn.params), n=3, cutoff=0.5)
            hint = f"; did you mean {', '.join(close)}?" if close else f"; its parameters: {', '.join(defn.params)}"
            raise fail(f"parameters.{p.name}", f"model {defn.name!r} has no parameter {p.name!r}{hint}")
        why = parameter_unit_conflict(defn, p.name, p.unit)
        if why:
            raise fail(f"parameters.{p.name}.unit", why)
    check_start_values(defn, {p.name: p.start for p in params}, f"{path} [parameters]")


# --------------------------------------------------------------------------------------------
# model files
# --------------------------------------------------------------------------------------------
def _models_dir() -> Path:
    import ffad_opt.problems as _p

    return Path(_p.__file__).resolve().parent / "models"


def builtin_model_names() -> tuple[str, ...]:
    """Names of the model files shipped in ``problems/models/``."""
    d = _models_dir()
    return tuple(sorted(p.stem for p in d.glob("*.toml"))) if d.is_dir() else ()


def model_file_path(name: str, near: str | Path | None = None) -> Path | None:
    """The model file ``name`` means: a path ending in ``.toml`` (relative to the directory
    ``near``), else ``problems/models/NAME.toml``; None when there is no such built-in file."""
    if name.endswith(".toml"):
        p = Path(name)
        if not p.is_absolute() and near is not None:
            p = Path(near) / p
        return p
    if not name or "/" in name or "\\" in name or name.startswith("."):
        return None
    p = _models_dir() / f"{name}.toml"
    return p if p.is_file() else None


def load_model_file(name_or_path: str | Path, near: str | Path | None = None) -> ModelDefinition:
    """The :class:`ModelDefinition` of a model file (a TOML file holding one ``[model]`` table)."""
    p = model_file_path(str(name_or_path), near) if not isinstance(name_or_path, Path) else name_or_path
    if p is None:
        raise InputError(f"no model file {name_or_path!r}; built-in models: {', '.join(builtin_model_names())}")
    if not p.is_file():
        raise InputError(f"model file {p} not found")
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: invalid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read the model file ({getattr(exc, 'strerror', None) or exc})") from None
    extra = [k for k in raw if k != "model"]
    if "model" not in raw or extra:
        raise InputError(f"{p}: a model file holds one [model] table" + (f" (found {', '.join(extra)})" if extra else ""))
    return parse_model_table(raw["model"], p)
