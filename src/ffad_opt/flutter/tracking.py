"""Eigenvalue branches along speed sweeps: MAC between eigenvectors, genesis names at low
dynamic pressure, and :func:`sweep` (eigen-decomposition along a speed grid with tracking by
MAC, ambiguous intervals subdivided)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ffad_opt import atmosphere

from .model import FlutterModel

__all__ = ["GENESIS_EAS_FPS", "mac", "mac_pair", "genesis_labels", "Sweep", "sweep"]

GENESIS_EAS_FPS = 25.0
"""Equivalent airspeed of the genesis point (low dynamic pressure, ~0.74 psf)."""


def mac(fm: FlutterModel, X, Y):
    """MAC matrix between the columns of X and Y (state-scaled)."""
    Xs = X * fm.state_scale[:, None]
    Ys = Y * fm.state_scale[:, None]
    num = np.abs(Xs.conj().T @ Ys) ** 2
    den = np.outer(np.sum(np.abs(Xs) ** 2, axis=0), np.sum(np.abs(Ys) ** 2, axis=0))
    return num / den


def mac_pair(fm: FlutterModel, ya, yb) -> float:
    """MAC of the eigenvectors held in two augmented unknown vectors."""
    n, i0 = fm.n, fm.nz + 2
    sc = fm.state_scale
    a = (ya[i0:i0 + n] + 1j * ya[i0 + n:]) * sc
    b = (yb[i0:i0 + n] + 1j * yb[i0 + n:]) * sc
    return abs(np.vdot(a, b)) ** 2 / (np.vdot(a, a).real * np.vdot(b, b).real)


def genesis_labels(fm: FlutterModel, A, w, X):
    """Genesis name of each eigenvalue of A (eigenvalues w, vectors X) at low dynamic pressure."""
    n = fm.n
    refs, labels = [], []
    for i in fm.elastic_modes:
        ke, kd = fm.states.index(f"eta{i}"), fm.states.index(f"etadot{i}")
        om, ze = fm.omegas[i], fm.zetas[i]
        lam = -ze * om + 1j * om * math.sqrt(1 - ze * ze)
        for l in (lam, lam.conjugate()):
            v = np.zeros(n, complex)
            v[ke], v[kd] = 1.0, l
            refs.append(v)
            labels.append(f"eta{i}")
    rig = [fm.states.index(s) for s in ("u", "alpha", "theta", "q")]
    wr, Xr = np.linalg.eig(A[np.ix_(rig, rig)])
    order = np.argsort(np.abs(wr))
    for rank, k in enumerate(order):
        v = np.zeros(n, complex)
        v[rig] = Xr[:, k]
        refs.append(v)
        labels.append("phugoid" if rank < 2 else "short-period")
    M = mac(fm, np.column_stack(refs), X)
    r, cidx = linear_sum_assignment(-M)
    out = [""] * n
    for a, b in zip(r, cidx):
        out[b] = labels[a]
    return out


@dataclass
class Sweep:
    """Tracked eigenvalues along a speed sweep at one altitude (tracks are columns)."""

    altitude_ft: float
    speeds: np.ndarray          # (N,)
    eigenvalues: np.ndarray     # (N, n)
    vectors: np.ndarray         # (N, n, n): vectors[k][:, j] is track j at speed k
    z: np.ndarray               # (N, nz): trim unknowns
    labels: list                # genesis name per track
    genesis_speed: float
    det: np.ndarray | None = None  # det K of the residualized modes at each speed


def _assign(fm: FlutterModel, wa, Xa, wb, Xb):
    """Assignment of the eigenpairs b to the tracks a (Hungarian, cost = 1 - MAC plus a small
    eigenvalue-distance term as tie-break): (perm with b[perm] in track order, cost matrix)."""
    M = mac(fm, Xa, Xb)
    scale = 0.5 * (np.abs(wa)[:, None] + np.abs(wb)[None, :]) + 1.0
    cost = (1.0 - M) + 0.5 * np.abs(wa[:, None] - wb[None, :]) / scale
    r, cidx = linear_sum_assignment(cost)
    perm = np.empty(len(wa), int)
    perm[r] = cidx
    return perm, cost


def _ambiguous(cost, perm, labels, margin=0.15) -> bool:
    """True if swapping two tracks of different genesis would cost almost nothing (< margin)."""
    C = cost[:, perm]                      # C[i, k]: track i takes the eigenpair assigned to k
    d = np.diag(C)
    swap = C + C.T - d[:, None] - d[None, :]
    lab = np.asarray(labels)
    diff = lab[:, None] != lab[None, :]
    return bool(np.any(diff & (swap < margin)))


def sweep(fm: FlutterModel, h: float, speeds, genesis: bool = True, min_step: float = 0.25,
          max_points: int = 400) -> Sweep:
    """Eigen-decompose A along ``speeds`` (ft/s) and track branches by MAC from the genesis speed.

    Intervals whose assignment is ambiguous between branches of different genesis are
    subdivided (down to ``min_step`` ft/s).
    """
    speeds = np.unique(np.asarray(speeds, dtype=float))
    sigma = float(atmosphere.density_ratio(h))
    vg = min(GENESIS_EAS_FPS / math.sqrt(sigma), speeds[0]) if genesis else speeds[0]
    grid = list(speeds) if vg >= speeds[0] else [vg] + list(speeds)
    # geometric filler between the genesis speed and the range (eigenvectors change fast there)
    if grid[0] < speeds[0]:
        r = speeds[0] / grid[0]
        k = int(math.ceil(math.log(r) / math.log(1.35)))
        grid = [grid[0] * r ** (i / k) for i in range(k)] + list(speeds)
    V = np.array(grid)
    A, Z = fm.trimmed_a(V, h)
    D = fm.last_det
    W, X = fm.eig(A)
    data = {float(v): (A[k], W[k], X[k], Z[k], D[k]) for k, v in enumerate(V)}

    def get(v):
        if v not in data:
            Ak, Zk = fm.trimmed_a(np.array([v]), h)
            wk, Xk = fm.eig(Ak[0])
            data[v] = (Ak[0], wk, Xk, Zk[0], fm.last_det[0])
        return data[v]

    A0, w0, X0, _, _ = get(float(V[0]))
    labels = genesis_labels(fm, A0, w0, X0)
    order = list(map(float, V))
    tracked_w, tracked_X, used = [w0], [X0], [order[0]]
    i = 1
    pending = order[1:]
    while pending:
        vb = pending[0]
        va = used[-1]
        _, wb, Xb, _, _ = get(vb)
        perm, cost = _assign(fm, tracked_w[-1], tracked_X[-1], wb, Xb)
        if vb - va > min_step and len(data) < max_points and _ambiguous(cost, perm, labels):
            pending.insert(0, 0.5 * (va + vb))
            continue
        pending.pop(0)
        tracked_w.append(wb[perm])
        tracked_X.append(Xb[:, perm])
        used.append(vb)
        i += 1
    Vt = np.array(used)
    return Sweep(altitude_ft=h, speeds=Vt, eigenvalues=np.array(tracked_w), vectors=np.array(tracked_X),
                 z=np.array([data[v][3] for v in used]), labels=labels, genesis_speed=float(V[0]),
                 det=np.array([data[v][4] for v in used]))
