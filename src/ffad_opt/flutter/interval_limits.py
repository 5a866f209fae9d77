"""When an interval of the flutter prediction can be trusted, and what a Monte Carlo run costs.

* :func:`normal_quantile`: the two-sided normal quantile of a confidence level (checked).
* :func:`interval_checks`: sanity checks of a delta-method interval (below the search floor,
  above the ceiling, past static divergence, a half-width beyond :data:`MAX_HALF_WIDTH_FRACTION`
  of the speed or frequency).
* :func:`min_draws` / :func:`check_draws`: the fewest Monte Carlo draws whose sample quantiles
  give the printed interval (:data:`MIN_TAIL_DRAWS` beyond each quantile: 200 at 95 %).
* :func:`monte_carlo_estimate`: wall time and memory of a run from a measured cost model, with
  the limits above which ``flutter-boundary`` refuses it (:data:`MC_MAX_SECONDS`, :data:`MC_MAX_BYTES`).
* :func:`unsolved_warning`: too many draws that did not solve on the point's branch.

Pure functions and constants; used by :mod:`.uncertainty` (docs/flutter-prediction.md).
"""
from __future__ import annotations

import math

from ffad_opt.errors import InputError

__all__ = ["DRAWS_PER_TASK", "MAX_HALF_WIDTH_FRACTION", "MC_MAX_BYTES", "MC_MAX_SECONDS", "MIN_TAIL_DRAWS",
           "UNSOLVED_WARNING", "check_draws", "format_estimate", "interval_checks", "min_draws",
           "monte_carlo_estimate", "normal_quantile", "unsolved_warning"]

DRAWS_PER_TASK = 25
"""Monte Carlo draws per Dask task (fixed: the chunking never depends on the worker count)."""
MIN_TAIL_DRAWS = 5
"""Draws expected beyond each printed sample quantile (the np >= 5 rule of a binomial count): the
minimum number of draws for a two-sided ``confidence`` interval is ``2 * 5 / (1 - confidence)``,
200 at 95 % (the 2.5 % quantile then has a standard error of about 0.19 sigma, 5 % of the width)."""
MAX_HALF_WIDTH_FRACTION = 0.10
"""A delta-method half-width above this fraction of the point's speed (or frequency) is flagged:
a 10 % change of the flutter speed is a 21 % change of the dynamic pressure, far outside the
first-order (linearised) range the derivatives at the point describe."""
MC_SECONDS_PER_DRAW = 6e-4
MC_SECONDS_PER_DRAW_POINT = 2e-4
MC_SECONDS_PER_TASK = 5e-3
MC_SECONDS_CLUSTER_START = 5.0
MC_BYTES_PER_DRAW_POINT = 64
MC_BYTES_PER_TASK = 20_000
MC_BYTES_PER_WORKER = 150 * 1024 ** 2
"""Cost model of the Monte Carlo draws (:func:`monte_carlo_estimate`), measured on the loaded
2-core machine and rounded up: CPU seconds per draw and per draw and flutter point (2000 draws:
1.9 s for 2 points, 16.5 s for 42 points, in-process), per Dask task (one 25-draw chunk), the
start of a local cluster (worker processes import CasADi and rebuild the re-solve functions:
2000 draws of 2 points took 8.6 s on 2 workers); bytes per draw and point (V and omega kept,
the quantiles' copies), per task (futures and results in flight) and per worker process."""
MC_MAX_SECONDS = 3600.0
MC_MAX_BYTES = 2 * 1024 ** 3
"""Monte Carlo runs estimated above one hour or 2 GB are refused unless ``accept_long_run``."""


def normal_quantile(confidence: float) -> float:
    """Two-sided normal quantile z with P(|N(0,1)| < z) = confidence."""
    from statistics import NormalDist

    if isinstance(confidence, bool) or not (isinstance(confidence, (int, float)) and 0.0 < confidence < 1.0):
        raise InputError(f"--confidence {confidence!r}: must be between 0 and 1 (e.g. 0.95)")
    return float(NormalDist().inv_cdf(0.5 + 0.5 * confidence))


