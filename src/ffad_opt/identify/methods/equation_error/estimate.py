"""Equation-error (linear regression) start values and the robust output-error pipeline.

For a longitudinal point-mass model of the HFB-320 type the aerodynamic coefficients can be
reconstructed from the measured accelerations, independently of any parameter guess:

* ``qbar = rho V^2 / 2`` (measured V, the model's constant density)
* ``CX = (ax - F cos(sigma_T)/m) / (S/m qbar)``, ``CZ = (az + F sin(sigma_T)/m) / (S/m qbar)``
* ``CD = -CX cos(alpha) - CZ sin(alpha)``, ``CL = CX sin(alpha) - CZ cos(alpha)``
* ``Cm = (qdot - FEIYLT F) / (S cbar/Iy qbar)``

and ordinary least squares on the model's regressors ``[1, V/V0, alpha]`` (CD, CL) and
``[1, V/V0, alpha, q cbarH/V0, delta_e]`` (Cm) gives start values.  These are biased by
measurement noise in the regressors, but close enough for output error to converge from.

:func:`robust_estimate` runs output error from whichever of the user's start and the
equation-error start has the lower ``det R``, and falls back to the other one when the first
run fails.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ffad_opt.errors import IdentificationError, InputError

from ...core.engine import estimate, evaluate_cost
from ...core.oeproblem import setup
from ...core.results import EstimationResult
from ...core.model import OutputErrorModel

__all__ = [
    "Regression",
    "regress",
    "reconstruct_coefficients",
    "equation_error_start",
    "robust_estimate",
    "REGRESSORS",
]

#: coefficient -> (parameter name, regressor name) pairs of the HFB-320-type model
REGRESSORS: dict[str, tuple[tuple[str, str], ...]] = {
    "CD": (("CD0", "1"), ("CDV", "V/V0"), ("CDalpha", "alpha")),
    "CL": (("CL0", "1"), ("CLV", "V/V0"), ("CLalpha", "alpha")),
    "Cm": (("Cm0", "1"), ("CmV", "V/V0"), ("Cmalpha", "alpha"), ("Cmq", "q*cbarH/V0"),
           ("Cmde", "delta_e")),
}
_CONSTANTS = ("S_by_m", "Sc_by_Iy", "FEIYLT", "V0", "m", "sigma_T", "rho", "cbarH")
_OUTPUTS = ("V", "alpha", "q", "qdot", "ax", "az")
_INPUTS = ("delta_e", "F")


@dataclass(frozen=True)
class Regression:
    """Ordinary least-squares fit ``y = X beta + e``."""

    names: tuple[str, ...]
    estimates: np.ndarray
    stderr: np.ndarray
    rms: float
    r_squared: float

    def as_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.estimates)}


def regress(y, regressors: Mapping[str, np.ndarray]) -> Regression:
    """Least squares of ``y`` on the named regressor columns (a constant must be given explicitly)."""
    y = np.asarray(y, float).ravel()
    names = tuple(regressors)
    X = np.column_stack([np.broadcast_to(np.asarray(regressors[k], float), y.shape) for k in names])
    ok = np.all(np.isfinite(X), axis=1) & np.isfinite(y)
    X, y = X[ok], y[ok]
    if len(y) <= len(names):
        raise IdentificationError(f"regression needs more than {len(names)} finite samples, got {len(y)}")
    # scale the columns for conditioning (1 and V/V0 are nearly collinear)
    s = np.linalg.norm(X, axis=0)
    s[s == 0] = 1.0
    beta_s, *_ = np.linalg.lstsq(X / s, y, rcond=None)
    beta = beta_s / s
    e = y - X @ beta
    dof = len(y) - len(names)
    s2 = float(e @ e) / dof
    cov = s2 * np.linalg.pinv((X / s).T @ (X / s)) / np.outer(s, s)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(e @ e) / ss_tot if ss_tot > 0 else 1.0
    return Regression(names, beta, np.sqrt(np.clip(np.diag(cov), 0, None)), math.sqrt(s2), r2)


def _require(model: OutputErrorModel, outputs: Sequence[str]):
    missing = [c for c in _CONSTANTS if c not in model.constants]
    missing += [f"output {o}" for o in _OUTPUTS if o not in outputs]
    missing += [f"input {i}" for i in _INPUTS if i not in model.inputs]
    if missing:
        raise IdentificationError(
            f"equation-error start needs an HFB-320-type model; model {model.name!r} lacks: "
            + ", ".join(missing))


def reconstruct_coefficients(model: OutputErrorModel, u, y_meas,
                             outputs: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """Measured CD, CL, Cm time histories plus the regressor columns (by regressor name)."""
    outputs = tuple(model.outputs if outputs is None else outputs)
    _require(model, outputs)
    c = model.constants
    U = np.atleast_2d(np.asarray(u, float))
    Z = np.atleast_2d(np.asarray(y_meas, float))
    if Z.shape[1] != len(outputs) or U.shape[1] != model.nu or len(U) != len(Z):
        raise InputError(f"u must be (N, {model.nu}) and y_meas (N, {len(outputs)}); "
                         f"got {U.shape} and {Z.shape}")
    z = {o: Z[:, i] for i, o in enumerate(outputs)}
    de = U[:, model.inputs.index("delta_e")]
    F = U[:, model.inputs.index("F")]
    V, alpha, q = z["V"], z["alpha"], z["q"]
    qbar = 0.5 * c["rho"] * V**2
    CX = (z["ax"] - F * np.cos(c["sigma_T"]) / c["m"]) / (c["S_by_m"] * qbar)
    CZ = (z["az"] + F * np.sin(c["sigma_T"]) / c["m"]) / (c["S_by_m"] * qbar)
    CD = -CX * np.cos(alpha) - CZ * np.sin(alpha)
    CL = CX * np.sin(alpha) - CZ * np.cos(alpha)
    Cm = (z["qdot"] - c["FEIYLT"] * F) / (c["Sc_by_Iy"] * qbar)
    return {"CD": CD, "CL": CL, "Cm": Cm, "1": np.ones_like(V), "V/V0": V / c["V0"],
            "alpha": alpha, "q*cbarH/V0": q * c["cbarH"] / c["V0"], "delta_e": de}


def equation_error_start(model: OutputErrorModel, u, y_meas,
                         outputs: Sequence[str] | None = None) -> dict[str, float]:
    """Start values for the HFB-320-type parameters from the three linear regressions."""
    cols = reconstruct_coefficients(model, u, y_meas, outputs)
    start: dict[str, float] = {}
    for coef, pairs in REGRESSORS.items():
        pairs = tuple((p, r) for p, r in pairs if p in model.params)
        if not pairs:
            continue
        reg = regress(cols[coef], {p: cols[r] for p, r in pairs})
        start.update(reg.as_dict())
    return start


def robust_estimate(model: OutputErrorModel, t, u, y_meas, free: Sequence[str],
                    start: Mapping[str, float] | None = None, **kwargs) -> EstimationResult:
    """Output error from the better (lower ``det R``) of ``start`` and the equation-error start.

    Accepts the keyword arguments of :func:`~ffad_opt.identify.core.engine.estimate`.  When the run
    from the better start raises or does not converge, the other start is tried and the lower
    final cost is returned.  A warning in the result names the start that was used.
    """
    setup_keys = ("x0", "fixed", "estimate_x0", "output_bias", "outputs", "weights", "bounds",
                  "simulator", "jit")
    prob = kwargs.pop("problem", None) or setup(
        model, t, u, y_meas, free, **{k: kwargs.pop(k) for k in setup_keys if k in kwargs})
    ee = equation_error_start(model, prob.U, prob.Z, prob.outputs)
    ee_start = dict(start or {})
    ee_start.update({k: v for k, v in ee.items() if k in prob.names})
    candidates = [("equation-error", ee_start)]
    if start is not None:
        candidates.append(("user", dict(start)))
    costs = []
    for _, st in candidates:
        try:
            costs.append(evaluate_cost(model, t, u, y_meas, st, problem=prob))
        except IdentificationError:
            costs.append(math.inf)
    order = np.argsort(costs, kind="stable")
    best: EstimationResult | None = None
    used = ""
    errors = []
    for i in order:
        label, st = candidates[i]
        if not np.isfinite(costs[i]):
            errors.append(f"{label} start: simulation not finite")
            continue
        try:
            res = estimate(model, t, u, y_meas, free, start=st, problem=prob, **kwargs)
        except IdentificationError as exc:
            errors.append(f"{label} start: {exc}")
            continue
        if best is None or res.cost < best.cost:
            best, used = res, label
        if res.converged:
            break
    if best is None:
        raise IdentificationError("output error failed from every start: " + "; ".join(errors))
    note = f"started from the {used} start values"
    return dataclasses.replace(best, warnings=best.warnings + (note,))
