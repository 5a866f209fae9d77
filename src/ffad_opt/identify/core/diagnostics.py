"""Residual diagnostics and the colour-corrected (sandwich) covariance of an estimate.

Pure numpy functions of the residuals ``E`` (``N x ny``, ``z_k - y_k`` stacked over the
segments of the estimate), the output sensitivities ``dY`` (``N x ny x n_theta``) and the
segment lengths ``lengths`` (``sum(lengths) == N``; one segment when omitted).  Lag products
are formed inside each segment only: no lag ever spans a segment boundary.

Residual whiteness (:func:`residual_diagnostics`)
    * autocorrelation ``r_l = sum_seg sum_k d_k d_{k+l} / sum_k d_k^2`` at lags ``1..20`` of
      each output, with ``d = e - mean(e)`` (one mean over all samples) and the 95 % bound
      ``+-1.96/sqrt(N)`` of a white sequence;
    * Ljung-Box ``Q(h) = N (N + 2) sum_{l=1..h} r_l^2 / n_l`` with ``n_l = N - S l`` the
      number of lag-``l`` pairs in ``S`` segments (``N - l`` for one record, the textbook
      form), compared with the chi-square 95 % point with ``h`` degrees of freedom (31.4 for
      ``h = 20``) and its p-value;
    * each residual's mean and RMS, and the lag-0 cross-correlation matrix between outputs.

Colour-corrected covariance (:func:`sandwich_covariance`)
    The Cramer-Rao covariance ``M^-1`` (``M = sum_k S_k^T R^-1 S_k``, ``S_k = dy_k/dtheta``)
    assumes white residuals.  For residuals that are a stationary coloured sequence with
    lag covariances ``Ree(l) = E[e_k e_{k+l}^T]`` the covariance of the estimate is the
    sandwich ``M^-1 B M^-1`` with (Morelli and Klein, J. Guidance 20(4), 1997)

        B = sum_{l=-L..L} w_l sum_seg sum_k S_k^T R^-1 Ree(l) R^-1 S_{k+l},
        Ree(l) = sum_seg sum_k e_k e_{k+l}^T / N,   Ree(-l) = Ree(l)^T,
        w_l = 1 - |l|/(L+1)                                     (Bartlett window)

    (pairs inside each segment only).  ``B`` is positive semi-definite for any ``L`` (it is
    the Bartlett-windowed long-run covariance of the score series), and for white residuals
    with ``R = diag Ree(0)`` its lag-0 term is exactly ``M``.  The bandwidth ``L`` is Andrews'
    (1991) AR(1) plug-in rule for the Bartlett kernel, ``L = ceil(1.1447 (alpha N)^(1/3))``,
    ``alpha = sum_i 4 rho_i^2/(1 - rho_i)^4 / sum_i (1 + rho_i)^2/(1 - rho_i)^2`` with
    ``rho_i`` the pooled lag-1 autocorrelation of residual ``i`` (clipped to ``[-0.97,
    0.97]``), limited to a quarter of the shortest segment.  White residuals (``rho ~ 0``)
    give ``L`` of 0-3 and a factor within a few percent of 1; AR(1) residuals with ``phi =
    0.9`` and 3000 samples give ``L ~ 75``.  The factor ``sqrt(diag(M^-1 B M^-1) /
    diag(M^-1))`` is the colour correction of each standard error.
"""
from __future__ import annotations

import math
import types
from dataclasses import dataclass, replace
from typing import Mapping, Sequence

import numpy as np
from scipy import stats

from ffad_opt.errors import InputError

__all__ = [
    "MAX_LAG",
    "FACTOR_WARNING",
    "ResidualDiagnostics",
    "SandwichResult",
    "segment_lengths",
    "lag_products",
    "lag_covariances",
    "autocorrelation",
    "ljung_box",
    "cross_correlation",
    "residual_diagnostics",
    "bartlett_bandwidth",
    "sandwich_covariance",
    "correction_warning",
    "weighted_sandwich",
    "add_diagnostics",
    "residuals_csv",
]

#: lags of the autocorrelation and of the Ljung-Box statistic
MAX_LAG = 20
#: a corrected/Cramer-Rao standard-error factor above this gets a one-line warning
FACTOR_WARNING = 1.5
#: Andrews' constant of the Bartlett kernel bandwidth, L = 1.1447 (alpha N)^(1/3)
_ANDREWS_BARTLETT = 1.1447
_RHO_CLIP = 0.97


