"""Monte Carlo coverage of the FRF confidence bands of ``ffad-opt frf`` (seeded).

The band is the circle ``|H^ - H| <= r`` about each estimate (``ffad_opt.frequency_response``
module doc: Bendat & Piersol's F-distribution result for the multiple-input H1 estimate with the
equivalent number of Welch averages; the period-to-period scatter for the harmonic estimate).
Truth: a discrete-time two-input, two-output system (exact ``H(e^{j w})`` by ``scipy.signal.freqz``):

    y1 = G11 u1 + G12 u2 + n1,   y2 = G21 u1 + G22 u2 + n2
    G11: resonance, poles 0.95 e^{+-j 2 pi 0.08};  G12: first order, pole 0.8;
    G21: resonance, poles 0.90 e^{+-j 2 pi 0.20};  G22: FIR 0.5, 0.3, -0.2

Cases (``--seeds`` records each; every record its own seed):

* ``welch-random``: inputs coloured Gaussian noise, correlated (``u2 = 0.5 u1 + w``), output
  noise white with 0.5 times the noise-free output's standard deviation (coherence 0.2-0.99 over
  frequency); 8192 samples, Hann 512-sample segments, 50 % overlap (31 segments, 29.4 equivalent).
* ``welch-multisine``: the inputs are the tool's two orthogonal multisines (``maneuvers.multisine``,
  one period over the record, as ``simulate`` flies them), the same noise; the band is
  conditional on the inputs, so a deterministic input is covered by the same result; then the
  same with 2048-sample segments (the leakage bias at the resonance falls with the segment).
* ``harmonic``: the same multisines repeated for 5 periods of 1024 samples, the first dropped
  (transient), white output noise; the band at every excited line from the 4 periods.
* ``local-polynomial``: one period of 2048 samples from rest (the transient in the record), the
  same noise; the band from the residual of the local fit (degree 2, 15 lines, 6 dof).
* ``lpm-record``: the whole-record local polynomial estimate (every line, every input) of 2048
  samples of the correlated random inputs from rest, the same noise.

Printed: per case the fraction of (record, line, output, input) inside the band, overall and by
the multiple coherence of the line (< 0.5, 0.5-0.9, >= 0.9), with its binomial standard error
over records; then ``coverage_welch_multisine``, ``coverage_harmonic``, ``coverage_local_polynomial`` and, last,
``coverage_welch: X`` (the random-input case).
Goal: within 0.93-0.97 for a 95 % band.

Usage: python bench/frf_coverage.py [--seeds N] [--confidence 0.95]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import scipy.signal as ss

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "src"))

from ffad_opt import frequency_response as fr  # noqa: E402
from ffad_opt.maneuvers import multisine  # noqa: E402


def _res(r, f):
    return [1.0], [1.0, -2 * r * np.cos(2 * np.pi * f), r * r]


SYSTEM = {(0, 0): _res(0.95, 0.08), (0, 1): ([0.2], [1.0, -0.8]), (1, 0): _res(0.90, 0.20),
          (1, 1): ([0.5, 0.3, -0.2], [1.0])}


def truth(f_norm):
    H = np.empty((f_norm.size, 2, 2), complex)
    for (i, j), (b, a) in SYSTEM.items():
        H[:, i, j] = ss.freqz(b, a, worN=2 * np.pi * f_norm)[1]
    return H


def respond(u, rng, noise_ratio=0.5, warm=0):
    y = np.zeros((u.shape[0], 2))
    for (i, j), (b, a) in SYSTEM.items():
        y[:, i] += ss.lfilter(b, a, u[:, j])
    y = y[warm:]
    return y + noise_ratio * y.std(axis=0) * rng.standard_normal(y.shape)


def inside(est, Ht):
    ok = np.isfinite(est.H) & np.isfinite(est.radius)
    hit = np.abs(est.H - Ht) <= est.radius
    mc = np.broadcast_to(est.multiple_coherence[:, :, None], est.H.shape)
    return hit[ok], mc[ok]


def summary(name, hits, mcs, per_record):
    hits, mcs = np.concatenate(hits), np.concatenate(mcs)
    pr = np.array(per_record)
    se = pr.std(ddof=1) / np.sqrt(pr.size)
    print(f"{name:16s} coverage {hits.mean():.4f} (se {se:.4f} over {pr.size} records, {hits.size} points)", end="")
    for lo, hi in ((0.0, 0.5), (0.5, 0.9), (0.9, 1.01)):
        sel = (mcs >= lo) & (mcs < hi)
        print(f"; coherence {lo:g}-{min(hi, 1):g}: {hits[sel].mean():.4f} ({sel.sum()})" if sel.any() else "", end="")
    print()
    return float(hits.mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--confidence", type=float, default=0.95)
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    conf = a.confidence
    n, seg = 8192, 512
    res = {}
    # --- welch, random inputs
    hits, mcs, pr = [], [], []
    for s in range(a.seeds):
        rng = np.random.default_rng(s)
        w = rng.standard_normal((n + 500, 2))
        u = np.column_stack([ss.lfilter([1.0], [1.0, -0.5], w[:, 0]), w[:, 1]])
        u[:, 1] += 0.5 * u[:, 0]
        y = respond(u, rng, warm=500)
        est = fr.welch_frf(u[500:], y, 1.0, seg, confidence=conf)
        h, m = inside(est, truth(est.f_hz))
        hits.append(h), mcs.append(m), pr.append(h.mean())
    print(f"welch: {est.n_averages} segments of {seg}, {est.n_effective:.2f} equivalent independent averages, "
          f"{conf:.0%} band")
    res["welch"] = summary("welch-random", hits, mcs, pr)
    # --- welch, orthogonal multisine inputs (one period)
    t = np.arange(n + 500) * 0.02
    u_ms = multisine(t, 10.0, 2, (0.2, 24.0), start_s=0.0).T       # 50 Hz grid: 0.2..24 Hz
    hits, mcs, pr = [], [], []
    for s in range(a.seeds):
        rng = np.random.default_rng(10_000 + s)
        y = respond(u_ms, rng, warm=500)
        est = fr.welch_frf(u_ms[500:], y, 1.0, seg, confidence=conf)
        h, m = inside(est, truth(est.f_hz))
        hits.append(h), mcs.append(m), pr.append(h.mean())
    res["welch_ms"] = summary("welch-multisine", hits, mcs, pr)
    # the same with 4x longer segments: the shortfall at high coherence is the Hann window's
    # leakage bias at the G11 resonance (it falls with the segment length; the band is for the
    # random error)
    hits, mcs, pr = [], [], []
    for s in range(a.seeds):
        rng = np.random.default_rng(10_000 + s)
        y = respond(u_ms, rng, warm=500)
        est = fr.welch_frf(u_ms[500:], y, 1.0, 4 * seg, confidence=conf)
        h, m = inside(est, truth(est.f_hz))
        hits.append(h), mcs.append(m), pr.append(h.mean())
    summary("  segments 2048", hits, mcs, pr)
    # --- harmonic, 5 periods of 1024, the first skipped
    per = 1024
    tp = np.arange(per) * 0.02
    one = multisine(tp, 10.0, 2, (0.2, 24.0), start_s=0.0).T
    u_h = np.tile(one, (5, 1))
    hits, mcs, pr = [], [], []
    for s in range(a.seeds):
        rng = np.random.default_rng(20_000 + s)
        y = respond(u_h, rng)
        est = fr.harmonic_frf(u_h, y, 1.0, 0, per, skip_periods=1, confidence=conf)
        Ht = truth(est.f_hz)
        ok = np.isfinite(est.H)
        hit = (np.abs(est.H - Ht) <= est.radius)[ok]
        mc = np.broadcast_to(est.multiple_coherence[:, :, None], est.H.shape)[ok]
        hits.append(hit), mcs.append(mc), pr.append(hit.mean())
    print(f"harmonic: {est.n_averages} periods of {per} samples, {est.f_hz.size} excited lines")
    res["harmonic"] = summary("harmonic", hits, mcs, pr)
    # --- local polynomial: ONE period of 2048 from rest (the transient in the record)
    per = 2048
    u_l = multisine(np.arange(per) * 0.02, 10.0, 2, (0.2, 24.0), start_s=0.0).T
    hits, mcs, pr = [], [], []
    for s in range(a.seeds):
        rng = np.random.default_rng(30_000 + s)
        y = respond(u_l, rng)
        est = fr.lpm_frf(u_l, y, 1.0, 0, per, confidence=conf)
        Ht = truth(est.f_hz)
        ok = np.isfinite(est.H)
        hit = (np.abs(est.H - Ht) <= est.radius)[ok]
        mc = np.broadcast_to(est.multiple_coherence[:, :, None], est.H.shape)[ok]
        hits.append(hit), mcs.append(mc), pr.append(hit.mean())
    print(f"local polynomial: one period of {per} samples from rest, degree {est.settings['degree']}, "
          f"{2 * est.settings['half_width_lines'] + 1} lines, dof {est.settings['dof']}")
    res["lpm"] = summary("local-polynomial", hits, mcs, pr)
    # --- local polynomial over a whole record of random inputs (no period, every line and input)
    hits, mcs, pr = [], [], []
    for s in range(a.seeds):
        rng = np.random.default_rng(40_000 + s)
        w = rng.standard_normal((2048, 2))
        u = np.column_stack([ss.lfilter([1.0], [1.0, -0.5], w[:, 0]), w[:, 1]])
        u[:, 1] += 0.5 * u[:, 0]
        y = respond(u, rng)
        est = fr.lpm_frf_record(u, y, 1.0, confidence=conf)
        h, m = inside(est, truth(est.f_hz))
        hits.append(h), mcs.append(m), pr.append(h.mean())
    print(f"local polynomial, whole record of 2048 random-input samples from rest, {2 * est.settings['half_width_lines'] + 1} "
          f"lines, dof {est.settings['dof']}")
    res["lpm_rec"] = summary("lpm-record", hits, mcs, pr)
    print(f"wall: {time.perf_counter() - t0:.1f} s")
    print(f"coverage_welch_multisine: {res['welch_ms']:.4f}")
    print(f"coverage_harmonic: {res['harmonic']:.4f}")
    print(f"coverage_local_polynomial: {res['lpm']:.4f}")
    print(f"coverage_local_polynomial_record: {res['lpm_rec']:.4f}")
    print(f"coverage_welch: {res['welch']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
