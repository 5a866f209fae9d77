"""The estimation-problem protocol: what :func:`.engine.estimate_problem`
needs from a problem object, so that estimation *methods* are problem builders, not new
optimisation loops.

The engine minimises the concentrated maximum-likelihood cost ``sum_i w_i ln r_i``
(``ln det R`` for unit weights) with ``R = diag(r)``, ``r = mean_k (z_k - y_k)^2`` over all
samples of all segments, by Gauss-Newton / Levenberg-Marquardt on ``theta``.  All it uses of
the problem is listed in :class:`EstimationProblem`; two optional hooks let a method act on
the loop without owning it:

``relax(theta, r) -> theta | None``
    called after every re-estimation of ``R`` (the start, and each accepted step) with the
    current ``theta`` and the new diagonal ``r``.  The output-error method has none.  The
    filter-error method recomputes its Kalman gain from ``R`` (and may rescale its
    process-noise parameters, returning the changed ``theta``).  When the hook returns a
    vector (even the same one) the engine simulates again at it and takes ``Y, dY`` and the
    cost from that run; ``R`` is not relaxed a second time in the same iteration.  ``None``
    means nothing changed.
``step_constraint(theta, d) -> d``
    called on every Gauss-Newton / Levenberg-Marquardt step before it is tried (after the
    bounds), returns the step to try instead (e.g. shortened so that ``diag(K C) <= 1``).

Problems built here: :class:`~.oeproblem.OEProblem` (one record, output error) and
:class:`~.segments.SegmentedProblem` (several records / time segments).  Methods of other
modules (filter error, stabilized output error, multiple shooting) provide the same members.
Every problem is one set of data; ``lengths`` gives its segments (residual diagnostics and
the colour-corrected covariance never form a lag across a segment boundary).
"""
from __future__ import annotations

from typing import Mapping, Protocol, runtime_checkable

import numpy as np

__all__ = ["EstimationProblem", "segment_lengths_of", "has_hook"]


@runtime_checkable
class EstimationProblem(Protocol):
    """Members the engine reads (see the module docstring for the optional hooks)."""

    #: the :class:`~.model.OutputErrorModel` (its name goes into the result)
    model: object
    #: estimated quantities, in ``theta`` order
    names: tuple[str, ...]
    #: ``"param" | "x0" | "bias" | ...`` per name (the filter-error method adds "noise")
    kinds: tuple[str, ...]
    #: bounds per name (``-inf`` / ``inf`` when open)
    lower: np.ndarray
    upper: np.ndarray
    #: fitted outputs (columns of ``Z`` and of ``Y``)
    outputs: tuple[str, ...]
    #: ``(N_total, ny)`` measured outputs, stacked over segments
    Z: np.ndarray
    #: ``(ny,)`` output weights of the estimator (1 for plain ML)
    weights: np.ndarray

    @property
    def n_theta(self) -> int: ...

    @property
    def cost_weights(self) -> np.ndarray | None:
        """Weights of ``sum_i w_i ln r_i``; None when all are 1 (cost ``ln det R``)."""

    def start_vector(self, start: Mapping[str, float] | None) -> np.ndarray:
        """``theta`` from start values by name (defaults for the names not given)."""

    def simulate(self, theta: np.ndarray) -> np.ndarray:
        """``(N_total, ny)`` model outputs (the residuals are ``Z - Y``)."""

    def simulate_sens(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Y`` and ``dY = dY/dtheta`` of shape ``(N_total, ny, n_theta)``."""

    def model_params(self, theta: np.ndarray) -> Mapping[str, float]:
        """The full model parameter vector by name at ``theta`` (for the report)."""

    def initial_state(self, theta: np.ndarray) -> Mapping[str, float]:
        """The initial state(s) the simulation uses at ``theta`` by name (per segment:
        ``<state>[<segment>]``)."""


def segment_lengths_of(problem) -> tuple[int, ...]:
    """The problem's segment lengths (one segment of ``len(Z)`` when it has none)."""
    lengths = getattr(problem, "lengths", None)
    return tuple(int(n) for n in lengths) if lengths else (int(len(problem.Z)),)


def has_hook(problem, name: str):
    """The problem's hook ``name`` (``relax`` / ``step_constraint``) or None."""
    fn = getattr(problem, name, None)
    return fn if callable(fn) else None