def segment_lengths(n: int, lengths: Sequence[int] | None = None) -> tuple[int, ...]:
    """Validated segment lengths (``(n,)`` when ``lengths`` is None)."""
    if lengths is None:
        return (int(n),)
    out = tuple(int(m) for m in lengths)
    if any(m < 1 for m in out) or sum(out) != n:
        raise InputError(f"segment lengths {out} must be positive and sum to the {n} samples")
    return out


def lag_products(X: np.ndarray, Y: np.ndarray, lag: int, lengths: Sequence[int]) -> np.ndarray:
    """``sum_seg sum_k X_k^T Y_{k+lag}`` over the pairs inside each segment (``X``, ``Y``:
    ``N x a`` and ``N x b``; result ``a x b``)."""
    out = np.zeros((X.shape[1], Y.shape[1]))
    start = 0
    for m in lengths:
        if m > lag:
            out += X[start:start + m - lag].T @ Y[start + lag:start + m]
        start += m
    return out


def _pairs(lengths: Sequence[int], lag: int) -> int:
    return int(sum(max(m - lag, 0) for m in lengths))


def autocorrelation(E: np.ndarray, max_lag: int = MAX_LAG,
                    lengths: Sequence[int] | None = None) -> np.ndarray:
    """``(ny, max_lag)`` autocorrelation of each residual column at lags ``1..max_lag``
    (pooled over segments; zero for a constant column)."""
    E = np.atleast_2d(np.asarray(E, float))
    lengths = segment_lengths(len(E), lengths)
    D = E - E.mean(axis=0)
    c0 = np.einsum("ki,ki->i", D, D)
    acf = np.zeros((E.shape[1], max_lag))
    for lag in range(1, max_lag + 1):
        start, c = 0, np.zeros(E.shape[1])
        for m in lengths:
            if m > lag:
                c += np.einsum("ki,ki->i", D[start:start + m - lag], D[start + lag:start + m])
            start += m
        acf[:, lag - 1] = np.divide(c, c0, out=np.zeros_like(c), where=c0 > 0)
    return acf


def ljung_box(acf: np.ndarray, n: int, lengths: Sequence[int] | None = None) -> np.ndarray:
    """Ljung-Box ``Q(h)`` (``h = acf.shape[-1]``) per row of ``acf``; ``n`` samples in total."""
    lengths = segment_lengths(n, lengths)
    acf = np.atleast_2d(acf)
    npairs = np.array([_pairs(lengths, lag) for lag in range(1, acf.shape[1] + 1)], float)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(npairs > 0, acf ** 2 / np.where(npairs > 0, npairs, 1.0), 0.0)
    return n * (n + 2.0) * terms.sum(axis=1)


def cross_correlation(E: np.ndarray) -> np.ndarray:
    """Lag-0 correlation matrix between the residual columns (0 off the diagonal for a
    constant column)."""
    E = np.atleast_2d(np.asarray(E, float))
    D = E - E.mean(axis=0)
    c = D.T @ D
    sd = np.sqrt(np.diag(c))
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = c / np.outer(sd, sd)
    rho[~np.isfinite(rho)] = 0.0
    np.fill_diagonal(rho, 1.0)
    return rho


