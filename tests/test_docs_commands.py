"""Every example command in README.md and docs/*.md runs as written (issue 16).

The commands are extracted from the Markdown at collection time, never copied into this file,
so a new example becomes a new test case by itself.

**What is an example command.**

* In a fenced code block whose info string is empty, ``bash``, ``sh``, ``shell``, ``console`` or
  ``text`` (not ``python``, ``toml``, ...): every line (a leading ``$ `` prompt and a trailing
  ``# comment`` dropped, split at ``&&``) that starts with ``ffad-opt``, ``.venv/bin/ffad-opt``,
  or ``python``/``python3``/``.venv/bin/python`` followed by ``scripts/...``.  A following line
  indented further than the command and starting with ``[`` or ``-`` continues it.  Other lines
  (``pip install``, ``pytest``, ``python bench/...``: benchmarks are measurements, run from
  ``bench/``) are not examples.
* In a table: a first cell that is one inline-code span starting like a command (``\\|`` in it
  is ``|``).
* Commands in running prose (inline code inside a sentence) name an option or a program; they
  are not examples.

**Templates.**  A command with ``[``, ``|``, ``...``/``…`` or a placeholder (a word, or a part of
a word between ``=,:/``, in capitals: ``LOG.csv``, ``ID.json``, ``DIR``, ``N``) is a template: it is
not run, but some concrete example in README.md or docs/*.md must *back* it: the same program
(``ffad-opt SUBCOMMAND`` or ``python scripts/X.py``), every option of the concrete command is an
option of the template, and every option of the template outside ``[...]`` is given (of options
written ``--a X|--b Y``, one).

**Running.**  Each fenced block (or table row) runs in a fresh sandbox ``tmp_path/repo`` that
mirrors the repository (``problems/`` and ``scripts/`` linked, ``data/flighttest/`` a real
directory of links to the committed files, so a default output lands in the sandbox) beside
``tmp_path/shared``, a link to the repository's ``../shared``; its commands run in order with
``bash -c`` (so ``>`` and globs work as for a user), ``ffad-opt`` and ``python`` being this
test's environment's.  A command that names ``../shared`` or a problem under
``problems/fvsysid`` / ``problems/hfb320`` / ``problems/geri/`` (their records are in ``../shared``) is skipped when
that directory is absent, and so are the commands after it in its block (they may read what
it writes).  Each command must exit with status 0.

**Markers** (HTML comments, invisible when rendered), for the nearest example command above
them in the same file (which must be concrete):

* ``<!-- docs-test: status 3 -->``: the documented exit status instead of 0;
* ``<!-- docs-test: expect 4.60676 0.004082 "3 iterations" -->``: each number must be printed by
  the command (stdout or stderr) to the digits written (``4.60676`` matches a printed
  4.606758..4.606765), and must also appear in the Markdown between the command and the marker,
  so the check and the quoted numbers cannot drift apart; a quoted text must appear in the
  output.  Several directives: ``<!-- docs-test: status 3; expect ... -->``.
"""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
DOC_FILES = (REPO / "README.md", *sorted((REPO / "docs").glob("*.md")))
SHELL_LANGUAGES = {"", "bash", "sh", "shell", "console", "text"}
TIMEOUT_S = 600
_SHARED_HINTS = ("../shared", "problems/fvsysid", "problems/hfb320", "problems/geri/", "bench/geri")
_MARKER = re.compile(r"<!--\s*docs-test:(.*?)-->", re.S)
_PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*(\.[A-Za-z0-9]+)?$")
_OPTION = re.compile(r"(?<![\w-])(--?[A-Za-z][\w-]*)")
_NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


@dataclass
class Example:
    """One example command of a Markdown file."""

    file: str                 # path relative to the repository
    line: int                 # 1-based line of the command
    text: str                 # the command as written
    block: int                # fenced block / table row number in the file
    status: int = 0
    expect: list[str] = field(default_factory=list)
    quoted: str = ""          # the Markdown between the command and its expect marker

    @property
    def template(self) -> bool:
        return is_template(self.text)

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}"


