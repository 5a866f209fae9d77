"""Scale-out on Dask (``dask.distributed``): seeded task batches on a local or remote cluster.

Used for Monte Carlo parameter draws (``flutter-boundary --monte-carlo``) and for batches of
simulated campaigns (coverage studies).  One concept: run a function over a list of task
items, in order, on

* this process (``workers=0``: no Dask at all, the reference for the determinism tests),
* a :class:`distributed.LocalCluster` started here (``workers=N``: N worker *processes*, one
  thread each, so CasADi evaluations never share a process), or
* an existing cluster (``scheduler="tcp://host:8786"``): an unreachable address is an
  :class:`~ffad_opt.errors.InputError` (one line, exit 2) after a short connect timeout.

Determinism: a task's random numbers come from :func:`task_rng`, seeded by
``numpy.random.SeedSequence(seed, spawn_key=(index,))`` — the ``index``-th child of
``SeedSequence(seed).spawn`` — keyed by the *task index*, never by the worker that runs it.
Results are gathered in task order, so a fixed seed gives identical results whatever the
worker count or the order in which tasks finish.

Progress: :class:`StderrProgress` draws a ``\\r`` bar on stderr; :func:`map_tasks` calls any
``progress(done, total)`` callback as tasks finish.
"""
from __future__ import annotations

import logging
import os
import signal
import sys
import threading
from contextlib import contextmanager

import numpy as np

from ffad_opt.errors import FfadError, InputError

CONNECT_TIMEOUT_S = 5.0
"""Seconds to wait for an existing scheduler before reporting it unreachable."""

__all__ = ["CONNECT_TIMEOUT_S", "StderrProgress", "chunk_ranges", "default_workers", "check_workers", "check_scheduler",
           "dask_client", "map_tasks", "quiet_logs", "sigint_held", "task_rng", "task_seed"]


def task_seed(seed: int, index: int) -> np.random.SeedSequence:
    """Seed sequence of task ``index``: ``SeedSequence(seed).spawn(index + 1)[index]``."""
    if int(index) < 0:
        raise ValueError(f"task index {index} must be non-negative")
    return np.random.SeedSequence(int(seed), spawn_key=(int(index),))


def task_rng(seed: int, index: int) -> np.random.Generator:
    """Random generator of task ``index`` (PCG64 from :func:`task_seed`)."""
    return np.random.Generator(np.random.PCG64(task_seed(seed, index)))


def chunk_ranges(n: int, size: int) -> list[range]:
    """``range(0, n)`` cut into consecutive ranges of ``size`` (the last one shorter)."""
    size = max(1, int(size))
    return [range(a, min(n, a + size)) for a in range(0, int(n), size)]


