"""The one writer of output files: every command that writes a file goes through here.

Rules (issue 10, "Files destroyed"), for every file a command writes (flight logs, sidecars,
model exports, JSON/CSV results, plots):

* a file the command **reads** (its vehicle TOML and the files that one ``extends``, its flight
  log, problem file and every record that names, a log's JSON sidecar, ...) is never overwritten, whatever the path spelling: the target is
  compared by ``(st_dev, st_ino)`` with every input, so symlinks and hard links are caught;
* an **existing** file is replaced only with ``--force``; a directory never;
* the target's directory must exist (or be creatable, for plot directories) and be writable:
  this is probed (a temporary file created and removed) when the target is checked, before the
  command's work starts, so a read-only place fails in a second, with one line;
* files are written **atomically**: each to a temporary file in the target's directory, all of a
  command's files staged first, then moved into place with ``os.replace`` with SIGINT held off,
  so a Ctrl-C (or any error) before that point leaves every target as it was and removes every
  temporary file (and any directory this writer created), and the CLI exits 130.

Usage::

    out = OutputFiles(force=args.force, reads=vehicle_files)
    out.check(path, "--out")                 # early: before the expensive work
    ...
    with out.writing() as w:                 # stage, then commit on a clean exit
        w.add(path, text_or_bytes, "--out")  # or a callable writing the (temporary) path given
        w.add(plot_path, lambda tmp: fig.savefig(tmp), "--plot")

A callable is given a temporary path with the target's suffix (so matplotlib and scipy pick
the format from it).  Errors are :class:`ffad_opt.errors.InputError` (one line, exit 2).

Test hook: with the environment variable ``FFAD_OPT_TEST_HOLD_BEFORE_COMMIT=<marker path>``
the writer, once everything is staged, writes the temporary paths to the marker file and waits
(up to 120 s) before committing, so a test can deliver SIGINT "during the write"
deterministically.
"""
from __future__ import annotations

import contextlib
import filecmp
import os
import signal
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable, Iterable, Union

from ffad_opt.errors import InputError

Content = Union[str, bytes, Callable[[Path], object]]
HOLD_ENV = "FFAD_OPT_TEST_HOLD_BEFORE_COMMIT"


