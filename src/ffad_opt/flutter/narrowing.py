"""What would narrow a flutter-speed interval: the standard error the prediction would have if
a group of considered parameters (the vehicle priors, :mod:`ffad_opt.identify.core.consider`)
were known exactly (a ground vibration test for the modal data, a weighing, a survey of the
sensor stations).

For a Gaussian posterior of the parameters ``x`` (covariance ``C``) and a linearised speed
``V = g' x``, knowing ``x_K`` exactly leaves the conditional variance

    ``var(V | x_K) = g' C g - h' C_KK^-1 h``,   ``h = C_{:,K}' g``

which does not depend on the value ``x_K`` is found to have: it is the expected variance after
an exact measurement of ``x_K`` (the value of that information).  With the considered
parameters held fixed (Schmidt consider covariance, independent priors ``P`` diagonal) the
reduction is the sum of the group's additive terms ``(g_c,j sd_j)^2``; with the considered
parameters updated by the data (:mod:`ffad_opt.identify.core.prior_update`) it is not additive:
most of them are determined by the logs together with the free parameters, and what they add
to the interval is in its data part (the flutter speed of the free parameters alone is
extrapolated differently by every vehicle consistent with the same responses), so
``largest_considered`` (the prior part's additive terms) does not say what to measure; this
does.

The groups are those of the parameter schema (:func:`ffad_opt.vehicle.parameter_names`):
:data:`GROUPS`, by name pattern; a name of no group is its own.  Pure functions.
"""
from __future__ import annotations

import math
import re
from typing import Callable, Sequence

import numpy as np

__all__ = ["GROUPS", "group_of", "groups", "if_known", "if_known_joint", "if_known_additive", "if_known_line"]

#: (group, pattern of the parameter names in it) in report order
GROUPS = (
    ("modal damping", r"zeta\d+"),
    ("modal frequencies", r"omega\d+"),
    ("generalized masses", r"M\d+"),
    ("mass and inertia", r"mass_scale|inertia_scale|weight_lbf|Iyy_lbin2|xcg_in"),
    ("sensor modal deflections", r"accel_\w+_deflection\d+"),
    ("mode shape at the cg", r"deflection_cg\d+|slope_cg\d+"),
    ("sensor stations", r"accel_\w+_(x_aft_ft|y_ft)"),
    ("aerodynamic coefficients", r"C[LDmT]\w*|C_Q\d+_\w+"),
    ("timing elements", r"\w*(servo|delay|filter)\w*"),
)


def group_of(name: str) -> str:
    """The group of the parameter ``name`` (:data:`GROUPS`), or the name itself."""
    for g, pat in GROUPS:
        if re.fullmatch(pat, name):
            return g
    return name


def groups(names: Sequence[str]) -> dict:
    """``{group: [indices into names]}`` in :data:`GROUPS` order, then the names of no group."""
    out: dict = {}
    order = [g for g, _ in GROUPS]
    for i, n in enumerate(names):
        out.setdefault(group_of(n), []).append(i)
    return dict(sorted(out.items(), key=lambda kv: (order.index(kv[0]) if kv[0] in order else len(order), kv[0])))


def if_known(total_var: float, reduction: Callable[[list], float], considered: Sequence[str]) -> list:
    """Per group of the ``considered`` names, and for all of them: ``speed_ktas_stderr`` if the
    group were known exactly (``reduction(indices)``: the variance it removes), the fraction of
    the variance that removes; sorted from the most narrowing."""
    rows = []
    for g, idx in groups(considered).items():
        left = max(float(total_var) - float(reduction(idx)), 0.0)
        rows.append({"group": g, "names": [considered[i] for i in idx], "speed_ktas_stderr": math.sqrt(left),
                     "variance_removed_fraction": 1.0 - left / total_var if total_var > 0 else 0.0})
    rows.sort(key=lambda r: r["speed_ktas_stderr"])
    if len(rows) > 1:
        left = max(float(total_var) - float(reduction(list(range(len(considered))))), 0.0)
        rows.append({"group": "all considered parameters", "names": list(considered),
                     "speed_ktas_stderr": math.sqrt(left),
                     "variance_removed_fraction": 1.0 - left / total_var if total_var > 0 else 0.0})
    return rows


def if_known_joint(cov, g, names: Sequence[str], considered: Sequence[str]) -> list:
    """:func:`if_known` for a joint Gaussian posterior ``cov`` over ``names`` (which contain the
    ``considered`` ones) and the speed sensitivities ``g`` (kt per unit, over ``names``)."""
    C = np.asarray(cov, float)
    g = np.asarray(g, float)
    pos = [list(names).index(n) for n in considered]
    tot = float(g @ C @ g)

    def reduction(idx):
        K = [pos[i] for i in idx]
        h = C[:, K].T @ g
        # pseudo-inverse: a quantity held at a bound has no posterior variance (a zero row)
        CKK = 0.5 * (C[np.ix_(K, K)] + C[np.ix_(K, K)].T)
        return float(h @ np.linalg.pinv(CKK, rcond=1e-12, hermitian=True) @ h)

    return if_known(tot, reduction, considered)


def if_known_additive(total_var: float, contrib, considered: Sequence[str]) -> list:
    """:func:`if_known` for independent additive terms ``contrib`` (the Schmidt consider
    covariance's ``(g_c,j sd_j)^2``): a group known removes its terms."""
    c = np.asarray(contrib, float)
    return if_known(total_var, lambda idx: float(np.sum(c[list(idx)])), considered)


def if_known_line(point: dict, top: int = 3) -> str:
    """One line: the point's speed standard error now and if the most narrowing groups of
    considered parameters, and all of them, were known exactly (``variance["if_known"]``,
    :mod:`ffad_opt.flutter.narrowing`)."""
    rows = point["variance"]["if_known"]
    best = [r for r in rows if r["group"] != "all considered parameters"][:top]
    alls = [r for r in rows if r["group"] == "all considered parameters"]
    txt = ", ".join(f"{r['group']} {r['speed_ktas_stderr']:.3f}" for r in best + alls)
    return f"speed stderr {point['speed_ktas_stderr']:.3f} kt; if known exactly: {txt} kt"
