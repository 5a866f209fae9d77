"""Process noise of the FFAD for the filter-error method (``--method fem``): which state
equations get an ``F`` entry by default, their units, and their start values.

A vertical gust enters the FFAD's aerodynamics as a gust angle of attack ``alpha_g = w_g / V``
(:func:`ffad_opt.eom.build_gust_functions`): it forces the lift (``alpha_dot``), the pitching
moment (``q_dot``) and the modal forces (``etaddot``).  Below the short period the vehicle
heaves with the gust, so its angle of attack follows ``-alpha_g``, and the Dryden gust
(MIL-HDBK-1797, ``L_w = 1750 ft`` at 3000 ft) is close to a random walk above ``V / L_w``
(0.04 rad/s at 40 kt): white noise on ``alpha_dot`` models it.  The default is kept small:

* ``F22`` on ``alpha_dot`` (rad/s per sqrt(Hz)): the gust angle of attack;
* ``F44`` on ``q_dot`` (rad/s^2 per sqrt(Hz)): the gust pitching moment.

The gust's modal forcing of the body-freedom mode is strongly correlated with the short-period
forcing; a diagonal ``F`` cannot say so, and an ``F88`` (``etadot1_dot``, 1/s^2 per sqrt(Hz))
of its own is left to the user (``[fem] F88 = ...``).  Speed, pitch attitude and altitude
(``F11``, ``F33``, ``F11_11``) are kinematic or barely forced by a vertical gust.

Start values: a tenth of the random walk of the measured increments,
``0.1 std(diff z) / sqrt(dt)`` (:func:`~ffad_opt.identify.methods.filter_error.estimate.default_noise`) for alpha and q over all
segments; the relaxation then scales them to the data.

The gust state of :func:`ffad_gust_model` (:data:`GUST_MODELS`):

* ``"dryden"`` (the default): a first-order (Dryden-like) gust with the time constant
  ``L_w / V`` of the atmosphere at the state's own airspeed and altitude (``L_w(h)`` the
  MIL-HDBK-1797 scale length of :func:`ffad_opt.turbulence.length_scale_w_ft`, or a fixed
  ``scale_ft``), written in the normalised state ``w_gn`` (ft/sqrt(s))::

      w_gn_dot = -(V / L_w) w_gn + F12_12 n,     w_g = sqrt(2 V / L_w) w_gn

  so that the stationary rms of ``w_g`` is ``F12_12`` itself: the process-noise entry is the
  Dryden ``sigma_w`` (ft/s), one value for logs flown at different speeds, comparable with
  ``simulate --turbulence SIGMA_W_FPS``.  First order, where the handbook's (and
  :mod:`ffad_opt.turbulence`'s) vertical filter is second order: both spectra fall as
  ``1/omega^2`` above ``V / L_w`` (0.04 rad/s at 40 kt, longer than a 20 s log), and an exact
  two-state form gave the same innovations to the plotted digit (Ljung-Box, docs).
* ``"random-walk"``: ``w_g_dot = F12_12 n`` (ft/s^2/sqrt(Hz)), the model before issue 14,
  kept as an option (``[fem] gust = "random-walk"``) with its exact former behaviour.

With the Dryden gust the initial pitch attitude of every log is estimated too
(``x0_theta[<log>]``, :data:`DRYDEN_X0`): a log that starts in gusty air is not at the calm
equilibrium ``theta = alpha + gamma0`` (in a steady updraft the flight path rises by
``w_g / V``, 0.9 deg at 1 ft/s and 40 kt), and that start error, 10x the attitude noise,
made the alpha and theta innovations of the first seconds the most coloured part of the
record.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ...methods.filter_error.estimate import noise_name

__all__ = ["DEFAULT_NOISE_STATES", "NOISE_UNITS", "GUST_STATE", "DRYDEN_STATE", "GUST_MODELS", "DEFAULT_GUST",
           "GUST_NOISE", "GUST_NOISE_START", "DRYDEN_NOISE_START", "DRYDEN_X0", "gust_state_name",
           "gust_noise_start", "check_gust", "noise_units", "default_ffad_noise", "ffad_gust_model",
           "scale_length_expression", "calm_fem_message", "calm_fem_note"]

#: gust-state forms of :func:`ffad_gust_model` (module doc); the first is the default
GUST_MODELS = ("dryden", "random-walk")
DEFAULT_GUST = "dryden"
#: the random-walk gust state (ft/s, vertical gust velocity, positive up)
GUST_STATE = "w_g"
#: the Dryden gust state, normalised: ``w_g = sqrt(2 V / L_w) w_gn`` (ft/sqrt(s), module doc)
DRYDEN_STATE = "w_gn"
#: the gust's process-noise entry (the 12th state) and its start values: random walk
#: ft/s^2 per sqrt(Hz) (a Dryden gust of sigma_w = 0.3 ft/s at 40 kt, L_w = 1750 ft:
#: ``sigma sqrt(3 V / L_w)``); Dryden: sigma_w itself, ft/s
GUST_NOISE = "F12_12"
GUST_NOISE_START = 0.1
DRYDEN_NOISE_START = 0.5
#: initial states estimated per log besides the gust's with the Dryden gust (module doc)
DRYDEN_X0 = ("theta",)

#: states whose equation has process noise by default (see the module docstring)
DEFAULT_NOISE_STATES = ("alpha", "q")

#: unit of ``F_ii`` (state unit per second per sqrt(Hz)) by state
NOISE_UNITS = {
    "V": "ft/s^2/sqrt(Hz)", "alpha": "rad/s/sqrt(Hz)", "theta": "rad/s/sqrt(Hz)", "q": "rad/s^2/sqrt(Hz)",
    "eta1": "1/s/sqrt(Hz)", "eta2": "1/s/sqrt(Hz)", "eta3": "1/s/sqrt(Hz)",
    "etadot1": "1/s^2/sqrt(Hz)", "etadot2": "1/s^2/sqrt(Hz)", "etadot3": "1/s^2/sqrt(Hz)", "h": "ft/s/sqrt(Hz)",
    GUST_STATE: "ft/s^2/sqrt(Hz)", DRYDEN_STATE: "ft/s",
}


def check_gust(gust: str, scale_ft=None) -> None:
    """Raise an :class:`~ffad_opt.errors.InputError` unless ``gust`` is one of
    :data:`GUST_MODELS` and ``scale_ft`` is None or a positive finite number (ft)."""
    from ffad_opt.errors import InputError

    if gust not in GUST_MODELS:
        raise InputError(f"[fem] gust = {gust!r}: choose {' or '.join(repr(g) for g in GUST_MODELS)}")
    if scale_ft is not None and (isinstance(scale_ft, bool) or not isinstance(scale_ft, (int, float))
                                 or not math.isfinite(scale_ft) or scale_ft <= 0):
        raise InputError(f"[fem] gust_scale_ft = {scale_ft!r}: must be a positive number of feet")
    if scale_ft is not None and gust != "dryden":
        raise InputError("[fem] gust_scale_ft applies to gust = \"dryden\" (a random walk has no scale length)")


def gust_state_name(gust: str) -> str:
    """The gust state of the ``gust`` form (``w_gn`` Dryden, ``w_g`` random walk)."""
    return DRYDEN_STATE if gust == "dryden" else GUST_STATE


def gust_noise_start(gust: str) -> float:
    """Start value of :data:`GUST_NOISE` for the ``gust`` form (in its unit, module doc)."""
    return DRYDEN_NOISE_START if gust == "dryden" else GUST_NOISE_START


def scale_length_expression(h, scale_ft=None):
    """``L_w`` (ft) as a CasADi expression of the altitude ``h`` (ft): the MIL-HDBK-1797 model
    of :func:`ffad_opt.turbulence.length_scale_w_ft` (``L_w = h`` from 10 ft to 1000 ft,
    linear to the 2000 ft value, constant above; equal to it at every altitude), or the
    constant ``scale_ft`` when given."""
    import casadi as ca

    from ffad_opt.turbulence import length_scale_w_ft

    if scale_ft is not None:
        return ca.DM(float(scale_ft))
    lo, l1, l2 = 10.0, length_scale_w_ft(1000.0), length_scale_w_ft(2000.0)
    mid = l1 + (h - 1000.0) * (l2 - l1) / 1000.0
    return ca.if_else(h <= 1000.0, ca.fmax(h, lo), ca.fmin(mid, l2))


def noise_units(states: Sequence[str]) -> dict[str, str]:
    """``{F_ii: unit}`` for the model's states (names of :func:`~ffad_opt.identify.methods.filter_error.estimate.noise_name`)."""
    return {noise_name(i): NOISE_UNITS.get(s, "state unit/s/sqrt(Hz)") for i, s in enumerate(states)}


