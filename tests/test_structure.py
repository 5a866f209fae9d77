"""Issue 9 acceptance, checked on the source tree (review K): no import cycles (also through
function-level imports), no import of another module's private names, no module over ~500
lines without a reason written at its top, and docs/architecture.md names every module."""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "ffad_opt"
ARCH = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"

# Known debt, owned by engineers at work on these files when this test was written: each entry
# must disappear (the test fails once it is stale, so the list cannot silently grow old).
KNOWN_CYCLES: set[frozenset] = set()
KNOWN_PRIVATE: set[tuple[str, str]] = set()
KNOWN_LONG: set[str] = set()
SIZE_LIMIT = 500
# modules whose rows are being written by their authors (uncommitted); empty when the page at
# HEAD names every module
PENDING_DOC: set[str] = set()


def _modules() -> dict[str, Path]:
    mods = {}
    for f in SRC.rglob("*.py"):
        parts = list(f.relative_to(SRC.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = f
    return mods


MODS = _modules()


def _resolve(name: str) -> str | None:
    while name and name not in MODS:
        name = name.rpartition(".")[0]
    return name or None


def _base_of(mod: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute module name of ``from X import ...`` (relative imports resolved)."""
    if not node.level:
        return node.module or ""
    cur = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
    cur = cur[: len(cur) - (node.level - 1)]
    return ".".join(cur + ([node.module] if node.module else []))


def _imports(mod: str, path: Path):
    """(target module, imported names, at module level?) of every ffad_opt import in ``mod``;
    ``if TYPE_CHECKING:`` blocks are skipped (annotations only)."""
    out = []

    def base_of(node: ast.ImportFrom) -> str:
        return _base_of(mod, path, node)

    def walk(nodes, top):
        for n in nodes:
            if isinstance(n, ast.Import):
                out.extend((_resolve(a.name), (), top) for a in n.names)
            elif isinstance(n, ast.ImportFrom):
                base = base_of(n)
                for a in n.names:   # "from pkg import submodule" imports the submodule
                    sub = _resolve(f"{base}.{a.name}")
                    tgt = sub if sub == f"{base}.{a.name}" else _resolve(base)
                    out.append((tgt, (a.name,) if sub != f"{base}.{a.name}" else (), top))
            elif isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                walk(n.body, False)
            elif isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test):
                continue
            else:
                for fld in ("body", "orelse", "finalbody", "handlers"):
                    walk(getattr(n, fld, None) or [], top)

    walk(ast.parse(path.read_text(encoding="utf-8")).body, True)
    return [(t, names, top) for t, names, top in out if t and t.startswith("ffad_opt") and t != mod]


def _cycles(graph: dict[str, set[str]]) -> list[frozenset]:
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v); on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w); low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop(); on.discard(w); comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(frozenset(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def _graph(module_level_only: bool) -> dict[str, set[str]]:
    g = {m: set() for m in MODS}
    for m, p in MODS.items():
        for t, _, top in _imports(m, p):
            # a package's __init__ re-exporting its submodules is not a design dependency
            if (top or not module_level_only) and not (p.name == "__init__.py" and t.startswith(m + ".")):
                g[m].add(t)
    return g


def test_scan_finds_a_cycle_it_is_shown():
    """The cycle finder itself: a -> b -> a is one cycle, c alone none."""
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [frozenset({"a", "b"})]


def test_no_module_level_import_cycles():
    assert _cycles(_graph(module_level_only=True)) == []


def test_no_import_cycles_through_function_level_imports():
    found = set(_cycles(_graph(module_level_only=False)))
    assert found - KNOWN_CYCLES == set(), "new import cycle(s)"
    assert KNOWN_CYCLES <= found, "a known cycle is gone: remove it from KNOWN_CYCLES"


def test_no_import_of_another_modules_private_names():
    bad = set()
    for m, p in MODS.items():
        for t, names, _ in _imports(m, p):
            if any(n.startswith("_") and not n.startswith("__") for n in names):
                bad.add((m, t))
            if t.rpartition(".")[2].startswith("_") and not t.startswith(m.rpartition(".")[0] + "."):
                bad.add((m, t))   # a private module (commands._common) only from its own package
        # Class._name / obj._name of a class imported from another module
        tree = ast.parse(p.read_text(encoding="utf-8"))
        imported = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                tgt = _resolve(_base_of(m, p, node))
                if tgt and tgt.startswith("ffad_opt"):
                    imported.update({a.asname or a.name: tgt for a in node.names})
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.attr.startswith("_") and not node.attr.startswith("__")
                    and node.value.id in imported and imported[node.value.id] != m):
                bad.add((m, imported[node.value.id]))
    assert bad - KNOWN_PRIVATE == set()


@pytest.mark.parametrize("path", sorted(p for p in SRC.rglob("*.py")), ids=lambda p: str(p.relative_to(SRC)))
def test_long_modules_say_why_at_the_top(path):
    rel = str(path.relative_to(SRC))
    n = len(path.read_text(encoding="utf-8").splitlines())
    if n <= SIZE_LIMIT or rel in KNOWN_LONG:
        return
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    assert re.search(r"^Size:", doc, re.M), f"{rel}: {n} lines and no 'Size:' reason in its docstring"


def test_known_long_modules_are_still_long():
    for rel in KNOWN_LONG:
        assert len((SRC / rel).read_text(encoding="utf-8").splitlines()) > SIZE_LIMIT, \
            f"{rel} is under {SIZE_LIMIT} lines now: remove it from KNOWN_LONG"


def test_architecture_names_every_module():
    text = ARCH.read_text(encoding="utf-8")
    missing = []
    for p in SRC.rglob("*.py"):
        rel = p.relative_to(SRC).as_posix()
        if p.name == "__init__.py" or (p.parent.name == "commands" and p.name != "_common.py"):
            continue   # packages; the sub-commands are one row (commands/*.py)
        if f"`{rel}`" not in text and rel not in PENDING_DOC:
            missing.append(rel)
    assert missing == []


def test_every_sub_package_has_a_docstring_naming_its_job():
    """Issue 15: a newcomer finds each room by its docstring (a sentence, not a stub)."""
    bare = []
    for init in SRC.rglob("__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))) or ""
        if len(doc.split()) < 5:
            bare.append(str(init.relative_to(SRC)))
    assert bare == []


# --------------------------------------------------------------------------------------------
# issue 15: identify/ arranged by concept, the old flat module paths kept for one release
def _moved():
    from ffad_opt.identify._deprecated import MOVED_MODULES

    return MOVED_MODULES


def test_identify_is_arranged_in_its_sub_packages():
    """Only the package, its private helper and the two name shims stay at the top of identify/."""
    top = sorted(p.name for p in (SRC / "identify").glob("*.py"))
    assert top == ["__init__.py", "_deprecated.py", "fvsysid.py", "hfb320.py"]
    assert {p.name for p in (SRC / "identify").iterdir() if p.is_dir() and (p / "__init__.py").is_file()} == \
        {"core", "methods", "problem_files", "models"}


def test_every_old_path_has_a_new_home_and_no_file():
    for old, new in _moved().items():
        assert f"ffad_opt.identify.{new}" in MODS, f"{old} -> {new}: no such module"
        assert not (SRC / "identify" / f"{old}.py").exists() and not (SRC / "identify" / old).is_dir()


def test_old_paths_import_the_new_module_with_a_deprecation_warning():
    import importlib
    import sys
    import warnings

    for old, new in _moved().items():
        sys.modules.pop(f"ffad_opt.identify.{old}", None)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            mod = importlib.import_module(f"ffad_opt.identify.{old}")
        assert mod is importlib.import_module(f"ffad_opt.identify.{new}")
        msgs = [str(w.message) for w in caught if issubclass(w.category, DeprecationWarning)]
        assert any(f"ffad_opt.identify.{old} is deprecated" in m and f"use ffad_opt.identify.{new}" in m
                   for m in msgs), (old, msgs)
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("ffad_opt.identify.no_such_module")


def test_public_names_are_reexported_once_from_the_package():
    import ffad_opt.identify as ident

    for name, where in ident._EXPORTS.items():
        assert getattr(ident, name) is getattr(__import__(f"ffad_opt.identify.{where}", fromlist=[name]), name)


def test_the_repository_uses_the_new_paths():
    """No module, test, bench or script of ours imports an old path (only the shim tests above)."""
    root = SRC.parents[1]
    old = "|".join(sorted(_moved(), key=len, reverse=True))
    # import statements and module names in strings (monkeypatch targets, import_module); prose may
    # still name an old path (the docstrings that explain the shims)
    pat = re.compile(rf"^\s*(from|import)\s+ffad_opt\.identify\.({old})\b|[\"']ffad_opt\.identify\.({old})\b"
                     rf"|^\s*from ffad_opt\.identify import .*\b({old})\b")
    bad = []
    for d in ("src", "tests", "bench", "scripts"):
        for f in (root / d).rglob("*.py"):
            if f.name in ("_deprecated.py", "test_structure.py"):
                continue
            for i, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
                if pat.search(line):
                    bad.append(f"{f.relative_to(root)}:{i}")
    pyproject = (root / "pyproject.toml").read_text(encoding="utf-8")
    assert "ffad_opt.identify.models.aeroelastic.plugin:VEHICLE_FAMILY" in pyproject
    assert bad == []


def test_every_package_is_installed_by_pyproject():
    """A non-editable ``pip install .`` installs only the packages pyproject.toml lists: every
    package directory under src/ffad_opt must be there (the sub-packages of issues 15 and 17
    were missing, so only an editable install worked)."""
    import tomllib

    listed = set(tomllib.loads((SRC.parent.parent / "pyproject.toml").read_text(encoding="utf-8"))
                 ["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(SRC.parent).parts) for p in SRC.rglob("__init__.py")}
    assert found - listed == set()