def file_identity(path) -> tuple[int, int] | None:
    """``(st_dev, st_ino)`` of ``path`` (the same for a symlink or hard link to it); None when
    it cannot be stat'ed."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def same_data(a, b) -> bool:
    """True when ``a`` and ``b`` hold the same bytes: one file (:func:`file_identity`: another
    spelling, a symlink or a hard link) or a byte-identical copy.  False when either cannot be
    read.  Used to refuse data given twice (``identify A.csv A.csv``, ``envelope``)."""
    ia, ib = file_identity(a), file_identity(b)
    if ia is None or ib is None:
        return False
    if ia == ib:
        return True
    try:
        if not (os.path.isfile(a) and os.path.isfile(b)) or os.path.getsize(a) != os.path.getsize(b):
            return False
        return filecmp.cmp(a, b, shallow=False)
    except OSError:
        return False


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


class OutputFiles:
    """The files one command writes: the rules above, for a set of inputs and one --force."""

    def __init__(self, force: bool = False, reads: Iterable = ()):
        self.force = bool(force)
        self._reads: list[tuple[Path, tuple[int, int]]] = []
        self._claimed: dict[str, str] = {}
        self.add_inputs(*reads)

    def add_inputs(self, *paths) -> None:
        """Declare more files the command reads (never to be overwritten)."""
        for p in paths:
            if p is None or str(p) == "":
                continue
            ident = file_identity(p)
            if ident is not None:
                self._reads.append((Path(p), ident))

    # ------------------------------------------------------------------ checks
    def check(self, path, option: str, make_dirs: bool = False) -> Path:
        """Validate one target now (the rules above); returns it as a Path.

        ``make_dirs``: the target's directory may be missing (it is then created at write time).
        """
        p = self._check_target(path, option, make_dirs)
        key = os.path.abspath(p)
        other = self._claimed.get(key)
        if other is not None and other != option:
            raise InputError(f"{p}: {option} is the same file as {other}")
        self._claimed[key] = option
        return p

    def _check_target(self, path, option: str, make_dirs: bool) -> Path:
        if path is None or str(path) == "":
            raise InputError(f"{option}: empty file name")
        p = Path(path)
        ident = file_identity(p)
        if ident is not None:
            for src, src_ident in self._reads:
                if ident == src_ident:
                    same = "" if os.path.abspath(src) == os.path.abspath(p) else f" {src}"
                    raise InputError(f"{p}: output is the input file{same} (this command reads it, so it is "
                                     f"never overwritten); choose another {option}")
        if p.is_dir():
            raise InputError(f"{p}: {option} is a directory")
        if (p.exists() or p.is_symlink()) and not self.force:
            raise InputError(f"{p}: output exists; use --force to overwrite it")
        directory = p.parent
        existing = directory
        while not existing.exists() and existing != existing.parent:
            if existing.is_symlink():
                break
            existing = existing.parent
        if existing != directory:
            if not make_dirs or not existing.is_dir():
                raise InputError(f"{p}: cannot write: directory {directory} does not exist")
        elif not directory.is_dir():
            raise InputError(f"{p}: cannot write: {directory} is not a directory")
        self._probe(existing, p, option)
        return p

    @staticmethod
    def _probe(directory: Path, p: Path, option: str) -> None:
        """Create and remove a temporary file in ``directory``: can we write there at all?"""
        try:
            fd, tmp = tempfile.mkstemp(prefix=".ffad-opt-probe.", dir=directory)
        except OSError as exc:
            raise InputError(f"{p}: {option}: cannot write in {directory} ({_why(exc)})") from None
        try:
            os.close(fd)
        finally:
            with contextlib.suppress(OSError):
                os.unlink(tmp)

    # ------------------------------------------------------------------ writing
    @contextlib.contextmanager
    def writing(self):
        """Context: ``add`` files to stage them; all are committed when the block exits cleanly."""
        stage = _Stage(self)
        try:
            yield stage
            stage.commit()
        except BaseException:
            stage.discard()
            raise

    def write(self, path, content: Content, option: str, make_dirs: bool = False) -> Path:
        """Write one file (check, stage, commit)."""
        with self.writing() as w:
            w.add(path, content, option, make_dirs)
        return Path(path)


class _Stage:
    def __init__(self, owner: OutputFiles):
        self.owner = owner
        self.staged: list[tuple[Path, Path, str]] = []   # (tmp, target, option)
        self.made_dirs: list[Path] = []

    def add(self, path, content: Content, option: str, make_dirs: bool = False) -> Path:
        """Stage ``content`` for ``path``; returns the temporary path holding it until the commit."""
        p = self.owner.check(path, option, make_dirs)
        if any(t == p for _, t, _ in self.staged):
            raise InputError(f"{p}: written twice ({option})")
        self._make_parent(p, option)
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=f".partial{p.suffix}", dir=p.parent)
        except OSError as exc:
            raise InputError(f"{p}: {option}: cannot write ({_why(exc)})") from None
        tmp = Path(tmp)
        self.staged.append((tmp, p, option))   # registered first: removed on any failure below
        try:
            if callable(content):
                os.close(fd)
                content(tmp)
            else:
                data = content.encode("utf-8") if isinstance(content, str) else bytes(content)
                with os.fdopen(fd, "wb") as fh:
                    fh.write(data)
            os.chmod(tmp, 0o666 & ~_umask())   # mkstemp makes 0600; give the usual permissions
        except OSError as exc:
            raise InputError(f"{p}: {option}: cannot write ({_why(exc)})") from None
        return tmp

    def _make_parent(self, p: Path, option: str) -> None:
        missing = []
        d = p.parent
        while not d.exists() and d != d.parent:
            missing.append(d)
            d = d.parent
        for d in reversed(missing):
            try:
                d.mkdir()
            except FileExistsError:
                continue
            except OSError as exc:
                raise InputError(f"{p}: {option}: cannot create directory {d} ({_why(exc)})") from None
            self.made_dirs.append(d)

    def commit(self) -> None:
        hold = os.environ.get(HOLD_ENV)
        if hold and self.staged:
            Path(hold).write_text("\n".join(str(t) for t, _, _ in self.staged) + "\n", encoding="utf-8")
            deadline = time.monotonic() + 120.0
            while time.monotonic() < deadline:
                time.sleep(0.01)
        with _sigint_held():
            for i, (tmp, target, option) in enumerate(self.staged):
                try:
                    os.replace(tmp, target)
                except OSError as exc:
                    self.staged = self.staged[i:]
                    raise InputError(f"{target}: {option}: cannot write ({_why(exc)})") from None
            self.staged = []
            self.made_dirs = []

    def discard(self) -> None:
        for tmp, _, _ in self.staged:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        self.staged = []
        for d in reversed(self.made_dirs):
            with contextlib.suppress(OSError):
                d.rmdir()
        self.made_dirs = []


@contextlib.contextmanager
def _sigint_held():
    """Defer SIGINT while the staged files are moved into place (delivered right after)."""
    can = hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread()
    if can:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if can:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