# ---------------------------------------------------------------------------- extraction
def command_start(text: str) -> bool:
    """Does ``text`` start like an example command (module doc)?"""
    words = text.split()
    if not words:
        return False
    if words[0] in ("ffad-opt", ".venv/bin/ffad-opt"):
        return True
    return words[0] in ("python", "python3", ".venv/bin/python") and len(words) > 1 \
        and words[1].startswith("scripts/")


def program(text: str) -> str:
    """``ffad-opt SUBCOMMAND`` or ``python scripts/X.py``: what a template and its backing share."""
    words = text.split()
    if words[0].endswith("ffad-opt"):
        return "ffad-opt " + (words[1] if len(words) > 1 else "")
    return "python " + words[1]


def is_template(text: str) -> bool:
    if any(mark in text for mark in ("[", "|", "...", "…")):
        return True
    for word in text.split():
        if any(_PLACEHOLDER.match(part) for part in re.split(r"[=,:/]", word) if part):
            return True
    return False


def _drop_comment(line: str) -> str:
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def _first_cell(row: str) -> str:
    cell = re.split(r"(?<!\\)\|", row.strip()[1:], maxsplit=1)[0].strip()
    m = re.fullmatch(r"`([^`]+)`", cell)
    return m.group(1).replace("\\|", "|").strip() if m else ""


def parse_markdown(text: str, name: str) -> list[Example]:
    """The example commands of one Markdown text, with their markers applied (module doc)."""
    examples: list[Example] = []
    lines = text.splitlines()
    fence: str | None = None
    block = 0
    current: tuple[Example, int] | None = None   # command that may continue, its indentation
    for number, raw in enumerate(lines, start=1):
        stripped = raw.strip()
        if stripped.startswith("```"):
            if fence is None:
                fence = stripped[3:].strip().split(" ")[0].lower()
                block += 1
            else:
                fence = None
            current = None
            continue
        if fence is not None:
            if fence not in SHELL_LANGUAGES:
                continue
            indent = len(raw) - len(raw.lstrip())
            body = _drop_comment(raw).strip()
            if current and indent > current[1] and body[:1] in ("[", "-"):
                current[0].text += " " + body
                continue
            current = None
            if body.startswith("$ "):
                body = body[2:]
            for segment in body.split("&&"):
                segment = segment.strip()
                if command_start(segment):
                    examples.append(Example(name, number, segment, block))
                    current = (examples[-1], indent)
            continue
        if stripped.startswith("|"):
            cell = _first_cell(stripped)
            if command_start(cell):
                block += 1
                examples.append(Example(name, number, cell, block))
        for marker in _MARKER.finditer(raw):
            if not examples:
                raise ValueError(f"{name}:{number}: docs-test marker before any example command")
            target = examples[-1]
            if target.template:
                raise ValueError(f"{name}:{number}: docs-test marker after the template {target.text!r} "
                                 f"({target.where}); markers apply to a concrete command")
            for directive in marker.group(1).split(";"):
                key, _, args = directive.strip().partition(" ")
                if key == "status":
                    target.status = int(args)
                elif key == "expect":
                    target.expect += shlex.split(args)
                    target.quoted = _MARKER.sub("", "\n".join(lines[target.line:number]))
                else:
                    raise ValueError(f"{name}:{number}: unknown docs-test directive {key!r}")
    return examples


def all_examples() -> list[Example]:
    out: list[Example] = []
    for path in DOC_FILES:
        out += parse_markdown(path.read_text(encoding="utf-8"), str(path.relative_to(REPO)))
    return out


# ---------------------------------------------------------------------------- templates
def _options(text: str) -> list[tuple[str, int, int, int]]:
    """(option, start, end, bracket depth) of every option in ``text``."""
    out = []
    for m in _OPTION.finditer(text):
        depth = text[:m.start()].count("[") - text[:m.start()].count("]")
        out.append((m.group(1), m.start(), m.end(), depth))
    return out


