"""Unstable-plant detection for output-error estimation.

Output error integrates the model open loop from ``x0`` with the measured inputs.  When the
model is unstable on the record's time scale the simulated response and its sensitivities
grow exponentially: the estimator either diverges or (typically, on data from a stabilised
closed loop) converges to a *stable*, wrong model.  Two checks, each giving one warning line:

* **unstable root**: eigenvalues of ``A = df/dx`` (exact CasADi Jacobian) at the reference
  point ``(x0, u_1)`` and at up to :data:`N_POINTS` samples along the record (states that are
  measured outputs take their measured values there, the others their ``x0`` values).  A root
  with ``Re(lambda) * T > GROWTH_LIMIT`` (``T`` the record length of the longest segment)
  grows by more than ``e`` within the record.
* **growing sensitivities**: the largest per-parameter ratio of the sensitivity envelope
  ``max_k |dy_k/dtheta_j|_{R^-1}`` over the last quarter of the record to that over its first
  half, compared with the same ratio of the measured outputs (the excitation).  Above
  :data:`SENSITIVITY_GROWTH_LIMIT` times the measured ratio the simulation is diverging.

Both are pure functions of their arguments; :func:`stability_warnings` is what the estimators
call (at the start values and at the estimate).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from .model import OutputErrorModel

__all__ = ["GROWTH_LIMIT", "SENSITIVITY_GROWTH_LIMIT", "N_POINTS", "REMEDY", "STDERR_PREFIXES", "RootCheck",
           "state_jacobian", "reference_points", "root_check", "sensitivity_growth",
           "stability_warnings", "problem_root_check", "problem_stability_warnings", "curvature_warning",
           "with_stability_warnings", "eigenvalues"]

#: warn when the fastest root grows by more than e^GROWTH_LIMIT over the record
GROWTH_LIMIT = 1.0
#: warn when the sensitivities grow this many times faster than the measured outputs
SENSITIVITY_GROWTH_LIMIT = 10.0
#: samples along the record (besides the reference point) where A is evaluated
N_POINTS = 10
#: what the warnings recommend
REMEDY = "use --method stabilized, fem or multiple-shooting"
#: the warnings of this module start with these (the command repeats them on stderr)
STDERR_PREFIXES = ("unstable model ", "sensitivities grow ", "unstable plant at the estimate")


def state_jacobian(model: OutputErrorModel) -> ca.Function:
    """``A(x, u, p) = df/dx`` (exact, SX)."""
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    p = ca.SX.sym("p", model.np)
    return ca.Function("A", [x, u, p], [ca.jacobian(model.f(x, u, p), x)], ["x", "u", "p"], ["A"])


def eigenvalues(model: OutputErrorModel, p, x, u, jac: ca.Function | None = None) -> np.ndarray:
    """Eigenvalues of ``df/dx`` at ``(x, u, p)``."""
    jac = jac or state_jacobian(model)
    return np.linalg.eigvals(np.array(jac(np.asarray(x, float), np.asarray(u, float),
                                          np.asarray(p, float)), dtype=float))


def reference_points(model: OutputErrorModel, x0, U, Z=None, outputs: Sequence[str] = (),
                     n_points: int = N_POINTS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(X, Uref, k)``: the reference point ``(x0, u_1)`` then ``n_points`` samples ``k`` spread
    over the record, states that are measured outputs at their measured values there."""
    U = np.atleast_2d(np.asarray(U, float))
    n = len(U)
    ks = np.unique(np.linspace(0, n - 1, n_points + 1).round().astype(int)[1:]) if n_points else []
    ks = np.concatenate([[0], ks]).astype(int)
    X = np.tile(np.asarray(x0, float).ravel(), (len(ks), 1))
    if Z is not None:
        Z = np.atleast_2d(np.asarray(Z, float))
        for i, s in enumerate(model.states):
            if s in outputs:
                X[1:, i] = Z[ks[1:], list(outputs).index(s)]
    return X, U[ks], ks


@dataclass(frozen=True)
class RootCheck:
    """The fastest-growing root found by :func:`root_check`."""

    eigenvalue: complex
    sample: int               # 0-based sample of the point where it occurred
    duration: float           # record length T used, s

    @property
    def growth(self) -> float:
        """``exp(Re(lambda) T)``: growth of the mode over the record."""
        return math.exp(min(700.0, self.eigenvalue.real * self.duration))

    @property
    def unstable(self) -> bool:
        return self.eigenvalue.real * self.duration > GROWTH_LIMIT


