"""Structure choice: which timing elements (:mod:`ffad_opt.timing`) the data support.

When the adequacy verdict of an identification (:mod:`ffad_opt.identify.core.adequacy`) fails, the timing elements
the model lacks are tried one at a time and kept only when the data support them
(``identify --auto-structure``, ``envelope --auto-structure``).

Candidates (:func:`candidates`; names of :func:`ffad_opt.timing.timing_names`)
    ``servo_tau_s`` and ``input_delay_s`` (shared by every surface) when the logs' surface
    columns are commands (``# surface_columns: commands``; on measured deflections they do not
    act); per sensor group present among the fitted outputs ``output_delay_<group>_s`` and
    ``sensor_filter_<group>_hz`` (groups ``body``: air data and IMU, ``structural``: the
    structural accelerometers).  Elements already free or already nonzero in the vehicle are
    not candidates.

Criterion: likelihood-ratio test, forward selection
    With the noise covariance estimated (output error: the residual covariance; filter error:
    the innovation covariance, :mod:`ffad_opt.identify.methods.filter_error.estimate`) ``-2 log L = N log det R_hat + const``, so
    the likelihood-ratio statistic of adding one element is
    ``LR = N (log det R_hat_0 - log det R_hat_1)`` (:func:`neg2_log_likelihood` from the
    residuals / innovations of each fit; N samples over all logs).  Under the smaller model it
    is asymptotically chi-square with 1 degree of freedom; the element's "none" value (0 s, or an
    infinite cut-off) is on the boundary of its range, where the statistic is the 50:50 mixture
    of chi-square(0) and chi-square(1), so the chi-square(1) point is conservative.  Each round
    tries every remaining candidate and adds the one with the largest ``LR`` when it exceeds the
    chi-square(1) point at ``1 - LEVEL / m`` (:data:`LEVEL` = 0.01, Bonferroni over the ``m``
    candidates of the round: family level 1 % per round).  Rounds stop when the verdict of the
    current fit is adequate, nothing is significant, or :data:`MAX_ROUNDS` elements were added.
    The information criteria of every candidate (``delta_aic = 2 - LR``, ``delta_bic = ln N - LR``,
    negative: the element is preferred) are reported beside it, not used.

    The statistic assumes white residuals: with turbulence use filter error (``--method fem``;
    ``envelope`` chooses it from the sidecars), else the gust response in the residuals
    inflates ``LR`` and spurious elements are kept.

:func:`choose_structure` runs it for any ``fit(free) -> identification``;
:class:`StructureChoice` is what it says (JSON ``structure``, text :meth:`StructureChoice.lines`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np
from scipy import stats

__all__ = ["LEVEL", "MAX_ROUNDS", "CRITERION", "Candidate", "StructureChoice", "candidates",
           "neg2_log_likelihood", "choose_structure", "choose_by_step"]

#: family significance level of one round of the likelihood-ratio test (Bonferroni over its candidates)
LEVEL = 0.01
#: at most this many elements are added
MAX_ROUNDS = 3
_TIMING_PREFIXES = ("servo_", "input_delay", "output_delay", "sensor_filter")
CRITERION = ("likelihood-ratio test, forward selection: add the element with the largest "
             "LR = N (log det R0 - log det R1) when LR > chi-square(1) at 1 - {level:g}/m "
             "(m candidates in the round); -2 log L from the {kind}")


def candidates(commands: bool, outputs: Sequence[str], free: Sequence[str] = (),
               present: Mapping[str, float] | None = None) -> tuple[str, ...]:
    """The timing elements to try (module doc): input elements only on logs of commands, output
    elements for the sensor groups among ``outputs``; not those in ``free`` or nonzero in
    ``present`` (the vehicle's timing table)."""
    from ffad_opt.timing import sensor_groups

    present = dict(present or {})
    out = ["servo_tau_s", "input_delay_s"] if commands else []
    groups = set(sensor_groups(outputs).values())
    for g in ("body", "structural"):
        if g in groups:
            out += [f"output_delay_{g}_s", f"sensor_filter_{g}_hz"]
    shared = {"output_delay_body_s": "output_delay_s", "output_delay_structural_s": "output_delay_s",
              "sensor_filter_body_hz": "sensor_filter_hz", "sensor_filter_structural_hz": "sensor_filter_hz"}
    return tuple(c for c in out if c not in free and shared.get(c) not in free
                 and not present.get(c, 0.0) > 0 and not present.get(shared.get(c, ""), 0.0) > 0)


def neg2_log_likelihood(result) -> float:
    """``N log det(E'E / N)`` of the residuals (innovations) ``E`` of an estimate: ``-2 log L``
    up to a constant when the noise covariance is estimated (module doc)."""
    E = np.asarray(result.residuals, float)
    n = len(E)
    sign, logdet = np.linalg.slogdet(E.T @ E / n)
    return float(n * logdet) if sign > 0 else math.inf


@dataclass(frozen=True)
class Candidate:
    """One candidate element tried in one round."""

    round: int
    name: str
    lr: float                 # likelihood-ratio statistic against the current structure
    threshold: float          # chi-square(1) point of the round
    p_value: float
    delta_aic: float
    delta_bic: float
    estimate: float | None
    stderr: float | None
    converged: bool
    accepted: bool = False
    error: str = ""

    def as_dict(self) -> dict:
        from ffad_opt.timing import unit_of

        return {"round": self.round, "name": self.name, "unit": unit_of(self.name), "lr": self.lr,
                "threshold": self.threshold, "p_value": self.p_value, "delta_aic": self.delta_aic,
                "delta_bic": self.delta_bic, "estimate": self.estimate, "stderr": self.stderr,
                "converged": self.converged, "accepted": self.accepted, "error": self.error}


@dataclass(frozen=True)
class StructureChoice:
    """What :func:`choose_structure` did: the adequacy that started it, the candidates tried
    (all rounds), the chosen elements with their estimates, and why it stopped."""

    base_free: tuple[str, ...]
    chosen: tuple[str, ...]
    tried: tuple[Candidate, ...]
    adequate_before: bool
    adequate_after: bool
    stopped: str
    level: float = LEVEL
    method: str = "oem"
    estimates: dict = field(default_factory=dict)     # timing element in the model -> (value, stderr)
    samples: int = 0

    @property
    def criterion(self) -> str:
        kind = "innovations of the filter-error fit" if self.method == "fem" else "output-error residuals"
        return CRITERION.format(level=self.level, kind=kind)

    def as_dict(self) -> dict:
        return {"criterion": self.criterion, "level": self.level, "samples": self.samples,
                "base_free": list(self.base_free), "candidates": sorted({c.name for c in self.tried}),
                "tried": [c.as_dict() for c in self.tried], "chosen": list(self.chosen),
                "element_estimates": {k: {"value": v, "stderr": s} for k, (v, s) in self.estimates.items()},
                "adequate_before": self.adequate_before, "adequate_after": self.adequate_after,
                "stopped": self.stopped, "note": self.note}

    @property
    def note(self) -> str:
        """Why an LR can be negative (the freed range of an element does not contain none)."""
        neg = sorted({c.name for c in self.tried if c.lr < 0 and not c.error})
        if not neg:
            return ""
        return (f"LR < 0 for {', '.join(neg)}: a freed element's range (a factor 2 either side of its start) does "
                "not contain none, and the data reject it anywhere in that range (the test is conservative)")

    def lines(self) -> list[str]:
        """The text report (one line per candidate, then the choice)."""
        from ffad_opt.timing import unit_of

        out = [f"structure choice ({self.criterion}):"]
        if not self.tried:
            out.append(f"  nothing tried: {self.stopped}")
            return out
        for c in self.tried:
            est = f"{c.estimate:.4g} +- {c.stderr:.2g} {unit_of(c.name)}" if c.estimate is not None \
                and c.stderr is not None else (c.error or "-")
            out.append(f"  round {c.round}: {c.name:<28} LR {c.lr:9.2f}  (chi2 {c.threshold:.2f}, p {c.p_value:.2g}; "
                       f"dAIC {c.delta_aic:+.1f}, dBIC {c.delta_bic:+.1f})  {est}"
                       + ("  <- added" if c.accepted else ""))
        ch = ", ".join(f"{k} = {v:.4g} +- {s:.2g} {unit_of(k)}" for k, (v, s) in self.estimates.items()
                       if k in self.chosen)
        out.append(f"  chosen: {ch or 'none (no element is supported by the data)'}; {self.stopped}")
        if self.note:
            out.append(f"  note: {self.note}")
        return out


def _param(result, name):
    try:
        p = result[name]
    except (KeyError, TypeError):
        return None, None
    return float(p.value), float(p.stderr)


def choose_structure(fit: Callable[[tuple], object], base_free: Sequence[str], cands: Sequence[str], *,
                     first=None, adequacy_of: Callable[[object], object] | None = None, level: float = LEVEL,
                     max_rounds: int = MAX_ROUNDS, always: bool = False,
                     result_of: Callable[[object], object] = lambda ident: ident.result,
                     progress=None) -> tuple[object, StructureChoice]:
    """Forward selection of timing elements (module doc).

    ``fit(free)``: an identification with these free names (``result_of(ident)`` its
    :class:`~ffad_opt.identify.core.results.EstimationResult`); ``first``: the fit of ``base_free`` when already made;
    ``adequacy_of(ident)``: its :class:`~ffad_opt.identify.core.adequacy.Adequacy` (None: every fit counts as
    inadequate); ``always``: try the candidates even when the first fit is adequate (the
    false-choice studies).  A candidate whose fit fails (an :class:`~ffad_opt.errors.FfadError`)
    is reported with its error and not added.  Returns ``(the chosen fit, StructureChoice)``."""
    from ffad_opt.errors import FfadError

    if not 0 < level < 1:
        raise ValueError(f"level {level!r} must be in (0, 1)")
    base_free = tuple(base_free)
    cur = first if first is not None else fit(base_free)
    res = result_of(cur)
    method = getattr(res, "method", "oem")
    n = int(np.asarray(res.residuals).shape[0])
    ok = bool(adequacy_of(cur).adequate) if adequacy_of is not None else False
    ok0 = ok
    if ok and not always:
        return cur, StructureChoice(base_free, (), (), True, True, "the model is adequate (every adequacy test "
                                    "passed)", level, method, {}, n)
    chosen: list[str] = []
    tried: list[Candidate] = []
    m2 = neg2_log_likelihood(res)
    stopped = ""
    rnd = 0
    while True:
        remaining = [c for c in cands if c not in chosen]
        if not remaining:
            stopped = "every candidate is in the model"
            break
        if rnd >= max_rounds:
            stopped = f"{max_rounds} elements added (the most tried)"
            break
        rnd += 1
        crit = float(stats.chi2.ppf(1.0 - level / len(remaining), 1))
        row = []
        for c in remaining:
            free = base_free + tuple(chosen) + (c,)
            try:
                ident = fit(free)
            except FfadError as exc:
                row.append((Candidate(rnd, c, 0.0, crit, 1.0, 2.0, math.log(n), None, None, False,
                                      error=str(exc).splitlines()[0][:200]), None))
                continue
            r = result_of(ident)
            lr = m2 - neg2_log_likelihood(r)
            v, s = _param(r, c)
            pv = float(stats.chi2.sf(max(lr, 0.0), 1))
            row.append((Candidate(rnd, c, float(lr), crit, pv, 2.0 - lr, math.log(n) - lr, v, s,
                                  bool(r.converged)), ident))
            if progress is not None:
                progress(c)
        ok_rows = [(cd, idt) for cd, idt in row if idt is not None and cd.converged]
        best = max(ok_rows, key=lambda x: x[0].lr, default=None)
        if best is None or not best[0].lr > crit:
            tried += [cd for cd, _ in row]
            stopped = ("no remaining element is significant" if best is not None
                       else "no candidate fit converged")
            break
        tried += [Candidate(**{**cd.__dict__, "accepted": cd is best[0]}) for cd, _ in row]
        chosen.append(best[0].name)
        cur = best[1]
        res = result_of(cur)
        m2 = neg2_log_likelihood(res)
        ok = bool(adequacy_of(cur).adequate) if adequacy_of is not None else False
        if ok and not always:
            stopped = "the model with the chosen elements is adequate"
            break
    timing_free = [c for c in base_free if c.startswith(_TIMING_PREFIXES)]
    est = {c: _param(res, c) for c in timing_free + chosen}
    return cur, StructureChoice(base_free, tuple(chosen), tuple(tried), ok0, ok, stopped, level, method, est, n)


def choose_by_step(logs, labels, paths, vehicle, free, opts, sims, tick, converged):
    """``envelope --auto-structure``: per step k the joint fit of the FlightLogs 1..k (``labels``
    their names, ``paths`` their files for the sidecars' stated noise) with the timing elements
    chosen so far, and, when its verdict is inadequate, :func:`choose_structure` over the
    remaining elements; ``opts`` and ``sims`` go to
    :func:`~ffad_opt.identify.models.aeroelastic.problem.identify_ffad_logs`, ``tick()`` is called per step,
    ``converged(result, what)`` checks each step's final fit.  Returns ``({k: fit}, [elements
    chosen by step k], [StructureChoice of step k])``."""
    from ffad_opt.flightlog import surface_columns
    from ...core.adequacy import ffad_adequacy, sidecar_noise
    from .problem import identify_ffad_logs

    commands = all(surface_columns(lg) == "commands" for lg in logs)
    joint, chosen_at, choices = {}, [], []
    chosen: tuple = ()
    for k in range(1, len(logs) + 1):
        noise = sidecar_noise(paths[:k])

        def fit(fr, k=k):
            return identify_ffad_logs(logs[:k], vehicle, free=fr, simulators=sims, **opts)

        first = fit(free + chosen)
        tick()
        cands = candidates(commands, first.result.outputs, free + chosen, getattr(vehicle, "timing", {}))
        ident, ch = choose_structure(fit, free + chosen, cands, first=first,
                                     adequacy_of=lambda r: ffad_adequacy(r, noise, reference=vehicle.params))
        converged(ident.result, f"logs 1..{k}" if k > 1 else f"log {labels[0]} alone")
        chosen = chosen + ch.chosen
        joint[k] = ident
        chosen_at.append(chosen)
        choices.append(ch)
    return joint, chosen_at, choices
