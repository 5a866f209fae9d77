"""Result types of output-error estimation: :class:`ParameterEstimate`,
:class:`IterationRecord`, :class:`EstimationResult` (with its lmfit-like fit report) and
:class:`MultiStartResult`."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ffad_opt.errors import IdentificationError

__all__ = ["ParameterEstimate", "IterationRecord", "EstimationResult", "MultiStartResult"]


@dataclass(frozen=True)
class ParameterEstimate:
    """One estimated quantity (lmfit-like)."""

    name: str
    value: float
    stderr: float
    initial: float
    kind: str = "param"  # "param" | "x0" | "bias" | "noise"
    at_bound: bool = False
    #: colour-corrected (Bartlett sandwich) standard error, :mod:`.diagnostics`; nan if not computed
    stderr_corrected: float = math.nan

    @property
    def stderr_percent(self) -> float:
        """Cramer-Rao standard error in percent of ``|value|`` (inf for a zero value)."""
        return 100.0 * self.stderr / abs(self.value) if self.value != 0 else math.inf


@dataclass(frozen=True)
class IterationRecord:
    iteration: int
    cost: float           # cost prod_i r_i^w_i (det R for unit weights) after the iteration
    step_norm: float      # 2-norm of the accepted change of theta
    halvings: int = 0     # step halvings (GN) or damping increases (LM) needed
    damping: float = 0.0  # Levenberg-Marquardt lambda used (0 for GN)


@dataclass(frozen=True)
class EstimationResult:
    """Outcome of :func:`estimate`.  ``params`` is ordered like ``names``."""

    model_name: str
    method: str
    names: tuple[str, ...]
    params: Mapping[str, ParameterEstimate]
    values: np.ndarray
    stderr: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    information: np.ndarray
    cost: float
    R: np.ndarray
    outputs: tuple[str, ...]
    rms: Mapping[str, float]
    residuals: np.ndarray
    y_model: np.ndarray
    model_params: Mapping[str, float]
    x0: Mapping[str, float]
    history: tuple[IterationRecord, ...]
    iterations: int
    converged: bool
    message: str
    warnings: tuple[str, ...]
    n_evaluations: int
    elapsed: float
    condition: float
    #: optimizer of the estimation loop (``method`` is the estimation method: oem, fem, ...)
    optimizer: str = "gauss-newton"
    #: colour-corrected standard errors and covariance (:func:`~.diagnostics.sandwich_covariance`)
    stderr_corrected: np.ndarray | None = None
    covariance_corrected: np.ndarray | None = None
    correction_window: str = ""
    #: residual whiteness statistics (:class:`~.diagnostics.ResidualDiagnostics`) or None
    diagnostics: object = None
    #: segment lengths of the stacked residuals (one entry for one record) and segment names
    lengths: tuple[int, ...] = ()
    segment_names: tuple[str, ...] = ()
    #: filter error: the iteration after which the divergence guard froze the R relaxation
    #: (the estimate is then optimal for that R, not the relaxation's fixed point); None: not frozen
    r_frozen_after: int | None = None

    def __getitem__(self, name: str) -> ParameterEstimate:
        try:
            return self.params[name]
        except KeyError:
            raise IdentificationError(
                f"no estimated quantity {name!r}; valid: {', '.join(self.names)}") from None

    @property
    def best_values(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.values)}

    def fit_report(self) -> str:
        lines = [f"[[Fit: {self.model_name}, {self.method} ({self.optimizer})]]",
                 f"    iterations: {self.iterations}   converged: {self.converged} ({self.message})",
                 f"    cost det(R): {self.cost:.6e}   evaluations: {self.n_evaluations}",
                 "[[Parameters]]"]
        w = max(len(n) for n in self.names) if self.names else 4
        for p in self.params.values():
            corr = (f" [corrected {p.stderr_corrected:.3e}]"
                    if math.isfinite(p.stderr_corrected) else "")
            lines.append(f"    {p.name:<{w}} = {p.value: .6e} +/- {p.stderr:.3e} "
                         f"({p.stderr_percent:.2f}%){corr} (init = {p.initial:.6g})"
                         + ("  [at bound]" if p.at_bound else ""))
        if self.correction_window:
            lines.append(f"    (+/-: Cramer-Rao; corrected: colour-corrected sandwich, {self.correction_window})")
        lines.append("[[Residual RMS]]")
        for k, v in self.rms.items():
            lines.append(f"    {k:<8} {v:.4e}")
        if self.diagnostics is not None:
            lines.extend(self.diagnostics.report_lines())
        if self.warnings:
            lines.append("[[Warnings]]")
            lines.extend(f"    {wn}" for wn in self.warnings)
        return "\n".join(lines)


@dataclass(frozen=True)
class MultiStartResult:
    """Outcome of :func:`multistart`; ``results[i]`` is None when start ``i`` failed."""

    best: EstimationResult
    starts: np.ndarray            # (n, n_free) start values
    costs: np.ndarray             # final det(R) per start (inf on failure)
    results: tuple[EstimationResult | None, ...]
    reached: np.ndarray           # bool per start: ended at the best optimum
    errors: tuple[str, ...]       # failure message per start ("" when it ran)

    @property
    def fraction(self) -> float:
        return float(np.mean(self.reached))
