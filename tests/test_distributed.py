"""Dask scale-out (``ffad_opt.distributed``): seeding, ordering, unreachable scheduler.

Oracles: numpy's own ``SeedSequence.spawn`` (the per-task seed must be its index-th child); the
in-process run (``workers=0``, no Dask) is the reference that 1- and 2-worker clusters must
reproduce *exactly* (bitwise: the same seeds and the same arithmetic, only the worker differs).
The clusters here run their workers as threads (``processes=False``, ~0.05 s to start); the
process-based cluster is exercised with the real Monte Carlo task in test_flutter_uncertainty.py.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from ffad_opt.distributed import (StderrProgress, chunk_ranges, dask_client, map_tasks, task_rng,
                                  task_seed)
from ffad_opt.errors import InputError


def _seeded_task(idx, seed, scale):
    """A task whose result depends on its own seed only; it sleeps a random, index-dependent time
    so that tasks finish out of order on two workers."""
    rng = task_rng(seed, idx)
    x = rng.standard_normal(50)
    time.sleep(0.002 * ((7 * idx) % 5))
    return idx, float(scale * np.sum(x ** 3)), x[:3].tolist()


def test_task_seed_is_the_spawned_child():
    for idx in (0, 3, 17):
        child = np.random.SeedSequence(42).spawn(idx + 1)[idx]
        assert np.array_equal(task_seed(42, idx).generate_state(8), child.generate_state(8))
    # different tasks, different streams
    assert task_rng(42, 0).standard_normal() != task_rng(42, 1).standard_normal()


def test_chunk_ranges_cover_in_order():
    r = chunk_ranges(23, 5)
    assert [len(c) for c in r] == [5, 5, 5, 5, 3]
    assert [i for c in r for i in c] == list(range(23))


@pytest.fixture(scope="module")
def clients():
    with dask_client(workers=1, processes=False) as c1, dask_client(workers=2, processes=False) as c2:
        yield {1: c1, 2: c2}


def test_same_results_whatever_the_worker_count(clients):
    items = list(range(24))
    ref = map_tasks(_seeded_task, items, client=None, shared=(7, 2.0))
    seen = []
    for n, client in clients.items():
        got = map_tasks(_seeded_task, items, client=client, shared=(7, 2.0),
                        progress=lambda k, tot: seen.append((k, tot)))
        assert got == ref, f"{n} worker(s) differ from the in-process run"
    assert [r[0] for r in ref] == items            # gathered in task order
    assert seen[-1] == (24, 24) and len(seen) == 48
    # and the seed matters
    assert map_tasks(_seeded_task, items[:3], shared=(8, 2.0)) != ref[:3]


def _failing_task(idx):
    if idx == 2:
        raise InputError("task 2 is bad")
    return idx


def test_task_error_is_raised_with_its_type(clients):
    with pytest.raises(InputError, match="task 2 is bad"):
        map_tasks(_failing_task, range(4), client=clients[2])


@pytest.mark.parametrize("address,why", [("tcp://127.0.0.1:9", "cannot reach the Dask scheduler"),
                                         ("no-port-here", "not a scheduler address"),
                                         ("not a url", "not a scheduler address"),
                                         ("tcp://:8786", "with a host name and a port"),
                                         ("tcp://127.0.0.1:99999", "with a host name and a port")])
def test_unreachable_scheduler_is_one_line(address, why):
    t0 = time.perf_counter()
    with pytest.raises(InputError) as exc:
        with dask_client(scheduler=address, timeout_s=0.5):
            pass
    msg = str(exc.value)
    assert "\n" not in msg and address in msg and why in msg
    assert time.perf_counter() - t0 < 10.0      # short timeout, not distributed's default 30 s


def test_bad_worker_counts():
    for bad in (-1, 2.5, True):
        with pytest.raises(InputError, match="--workers"):
            with dask_client(workers=bad):
                pass
    with pytest.raises(InputError, match="not both"):
        with dask_client(workers=2, scheduler="tcp://127.0.0.1:9"):
            pass
    with dask_client(workers=0) as c:
        assert c is None


def test_progress_bar_writes_and_clears():
    import io

    s = io.StringIO()
    bar = StderrProgress("mc", unit="draws", stream=s)
    bar(5, 10)
    assert "5/10 draws" in s.getvalue() and "#" * 15 in s.getvalue()
    bar.close()
    assert s.getvalue().endswith("\r")
