"""Fit quality of a simulated output per channel: the coefficient of determination
``R^2 = 1 - SSE/SST`` (``SST`` about the measured mean) and Theil's inequality coefficient
``U = rms(z - y) / (rms(z) + rms(y))`` (0: perfect, 1: no skill; Jategaonkar, *Flight Vehicle
System Identification*, sec. 11.3).  ``y`` is the *simulated* output (the deterministic model
from the initial state), never a one-step prediction."""
from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["r_squared", "theil_u", "fit_quality", "report_lines"]


def r_squared(z, y) -> float:
    z, y = np.asarray(z, float), np.asarray(y, float)
    sst = float(np.sum((z - z.mean()) ** 2))
    return float(1.0 - np.sum((z - y) ** 2) / sst) if sst > 0 else float("nan")


def theil_u(z, y) -> float:
    z, y = np.asarray(z, float), np.asarray(y, float)
    den = float(np.sqrt(np.mean(z ** 2)) + np.sqrt(np.mean(y ** 2)))
    return float(np.sqrt(np.mean((z - y) ** 2)) / den) if den > 0 else float("nan")


def fit_quality(Z, Y, outputs: Sequence[str]) -> dict:
    """``{"outputs": {name: {"r2", "theil"}}, "r2_mean"}`` over the columns of ``Z``/``Y``."""
    Z, Y = np.asarray(Z, float), np.asarray(Y, float)
    per = {o: {"r2": r_squared(Z[:, j], Y[:, j]), "theil": theil_u(Z[:, j], Y[:, j])}
           for j, o in enumerate(outputs)}
    return {"outputs": per, "r2_mean": float(np.mean([v["r2"] for v in per.values()])),
            "output": "simulated"}


def report_lines(fit: dict) -> list[str]:
    lines = ["fit of the simulated output (R^2 = 1 - SSE/SST, Theil U):"]
    for o, v in fit["outputs"].items():
        lines.append(f"  {o:<16} R^2 {v['r2']:8.4f}   Theil U {v['theil']:7.4f}")
    lines.append(f"  {'mean':<16} R^2 {fit['r2_mean']:8.4f}")
    st = fit.get("start")
    if st:
        lines.append("  at the start values: " + ", ".join(f"{o} {v['r2']:.3f}" for o, v in st["outputs"].items())
                     + f"; mean {st['r2_mean']:.3f}")
    return lines
