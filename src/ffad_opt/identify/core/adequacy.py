"""Model adequacy of one identification: a verdict from the residuals (or filter innovations),
the inputs, the stated sensor noise and the estimates.

:func:`adequacy` returns :class:`Adequacy` (``adequate`` and one :class:`AdequacyTest` per test,
JSON ``adequacy: {adequate, tests: [{name, statistic, threshold, passed, advice}]}``); the
verdict is ``adequate`` when every test passes.  The tests (pure numpy, pooled over the
segments of the estimate, no lag across a segment boundary):

``input_cross_correlation`` (unmodelled input dynamics: delay, servo lag, sensor filters)
    For every output ``i`` and every input ``j`` that moves, the standardised residual
    ``e_i`` is regressed on the lagged standardised input ``u_j(k - l)``, ``l = -L..L``
    (:data:`CROSS_LAGS` samples each side); with ``e_i`` white and independent of ``u_j``,
    ``N R^2 ~ chi-square(2L + 1)`` whatever the input's own colour (the independence test of
    Ljung, *System Identification*, 2nd ed., Sec. 16.6: ``N r' P_u^-1 r`` with ``r`` the
    cross-correlations at the lags and ``P_u`` the input's lag-correlation matrix).  The
    pair statistics are compared with the chi-square point at ``1 - alpha / n_pairs``
    (Bonferroni: family level :data:`ALPHA`); the test statistic is the largest ratio
    ``Q / threshold`` over the pairs (passes at <= 1).  The advice follows the sign of the
    dominant lag of the worst pair (its largest regression coefficient): correlation with *past* inputs (``l > 0``: the measured
    response comes later than the model's) points to a delay or lag the model lacks.
``whiteness``
    Ljung-Box ``Q(20)`` of each output (:mod:`.diagnostics`); statistic the number of outputs
    beyond their chi-square(20) point at :data:`WHITENESS_LEVEL`, threshold
    :data:`WHITENESS_MAX_FRACTION` of the outputs (a filter-error fit of the FFAD's
    structural accelerometers keeps a small colour from the simulated gust's sampling, docs).
``innovation_rms`` (when the sensor noise is stated)
    Residual rms of each output over its stated sensor-noise standard deviation; threshold
    :data:`RMS_RATIO_OEM` for output error, :data:`RMS_RATIO_FEM` for filter error (its
    innovations carry the unpredictable part of the gust response besides the sensor noise:
    with the true model up to 2.2x on the FFAD's wing accelerometers at sigma_w = 1 ft/s).
``physical_estimates``
    Negative modal damping (``zeta<i>``), modal frequencies out of their order
    (``omega1 < omega2 < omega3`` as the vehicle has them), negative time constants or delays
    (``*_tau_s``, ``*_delay_s``): the number of such estimates (threshold 0).
``convergence``
    The estimator's convergence flag (statistic 1 when converged).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from scipy import stats

from .diagnostics import segment_lengths

__all__ = ["ALPHA", "CROSS_LAGS", "WHITENESS_LEVEL", "WHITENESS_MAX_FRACTION", "RMS_RATIO_OEM", "RMS_RATIO_FEM",
           "UNKNOWN", "AdequacyTest", "Adequacy", "input_cross_correlation", "adequacy", "stated_noise",
           "sidecar_noise", "ffad_adequacy", "adequacy_warning"]

#: family significance level of the cross-correlation test
ALPHA = 0.05
#: lags (samples) each side of the cross-correlation test
CROSS_LAGS = 10
#: level of the per-output Ljung-Box test of the whiteness test, and the fraction of outputs
#: that may fail it
WHITENESS_LEVEL = 0.01
WHITENESS_MAX_FRACTION = 0.3
#: residual rms / stated sensor noise above which an output fails (output error, filter error)
RMS_RATIO_OEM = 1.5
RMS_RATIO_FEM = 3.0
_MODE_FREQUENCIES = ("omega1", "omega2", "omega3")
UNKNOWN = "adequacy unknown"
"""What a prediction from an ID file without an ``adequacy`` verdict says (``adequate: null``)."""


@dataclass(frozen=True)
class AdequacyTest:
    """One test: its statistic, the threshold it is compared with, whether it passed, and the
    advice (the likely cause when it failed; empty when it passed)."""

    name: str
    statistic: float
    threshold: float
    passed: bool
    advice: str = ""
    detail: str = ""

    def as_dict(self) -> dict:
        return {"name": self.name, "statistic": float(self.statistic), "threshold": float(self.threshold),
                "passed": bool(self.passed), "advice": self.advice, "detail": self.detail}


@dataclass(frozen=True)
class Adequacy:
    """The verdict of one identification: adequate when every test passed."""

    tests: tuple[AdequacyTest, ...]

    @property
    def adequate(self) -> bool:
        return all(t.passed for t in self.tests)

    def as_dict(self) -> dict:
        return {"adequate": self.adequate, "tests": [t.as_dict() for t in self.tests]}

    def warning(self) -> str | None:
        """One line naming the failed tests and their advice, or None when adequate."""
        bad = [t for t in self.tests if not t.passed]
        if not bad:
            return None
        return "model inadequate: " + "; ".join(f"{t.name} ({t.detail}): {t.advice}" if t.detail
                                                 else f"{t.name}: {t.advice}" for t in bad)


def _segments(X: np.ndarray, lengths: Sequence[int]):
    start = 0
    for m in lengths:
        yield X[start:start + m]
        start += m


def input_cross_correlation(E: np.ndarray, U: np.ndarray, lengths: Sequence[int] | None = None,
                            lags: int = CROSS_LAGS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Q, b, moving)``: the independence statistic ``Q[i, j] = N R^2`` of residual ``i`` on
    input ``j`` at lags ``-lags..lags`` (module doc; NaN for an input that does not move), the
    regression coefficients ``b[i, j, l + lags]`` of the standardised residual on the
    standardised ``u_j(k - l)`` (the input's colour removed: their largest entry is at the lag
    of the response the model misses) and which inputs move."""
    E = np.atleast_2d(np.asarray(E, float))
    U = np.atleast_2d(np.asarray(U, float))
    lengths = segment_lengths(len(E), lengths)
    if len(U) != len(E):
        raise ValueError(f"inputs have {len(U)} rows for {len(E)} residual rows")
    ny, nu, nl = E.shape[1], U.shape[1], 2 * lags + 1
    moving = np.array([np.ptp(U[:, j]) > 0 for j in range(nu)])
    Q = np.full((ny, nu), np.nan)
    r = np.full((ny, nu, nl), np.nan)
    for j in np.flatnonzero(moving):
        rows_x, rows_e = [], []
        for Es, Us in zip(_segments(E, lengths), _segments(U[:, j], lengths)):
            m = len(Es)
            if m <= 2 * lags + 1:
                continue
            # rows k = lags .. m-lags-1; column l + lags holds u(k - l)
            X = np.column_stack([Us[lags - l:m - lags - l] for l in range(-lags, lags + 1)])
            rows_x.append(X)
            rows_e.append(Es[lags:m - lags])
        if not rows_x:
            continue
        X = np.vstack(rows_x)
        Ee = np.vstack(rows_e)
        X = X - X.mean(axis=0)
        sx = X.std(axis=0)
        if not np.all(sx > 0):
            continue
        X = X / sx
        D = Ee - Ee.mean(axis=0)
        sd = D.std(axis=0)
        n = len(X)
        coef, *_ = np.linalg.lstsq(X, D, rcond=1e-10)
        fit = X @ coef
        with np.errstate(divide="ignore", invalid="ignore"):
            r2 = np.where(sd > 0, np.sum(fit * D, axis=0) / np.sum(D * D, axis=0), 0.0)
            r[:, j, :] = np.where(sd[:, None] > 0, coef.T / np.where(sd > 0, sd, 1.0)[:, None], 0.0)
        Q[:, j] = n * r2
    return Q, r, moving


