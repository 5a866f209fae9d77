"""The considered parameters' share of a flutter point's interval (issue 14, item 4).

A point predicted from estimates ``theta_hat`` (covariance ``C``, speed sensitivities
``g_theta``) of a vehicle whose other parameters ``c`` carry prior standard deviations ``sd``
(vehicle file) gets the variance

    ``var(V_f) = g_theta' C g_theta  +  sum_j (g_c,j sd_j)^2``,  ``g_c = dV_f/dc (direct) + g_theta' D``

with ``D = d theta_hat / d c`` the consider sensitivity of the estimates
(:mod:`ffad_opt.identify.core.consider`) and the direct sensitivities from
:mod:`ffad_opt.flutter.sensitivity` (exact implicit-function derivatives).  The first term is
the estimated part, the sum the considered part (priors independent).  :func:`consider_point`
applies it to a point dict (``envelope`` and ``flutter-boundary --identified``).

With the considered parameters *updated by the data* (the default,
:mod:`ffad_opt.identify.core.prior_update`) the point is predicted at the joint estimate and its
interval is that of the joint posterior covariance; :func:`update_point` splits its variance
exactly into the noise part and the priors' part, one additive term per considered parameter.

Both give ``variance["if_known"]``: the speed's standard error if a group of considered
parameters were known exactly (:mod:`.narrowing`: what to measure to narrow the interval).
"""
from __future__ import annotations

import math

import numpy as np

from ffad_opt import atmosphere
from ffad_opt.units import FPS_TO_KT

from .narrowing import if_known_additive, if_known_joint

__all__ = ["consider_point", "update_point"]


def consider_point(d: dict, s_theta: dict, s_c, consider, z: float, altitude_ft: float, top: int = 5) -> None:
    """Widen the point dict ``d`` (speed, ``speed_ktas_stderr`` of the estimates, their
    sensitivities ``s_theta``: name -> kt per unit) by the considered parameters: ``s_c`` the
    direct flutter-speed (kt) and frequency sensitivities to them (:class:`~.flutter.sensitivity.PointSensitivity`),
    ``consider`` the :class:`~ffad_opt.identify.core.consider.ConsiderSensitivity` of the estimates.
    ``var = g_theta' C g_theta + sum_j (g_cj sd_j)^2``, ``g_c = direct + g_theta' D``.  The
    point's interval and stderr become the total ones; ``variance`` splits them and names the
    largest contributors; the estimated-only interval stays as ``speed_ktas_interval_estimated``."""
    gt = np.array([s_theta[n] for n in consider.free])
    direct = np.asarray(s_c.dspeed_fps, float) * FPS_TO_KT
    gc = direct + gt @ consider.D
    contrib = (gc * consider.sd) ** 2
    var_e = float(d["speed_ktas_stderr"]) ** 2
    var_c = float(np.sum(contrib))
    sd = math.sqrt(var_e + var_c)
    v = float(d["speed_ktas"])
    wt = None
    if "frequency_radps_sensitivity" in d:
        wt = np.array([d["frequency_radps_sensitivity"][n] for n in consider.free])
    gw = np.asarray(s_c.dfrequency_radps, float) + (wt @ consider.D if wt is not None else 0.0)
    var_w = float(np.sum((gw * consider.sd) ** 2))
    sw = math.sqrt(float(d["frequency_radps_stderr"]) ** 2 + var_w)
    r = math.sqrt(float(atmosphere.density_ratio(altitude_ft)))
    d["speed_ktas_interval_estimated"] = list(d["speed_ktas_interval"])
    d["speed_ktas_stderr_estimated"] = float(d["speed_ktas_stderr"])
    d["speed_ktas_interval"] = [v - z * sd, v + z * sd]
    d["speed_keas_interval"] = [(v - z * sd) * r, (v + z * sd) * r]
    d["speed_ktas_stderr"] = sd
    w = float(d["frequency_radps"])
    d["frequency_radps_interval"] = [w - z * sw, w + z * sw]
    d["frequency_radps_stderr"] = sw
    order = np.argsort(-contrib)[:top]
    d["variance"] = {
        "speed_ktas2": {"estimated": var_e, "considered": var_c, "total": var_e + var_c},
        "considered_fraction": var_c / (var_e + var_c) if var_e + var_c > 0 else 0.0,
        "largest_considered": [{"name": consider.names[j], "prior_sd": float(consider.sd[j]),
                                "dspeed_ktas_direct": float(direct[j]), "dspeed_ktas_total": float(gc[j]),
                                "variance_ktas2": float(contrib[j]),
                                "fraction_of_total": float(contrib[j] / (var_e + var_c)) if var_e + var_c > 0 else 0.0}
                               for j in order if contrib[j] > 0],
        "if_known": if_known_additive(var_e + var_c, contrib, consider.names)}


def update_point(d: dict, s_all: dict, update, kind: str, estimated, z: float, top: int = 5) -> None:
    """Split the variance of the point dict ``d``, predicted at the updated estimate of
    ``update`` (:class:`~ffad_opt.identify.core.prior_update.PriorUpdate`) with its joint
    ``kind`` covariance (``"corrected"`` / ``"cramer-rao"``; the interval is already the total
    one), into the data part and the prior part (``variance``, the largest considered
    contributors by their exact additive terms), with ``s_all`` the speed sensitivities (kt
    per unit) to every name of the update.  ``estimated``: ``(speed_ktas, stderr)`` of the same
    point predicted from the estimates alone, every considered parameter at its vehicle value
    (what the prediction was before issue 14), or None when that vehicle has no such point;
    it becomes ``speed_ktas_estimated`` and ``speed_ktas_interval_estimated``."""
    g = np.array([float(s_all[n]) for n in update.names])
    nf = len(update.free)
    var_d = float(g @ update.data[kind] @ g)
    contrib = update.prior_contributions(g)
    var_p = float(np.sum(contrib))
    tot = var_d + var_p
    if estimated is not None:
        ve, se = float(estimated[0]), float(estimated[1])
        d["speed_ktas_estimated"] = ve
        d["speed_ktas_stderr_estimated"] = se
        d["speed_ktas_interval_estimated"] = [ve - z * se, ve + z * se]
    post = np.sqrt(np.clip(np.diag(update.covariance[kind])[nf:], 0, None))
    order = np.argsort(-contrib)[:top]
    d["variance"] = {
        "method": "considered parameters updated by the data (joint estimate with their priors): estimated = the "
                  "noise through the joint estimate, considered = the priors through it (additive split)",
        "speed_ktas2": {"estimated": var_d, "considered": var_p, "total": tot},
        "considered_fraction": var_p / tot if tot > 0 else 0.0,
        "largest_considered": [{"name": update.considered[j], "prior_sd": float(update.sd[j]),
                                "posterior_sd": float(post[j]),
                                "dspeed_ktas_direct": float(g[nf + j]),
                                "variance_ktas2": float(contrib[j]),
                                "fraction_of_total": float(contrib[j] / tot) if tot > 0 else 0.0}
                               for j in order if contrib[j] > 0],
        "if_known": if_known_joint(update.covariance[kind], g, update.names, update.considered)}
