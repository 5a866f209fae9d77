"""Model-free modal estimates of one flight log: frequency and damping of the flutter-relevant
modes straight from the record, with their own uncertainty.

Method: subspace identification (PO-MOESP)
    The record's surface inputs ``u`` (the moving ``delta*`` channels) and its dynamic
    responses ``y`` (``alpha``, ``q``, ``az`` and the structural accelerometers present; not
    airspeed, altitude or pitch attitude, which carry the slow phugoid and drift) are detrended
    (a line per contiguous segment) and scaled to unit standard deviation.  A discrete
    state-space model of order :data:`ORDER` is fitted by the past-outputs MOESP subspace
    method (Verhaegen, Int. J. Control 59(3), 1994; Katayama, *Subspace Methods for System
    Identification*, 2005, Sec. 9.3): the block-Hankel matrices of future inputs, past inputs
    and outputs (the instruments) and future outputs (:data:`BLOCK_ROWS` block rows each) are
    LQ-factored, the extended observability matrix is the leading left singular subspace of the
    future-output block projected on the instruments, ``A`` follows from its shift invariance,
    and the continuous roots are ``lambda = ln(z) / dt``.  The models of the orders
    :data:`ORDERS` come from one SVD; a mode's root is the median (real and imaginary parts)
    of its matched roots over the orders (a stabilization-diagram rule: a physical root
    persists when the order changes, a noise root near it does not).  Why a subspace method: it takes the
    several simultaneous inputs of the test points (orthogonal multisines on delta2..4) and the
    several responses at once, is consistent with sensor noise *and* process noise (turbulence:
    the past outputs as instruments), needs no start values and no model, and is the usual
    tool for flight-flutter data (stochastic / combined subspace identification).  An
    eigensystem realization from impulse responses needs them estimated first (one FRF per
    input pair, noisy outside the excited band); a frequency-response fit needs start values.
Which root is which mode
    The labels only come from a model: for every branch wanted (:data:`BRANCHES`) the estimated
    root nearest (relative distance in the complex plane) to the given reference root (the
    start vehicle's branch root at the log's condition) is taken, when within
    :data:`MATCH_TOLERANCE` of it; every estimated root is used once.  The values are the
    record's.  A branch without a match (e.g. a mode outside the excited band: above a
    0.2-8 Hz multisine) is reported as not found, not guessed; so is a mode above
    :data:`NYQUIST_FRACTION` of the Nyquist frequency (eta3 of the FFAD at 50 Hz).
Uncertainty: delete-one-block jackknife
    The record is cut into :data:`BLOCKS` contiguous blocks; the estimate is repeated with each
    block left out (the rest as one or two contiguous segments, whose Hankel columns are
    stacked), every replicate's roots are matched to the full-record ones (within
    :data:`REPLICATE_TOLERANCE`), and the jackknife
    standard error ``sqrt((M - 1) / M sum (theta_i - theta_bar)^2)`` of frequency and damping
    ratio gives the interval ``theta +- t_{M-1}(1 - (1 - p)/2) se`` (Student t, M - 1 degrees
    of freedom).  Its coverage is checked by the seeded Monte Carlo study
    ``bench/modal_estimation.py`` (docs/flutter-prediction.md).

Units: rad/s, s; damping ratio ``zeta = -Re(lambda) / |lambda|`` (positive stable).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
from scipy import stats

__all__ = ["NYQUIST_FRACTION", "REPLICATE_TOLERANCE", "ORDERS", "BLOCK_ROWS", "BLOCKS", "MATCH_TOLERANCE", "BRANCHES", "RESPONSES", "METHOD",
           "ModeEstimate", "ModalEstimate", "subspace_roots", "modal_estimate", "log_signals"]

#: state dimensions of the subspace models (short period, 1st bending, phugoid and spare roots);
#: a mode's estimate is the median of its roots over these orders
ORDERS = (8, 10, 12, 14)
#: block rows of the Hankel matrices (past and future), samples
BLOCK_ROWS = 12
#: blocks of the delete-one jackknife
BLOCKS = 8
#: largest |lambda - lambda_ref| / |lambda_ref| of a matched root
MATCH_TOLERANCE = 0.2
#: roots above this fraction of the Nyquist frequency are not used (aliasing, no resolution)
NYQUIST_FRACTION = 0.8
#: largest |lambda_i - lambda| / |lambda| of a jackknife replicate's root matched to the record's
#: (wider than MATCH_TOLERANCE: a heavily damped root scatters more between replicates)
REPLICATE_TOLERANCE = 0.4
#: the flutter-relevant branches: the flutter branches and their coupling partners (classical margin)
BRANCHES = ("eta1", "short-period", "eta2", "eta3")
#: response channels used (those present in the log)
RESPONSES = ("alpha", "q", "az", "accel_cb_fwd", "accel_cb_aft", "accel_wing_fwd", "accel_wing_aft")
METHOD = (f"PO-MOESP subspace identification (orders {', '.join(map(str, ORDERS))}, median root; {BLOCK_ROWS} block rows) of the surface inputs to "
          f"alpha, q, az and the structural accelerometers; delete-one-block jackknife ({BLOCKS} blocks), "
          "Student t intervals")


@dataclass(frozen=True)
class ModeEstimate:
    """One mode from the record: frequency ``|Im lambda|`` (rad/s) and damping ratio with
    jackknife standard errors and intervals; None when not found."""

    branch: str
    frequency_radps: float | None
    damping_ratio: float | None
    frequency_radps_stderr: float | None = None
    damping_ratio_stderr: float | None = None
    frequency_radps_interval: tuple | None = None
    damping_ratio_interval: tuple | None = None
    eigenvalue: complex | None = None
    replicates: int = 0
    note: str = ""

    @property
    def found(self) -> bool:
        return self.eigenvalue is not None

    def as_dict(self) -> dict:
        ev = None if self.eigenvalue is None else [float(self.eigenvalue.real), float(self.eigenvalue.imag)]
        return {"branch": self.branch, "found": self.found, "frequency_radps": self.frequency_radps,
                "frequency_radps_stderr": self.frequency_radps_stderr,
                "frequency_radps_interval": list(self.frequency_radps_interval) if self.frequency_radps_interval
                else None, "damping_ratio": self.damping_ratio, "damping_ratio_stderr": self.damping_ratio_stderr,
                "damping_ratio_interval": list(self.damping_ratio_interval) if self.damping_ratio_interval else None,
                "eigenvalue_re_im": ev, "jackknife_replicates": self.replicates, "note": self.note}


@dataclass(frozen=True)
class ModalEstimate:
    """The model-free estimates of one log (:func:`modal_estimate`)."""

    modes: Mapping[str, ModeEstimate]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    samples: int
    confidence: float
    method: str = METHOD
    notes: tuple[str, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict:
        return {"method": self.method, "confidence": self.confidence, "inputs": list(self.inputs),
                "outputs": list(self.outputs), "samples": self.samples,
                "modes": {g: m.as_dict() for g, m in self.modes.items()}, "notes": list(self.notes)}

    def eigenvalue(self, branch: str) -> complex | None:
        m = self.modes.get(branch)
        return None if m is None else m.eigenvalue


# ------------------------------------------------------------------------------------------
def _hankel(x: np.ndarray, start: int, rows: int, cols: int) -> np.ndarray:
    """Block Hankel matrix: block row i holds x[start + i + j] over columns j (``rows * d x cols``)."""
    d = x.shape[1]
    H = np.empty((rows * d, cols))
    for i in range(rows):
        H[i * d:(i + 1) * d] = x[start + i:start + i + cols].T
    return H


def subspace_roots(segments: Sequence[tuple[np.ndarray, np.ndarray]], dt: float, orders: Sequence[int] = ORDERS,
                   block_rows: int = BLOCK_ROWS) -> list[np.ndarray]:
    """Continuous-time roots (rad/s) of the PO-MOESP models of the ``orders`` (one SVD) from the
    ``(U, Y)`` segments (each ``N_k x m`` and ``N_k x l``, already detrended and scaled; their
    Hankel columns are stacked)."""
    s = int(block_rows)
    blocks = []
    for U, Y in segments:
        cols = len(U) - 2 * s + 1
        if cols < 1:
            continue
        blocks.append(np.vstack([_hankel(U, s, s, cols), _hankel(U, 0, s, cols), _hankel(Y, 0, s, cols),
                                 _hankel(Y, s, s, cols)]))
    if not blocks:
        raise ValueError(f"record too short for {s} block rows")
    Z = np.hstack(blocks)
    m, l = segments[0][0].shape[1], segments[0][1].shape[1]
    if Z.shape[1] < Z.shape[0]:
        raise ValueError(f"record too short: {Z.shape[1]} Hankel columns for {Z.shape[0]} rows")
    R = np.linalg.qr(Z.T, mode="r")
    L = R.T
    a, b = s * m, s * m + s * (m + l)
    L32 = L[b:, a:b]
    Uo, sv, _ = np.linalg.svd(L32, full_matrices=False)

    def roots(n):
        n = min(n, len(sv))
        G = Uo[:, :n] * np.sqrt(sv[:n])
        A = np.linalg.lstsq(G[:-l], G[l:], rcond=None)[0]
        z = np.linalg.eigvals(A)
        z = z[np.abs(z) > 1e-12]
        return np.log(z.astype(complex)) / dt

    return [roots(n) for n in orders]


def _prepare(U: np.ndarray, Y: np.ndarray):
    """Detrend (a line) and scale to unit sd, per channel."""
    t = np.arange(len(U), dtype=float)

    def clean(X):
        X = np.asarray(X, float)
        P = np.polyfit(t, X, 1)
        D = X - (np.outer(t, P[0]) + P[1])
        return D

    return clean(U), clean(Y)


def _match(roots: np.ndarray, refs: Mapping[str, complex], tol: float, w_max: float = math.inf) -> dict:
    """Branch -> the estimated root (upper half plane, below ``w_max`` rad/s) nearest its
    reference (relative distance within ``tol``), every root used once, branches in order of
    their best distance."""
    up = [r for r in roots if 1e-6 < r.imag < w_max]
    pairs = sorted(((abs(r - complex(ref)) / abs(complex(ref)), g, i) for g, ref in refs.items() if ref is not None
                    for i, r in enumerate(up)), key=lambda x: x[0])
    out, used = {}, set()
    for d, g, i in pairs:
        if g in out or i in used or d > tol:
            continue
        out[g] = up[i]
        used.add(i)
    return out


def _none(references, why, confidence, inames=(), onames=(), n=0) -> ModalEstimate:
    """Every mode not found, for the reason ``why`` (a record the method cannot use)."""
    return ModalEstimate({g: ModeEstimate(g, None, None, note=why) for g in references}, tuple(inames),
                         tuple(onames), int(n), float(confidence), notes=(why,))


def log_signals(log, inputs: Sequence[str] | None = None, outputs: Sequence[str] | None = None):
    """``(U, Y, input names, output names, dt)`` of a FlightLog: the moving surface channels and
    the response channels of :data:`RESPONSES` present (internal units)."""
    ch = log.channels
    if inputs is None:
        inputs = [c for c in ch if c.startswith("delta") and np.ptp(ch[c]) > 0]
    if outputs is None:
        outputs = [c for c in RESPONSES if c in ch]
    if not inputs:
        raise ValueError("no surface input moves in the log")
    if not outputs:
        raise ValueError("no response channel (alpha, q, az, accel_*) in the log")
    t = np.asarray(log.time_s, float)
    U = np.column_stack([ch[c] for c in inputs])
    Y = np.column_stack([ch[c] for c in outputs])
    return U, Y, tuple(inputs), tuple(outputs), float(np.median(np.diff(t)))


def modal_estimate(log, references: Mapping[str, complex], *, confidence: float = 0.95,
                   orders: Sequence[int] = ORDERS,
                   block_rows: int = BLOCK_ROWS, blocks: int = BLOCKS, tol: float = MATCH_TOLERANCE,
                   start_s: float | None = None) -> ModalEstimate:
    """The model-free estimates of the branches in ``references`` (branch -> reference root,
    rad/s, used only to name the roots) from the FlightLog ``log`` (module doc).  ``start_s``:
    ignore the samples before it (default: from the first input motion, less one block-row
    span)."""
    try:
        U, Y, inames, onames, dt = log_signals(log)
    except ValueError as exc:
        return _none(references, str(exc), confidence)
    if start_s is None:
        moving = np.flatnonzero(np.any(np.abs(U - U[0]) > 0, axis=1))
        k0 = max(int(moving[0]) - block_rows, 0) if moving.size else 0
    else:
        k0 = int(np.searchsorted(np.asarray(log.time_s), start_s))
    U, Y = U[k0:], Y[k0:]
    N = len(U)
    su, sy = U.std(axis=0), Y.std(axis=0)
    su[su == 0], sy[sy == 0] = 1.0, 1.0
    notes = []

    def run(index_sets, refs, tol=tol):
        segs = []
        for idx in index_sets:
            if len(idx) > 2 * block_rows + 1:
                u, y = _prepare(U[idx] / su, Y[idx] / sy)
                segs.append((u, y))
        per_order = [_match(r, refs, tol, w_max) for r in subspace_roots(segs, dt, orders, block_rows)]
        out = {}
        for g in refs:
            got = [m[g] for m in per_order if g in m]
            if 2 * len(got) > len(per_order) - 1:     # found at half the orders or more
                out[g] = complex(np.median([x.real for x in got]), np.median([x.imag for x in got]))
        return out

    w_max = NYQUIST_FRACTION * math.pi / dt
    refs = {g: complex(r) for g, r in references.items() if r is not None and abs(complex(r).imag) < w_max}
    try:
        matched = run([np.arange(N)], refs)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return _none(references, f"no subspace model: {exc}", confidence, inames, onames, N)
    edges = np.linspace(0, N, blocks + 1).astype(int)
    reps = {g: [] for g in matched}
    for b in range(blocks):
        parts = [np.arange(0, edges[b]), np.arange(edges[b + 1], N)]
        try:
            mm = run([p for p in parts if len(p)], {g: matched[g] for g in matched}, REPLICATE_TOLERANCE)
        except (ValueError, np.linalg.LinAlgError):
            continue
        for g in matched:
            reps[g].append(mm.get(g))
    tq = float(stats.t.ppf(0.5 + 0.5 * confidence, blocks - 1))
    modes = {}
    for g in references:
        if g not in refs:
            modes[g] = ModeEstimate(g, None, None, note=f"above {NYQUIST_FRACTION:g} x the Nyquist frequency "
                                    f"({w_max:.1f} rad/s): not estimable at the log's sample rate")
            continue
        if g not in matched:
            modes[g] = ModeEstimate(g, None, None, note="no root of the record near this mode (not excited in "
                                    "the record's band, or too heavily damped)")
            continue
        lam = matched[g]
        w, z = float(abs(lam.imag)), float(-lam.real / abs(lam))
        rr = reps[g]
        if len(rr) < blocks or any(x is None for x in rr):
            miss = sum(x is None for x in rr) + blocks - len(rr)
            modes[g] = ModeEstimate(g, w, z, eigenvalue=lam, replicates=len(rr) - miss,
                                    note=f"the mode is lost in {miss} of {blocks} jackknife replicates: no "
                                         "uncertainty (an unreliable estimate)")
            continue
        W = np.array([abs(x.imag) for x in rr])
        Zr = np.array([-x.real / abs(x) for x in rr])
        f = math.sqrt((blocks - 1) / blocks)
        sw = float(f * math.sqrt(np.sum((W - W.mean()) ** 2)))
        sz = float(f * math.sqrt(np.sum((Zr - Zr.mean()) ** 2)))
        modes[g] = ModeEstimate(g, w, z, sw, sz, (w - tq * sw, w + tq * sw), (z - tq * sz, z + tq * sz), lam, blocks)
    return ModalEstimate(modes, inames, onames, N, float(confidence), notes=tuple(notes))