@dataclass(frozen=True)
class ResidualDiagnostics:
    """Whiteness statistics of the residuals of one estimate (see the module docstring)."""

    outputs: tuple[str, ...]
    n: int
    lengths: tuple[int, ...]
    acf: np.ndarray            # (ny, max_lag), lags 1..max_lag
    bound: float               # 1.96 / sqrt(n)
    ljung_box: np.ndarray      # (ny,) Q(max_lag)
    critical: float            # chi-square 95 % point, max_lag dof
    p_value: np.ndarray        # (ny,)
    mean: np.ndarray           # (ny,)
    rms: np.ndarray            # (ny,)
    cross: np.ndarray          # (ny, ny) lag-0 correlation

    @property
    def max_lag(self) -> int:
        return int(self.acf.shape[1])

    @property
    def outside(self) -> np.ndarray:
        """Number of lags 1..max_lag per output with ``|r_l|`` beyond the 95 % bound."""
        return np.sum(np.abs(self.acf) > self.bound, axis=1)

    def as_dict(self) -> dict:
        """JSON-ready form (the ``diagnostics`` object of ``identify --json``)."""
        per = {}
        for i, o in enumerate(self.outputs):
            per[o] = {
                "mean": float(self.mean[i]),
                "rms": float(self.rms[i]),
                "autocorrelation": [float(v) for v in self.acf[i]],
                "lags_outside_bound": int(self.outside[i]),
                "ljung_box_q": float(self.ljung_box[i]),
                "ljung_box_p_value": float(self.p_value[i]),
                "white": bool(self.ljung_box[i] <= self.critical),
            }
        return {
            "samples": self.n,
            "segments": list(self.lengths),
            "lags": self.max_lag,
            "autocorrelation_bound": self.bound,
            "ljung_box_critical": self.critical,
            "ljung_box_dof": self.max_lag,
            "outputs": per,
            "cross_correlation": {"outputs": list(self.outputs),
                                  "matrix": [[float(v) for v in row] for row in self.cross]},
        }

    def report_lines(self) -> list[str]:
        """Text block: one line per output, then the largest cross-correlation."""
        w = max([len(o) for o in self.outputs] + [6])
        lines = [f"[[Residual diagnostics]]  N = {self.n}"
                 + (f" in {len(self.lengths)} segments" if len(self.lengths) > 1 else "")
                 + f"; autocorrelation bound +-{self.bound:.3f}; Ljung-Box Q({self.max_lag}) "
                 f"critical {self.critical:.1f}",
                 f"    {'output':<{w}} {'mean':>11} {'rms':>11} {'r1':>7} {'>bound':>6} "
                 f"{'Q':>10} {'p':>8}"]
        for i, o in enumerate(self.outputs):
            lines.append(f"    {o:<{w}} {self.mean[i]: .4e} {self.rms[i]: .4e} "
                         f"{self.acf[i, 0]:+7.3f} {int(self.outside[i]):>3}/{self.max_lag:<2} "
                         f"{self.ljung_box[i]:10.1f} {self.p_value[i]:8.2g}")
        ny = len(self.outputs)
        if ny > 1:
            off = np.abs(self.cross - np.eye(ny))
            i, j = np.unravel_index(int(np.argmax(off)), off.shape)
            lines.append(f"    largest lag-0 cross-correlation: {self.cross[i, j]:+.3f} "
                         f"({self.outputs[i]}, {self.outputs[j]})")
        return lines


def residual_diagnostics(E: np.ndarray, outputs: Sequence[str], lengths: Sequence[int] | None = None,
                         max_lag: int = MAX_LAG) -> ResidualDiagnostics:
    """All whiteness statistics of the ``N x ny`` residuals (pooled over ``lengths``)."""
    E = np.atleast_2d(np.asarray(E, float))
    outputs = tuple(outputs)
    if E.shape[1] != len(outputs):
        raise InputError(f"residuals have {E.shape[1]} columns for {len(outputs)} outputs")
    n = len(E)
    lengths = segment_lengths(n, lengths)
    if max_lag < 1:
        raise InputError(f"max_lag must be >= 1, got {max_lag}")
    acf = autocorrelation(E, max_lag, lengths)
    q = ljung_box(acf, n, lengths)
    crit = float(stats.chi2.ppf(0.95, max_lag))
    return ResidualDiagnostics(
        outputs=outputs, n=n, lengths=lengths, acf=acf, bound=1.96 / math.sqrt(n),
        ljung_box=q, critical=crit, p_value=stats.chi2.sf(q, max_lag),
        mean=E.mean(axis=0), rms=np.sqrt(np.mean(E ** 2, axis=0)), cross=cross_correlation(E))