def stated_noise(noise_std: Mapping[str, float]) -> dict[str, float]:
    """A sidecar's ``noise.std`` (file columns with their units, ``alpha_deg``, ``q_degps``,
    ``nz_g``, ...) as ``{channel: std}`` in internal units (:func:`ffad_opt.flightlog.parse_column`;
    ``nz_g`` is the channel ``az`` in ft/s^2)."""
    from ffad_opt.flightlog import parse_column

    out = {}
    for col, v in dict(noise_std).items():
        try:
            name, _, factor = parse_column(col)
        except Exception:   # a column this version does not know: not a stated noise it can use
            continue
        out[name] = abs(float(v) * float(factor))
    return out


def _cross_test(result, U, input_names, lengths) -> AdequacyTest:
    E = np.asarray(result.residuals, float)
    Q, r, moving = input_cross_correlation(E, U, lengths, CROSS_LAGS)   # r: regression coefficients
    n_pairs = int(np.sum(np.isfinite(Q)))
    dof = 2 * CROSS_LAGS + 1
    if n_pairs == 0:
        return AdequacyTest("input_cross_correlation", 0.0, 1.0, True, "", "no input moves")
    crit = float(stats.chi2.ppf(1.0 - ALPHA / n_pairs, dof))
    ratio = np.where(np.isfinite(Q), Q / crit, -np.inf)
    i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    worst = float(ratio[i, j])
    passed = worst <= 1.0
    lag = int(np.argmax(np.abs(r[i, j]))) - CROSS_LAGS
    detail = (f"worst {result.outputs[i]} vs {input_names[j]}: N R^2 {Q[i, j]:.1f} against {crit:.1f} "
              f"(chi-square {dof} dof at 1 - {ALPHA:g}/{n_pairs}), largest coefficient at lag {lag:+d} samples; {int(np.sum(ratio > 1.0))} of {n_pairs} pairs beyond")
    advice = ""
    if not passed:
        if lag > 0:
            advice = ("residuals lag the inputs: free input_delay_s or servo_tau_s (or an output delay / "
                      "sensor filter the model lacks)")
        elif lag < 0:
            advice = ("residuals lead the inputs: the model responds too late (a delay or lag set too large) "
                      "or the inputs are fed back from the outputs")
        else:
            advice = ("residuals move with the inputs at lag 0: a control derivative, sensor gain or "
                      "feed-through term is off (or an unmodelled fast input filter)")
    return AdequacyTest("input_cross_correlation", worst, 1.0, passed, advice, detail)