def interval_checks(point, speed_interval, frequency_interval, speed_range_kt, divergence=None,
                    confidence: float = 0.95) -> list:
    """Sanity checks of a point's delta-method interval: one message per problem.

    Flagged: an interval reaching below the search floor or above the ceiling of the speed range
    (the onset could be outside the range searched, where no crossing is solved), past the static
    divergence speed of its altitude (``divergence``: ``speed_ktas``; the model is not valid there)
    when the point itself is below it, and a half-width above :data:`MAX_HALF_WIDTH_FRACTION` of the
    speed or of the frequency (the linearisation is not meaningful that far)."""
    lo, hi = speed_interval
    wlo, whi = frequency_interval
    floor, ceiling = speed_range_kt
    v, w = point.speed_ktas, point.frequency_radps
    pct = f"{100 * confidence:g} %"
    what = f"{pct} interval [{lo:.2f}, {hi:.2f}] KTAS"
    out = []
    if lo < floor:
        out.append(f"{what} reaches below the search floor {floor:g} KTAS (the onset may lie below the range "
                   "searched; lower --speed-range-kt)")
    if hi > ceiling:
        out.append(f"{what} reaches above the search ceiling {ceiling:g} KTAS (raise --speed-range-kt)")
    if divergence is not None and v < divergence["speed_ktas"] <= hi:
        out.append(f"{what} reaches past the static divergence speed {divergence['speed_ktas']:.2f} KTAS, where "
                   "the level trim is statically unstable and the model is not valid")
    half = 0.5 * (hi - lo)
    if half > MAX_HALF_WIDTH_FRACTION * abs(v):
        out.append(f"half-width {half:.3g} kt is {100 * half / abs(v):.0f} % of the speed {v:.2f} KTAS (more than "
                   f"{100 * MAX_HALF_WIDTH_FRACTION:g} %): the first-order (delta-method) interval is not meaningful "
                   "that far; use --monte-carlo or more data")
    whalf = 0.5 * (whi - wlo)
    if whalf > MAX_HALF_WIDTH_FRACTION * abs(w):
        out.append(f"frequency half-width {whalf:.3g} rad/s is {100 * whalf / abs(w):.0f} % of {w:.2f} rad/s (more "
                   f"than {100 * MAX_HALF_WIDTH_FRACTION:g} %): the first-order interval is not meaningful that far")
    return out


def min_draws(confidence: float) -> int:
    """Fewest Monte Carlo draws whose sample quantiles give a two-sided ``confidence`` interval:
    :data:`MIN_TAIL_DRAWS` draws expected beyond each quantile (200 at 95 %, 100 at 90 %, 1000 at 99 %)."""
    normal_quantile(confidence)
    return int(math.ceil(2 * MIN_TAIL_DRAWS / (1.0 - confidence) - 1e-6))


def check_draws(n_draws, confidence: float) -> int:
    """``n_draws`` if it is a whole number of at least :func:`min_draws` (``confidence``), else
    an :class:`InputError` naming the minimum (0 and negative numbers included: omit
    ``--monte-carlo`` for the delta method alone)."""
    need = min_draws(confidence)
    if isinstance(n_draws, bool) or not isinstance(n_draws, int) or not need <= n_draws <= 10_000_000:
        if isinstance(n_draws, int) and not isinstance(n_draws, bool) and n_draws > 10_000_000:
            raise InputError(f"--monte-carlo {n_draws}: at most 10000000 draws")
        raise InputError(f"--monte-carlo {n_draws!r}: the {100 * confidence:g} % interval is the "
                         f"{50 * (1 - confidence):g} % and {50 * (1 + confidence):g} % sample quantiles, which need at "
                         f"least {need} draws ({MIN_TAIL_DRAWS} beyond each); omit --monte-carlo for the "
                         "delta-method interval alone")
    return n_draws


def monte_carlo_estimate(n_draws: int, n_points: int, workers: int) -> dict:
    """Estimated wall time (s) and memory (bytes) of ``n_draws`` draws of ``n_points`` points on
    ``workers`` processes (0: this process), from the cost model constants above."""
    tasks = -(-int(n_draws) // DRAWS_PER_TASK)
    npt = max(int(n_points), 1)
    cpu = n_draws * (MC_SECONDS_PER_DRAW + npt * MC_SECONDS_PER_DRAW_POINT) + (tasks * MC_SECONDS_PER_TASK
                                                                               if workers else 0.0)
    mem = n_draws * npt * MC_BYTES_PER_DRAW_POINT
    if workers:
        mem += tasks * MC_BYTES_PER_TASK + workers * MC_BYTES_PER_WORKER
    return {"draws": int(n_draws), "points": int(n_points), "tasks": int(tasks), "workers": int(workers),
            "seconds": cpu / max(1, workers) + (MC_SECONDS_CLUSTER_START if workers else 0.0),
            "memory_bytes": int(mem)}


def format_estimate(e: dict) -> str:
    t = e["seconds"]
    when = f"{t:.0f} s" if t < 120 else (f"{t / 60:.0f} min" if t < 7200 else f"{t / 3600:.1f} h")
    on = f"{e['workers']} worker process(es)" if e["workers"] else "this process"
    return (f"--monte-carlo {e['draws']}: {e['draws']} draws x {e['points']} point(s) on {on}: estimated {when} "
            f"and {e['memory_bytes'] / 1024 ** 2:.0f} MB")


#: share of unsolved Monte Carlo draws above which the quantiles get a warning
UNSOLVED_WARNING = 0.01


def unsolved_warning(draws: int, solved: int) -> str | None:
    """One-line warning when more than :data:`UNSOLVED_WARNING` of the draws did not solve on the
    point's branch (the quantiles then describe only the solved draws and may be too narrow)."""
    if draws <= 0 or (draws - solved) <= UNSOLVED_WARNING * draws:
        return None
    return (f"{draws - solved} of {draws} Monte Carlo draws ({100.0 * (draws - solved) / draws:.1f} %) did not "
            "solve on this branch (onset moved to another branch or out of the speed range): the sample "
            "quantiles describe only the solved draws and may be too narrow")
