"""Memory that grows linearly with the record (issue 10): simulate and its manoeuvre generator.

No timing assertions: memory is counted by ``tracemalloc`` (numpy buffers are traced) and by
the lengths of the CasADi functions the simulator builds.  ``bench/scaling.py`` measures time
and peak RSS in subprocesses.
"""
from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from ffad_opt import maneuvers
from ffad_opt.simulate import CHUNK_SAMPLES, Simulator, simulate


@pytest.fixture(scope="module")
def sim50(ffad):
    return Simulator(ffad.model, 50.0)


def _peak_bytes(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_multisine_memory_linear_in_duration():
    """Peak memory of a 4x longer multisine is ~4x (it was ~16x: an N x harmonics array)."""
    t1, t4 = (np.arange(int(d * 50) + 1) / 50.0 for d in (100.0, 400.0))
    p1 = _peak_bytes(lambda: maneuvers.multisine(t1, 1.0, 3))
    p4 = _peak_bytes(lambda: maneuvers.multisine(t4, 1.0, 3))
    # linear: at most 4 (fixed costs make it less); the N x harmonics array gave ~16
    assert p4 / p1 < 6.0, (p1, p4)


def test_multisine_grid_sum_equals_direct_sum():
    """The FFT sum of sines is the direct sum (one window of a record, several surfaces)."""
    t = np.arange(0, 37.3 + 1e-9, 0.02)
    s = maneuvers.multisine(t, 1.0, 3, start_s=1.0)
    i0, n, dt = int(np.searchsorted(t, 1.0 - 1e-9)), t.size - int(np.searchsorted(t, 1.0 - 1e-9)), 0.02
    period = n * dt
    for j, ks in enumerate(maneuvers.multisine_harmonics(3, period, nyquist_hz=25.0)):
        ph = maneuvers._schroeder_phases(ks.size)
        ph = ph + 2 * np.pi * ks * maneuvers._zero_start_shift(ks, period, ph) / period
        direct = maneuvers._sum_of_sines(np.arange(n) * dt, ks, period, ph)
        ref = np.radians(1.0) * direct / np.max(np.abs(direct))
        # the direct sum rounds sin(arg) with |arg| up to 2 pi k_max ~ 2.5e3 rad (~5e-13 each);
        # 1e-12 rad is far below any signal detail, a wrong harmonic or phase gives ~1e-2 rad
        np.testing.assert_allclose(s[j, i0:], ref, rtol=0, atol=1e-12)


def test_simulate_memory_linear_in_duration(sim50):
    """simulate of a 4x longer multisine needs ~4x the traced peak (not 16x)."""
    run = lambda d: simulate(3000, 60, "multisine", "delta2,delta3", 0.2, d, 50.0, simulator=sim50)
    run(10.0)  # build the chunk functions once, outside the measurement
    p1 = _peak_bytes(lambda: run(60.0))
    p4 = _peak_bytes(lambda: run(240.0))
    # linear: at most 4 (fixed costs make it less); the quadratic multisine gave ~18
    assert p4 / p1 < 6.0, (p1, p4)


def test_simulator_chunks_equal_one_call(sim50, ffad):
    """Chunked integration (state carried across chunks) equals one mapaccum over the record,
    and no function longer than a chunk is built."""
    n = 2 * CHUNK_SAMPLES + 123
    op = ffad.trimmer.trim(3000.0, 60.0)
    t = np.arange(n) / 50.0
    U = np.tile(op.u, (n, 1))
    U[:, 2] += maneuvers.multisine(t, 0.5, 1)[0]
    calls = []
    X, Y = sim50.run(op.x, U, op.p, progress=lambda done, total: calls.append((done, total)))
    assert calls == [(CHUNK_SAMPLES, n - 1), (2 * CHUNK_SAMPLES, n - 1), (n - 1, n - 1)]   # per chunk
    assert sim50.fine_columns == 0      # calm: no gust columns on the step grid (an empty input)
    whole = np.asarray(sim50.step.mapaccum("whole", n - 1)(op.x, U[:-1].T, U[1:].T, np.zeros((0, n - 1)),
                                                             op.p)).T
    np.testing.assert_array_equal(X[1:], whole)   # same operations in the same order: bit-equal
    assert Y.shape == (n, ffad.model.g.size1_out(0)) and np.all(np.isfinite(Y))
    assert max(k[1] for k in sim50._cache) <= CHUNK_SAMPLES


# ------------------------------------------------------------------ flight-log reader/writer
def _write_csv(path, n, bad_row=None, bad_cell="x"):
    t = np.arange(n) / 100.0
    with open(path, "w") as fh:
        fh.write("# source: test\ntime_s,delta3_deg,alpha_deg,q_degps\n")
        for i in range(n):
            cell = bad_cell if i == bad_row else f"{np.sin(t[i]):.10g}"
            fh.write(f"{float(t[i])!r},{-3.5 + 0.1 * np.sin(3 * t[i]):.10g},{cell},{np.cos(t[i]):.6g}\n")
            if i == 5:
                fh.write("# a comment line among the data\n\n")   # line-by-line path for that block
    return path


def test_read_log_blocks_give_the_same_log_and_messages(tmp_path, monkeypatch):
    """The streaming reader gives the same log, and the same messages, for any block size."""
    from ffad_opt import flightlog
    from ffad_opt.errors import FlightLogError
    from ffad_opt.flightlog import reader

    good = _write_csv(tmp_path / "good.csv", 3000)
    bad = _write_csv(tmp_path / "bad.csv", 3000, bad_row=2500)
    nan = _write_csv(tmp_path / "nan.csv", 3000, bad_row=2900, bad_cell="nan")
    results = {}
    for block in (1 << 20, 4096, 100):
        monkeypatch.setattr(reader, "BLOCK_BYTES", block)
        log = flightlog.read_log(good)
        msgs = []
        for p in (bad, nan):
            with pytest.raises(FlightLogError) as exc:
                flightlog.read_log(p)
            msgs.append(str(exc.value))
        results[block] = (log, msgs)
    ref, ref_msgs = results[1 << 20]
    assert len(ref) == 3000 and ref.metadata == {"source": "test"}
    # data row 2501 sits on line 2 (comments/header) + 2 (comment, blank) + 2501
    assert ref_msgs[0].endswith("non-numeric value 'x' in column 'alpha_deg' at data row 2501 (line 2505)")
    assert "NaN value 'nan' in column 'alpha_deg' at data row 2901 (line 2905)" in ref_msgs[1]
    for log, msgs in results.values():
        assert msgs == ref_msgs
        np.testing.assert_array_equal(log.time_s, ref.time_s)
        for k in ref.channels:
            np.testing.assert_array_equal(log.channels[k], ref.channels[k])


def test_read_and_write_log_memory_linear(tmp_path, monkeypatch):
    """Reading and writing a 4x longer log needs at most ~4x the traced peak: no whole-file
    text, no list of rows (the old reader held ~1.5 kB of Python objects per row)."""
    from ffad_opt.flightlog import read_log, reader, write_log

    monkeypatch.setattr(reader, "BLOCK_BYTES", 1 << 16)   # many blocks even in a small test

    p1 = _write_csv(tmp_path / "a.csv", 20000)
    p4 = _write_csv(tmp_path / "b.csv", 80000)
    peaks = []
    for p in (p1, p4):
        peak_read = _peak_bytes(lambda: read_log(p))
        log = read_log(p)
        peak_write = _peak_bytes(lambda: write_log(tmp_path / "out.csv", log))
        peaks.append((peak_read, peak_write))
    (r1, w1), (r4, w4) = peaks
    assert r4 / r1 < 6.0 and w4 / w1 < 6.0, peaks
    # per row (4 columns): 32 bytes of numbers, a few copies -> ~115 B read, ~130 B write;
    # the whole-file reader/writer measured ~760 B and ~410 B per row
    assert r4 / 80000 < 300 and w4 / 80000 < 250, peaks


# ------------------------------------------------------------------ progress line
class _Tty:
    def __init__(self, tty=True):
        self.text, self.tty = "", tty

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_terminal_only_and_erased(monkeypatch):
    from ffad_opt.progress import ENV, Progress

    monkeypatch.delenv(ENV, raising=False)
    pipe = _Tty(tty=False)
    with Progress("x", stream=pipe, delay_s=0.0) as pr:
        pr(1, 2)
    assert pipe.text == ""                      # pipes/files/tests see nothing
    tty = _Tty()
    with Progress("simulate", stream=tty, delay_s=0.0) as pr:
        pr(50, 200)
    assert "simulate:  25% (50/200)" in tty.text
    assert tty.text.endswith("\r\033[K")         # the line is erased at the end
    monkeypatch.setenv(ENV, "0")
    off = _Tty()
    with Progress("x", stream=off, delay_s=0.0) as pr:
        pr(1, 2)
    assert off.text == ""