def _whiteness_test(result) -> AdequacyTest | None:
    d = result.diagnostics
    if d is None:
        return None
    crit = float(stats.chi2.ppf(1.0 - WHITENESS_LEVEL, d.max_lag))
    bad = [o for o, q in zip(d.outputs, d.ljung_box) if q > crit]
    limit = math.floor(WHITENESS_MAX_FRACTION * len(d.outputs))
    passed = len(bad) <= limit
    detail = (f"{len(bad)} of {len(d.outputs)} outputs beyond Ljung-Box Q({d.max_lag}) {crit:.1f} "
              f"(level {WHITENESS_LEVEL:g})" + (f": {', '.join(bad)}" if bad else ""))
    advice = "" if passed else ("coloured residuals: the model misses dynamics or the noise model is wrong "
                                "(turbulence: --method fem; unmodelled elements: see the other tests)")
    return AdequacyTest("whiteness", float(len(bad)), float(limit), passed, advice, detail)


def _rms_test(result, noise: Mapping[str, float]) -> AdequacyTest | None:
    pairs = [(o, float(result.rms[o]) / float(noise[o])) for o in result.outputs
             if o in noise and noise[o] > 0 and o in result.rms]
    if not pairs:
        return None
    limit = RMS_RATIO_FEM if getattr(result, "method", "oem") == "fem" else RMS_RATIO_OEM
    o, worst = max(pairs, key=lambda p: p[1])
    passed = worst <= limit
    detail = f"largest {o}: rms {worst:.2f} x the stated sensor noise"
    advice = "" if passed else (f"residuals on {o} far above its sensor noise: the model misses a response there "
                                "(unmodelled dynamics, sensor position or modal deflection off) or the stated "
                                "noise is too small")
    return AdequacyTest("innovation_rms" if getattr(result, "method", "oem") == "fem" else "residual_rms",
                        worst, limit, passed, advice, detail)