def default_workers() -> int:
    """Workers of the default local cluster: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def check_workers(workers) -> int | None:
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0 or workers > 1024:
        raise InputError(f"--workers {workers!r}: expected a whole number of workers, 0 (this process) to 1024")
    return workers


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None, processes: bool = True,
                timeout_s: float | None = None):
    """Context manager yielding a :class:`distributed.Client`, or ``None`` for ``workers=0``.

    ``scheduler`` connects to an existing cluster (``workers`` must then be None); otherwise a
    LocalCluster of ``workers`` processes (default :func:`default_workers`), one thread each,
    HTTP server on a free port, is started and closed on exit.  ``processes=False`` runs the
    workers as threads of this process (tests: faster start; CasADi calls then share it).
    ``timeout_s``: connect timeout for ``scheduler`` (default :data:`CONNECT_TIMEOUT_S`).
    """
    workers = check_workers(workers)
    if scheduler is not None and workers is not None:
        raise InputError("give either --workers (a local cluster) or --scheduler (an existing one), not both")
    if scheduler is None and workers == 0:
        yield None
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        address = str(scheduler).strip()
        timeout = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
        check_scheduler(address, timeout)   # before a Client exists: a failed one hangs 2 x timeout in __del__
        try:
            client = Client(address, timeout=timeout, set_as_default=False)
        except Exception as exc:  # OSError (timeout, refused), ValueError (malformed address), ...
            why = " ".join(str(exc).split()) or type(exc).__name__
            raise InputError(f"--scheduler {address!r}: cannot reach the Dask scheduler ({why})") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers if workers is not None else default_workers()
    cluster = None
    failed = False
    try:
        # the cluster's threads and worker processes never see Ctrl-C; its logs at CRITICAL only
        # (workers log lost heartbeats at ERROR when a Ctrl-C tears the cluster down; a task's
        # error comes back through its future)
        with sigint_held():
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes, dashboard_address=":0",
                                   silence_logs=logging.CRITICAL)
        client = Client(cluster, set_as_default=False)
        from distributed.gc import disable_gc_diagnosis

        # the scheduler's GC-pause logging runs in gc callbacks of this process: a Ctrl-C landing
        # there is "ignored" and leaves it asserting in every later collection
        disable_gc_diagnosis(force=True)
        try:
            yield client
        except BaseException:   # Ctrl-C or a task's error: the caller reports it, in one line
            failed = True
            raise
        finally:
            with quiet_logs(failed):
                client.close()
    finally:
        if cluster is not None:
            with quiet_logs(failed):
                cluster.close()


@contextmanager
def quiet_logs(active: bool = True):
    """The ``distributed``, ``asyncio`` and ``tornado`` loggers silenced while a cluster is torn
    down mid-flight (its scheduler then logs every cancelled transfer and task: dozens of
    tracebacks for one Ctrl-C); the loggers' levels are restored afterwards."""
    if not active:
        yield
        return
    import gc

    loggers = [logging.getLogger(name) for name in ("distributed", "asyncio", "tornado")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        gc.collect()    # "Task exception was never retrieved" is logged when the task is collected
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def check_scheduler(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """InputError unless ``address`` is ``[tcp://]HOST:PORT`` of a Dask scheduler answering
    within ``timeout_s``: the address is parsed, then asked for its identity over a bare RPC
    connection (on a private event loop, closed on return).  Without this, a malformed or
    wrong address leaves a half-built ``Client`` whose finaliser blocks for 2 x the timeout
    and prints ``Exception ignored in Client.__del__``."""
    import asyncio

    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.core import rpc

    def refuse(why: str):
        raise InputError(f"--scheduler {address!r}: {why}")

    try:
        scheme, location = parse_address(address)
    except ValueError as exc:
        refuse(f"not a scheduler address ({exc}); expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786")
    if scheme not in ("tcp", "tls"):
        return   # inproc://, ucx://, ...: left to distributed
    try:
        host, port = parse_host_port(location)
    except (ValueError, TypeError) as exc:
        refuse(f"not a scheduler address ({' '.join(str(exc).split())}); expected tcp://HOST:PORT, "
               "e.g. tcp://127.0.0.1:8786")
    if not host or not (0 < int(port) < 65536):
        refuse("expected tcp://HOST:PORT with a host name and a port 1-65535, e.g. tcp://127.0.0.1:8786")
    if scheme == "tls":
        return   # needs the security settings of the Client

    async def identity():
        async with rpc(address, timeout=timeout_s) as r:
            return await asyncio.wait_for(r.identity(), timeout_s)

    try:
        info = asyncio.run(identity())
    except (TimeoutError, asyncio.TimeoutError):
        refuse(f"cannot reach the Dask scheduler (no answer within {timeout_s:g} s)")
    except Exception as exc:   # refused, reset, not a Dask peer (garbage on the wire), ...
        why = " ".join(str(exc).split()) or type(exc).__name__
        refuse(f"cannot reach the Dask scheduler ({why})")
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        kind = info.get("type") if isinstance(info, dict) else type(info).__name__
        refuse(f"answers, but is not a Dask scheduler (it is a {kind})")


@contextmanager
def sigint_held():
    """SIGINT blocked in this (main) thread while the block runs, delivered when it ends.

    Threads and processes started inside inherit the blocked mask (``pthread_sigmask`` is
    inherited by new threads, ``fork`` and ``exec``), so a Ctrl-C -- which the terminal sends
    to the whole process group -- reaches only this process: it raises ``KeyboardInterrupt``
    here (after the block, so nothing it started is left unreferenced) and the ``finally``
    clauses shut the cluster down, instead of every worker printing its own traceback.
    Outside the main thread, or without ``pthread_sigmask``, it does nothing.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()   # started later, it would unblock SIGINT in this thread
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextmanager
def interrupt_kept():
    """A Ctrl-C never lost while tasks run on a cluster: ``KeyboardInterrupt`` raised inside a
    garbage-collector callback or a finaliser (``distributed``'s GC diagnosis in the scheduler
    runs in this process) is "ignored" by Python and printed as ``Exception ignored in ...``.
    Inside the block such an interrupt is recorded instead of printed; ``interrupted()`` says
    whether one came (the caller re-raises it at a safe point)."""
    seen = []
    previous = sys.unraisablehook

    def hook(unraisable):
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            seen.append(True)
        else:
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield lambda: bool(seen)
    finally:
        sys.unraisablehook = previous


def map_tasks(fn, items, client=None, progress=None, shared=None) -> list:
    """``[fn(item, *shared) for item in items]``, on ``client``'s cluster when given.

    ``shared`` (a tuple of arguments common to every task, e.g. a model) is sent to the cluster
    once (``scatter``, broadcast) instead of with each task.  Results come back in task order;
    an exception raised by a task is raised here (its own type, e.g. an ``FfadError``).
    ``progress(done, total)`` is called as tasks finish.
    """
    items = list(items)
    shared = tuple(shared or ())
    total = len(items)
    if client is None:
        out = []
        for k, item in enumerate(items):
            out.append(fn(item, *shared))
            if progress is not None:
                progress(k + 1, total)
        return out
    from distributed import as_completed
    from distributed.client import FutureCancelledError, FuturesCancelledError

    sh = [client.scatter(s, broadcast=True) for s in shared]
    futures = [client.submit(fn, item, *sh, pure=False) for item in items]
    try:
        done = 0
        with interrupt_kept() as interrupted:
            for fut in as_completed(futures, loop=client.loop):
                if interrupted():
                    raise KeyboardInterrupt
                fut.result()                     # raises a task's exception here
                done += 1
                if progress is not None:
                    progress(done, total)
            if interrupted():
                raise KeyboardInterrupt
        return client.gather(futures)
    except (FutureCancelledError, FuturesCancelledError) as exc:   # the cluster, not a task, failed
        why = getattr(exc, "reason", None) or " ".join(str(exc).split()[:12])
        raise FfadError(f"the Dask cluster lost the tasks after {done} of {total} ({why}); "
                        "run again, with fewer --workers or on this process (--workers 0)") from None
    finally:
        for f in futures:
            f.cancel()


class StderrProgress:
    """``\\r`` progress bar on a stream (stderr by default); ``close()`` clears it."""

    def __init__(self, label: str, unit: str = "tasks", stream=None, width: int = 30):
        self.label, self.unit, self.width = label, unit, width
        self.stream = stream if stream is not None else sys.stderr
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        fill = int(round(self.width * done / total)) if total else self.width
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (self.width - fill)}] {done}/{total} {self.unit}")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\r" + " " * (len(self.label) + self.width + 32) + "\r")
            self.stream.flush()
            self.shown = False