def default_ffad_noise(states: Sequence[str], outputs: Sequence[str], Zs, dts) -> dict[str, float]:
    """Start values ``{F22: ..., F44: ...}`` for :data:`DEFAULT_NOISE_STATES` from the measured
    ``alpha`` / ``q`` of the logs (``Zs``: per log ``(N, ny)`` in ``outputs`` order; ``dts``
    their time steps): ``0.1 std(diff z) / sqrt(dt)`` pooled over the logs (increments never
    across a log boundary); a state without its measurement gets 1e-3 of its unit."""
    out = {}
    for s in DEFAULT_NOISE_STATES:
        i = list(states).index(s)
        if s in outputs:
            j = list(outputs).index(s)
            inc = np.concatenate([np.diff(np.asarray(Z, float)[:, j]) / math.sqrt(dt) for Z, dt in zip(Zs, dts)])
            v = 0.1 * float(np.std(inc))
        else:
            v = 1e-3
        out[noise_name(i)] = v if v > 0 else 1e-3
    return out


def ffad_gust_model(vehicle, outputs=None, gust: str = DEFAULT_GUST, scale_ft=None):
    """The identification model of :func:`~.family.ffad_model` (thrust input ``thrust_lbf``)
    with a twelfth state, the vertical gust, entering the aerodynamics as ``alpha_g = w_g / V``
    exactly as in the simulation (:func:`ffad_opt.eom.build_gust_functions`).

    ``gust="random-walk"``: the state is ``w_g`` (ft/s, up), ``w_g_dot = F12_12 n`` (the
    Dryden spectrum above ``V / L_w``: ``F = sigma_w sqrt(3 V / L_w)``, 0.34 ft/s^2/sqrt(Hz)
    for 1 ft/s at 40 kt).  ``gust="dryden"``: the state is ``w_gn`` (ft/sqrt(s)),
    ``w_gn_dot = -(V / L_w) w_gn + F12_12 n``, ``w_g = sqrt(2 V / L_w) w_gn`` with ``V``,
    ``h`` the airspeed and altitude states and ``L_w`` :func:`scale_length_expression`
    (``scale_ft``: a fixed scale length), so ``F12_12`` is the gust's rms ``sigma_w`` (ft/s;
    module doc).  With the filter-error method the gust is estimated along the record (the
    filter's state), and its process noise is one parameter that acts on ``alpha_dot``,
    ``q_dot`` and the modal equations with the vehicle's own gust derivatives and their
    correlation."""
    import casadi as ca

    from ffad_opt import atmosphere
    from ffad_opt.eom import INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES, build_gust_functions
    from ffad_opt.vehicle import PARAMETER_NAMES

    from .family import EXTRA_PARAMS, OUTPUTS, check_names
    from ...core.model import OutputErrorModel

    check_gust(gust, scale_ft)
    outputs = OUTPUTS if outputs is None else tuple(outputs)
    check_names(outputs, OUTPUTS, "output")
    eom_name = {"altitude": "h"}
    fw, gw = build_gust_functions(vehicle)
    nx = len(STATE_NAMES)
    x = ca.SX.sym("x", nx + 1)
    u = ca.SX.sym("u", len(INPUT_NAMES))
    p = ca.SX.sym("p", len(PARAMETER_NAMES) + len(EXTRA_PARAMS))
    pv = p[:len(PARAMETER_NAMES)]
    thrust = u[4] + p[len(PARAMETER_NAMES)]  # + thrust_offset, lbf
    if vehicle.thrust_model == "constant-thrust-coefficient":
        V, h = x[STATE_NAMES.index("V")], x[STATE_NAMES.index("h")]
        thrust = thrust / (0.5 * atmosphere.density_slugft3(h) * V ** 2 * pv[PARAMETER_NAMES.index("S_ft2")])
    ue = ca.vertcat(u[:4], thrust)
    xs, wg = x[:nx], x[nx]
    gdot = 0
    if gust == "dryden":
        V, h = x[STATE_NAMES.index("V")], x[STATE_NAMES.index("h")]
        L_w = scale_length_expression(h, scale_ft)
        gdot = -(V / L_w) * x[nx]
        wg = ca.sqrt(2 * V / L_w) * x[nx]
    y_all = gw(xs, ue, pv, wg)
    y = ca.vertcat(*[y_all[OUTPUT_NAMES.index(eom_name.get(o, o))] for o in outputs])
    xdot = ca.vertcat(fw(xs, ue, pv, wg), gdot)
    f = ca.Function("f", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"]).expand()
    g = ca.Function("g", [x, u, p], [y], ["x", "u", "p"], ["y"]).expand()
    return OutputErrorModel("ffad", STATE_NAMES + (gust_state_name(gust),), INPUT_NAMES[:4] + ("thrust_lbf",), outputs,
                            PARAMETER_NAMES + EXTRA_PARAMS, f, g, constants={},
                            defaults={**dict(vehicle.params), "thrust_offset": 0.0})


def calm_fem_message(logs, exc) -> str:
    """The message of a filter-error run whose Riccati equation failed: on a log without (or
    with little) turbulence the gust process noise is not identifiable (it goes to zero, and
    with it the stabilizing filter gain), so the answer is output error."""
    calm = [str(lg.source.name if lg.source is not None else f"log {i + 1}") for i, lg in enumerate(logs)
            if lg.source is not None and "turbulence" not in lg.metadata and "generator" in lg.metadata]
    which = (f"{', '.join(calm)} record{'' if len(calm) > 1 else 's'} no turbulence (no '# turbulence:' line), so "
             if calm else "")
    return (f"--method fem: {which}the gust process noise F12_12 is not identifiable from "
            f"{'these logs' if len(logs) > 1 else 'this log'} (the filter Riccati equation failed: {exc}); "
            "use --method oem for a calm log")


def calm_fem_note(logs) -> str:
    """The note of a filter-error fit whose gust process noise went to its bound 0: the logs
    show no turbulence, so the filter gain is zero and the estimate is output error's."""
    calm = [str(lg.source.name if lg.source is not None else f"log {i + 1}") for i, lg in enumerate(logs)
            if lg.source is not None and "turbulence" not in lg.metadata and "generator" in lg.metadata]
    which = f" ({', '.join(calm)} record{'' if len(calm) > 1 else 's'} no turbulence)" if calm else ""
    return (f"--method fem: the gust process noise F12_12 went to its bound 0{which}: no turbulence is seen, the "
            "filter gain is zero and this is the output-error estimate; use --method oem for a calm log")