def _physical_test(result, reference: Mapping[str, float] | None) -> AdequacyTest:
    est = {n: p.value for n, p in result.params.items()}
    mp = dict(result.model_params)
    bad = []
    for n, v in est.items():
        base = n.split("[", 1)[0]
        if base.startswith("zeta") and v < 0:
            bad.append(f"{n} = {v:.4g} < 0 (negative structural damping)")
        if (base.endswith("_tau_s") or base.endswith("_delay_s")) and v < 0:
            bad.append(f"{n} = {v:.4g} s < 0")
    freqs = [f for f in _MODE_FREQUENCIES if f in mp]
    if len(freqs) > 1 and any(f in est for f in freqs):
        ref = dict(reference or {})
        order_ref = sorted(freqs, key=lambda f: ref[f]) if all(f in ref for f in freqs) else freqs
        order_now = sorted(freqs, key=lambda f: mp[f])
        if order_now != order_ref:
            bad.append("modal frequencies out of order: " + " < ".join(f"{f} {mp[f]:.4g}" for f in order_now))
    advice = "" if not bad else ("physically impossible estimates: the model structure or the data cannot "
                                 "determine them (fix them, or free the element the data point to)")
    return AdequacyTest("physical_estimates", float(len(bad)), 0.0, not bad, advice, "; ".join(bad))


def adequacy(result, U=None, input_names: Sequence[str] = (), noise: Mapping[str, float] | None = None,
             reference: Mapping[str, float] | None = None) -> Adequacy:
    """The verdict of one identification (module doc).

    ``result``: an :class:`~.results.EstimationResult` (residuals stacked over its segments,
    ``lengths``, ``diagnostics``); ``U``: the inputs stacked like the residuals (``N x nu``,
    columns ``input_names``; None: no cross-correlation test); ``noise``: stated sensor-noise
    standard deviation per output in the model's internal units (None or empty: no rms
    test); ``reference``: parameter values giving the expected modal-frequency order (e.g.
    the start vehicle's; default ``omega1 < omega2 < omega3``)."""
    tests = []
    lengths = segment_lengths(len(result.residuals), result.lengths or None)
    if U is not None:
        tests.append(_cross_test(result, U, tuple(input_names), lengths))
    for t in (_whiteness_test(result), _rms_test(result, noise or {})):
        if t is not None:
            tests.append(t)
    tests.append(_physical_test(result, reference))
    tests.append(AdequacyTest("convergence", 1.0 if result.converged else 0.0, 1.0, bool(result.converged),
                              "" if result.converged else
                              "not converged: the estimates are the last iterate (more --max-iter, other start "
                              "values, fewer free parameters, or a model that fits)", result.message))
    return Adequacy(tuple(tests))


def sidecar_noise(paths) -> dict:
    """Stated sensor noise (internal units) from the logs' JSON sidecars (same stem, ``.json``,
    ``noise.std``): per channel the largest over the logs; {} without sidecars (``None``
    entries, logs in memory, are skipped)."""
    import json
    from pathlib import Path

    out: dict = {}
    for p in paths or ():
        if p is None:
            continue
        side = Path(p).with_suffix(".json")
        try:
            std = json.loads(side.read_text())["noise"]["std"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if isinstance(std, dict):
            for k, v in stated_noise(std).items():
                out[k] = max(out.get(k, 0.0), v)
    return out


def ffad_adequacy(ident, noise: Mapping[str, float] | None = None,
                  reference: Mapping[str, float] | None = None) -> Adequacy:
    """The verdict of a joint FFAD identification (:class:`~ffad_opt.identify.models.aeroelastic.problem.FFADLogsIdentification`):
    :func:`adequacy` with the surface inputs (``delta*``) of its logs stacked like the residuals.
    What ``identify`` with several logs or filter error and every ``envelope`` step use."""
    U = np.vstack([d.U for d in ident.data])
    inputs = ident.problem.model.inputs
    surf = [j for j, n in enumerate(inputs) if n.startswith("delta")]
    return adequacy(ident.result, U[:, surf], [inputs[j] for j in surf], noise, reference=reference)


def adequacy_warning(verdict: Mapping | None) -> str | None:
    """One line for a verdict as a dict (``{adequate, tests}``, the JSON form): ``None`` when
    adequate, the failed tests with their advice when not, :data:`UNKNOWN` when the verdict is
    missing or ``adequate`` is null."""
    if not isinstance(verdict, Mapping) or verdict.get("adequate") is None:
        why = verdict.get("note") if isinstance(verdict, Mapping) else None
        if why and str(why).startswith(UNKNOWN):
            return str(why)
        return UNKNOWN + (f" ({why})" if why else "")
    if verdict.get("adequate") is True:
        return None
    bad = [t for t in verdict.get("tests", []) if isinstance(t, Mapping) and not t.get("passed", True)]
    return "model inadequate: " + "; ".join(
        f"{t.get('name')}: {t.get('advice') or 'failed'}" for t in bad) if bad else "model inadequate"