def required_groups(template: str) -> list[set[str]]:
    """Options outside ``[...]``; ``--a X|--b Y`` is one group of which one is required."""
    groups: list[set[str]] = []
    last_end = None
    for name, start, end, depth in _options(template):
        if depth:
            continue
        if groups and last_end is not None and template[last_end:start].rstrip().endswith("|"):
            groups[-1].add(name)
        else:
            groups.append({name})
        last_end = end
    return groups


def backs(concrete: str, template: str) -> bool:
    if program(concrete) != program(template):
        return False
    given = {o[0] for o in _options(concrete)}
    allowed = {o[0] for o in _options(template)}
    return given <= allowed and all(group & given for group in required_groups(template))


def unbacked(examples: list[Example]) -> list[Example]:
    concrete = [e.text for e in examples if not e.template]
    return [t for t in examples if t.template and not any(backs(c, t.text) for c in concrete)]


# ---------------------------------------------------------------------------- numbers
def _normalise(text: str) -> str:
    return text.replace("\u2212", "-").replace("\u2009", " ").replace("\u202f", " ")


def _resolution(token: str) -> float:
    """Half a unit in the last written digit of ``token``."""
    mantissa, _, exponent = token.lower().partition("e")
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    return 0.5 * 10.0 ** (-decimals + (int(exponent) if exponent else 0))


def number_printed(token: str, output: str) -> bool:
    """Is the number ``token`` in ``output`` to the digits written?"""
    value, tol = float(token), _resolution(token) * (1 + 1e-9)
    return any(abs(float(m.group()) - value) <= tol for m in _NUMBER.finditer(_normalise(output)))


def is_number(token: str) -> bool:
    return bool(_NUMBER.fullmatch(token))


def check_expectations(example: Example, output: str) -> list[str]:
    """The expectations of ``example`` not met, one line each."""
    problems = []
    quoted = _normalise(example.quoted)
    for token in example.expect:
        if is_number(token):
            if not any(m.group() == token for m in _NUMBER.finditer(quoted)) \
                    and not re.search(rf"(?<![\w.]){re.escape(token.lstrip('+'))}(?![\d])", quoted):
                problems.append(f"{token}: not quoted in the Markdown between the command and its marker")
            if not number_printed(token, output):
                problems.append(f"{token}: not printed by the command")
        elif token not in output:
            problems.append(f"{token!r}: not in the output")
    return problems


# ---------------------------------------------------------------------------- running
def needs_shared(text: str) -> bool:
    return any(hint in text for hint in _SHARED_HINTS)


def make_sandbox(tmp: Path) -> Path:
    """``tmp/repo`` mirroring the repository, ``tmp/shared`` its ``../shared`` (module doc)."""
    root = tmp / "repo"
    (root / "data" / "flighttest").mkdir(parents=True)
    for name in ("problems", "scripts"):
        (root / name).symlink_to(REPO / name, target_is_directory=True)
    for f in (REPO / "data" / "flighttest").iterdir():
        (root / "data" / "flighttest" / f.name).symlink_to(f)
    (root / ".venv").symlink_to(Path(sys.prefix), target_is_directory=True)
    if SHARED.is_dir():
        (tmp / "shared").symlink_to(SHARED, target_is_directory=True)
    return root


