"""Modal analysis of a linear model: eigenvalues, frequency, damping, eigenvectors, names.

Each complex pair (or real root) is reported with natural frequency (rad/s and Hz), damping
ratio, time constant for real roots, the normalised eigenvector (largest component 1) and a
name: ``phugoid`` / ``short period`` for the rigid-body pairs, ``AE mode i`` for a pair whose
eigenvector is dominated by the elastic states of mode i (Sec. 8 of the paper).
"""
from __future__ import annotations

import numpy as np

from ffad_opt.linearize import LinearModel


def modes(lm: LinearModel) -> list[dict]:
    w, V = np.linalg.eig(lm.A)
    out = []
    for k in np.argsort(np.abs(w)):
        lam = w[k]
        if lam.imag < -1e-9:
            continue
        v = V[:, k]
        v = v / v[np.argmax(np.abs(v))]
        wn = abs(lam)
        entry = {
            "eigenvalue": [float(lam.real), float(lam.imag)],
            "frequency_radps": float(wn),
            "frequency_hz": float(wn / (2 * np.pi)),
            "damping": float(-lam.real / wn) if wn > 0 else 0.0,
            "oscillatory": bool(abs(lam.imag) > 1e-9),
            "eigenvector": {s: [float(c.real), float(c.imag)] for s, c in zip(lm.states, v)},
        }
        if not entry["oscillatory"]:
            entry["time_constant_s"] = float(-1 / lam.real) if lam.real != 0 else float("inf")
        out.append(entry)
    _name(out, lm)
    return out


def _energy(entry, states, names):
    return sum(abs(complex(*entry["eigenvector"][s])) ** 2 for s in names if s in states)


def _name(out, lm: LinearModel):
    states = lm.states
    # the model's elastic modes (1 when all are truncated: no elastic energy, never chosen)
    nums = tuple(int(s[3:]) for s in states if s.startswith("eta") and s[3:].isdigit()) or (1,)
    rigid = [m for m in out if m["oscillatory"]]
    for m in out:
        m["name"] = "real root"
    for m in rigid:
        e_rigid = _energy(m, states, ("u", "alpha", "theta", "q"))
        # scale rates by frequency so that eta and etadot count alike
        elastic = {i: sum(abs(complex(*m["eigenvector"][s])) ** 2 / (m["frequency_radps"] ** 2 if s.startswith("etadot") else 1.0)
                          for s in (f"eta{i}", f"etadot{i}") if s in states) for i in nums}
        best = max(elastic, key=elastic.get)
        if elastic[best] * m["frequency_radps"] ** 2 > e_rigid and any(f"eta{i}" in states for i in nums):
            m["name"] = f"AE mode {best}"
        elif abs(complex(*m["eigenvector"].get("u", [0, 0]))) >= 0.99 and m["frequency_radps"] < 3:
            m["name"] = "phugoid"
        else:
            m["name"] = "short period" if not any(s.startswith("eta") for s in states) else "elastic short period"
