"""Model-free modal estimates (``ffad_opt.modal_estimation``): the subspace method on a system
with known roots, and on simulated FFAD logs against the linear model's eigenvalues at the
log's condition (the jackknife intervals' coverage is ``bench/modal_estimation.py``)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from ffad_opt import modal_estimation as me


def _two_mode_record(n=3000, dt=0.02, noise=0.0, seed=0):
    """A continuous 2-input, 3-output system with roots -1.5 +- 12j and -3 +- 30j, sampled
    exactly (zero-order hold), driven by white inputs."""
    lam = [complex(-1.5, 12.0), complex(-3.0, 30.0)]
    A = np.zeros((4, 4))
    for k, l_ in enumerate(lam):
        A[2 * k:2 * k + 2, 2 * k:2 * k + 2] = [[l_.real, l_.imag], [-l_.imag, l_.real]]
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(4, 2))
    C = rng.normal(size=(3, 4))
    M = expm(np.block([[A, B], [np.zeros((2, 6))]]) * dt)
    Ad, Bd = M[:4, :4], M[:4, 4:]
    U = rng.normal(size=(n, 2))
    x = np.zeros(4)
    Y = np.empty((n, 3))
    for k in range(n):
        Y[k] = C @ x
        x = Ad @ x + Bd @ U[k]
    Y += noise * Y.std(axis=0) * rng.normal(size=Y.shape)
    return U, Y, dt, lam


def test_subspace_roots_of_a_known_system():
    """Noise-free: the order-4 model's roots are the system's to 1e-6 rad/s (exact sampling)."""
    U, Y, dt, lam = _two_mode_record()
    (r,) = me.subspace_roots([(U, Y)], dt, orders=(4,), block_rows=10)
    up = sorted([x for x in r if x.imag > 0], key=lambda x: x.imag)
    assert len(up) == 2
    for a, b in zip(up, lam):
        assert abs(a - b) < 1e-6, (a, b)


def test_subspace_with_noise_and_stacked_segments():
    """5 % output noise, the record in two segments (their Hankel columns stacked): roots within
    2 % (the noise bias of a 3000-sample record is far smaller)."""
    U, Y, dt, lam = _two_mode_record(noise=0.05, seed=3)
    (r,) = me.subspace_roots([(U[:1500], Y[:1500]), (U[1500:], Y[1500:])], dt, orders=(4,), block_rows=10)
    up = sorted([x for x in r if x.imag > 0], key=lambda x: x.imag)
    for a, b in zip(up, lam):
        assert abs(a - b) / abs(b) < 0.02, (a, b)


@pytest.fixture(scope="module")
def ffad_log(tmp_path_factory):
    """A 20 s multisine log of the default vehicle at 36 KTAS, 3000 ft (noise, structural
    sensors, no turbulence) and the linear model's roots at its condition."""
    from ffad_opt.eom import build_model
    from ffad_opt.flightlog import read_log
    from ffad_opt.flutter import FlutterModel
    from ffad_opt.flutter.classical import branch_roots
    from ffad_opt.simulate import simulate
    from ffad_opt.units import KT_TO_FPS
    from ffad_opt.vehicle import load_vehicle

    V = 36.0 * KT_TO_FPS
    res = simulate(3000.0, V, "multisine", ("delta2", "delta3", "delta4"), 1.5, 20.0, 50.0, noise=True, seed=1,
                   structural_sensors=True, f0_hz=0.2, f1_hz=8.0)
    p = Path(tmp_path_factory.mktemp("modal")) / "log.csv"
    res.write(p)
    roots = branch_roots(FlutterModel(build_model(load_vehicle("ffad"))), 3000.0, [V], me.BRANCHES)
    return read_log(p), {g: roots[g][0] for g in me.BRANCHES}


def test_ffad_bending_mode_from_the_record(ffad_log):
    """eta1 (30.2 rad/s, zeta 0.151) from the record: within 3 jackknife standard errors and
    within 5 % (frequency) / 0.04 (damping ratio) of the linear model's root; eta3 (145 rad/s)
    is above 0.8 x Nyquist at 50 Hz and said so."""
    log, refs = ffad_log
    m = me.modal_estimate(log, refs)
    e = m.modes["eta1"]
    lam = refs["eta1"]
    w0, z0 = abs(lam.imag), -lam.real / abs(lam)
    assert e.found and e.frequency_radps_stderr is not None
    assert abs(e.frequency_radps - w0) < 3 * e.frequency_radps_stderr and abs(e.frequency_radps / w0 - 1) < 0.05
    assert abs(e.damping_ratio - z0) < 3 * e.damping_ratio_stderr and abs(e.damping_ratio - z0) < 0.04
    lo, hi = e.frequency_radps_interval
    assert lo < e.frequency_radps < hi and e.replicates == me.BLOCKS
    assert not m.modes["eta3"].found and "Nyquist" in m.modes["eta3"].note
    d = m.as_dict()
    assert d["modes"]["eta1"]["found"] is True and "PO-MOESP" in d["method"]


def test_a_record_too_short_is_said_not_raised(ffad_log):
    """A 0.6 s piece of the log has fewer Hankel columns than rows: every mode not found, the
    reason in the note (no exception: the envelope goes on with its model-based values)."""
    log, refs = ffad_log
    m = me.modal_estimate(log.window(1.0, 1.6), refs)
    assert not any(x.found for x in m.modes.values())
    assert "too short" in m.modes["eta1"].note