def root_check(model: OutputErrorModel, p, x0, U, dt: float, Z=None, outputs: Sequence[str] = (),
               duration: float | None = None, jac: ca.Function | None = None) -> RootCheck:
    """The root of ``df/dx`` with the largest real part over :func:`reference_points`."""
    jac = jac or state_jacobian(model)
    X, Ur, ks = reference_points(model, x0, U, Z, outputs)
    T = duration if duration is not None else dt * (len(np.atleast_2d(U)) - 1)
    best = None
    for xk, uk, k in zip(X, Ur, ks):
        if not np.all(np.isfinite(xk)):
            continue
        ev = eigenvalues(model, p, xk, uk, jac)
        if not np.all(np.isfinite(ev)):
            continue
        lam = complex(ev[int(np.argmax(ev.real))])
        if best is None or lam.real > best[0].real:
            best = (lam, int(k))
    if best is None:
        return RootCheck(complex(math.nan), 0, float(T))
    return RootCheck(best[0], best[1], float(T))


def sensitivity_growth(dY: np.ndarray, r: np.ndarray, Z: np.ndarray) -> tuple[float, float, int]:
    """``(sensitivity ratio, measured-output ratio, parameter index)``: envelope over the last
    quarter of the record over the envelope over its first half, for the fastest-growing
    parameter column of ``dY`` ``(N, ny, m)`` (weighted by ``1/r``) and for the measured
    outputs ``Z`` (normalised by their standard deviations)."""
    n = len(Z)
    if n < 8 or dY.shape[2] == 0:
        return 1.0, 1.0, 0
    q, h = max(1, n // 4), n // 2
    with np.errstate(all="ignore"):
        s = np.sqrt(np.einsum("kij,i->kj", dY * dY, 1.0 / np.asarray(r, float)))
        early, late = s[:h].max(axis=0), s[-q:].max(axis=0)
        ratio = np.where(early > 0, late / early, np.where(late > 0, np.inf, 1.0))
        sd = Z.std(axis=0)
        zn = np.linalg.norm((Z - Z.mean(axis=0)) / np.where(sd > 0, sd, 1.0), axis=1)
        zr = float(zn[-q:].max() / zn[:h].max()) if zn[:h].max() > 0 else 1.0
    j = int(np.nanargmax(np.where(np.isfinite(ratio), ratio, np.inf)))
    return float(ratio[j]), zr, j


def _root_warning(rc: RootCheck, where: str, segment: str = "") -> str:
    lam = rc.eigenvalue
    point = "the reference point (x0, u_1)" if rc.sample == 0 else f"sample {rc.sample + 1}"
    if segment:
        point += f" of segment {segment}"
    return (f"unstable model {where}: eigenvalue {lam.real:.4g}{lam.imag:+.4g}j 1/s of df/dx at "
            f"{point} grows x{rc.growth:.3g} over the {rc.duration:.4g} s record; output error "
            f"integrates it open loop (diverges, or is biased towards a stable model): {REMEDY}")


def _growth_warning(gs: float, gz: float, name: str, where: str) -> str:
    return (f"sensitivities grow {where}: dy/d{name} is x{gs:.3g} larger over the last quarter of "
            f"the record than over its first half (measured outputs x{gz:.2g}): the simulation "
            f"diverges; {REMEDY}")


def _growing(gs: float, gz: float) -> bool:
    return gs > SENSITIVITY_GROWTH_LIMIT * max(gz, 1.0)


def stability_warnings(model: OutputErrorModel, p, x0, U, dt: float, *, where: str,
                       Z=None, outputs: Sequence[str] = (), dY=None, r=None,
                       names: Sequence[str] = (), duration: float | None = None,
                       jac: ca.Function | None = None) -> list[str]:
    """One-line warnings (possibly none) for an unstable model or diverging sensitivities
    ``where`` (e.g. ``"at the start values"``, ``"at the estimate"``)."""
    out: list[str] = []
    rc = root_check(model, p, x0, U, dt, Z, outputs, duration, jac)
    if rc.unstable:
        out.append(_root_warning(rc, where))
    if dY is not None and r is not None and Z is not None:
        gs, gz, j = sensitivity_growth(np.asarray(dY), np.asarray(r), np.asarray(Z))
        if _growing(gs, gz):
            out.append(_growth_warning(gs, gz, names[j] if j < len(names) else f"column {j + 1}", where))
    return out


def _parts(prob, theta):
    """``(parts, local thetas, segment names)`` of an OEProblem / SegmentedProblem (None when
    the problem has no records)."""
    parts = getattr(prob, "segments", None)
    if parts is None:
        if not hasattr(prob, "split") or not hasattr(prob, "U"):
            return None
        return (prob,), (np.asarray(theta, float),), ("",)
    return (parts, tuple(prob.local(theta, i) for i in range(len(parts))),
            tuple(getattr(prob, "segment_names", ("",) * len(parts))))


def problem_root_check(prob, theta, jac: ca.Function | None = None) -> tuple[RootCheck | None, str]:
    """The fastest-growing root of an output-error problem at ``theta`` over its segments
    (:func:`root_check`, ``T`` the longest segment) and the segment's name ("" for one
    record); ``(None, "")`` for a problem without records."""
    got = _parts(prob, theta)
    if got is None:
        return None, ""
    parts, locs, seg_names = got
    jac = jac or state_jacobian(prob.model)
    T = max(pp.dt * (len(pp.U) - 1) for pp in parts)
    worst, worst_seg = None, ""
    for pp, th, nm in zip(parts, locs, seg_names):
        p, x0, _ = pp.split(th)
        rc = root_check(pp.model, p, x0, pp.U, pp.dt, pp.Z, pp.outputs, T, jac)
        if np.isfinite(rc.eigenvalue.real) and (worst is None or rc.eigenvalue.real > worst.eigenvalue.real):
            worst, worst_seg = rc, nm
    return worst, (worst_seg if len(parts) > 1 else "")


def problem_stability_warnings(prob, theta, dY=None, r=None, *, where: str,
                               jac: ca.Function | None = None) -> list[str]:
    """:func:`stability_warnings` for an output-error problem (:class:`~.oeproblem.OEProblem`
    or :class:`~.segments.SegmentedProblem`: the worst root and the fastest sensitivity growth
    over its segments, at most one warning of each kind).  Problems of other methods
    (``prob.method`` not ``"oem"``: their simulation feeds the measurements back) and problems
    without records get none."""
    if getattr(prob, "method", "oem") != "oem":
        return []
    worst, seg = problem_root_check(prob, theta, jac)
    if worst is None:
        return []
    parts = _parts(prob, theta)[0]
    out = [_root_warning(worst, where, seg)] if worst.unstable else []
    if dY is not None and r is not None:
        dY = np.asarray(dY)
        off = np.concatenate([[0], np.cumsum([len(pp.Z) for pp in parts])])
        best = (0.0, 1.0, 0)
        for i, pp in enumerate(parts):
            g = sensitivity_growth(dY[off[i]:off[i + 1]], np.asarray(r), pp.Z)
            if g[0] / max(g[1], 1.0) > best[0] / max(best[1], 1.0):
                best = g
        if _growing(best[0], best[1]):
            out.append(_growth_warning(best[0], best[1], prob.names[best[2]], where))
    return out


def curvature_warning(rc: RootCheck | None) -> str | None:
    """The note of an estimate whose plant is unstable on the record's time scale (the
    methods that can estimate one: multiple shooting): the likelihood is then strongly
    curved, the Cramer-Rao errors hold per parameter but the joint ellipsoid does not
    (``bench/coverage_unstable.py``)."""
    if rc is None or not rc.unstable:
        return None
    lam = rc.eigenvalue
    return (f"unstable plant at the estimate (eigenvalue {lam.real:.4g}{lam.imag:+.4g}j 1/s, x{rc.growth:.3g} "
            f"over the record): the likelihood is strongly curved; the Cramer-Rao standard errors hold "
            f"per parameter (about 92-95 % coverage of +-1.96 stderr in bench/coverage_unstable.py) but "
            f"the joint Cramer-Rao ellipsoid and covariance do not (use likelihood-ratio regions)")


def with_stability_warnings(prob, result, start_theta=None):
    """``result`` (an output-error :class:`~.results.EstimationResult` on ``prob``) with the
    :func:`problem_stability_warnings` at its start values (``start_theta``, default the
    results' initial values) and at its estimate appended (one more simulation each)."""
    import dataclasses

    theta0 = np.asarray(start_theta if start_theta is not None
                        else [p.initial for p in result.params.values()], float)
    jac = state_jacobian(prob.model)
    new: list[str] = []
    for th, where in ((np.clip(theta0, prob.lower, prob.upper), "at the start values"),
                      (np.asarray(result.values, float), "at the estimate")):
        with np.errstate(all="ignore"):
            Y, dY = prob.simulate_sens(th)
            r = np.mean((prob.Z - Y) ** 2, axis=0)
        ok = np.all(np.isfinite(r)) and np.all(np.isfinite(dY))
        new += problem_stability_warnings(prob, th, dY if ok else None, r if ok else None,
                                          where=where, jac=jac)
    return dataclasses.replace(result, warnings=tuple(result.warnings) + tuple(new)) if new else result