def run_example(example: Example, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env.update(FFAD_OPT_PROGRESS="0", MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1")
    return subprocess.run(["bash", "-c", example.text], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=TIMEOUT_S)


EXAMPLES = all_examples()
BLOCKS: dict[tuple[str, int], list[Example]] = {}
for _e in EXAMPLES:
    if not _e.template:
        BLOCKS.setdefault((_e.file, _e.block), []).append(_e)


@pytest.mark.parametrize("key", list(BLOCKS), ids=[f"{f}:{BLOCKS[(f, b)][0].line}" for f, b in BLOCKS])
def test_example_block_runs(key, tmp_path):
    """Every concrete example runs with its documented status and prints the numbers quoted."""
    cwd = make_sandbox(tmp_path)
    ran = 0
    for example in BLOCKS[key]:
        if needs_shared(example.text) and not SHARED.is_dir():
            break     # the rest of the block may read what this command writes
        proc = run_example(example, cwd)
        ran += 1
        output = proc.stdout + proc.stderr
        assert proc.returncode == example.status, (
            f"{example.where}: `{example.text}` exited {proc.returncode}, the docs say {example.status}:\n"
            + output[-3000:])
        problems = check_expectations(example, output)
        assert not problems, f"{example.where}: `{example.text}`:\n  " + "\n  ".join(problems) + \
            "\n--- output ---\n" + output[-4000:]
    if not ran:
        pytest.skip(f"needs {SHARED}")


def test_every_template_is_backed_by_a_concrete_example():
    missing = unbacked(EXAMPLES)
    assert not missing, "templates without a concrete example (module doc):\n" + "\n".join(
        f"  {t.where}: {t.text}" for t in missing)


def test_extraction_finds_the_documented_commands():
    """The extraction is not vacuous: the README's table and the documents' blocks are found
    (counts at the time of writing: at least these many)."""
    by_file: dict[str, int] = {}
    for e in EXAMPLES:
        by_file[e.file] = by_file.get(e.file, 0) + 1
    assert by_file.get("README.md", 0) >= 25, by_file
    for name in ("docs/identification.md", "docs/flutter.md", "docs/flight-logs.md", "docs/flutter-prediction.md"):
        assert by_file.get(name, 0) >= 2, (name, by_file)
    assert sum(not e.template for e in EXAMPLES) >= 25
    assert sum(bool(e.expect) for e in EXAMPLES) >= 4   # numbers quoted and checked


# ---------------------------------------------------------------------------- the rules themselves
SAMPLE = """\
Intro `ffad-opt trim --altitude-ft 1` in prose is not an example.

| command | what |
|---|---|
| `ffad-opt trim --altitude-ft H --airspeed-fps V [--json]` | template |
| `ffad-opt linearize --airspeed-fps 60\\|--airspeed-kt 35 --model full` | template |

```bash
python3 -m venv .venv && .venv/bin/ffad-opt reproduce   # the install line
ffad-opt flutter-boundary [--altitudes-ft 0,1000]
                          [--json]
ffad-opt trim --altitude-ft 3000 --airspeed-fps 60
python bench/trim.py
```

The result: alpha 4.6734 deg.
<!-- docs-test: expect 4.6734 "alpha_deg"; status 0 -->

```python
ffad-opt not-a-command-in-python
```
"""


def test_extraction_rules_on_a_sample():
    ex = parse_markdown(SAMPLE, "sample.md")
    assert [(e.line, e.text) for e in ex] == [
        (5, "ffad-opt trim --altitude-ft H --airspeed-fps V [--json]"),
        (6, "ffad-opt linearize --airspeed-fps 60|--airspeed-kt 35 --model full"),
        (9, ".venv/bin/ffad-opt reproduce"),
        (10, "ffad-opt flutter-boundary [--altitudes-ft 0,1000] [--json]"),
        (12, "ffad-opt trim --altitude-ft 3000 --airspeed-fps 60"),
    ]
    assert [e.template for e in ex] == [True, True, False, True, False]
    assert ex[4].expect == ["4.6734", "alpha_deg"] and ex[4].status == 0
    assert "4.6734" in ex[4].quoted
    # the trim template is backed by the concrete trim; the linearize and flutter-boundary ones by nothing
    assert [t.text for t in unbacked(ex)] == [ex[1].text, ex[3].text]
    assert required_groups(ex[1].text) == [{"--airspeed-fps", "--airspeed-kt"}, {"--model"}]
    assert backs("ffad-opt linearize --airspeed-kt 35 --model rigid", ex[1].text)
    assert not backs("ffad-opt linearize --airspeed-kt 35", ex[1].text)               # --model required
    assert not backs("ffad-opt linearize --airspeed-kt 35 --model full --json", ex[1].text)  # not an option
    assert not backs("ffad-opt trim --altitude-ft 3000", ex[1].text)                  # other program


def test_marker_rules():
    with pytest.raises(ValueError, match="before any example"):
        parse_markdown("<!-- docs-test: status 2 -->\n", "x.md")
    with pytest.raises(ValueError, match="after the template"):
        parse_markdown("```\nffad-opt identify LOG.csv\n```\n<!-- docs-test: status 3 -->\n", "x.md")
    with pytest.raises(ValueError, match="unknown docs-test directive"):
        parse_markdown("```\nffad-opt reproduce\n```\n<!-- docs-test: expext 1.0 -->\n", "x.md")


def test_number_checks():
    # printed to more digits: matches to the digits written, not beyond half a unit
    assert number_printed("4.60676", "CL_alpha   4.606758  0.004082")
    assert not number_printed("4.60676", "CL_alpha   4.606770")
    assert number_printed("-0.966", "warning: high correlation -0.966 between")
    assert not number_printed("-0.966", "correlation 0.966")
    assert number_printed("4.075350e-17", "cost det(R) 4.075350e-17;")
    assert not number_printed("4.075350e-17", "cost det(R) 4.075350e-16;")
    ex = parse_markdown("```\nffad-opt reproduce\n```\nquoted 46.72 KTAS\n"
                        "<!-- docs-test: expect 46.72 27.14 \"BFF\" -->\n", "x.md")[0]
    # 27.14 is printed but not quoted in the text; "BFF" is not printed
    assert check_expectations(ex, "BFF 46.72 27.14") == [
        "27.14: not quoted in the Markdown between the command and its marker"]
    unquoted = "27.14: not quoted in the Markdown between the command and its marker"
    assert check_expectations(ex, "46.716 27.144") == [unquoted, "'BFF': not in the output"]
    assert check_expectations(ex, "46.73 27.14 BFF") == ["46.72: not printed by the command", unquoted]


def test_dryden_scale_length_is_stated_as_the_code_computes():
    """simulate --help, docs/flight-logs.md and docs/identification.md state the MIL-HDBK-1797 scale
    length that ffad_opt.turbulence computes (issue 16: they gave three different ones)."""
    from ffad_opt.commands import simulate
    from ffad_opt.turbulence import length_scale_w_ft

    # the code: L_w = h from 10 to 1000 ft (10 ft below), linear to 1750 ft at 2000 ft, 1750 ft above
    assert [length_scale_w_ft(h) for h in (0.0, 5.0, 500.0, 1000.0, 1500.0, 2000.0, 3000.0, 10000.0)] == \
        [10.0, 10.0, 500.0, 1000.0, 1375.0, 1750.0, 1750.0, 1750.0]
    import argparse

    parser = argparse.ArgumentParser()
    simulate.add_arguments(parser)
    help_text = " ".join(next(a.help for a in parser._actions if "--turbulence" in a.option_strings).split())
    assert "L_w = altitude from 10 to 1000 ft, linear to 1750 ft at 2000 ft, 1750 ft above" in help_text
    logs = " ".join((REPO / "docs" / "flight-logs.md").read_text(encoding="utf-8").split())
    assert "`L_w = h` from 10 ft to 1000 ft, the 10 ft value below, linear from 1000 ft to 1750 ft " \
           "between 1000 and 2000 ft, 1750 ft above: 1750 ft at the usual 3000 ft" in logs
    ident = " ".join((REPO / "docs" / "identification.md").read_text(encoding="utf-8").split())
    assert "L_w = 3000 ft:" not in ident and "1750 ft at 3000 ft" in ident