# --------------------------------------------------------------------------------------------
# colour-corrected covariance
# --------------------------------------------------------------------------------------------
def bartlett_bandwidth(E: np.ndarray, lengths: Sequence[int] | None = None) -> int:
    """Andrews' (1991) AR(1) plug-in bandwidth of the Bartlett kernel for the residual
    series ``E`` (columns standardised; see the module docstring); at most a quarter of the
    shortest segment."""
    E = np.atleast_2d(np.asarray(E, float))
    n = len(E)
    lengths = segment_lengths(n, lengths)
    D = E - E.mean(axis=0)
    c0 = np.einsum("ka,ka->a", D, D)
    c1 = np.diag(lag_products(D, D, 1, lengths))
    ok = c0 > 0
    if not np.any(ok):
        return 0
    rho = np.clip(c1[ok] / c0[ok], -_RHO_CLIP, _RHO_CLIP)
    alpha = np.sum(4 * rho ** 2 / (1 - rho) ** 4) / np.sum((1 + rho) ** 2 / (1 - rho) ** 2)
    band = math.ceil(_ANDREWS_BARTLETT * (alpha * n) ** (1.0 / 3.0))
    return int(max(0, min(band, min(lengths) // 4)))


@dataclass(frozen=True)
class SandwichResult:
    covariance: np.ndarray     # M^-1 B M^-1
    stderr: np.ndarray         # sqrt of its diagonal (inf where the Cramer-Rao one is)
    factor: np.ndarray         # stderr / Cramer-Rao stderr
    bandwidth: int             # Bartlett lags L
    window: str                # description for reports


def _fft_length(n: int) -> int:
    """A fast FFT length >= ``n`` (scipy's next 5-smooth number)."""
    from scipy import fft as sfft

    return int(sfft.next_fast_len(int(n), real=True))


def lag_covariances(E: np.ndarray, max_lag: int, lengths: Sequence[int]) -> np.ndarray:
    """``(max_lag + 1, ny, ny)`` sums ``sum_seg sum_k e_k e_{k+l}^T`` for ``l = 0..max_lag``,
    pairs inside each segment only (one FFT cross-correlation per segment; the same numbers
    as :func:`lag_products` at every lag, to round-off)."""
    from scipy import fft as sfft

    ny = E.shape[1]
    out = np.zeros((max_lag + 1, ny, ny))
    start = 0
    for m in lengths:
        seg = E[start:start + m]
        start += m
        nf = _fft_length(m + max_lag + 1)
        Eh = sfft.rfft(seg, n=nf, axis=0)                          # (nf/2+1, ny)
        # c_ab(l) = sum_k e_a,k e_b,k+l  <->  conj(Eh_a) Eh_b
        c = sfft.irfft(np.conj(Eh)[:, :, None] * Eh[:, None, :], n=nf, axis=0)
        top = min(max_lag, m - 1)
        out[:top + 1] += c[:top + 1]
    return out


def _windowed_information(dY: np.ndarray, A: np.ndarray, w: np.ndarray,
                          lengths: Sequence[int]) -> np.ndarray:
    """``B = sum_{l=-L..L} w_|l| sum_seg sum_k S_k^T A_l S_{k+l}`` with ``A_{-l} = A_l^T``
    (``A``: ``(L+1, ny, ny)``, ``S_k = dY[k]`` ``ny x p``, pairs inside each segment).

    Written as ``B = sum_k S_k^T T_k`` with ``T_k = sum_l w_|l| A_l S_{k+l}``, a matrix-valued
    correlation of the sensitivity sequence with the windowed kernel, done by FFT per segment
    (zero padding to ``m + L`` keeps the circular products from wrapping): ``O(N ny p (ny +
    p) + N ny p log N)`` instead of ``O(L N ny p (ny + p))`` for the lag-by-lag sum."""
    from scipy import fft as sfft

    L = A.shape[0] - 1
    ny, p = dY.shape[1], dY.shape[2]
    out = np.zeros((p, p))
    start = 0
    for m in lengths:
        S = dY[start:start + m]
        start += m
        Lm = min(L, m - 1)
        nf = _fft_length(m + Lm + 1)
        # T = K' (*) S (convolution) with K'_d = w_|d| A_{-d}: K'_{-l} = w_l A_l, K'_{l} = w_l A_l^T
        K = np.zeros((nf, ny, ny))
        K[0] = w[0] * A[0]
        if Lm > 0:
            lags = np.arange(1, Lm + 1)
            K[nf - lags] = w[lags, None, None] * A[lags]
            K[lags] = w[lags, None, None] * np.transpose(A[lags], (0, 2, 1))
        Kh = sfft.rfft(K, axis=0)                                   # (nf/2+1, ny, ny)
        # the columns of S are independent: transform a block of them at a time, so the
        # complex work arrays stay ~2^21 values instead of ~3 copies of dY on a long record
        Sf = S.reshape(-1, p)
        step = max(1, min(p, (1 << 21) // max(1, nf * ny)))
        for j0 in range(0, p, step):
            j1 = min(p, j0 + step)
            Sh = sfft.rfft(S[:, :, j0:j1], n=nf, axis=0)            # (nf/2+1, ny, j1-j0)
            T = sfft.irfft(np.matmul(Kh, Sh), n=nf, axis=0)[:m]     # (m, ny, j1-j0)
            out[:, j0:j1] += Sf.T @ T.reshape(-1, j1 - j0)
    return out


def sandwich_covariance(dY: np.ndarray, E: np.ndarray, r: np.ndarray, cov: np.ndarray,
                        lengths: Sequence[int] | None = None,
                        bandwidth: int | None = None) -> SandwichResult:
    """Colour-corrected covariance ``C B C`` with ``C = cov`` the Cramer-Rao covariance
    ``M^-1`` (an infinite diagonal entry marks a singular direction: it stays infinite) and
    ``B`` the Bartlett-windowed sensitivity-weighted residual autocovariance (module
    docstring); ``bandwidth`` overrides the automatic lag count."""
    E = np.atleast_2d(np.asarray(E, float))
    dY = np.asarray(dY, float)
    n = len(E)
    lengths = segment_lengths(n, lengths)
    cov = np.asarray(cov, float)
    bad = ~np.isfinite(np.diag(cov))
    C = np.where(np.isfinite(cov), cov, 0.0)
    C[bad, :] = 0.0
    C[:, bad] = 0.0
    L = bartlett_bandwidth(E, lengths) if bandwidth is None else int(bandwidth)
    if L < 0:
        raise InputError(f"bandwidth must be >= 0, got {L}")
    wi = 1.0 / np.asarray(r, float)
    A = wi[None, :, None] * (lag_covariances(E, L, lengths) / n) * wi[None, None, :]
    w = 1.0 - np.arange(L + 1) / (L + 1.0)
    B = _windowed_information(dY, A, w, lengths)
    B = 0.5 * (B + B.T)
    V = C @ B @ C
    V = 0.5 * (V + V.T)
    sd_cr = np.sqrt(np.clip(np.diag(C), 0, None))
    sd = np.sqrt(np.clip(np.diag(V), 0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(sd_cr > 0, sd / np.where(sd_cr > 0, sd_cr, 1.0), np.nan)
    sd = np.where(bad, np.inf, sd)
    factor = np.where(bad, np.nan, factor)
    V[bad, bad] = np.inf
    rule = "Andrews AR(1) rule" if bandwidth is None else "given"
    window = f"Bartlett window, {L} lags ({rule}), residual autocovariance (Morelli-Klein)"
    return SandwichResult(V, sd, factor, L, window)


def correction_warning(names: Sequence[str], factor: np.ndarray,
                       limit: float = FACTOR_WARNING, method: str = "oem") -> str | None:
    """One-line warning when a colour-correction factor exceeds ``limit`` (None otherwise);
    the remedy it names depends on the ``method`` that produced the residuals."""
    f = np.asarray(factor, float)
    big = [i for i in np.argsort(-np.nan_to_num(f, nan=0.0)) if np.isfinite(f[i]) and f[i] > limit]
    if not big:
        return None
    shown = ", ".join(f"{names[i]} x{f[i]:.2f}" for i in big[:4])
    more = f" and {len(big) - 4} more" if len(big) > 4 else ""
    return (f"coloured residuals: colour-corrected standard errors exceed the Cramer-Rao ones by "
            f"more than {limit:g}x for {len(big)} quantities ({shown}{more}); the Cramer-Rao "
            "errors are too small (" + ("the process-noise model does not whiten the innovations: use the "
                                       "colour-corrected errors, or model the disturbance as a state)"
                                       if method == "fem" else "consider --method fem)"))


def weighted_sandwich(dY: np.ndarray, E: np.ndarray, r: np.ndarray, weights: np.ndarray,
                      cov_cr: np.ndarray, lengths: Sequence[int] | None = None,
                      bandwidth: int | None = None) -> SandwichResult:
    """Colour-corrected covariance of the *weighted* estimator (cost ``sum_i w_i ln r_i``):
    ``M_w^-1 B_w M_w^-1`` with ``M_w = sum_k S_k^T W S_k``, ``W = diag(w / r)`` and ``B_w`` the
    Bartlett-windowed ``sum S_k^T W Ree(l) W S_{k+l}`` (module docstring with ``r / w`` in
    place of ``r``).  With unequal weights the estimator is not the ML one, so its covariance
    exceeds the Cramer-Rao bound ``cov_cr`` even for white residuals; ``factor`` is still
    relative to ``cov_cr``.  Directions singular in ``cov_cr`` stay infinite."""
    w = np.asarray(weights, float)
    n, ny, m = dY.shape
    bad = ~np.isfinite(np.diag(np.asarray(cov_cr, float)))
    Wd = w / np.asarray(r, float)
    A = (dY * np.sqrt(Wd)[None, :, None]).reshape(n * ny, m)
    Mw = A.T @ A
    keep = ~bad
    Cw = np.zeros((m, m))
    if np.any(keep):
        Cw[np.ix_(keep, keep)] = np.linalg.pinv(Mw[np.ix_(keep, keep)])
    sw = sandwich_covariance(dY, E, np.asarray(r, float) / w, Cw, lengths, bandwidth)
    sd_cr = np.sqrt(np.clip(np.where(bad, 0.0, np.diag(cov_cr)), 0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(sd_cr > 0, sw.stderr / np.where(sd_cr > 0, sd_cr, 1.0), np.nan)
    V = sw.covariance.copy()
    V[bad, bad] = np.inf
    return SandwichResult(V, np.where(bad, np.inf, sw.stderr), np.where(bad, np.nan, factor),
                          sw.bandwidth, sw.window + "; weighted estimator (output weights)")


def add_diagnostics(result, dY: np.ndarray, lengths: Sequence[int] | None = None,
                    bandwidth: int | None = None, weights: np.ndarray | None = None):
    """``result`` (an :class:`~.results.EstimationResult`) with its residual diagnostics, the
    colour-corrected covariance / standard errors (also in each ``ParameterEstimate``) and,
    when a factor exceeds :data:`FACTOR_WARNING`, the one-line warning; ``dY`` are the output
    (or innovation) sensitivities at the estimate, stacked like ``result.residuals``.
    ``weights`` (per fitted output; None = all 1): the corrected covariance is then that of
    the weighted estimator (:func:`weighted_sandwich`)."""
    E = np.asarray(result.residuals, float)
    lengths = segment_lengths(len(E), lengths)
    diag = residual_diagnostics(E, result.outputs, lengths)
    r = np.diag(np.asarray(result.R, float))
    if weights is not None and not np.all(np.asarray(weights, float) == 1.0):
        sw = weighted_sandwich(dY, E, r, weights, result.covariance, lengths, bandwidth)
    else:
        sw = sandwich_covariance(dY, E, r, result.covariance, lengths, bandwidth)
    params = {nm: replace(p, stderr_corrected=float(sw.stderr[i]))
              for i, (nm, p) in enumerate(result.params.items())}
    warnings = tuple(result.warnings)
    msg = correction_warning(result.names, sw.factor, method=getattr(result, "method", "oem") or "oem")
    if msg is not None:
        warnings = warnings + (msg,)
    return replace(result, params=types.MappingProxyType(params), stderr_corrected=sw.stderr,
                   covariance_corrected=sw.covariance, correction_window=sw.window,
                   diagnostics=diag, lengths=lengths, warnings=warnings)


def _unit_suffix(unit: str) -> str:
    u = unit.strip()
    if not u or u == "model units":
        return ""
    return "_" + u.replace("ft/s^2", "fps2").replace("ft/s", "fps").replace("/s^2", "ps2") \
        .replace("/s", "ps").replace("^", "").replace("/", "p").replace(" ", "")


def residuals_csv(result, t, units: Mapping[str, str] | None = None) -> str:
    """CSV text of the residuals of ``result`` at the sample times ``t`` (stacked like the
    residuals): ``time_s``, ``segment`` (several segments), then per output
    ``<output>_measured``, ``_model``, ``_residual`` with the output's unit appended
    (``units``: output -> internal unit, e.g. ``alpha_measured_rad``)."""
    import io

    E = np.asarray(result.residuals, float)
    Y = np.asarray(result.y_model, float)
    t = np.asarray(t, float).ravel()
    if len(t) != len(E):
        raise InputError(f"residuals_csv: {len(t)} times for {len(E)} residual rows")
    lengths = tuple(getattr(result, "lengths", ()) or (len(E),))
    names = tuple(getattr(result, "segment_names", ()) or ())
    several = len(lengths) > 1
    if several and len(names) != len(lengths):
        names = tuple(f"seg{i + 1}" for i in range(len(lengths)))
    head = ["time_s"] + (["segment"] if several else [])
    for o in result.outputs:
        sfx = _unit_suffix((units or {}).get(o, ""))
        head += [f"{o}_measured{sfx}", f"{o}_model{sfx}", f"{o}_residual{sfx}"]
    seg = np.repeat(np.arange(len(lengths)), lengths)
    buf = io.StringIO()
    buf.write(",".join(head) + "\n")
    for k in range(len(E)):
        row = [repr(float(t[k]))] + ([names[seg[k]]] if several else [])
        for i in range(E.shape[1]):
            row += [repr(float(Y[k, i] + E[k, i])), repr(float(Y[k, i])), repr(float(E[k, i]))]
        buf.write(",".join(row) + "\n")
    return buf.getvalue()
