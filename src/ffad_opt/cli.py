"""Command-line entry point ``ffad-opt``.

Each sub-command lives in ``ffad_opt.commands.<name>`` and exposes ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``.  Those modules import nothing heavy at
module level, so ``ffad-opt --help`` stays fast; CasADi is imported inside ``run``.

Every :class:`ffad_opt.errors.FfadError` (and argparse usage error) becomes one line on
stderr and exit status 2 — never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys

COMMANDS = (
    "trim",
    "linearize",
    "flutter_boundary",
    "simulate",
    "identify",
    "envelope",
    "design_input",
    "convert",
    "frf",
    "reproduce",
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit status 2, and takes a value that
    starts with a minus sign -- a negative number (``-1e3``) or a range (``-10:10``,
    ``-1000:10000:500``) -- as a value, not as an option (no option looks like a number)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(:[-+.\deE]*)*$")

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from ffad_opt import __version__

    parser = _Parser(
        prog="ffad-opt", allow_abbrev=False,
        description="Flight dynamics, trim, flutter and identification of the FFAD flexible flying wing.",
    )
    parser.add_argument("--version", action="version", version=f"ffad-opt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"ffad_opt.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"ffad_opt.commands.{name}":
                continue  # command not built yet
            raise
        p = sub.add_parser(name.replace("_", "-"), help=module.HELP, description=module.HELP, allow_abbrev=False)
        p.add_argument(
            "--vehicle",
            default="ffad",
            metavar="NAME|PATH",
            help="vehicle data: a name in problems/ (ffad, ffad-as-printed) or a TOML path (default: ffad)",
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


class _HeldDiagnostics:
    """Stand-in for ``sys.stderr`` while a command runs: CasADi's own ``CasADi - ... WARNING``
    lines are held back (everything else -- progress, notes -- passes through at once), so that
    a failing command's one-line error is the only thing it prints; a successful command
    prints the held lines when it is done.  Python warnings are held the same way (see main)."""

    PREFIX = "CasADi - "

    def __init__(self, stream):
        self.stream = stream
        self.held: list[str] = []
        self._line = ""

    def write(self, text: str) -> int:
        self._line += text
        while self._line:
            if self._line.startswith(self.PREFIX) or self.PREFIX.startswith(self._line):
                if "\n" not in self._line:
                    break                       # maybe a CasADi line: wait for its end
                line, self._line = self._line.split("\n", 1)
                if line.startswith(self.PREFIX):
                    self.held.append(line + "\n")
                else:
                    self.stream.write(line + "\n")
                continue
            cut = self._line.find("\n")
            chunk, self._line = (self._line, "") if cut < 0 else (self._line[:cut + 1], self._line[cut + 1:])
            self.stream.write(chunk)
            if cut < 0:
                break
        return len(text)

    def flush(self) -> None:
        self.stream.flush()

    def finish(self, show: bool) -> None:
        pending, self._line = self._line, ""
        if pending and not pending.startswith(self.PREFIX):
            self.stream.write(pending)
        elif pending:
            self.held.append(pending + "\n")
        if show:
            for line in self.held:
                self.stream.write(line)
        self.held = []
        self.stream.flush()

    def __getattr__(self, name):   # isatty, fileno, encoding, ... of the real stream
        return getattr(self.stream, name)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help(sys.stderr)
        return 2
    import warnings

    from ffad_opt.errors import FfadError

    real_stderr = sys.stderr
    held = _HeldDiagnostics(real_stderr)
    show = True   # held diagnostics are dropped only when the command fails with its one-line error
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        sys.stderr = held
        try:
            return int(args._run(args) or 0)
        except FfadError as exc:
            show = False
            print(f"ffad-opt {args.command}: error: {exc}", file=real_stderr)
            return 2
        except BrokenPipeError:  # e.g. piped into head
            try:
                sys.stdout = None
            finally:
                return 0
        except KeyboardInterrupt:
            show = False
            print("ffad-opt: interrupted", file=real_stderr)
            return 130
        finally:
            if sys.stderr is held:
                sys.stderr = real_stderr
            held.finish(show=show)
            if show:
                for w in caught:
                    real_stderr.write(warnings.formatwarning(w.message, w.category, w.filename, w.lineno, w.line))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
