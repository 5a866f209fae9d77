"""Reduced-order models: truncation and residualization of elastic modes (Eqns 11-13).

* **Truncation** deletes a mode's two states (eta_i, etadot_i): both its dynamics and its
  static-elastic effect on the aerodynamics are lost (Sec. 7).  The deleted mode does not
  move, so its acceleration is zero too: its share of the outputs that measure accelerations
  on the structure (``a_plunge_cg = a_plunge + sum deflection_cg_i etaddot_i``) is removed from
  C and D (``LinearModel.rate_feedthrough`` F = dy/dxdot: ``C -= F_2 A_21``, ``D -= F_2 B_2``).
  With all three truncated this is the rigid model, in which ``a_plunge_cg = a_plunge``.
* **Residualization** sets the mode's rates to zero (etadot_i = 0, etaddot_i = 0) and solves
  for its static deflection, which is substituted back (Eqns 11-12)::

      A_r = A11 - A12 A22^-1 A21,  B_r = B1 - A12 A22^-1 B2
      C_r = C1 - C2 A22^-1 A21,    D_r = D - C2 A22^-1 B2

  where "2" are the residualized states.  With all three modes residualized this is the
  paper's static-elastic ("in-flight shape") rigid-body model, Eqn 14 and Table 7.

Both act on any :class:`~ffad_opt.linearize.LinearModel` whose states are named ``eta<i>`` /
``etadot<i>`` (any number of modes; 1..3 for the FFAD); a mode number not in the model or in
both sets is an ``InputError``.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ffad_opt.errors import InputError
from ffad_opt.linearize import LinearModel

MODE_NUMBERS = (1, 2, 3)


def parse_modes(text, option: str = "--modes", n_modes: int = len(MODE_NUMBERS)) -> tuple[int, ...]:
    """``"2,3"`` -> (2, 3).  Accepts ints 1..n_modes (also ``eta2``; the vehicle's mode count,
    3 for the FFAD); anything else is an InputError."""
    known = tuple(range(1, n_modes + 1))
    listed = ", ".join(map(str, known))
    if text is None:
        return ()
    if isinstance(text, (list, tuple)):
        items = [str(t) for t in text]
    else:
        items = [t.strip() for t in str(text).split(",")]
    if not items or any(t == "" for t in items) and str(text).strip() != "":
        raise InputError(f"{option} {text!r}: expected a comma-separated list of mode numbers, e.g. 2,3")
    out = []
    for t in items:
        if t == "":
            continue
        s = t.lower().removeprefix("eta")
        try:
            i = int(s)
        except ValueError:
            raise InputError(f"{option} {text!r}: {t!r} is not a mode number (modes are {listed})") from None
        if i not in known:
            raise InputError(f"{option} {text!r}: unknown mode {i} (modes are {listed})")
        if i in out:
            raise InputError(f"{option} {text!r}: mode {i} given twice")
        out.append(i)
    return tuple(sorted(out))


def model_modes(lm: LinearModel) -> tuple[int, ...]:
    """The elastic mode numbers whose states ``eta<i>`` are in the model."""
    return tuple(int(s[3:]) for s in lm.states if s.startswith("eta") and s[3:].isdigit())


def _mode_states(lm: LinearModel, modes) -> list[int]:
    idx = []
    for i in modes:
        if not isinstance(i, int) or isinstance(i, bool) or i < 1:
            raise InputError(f"mode number {i!r} is not a positive integer")
        for name in (f"eta{i}", f"etadot{i}"):
            if name not in lm.states:
                raise InputError(f"mode {i} is not in this model (states: {', '.join(lm.states)})")
            idx.append(lm.states.index(name))
    return idx


def _keep(lm: LinearModel, drop: list[int]):
    keep = [k for k in range(len(lm.states)) if k not in drop]
    return keep, tuple(lm.states[k] for k in keep), tuple(lm.state_units[k] for k in keep)


def truncate(lm: LinearModel, modes) -> LinearModel:
    """Delete the states of ``modes`` (iterable of mode numbers)."""
    modes = sorted(set(modes))
    drop = _mode_states(lm, modes)
    keep, names, units = _keep(lm, drop)
    C, D, F = lm.C[:, keep], lm.D, lm.rate_feedthrough
    if F is not None:   # the deleted states' derivatives are zero: remove their part of y
        C = C - F[:, drop] @ lm.A[np.ix_(drop, keep)]
        D = D - F[:, drop] @ lm.B[drop]
        F = F[:, keep]
    return replace(lm, A=lm.A[np.ix_(keep, keep)], B=lm.B[keep], C=C, D=D, states=names,
                   state_units=units, rate_feedthrough=F,
                   description=lm.description + f", modes {_txt(modes)} truncated")


def residualize(lm: LinearModel, modes) -> LinearModel:
    """Residualize ``modes`` (quasi-static elastic deflection, Eqns 11-13)."""
    modes = sorted(set(modes))
    drop = _mode_states(lm, modes)
    keep, names, units = _keep(lm, drop)
    A, B, C, D = lm.A, lm.B, lm.C, lm.D
    A11, A12 = A[np.ix_(keep, keep)], A[np.ix_(keep, drop)]
    A21, A22 = A[np.ix_(drop, keep)], A[np.ix_(drop, drop)]
    try:
        X = np.linalg.solve(A22, np.hstack([A21, B[drop]]))
    except np.linalg.LinAlgError:
        raise InputError(f"cannot residualize modes {_txt(modes)}: the static aeroelastic matrix is singular "
                         "(divergence speed)") from None
    nk = len(keep)
    return replace(lm, A=A11 - A12 @ X[:, :nk], B=B[keep] - A12 @ X[:, nk:], C=C[:, keep] - C[:, drop] @ X[:, :nk],
                   D=D - C[:, drop] @ X[:, nk:], states=names, state_units=units,
                   rate_feedthrough=None if lm.rate_feedthrough is None else lm.rate_feedthrough[:, keep],
                   description=lm.description + f", modes {_txt(modes)} residualized")


def reduce(lm: LinearModel, residualize_modes=(), truncate_modes=()) -> LinearModel:
    """Apply residualization and truncation (disjoint mode sets)."""
    both = set(residualize_modes) & set(truncate_modes)
    if both:
        raise InputError(f"mode(s) {_txt(sorted(both))} cannot be both residualized and truncated")
    out = lm
    if truncate_modes:
        out = truncate(out, truncate_modes)
    if residualize_modes:
        out = residualize(out, residualize_modes)
    return out


def rigid(lm: LinearModel) -> LinearModel:
    """The 4-state rigid-body model of the undeformed vehicle (all modes truncated; Eqn 1).

    The modes are frozen at their trim deflection: no elastic states, no modal accelerations,
    so the structure-mounted outputs equal the mean-axis ones (``theta_cg = theta``,
    ``q_cg = q``, ``a_plunge_cg = a_plunge``)."""
    all_modes = model_modes(lm)
    out = truncate(lm, all_modes)
    desc = out.description.replace(f", modes {_txt(all_modes)} truncated", "").replace("full-order", "rigid (Eqn 1 form)")
    return replace(out, description=desc)


def _txt(modes) -> str:
    return ",".join(str(m) for m in modes)
