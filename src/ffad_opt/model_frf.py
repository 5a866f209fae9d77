"""The frequency response of a linear(ised) vehicle at a record's condition, as the record sees it.

Model response
    :func:`state_space_frf` evaluates ``C (j w I - A)^-1 B + D``; :func:`model_frf` linearises a
    vehicle (:mod:`ffad_opt.eom`) at the level trim of the record's condition with its servo and
    sensor-filter elements (:mod:`ffad_opt.timing`, exact CasADi Jacobians of the augmented
    model) and applies each delay exactly, ``e^{-j w tau}`` (the identification uses its Pade
    approximant, whose phase error at Nyquist is at most ``timing.PADE_TOL_RAD``).
    :func:`hold_factor` is the sampled-data factor between the record's input samples and the
    continuous model: ``foh`` (linear interpolation between samples, what ``simulate`` flies and
    ``identify`` assumes) ``sum_n H(f + n f_s) sinc^2((f + n f_s)/f_s)`` (images ``|n| <= 10``),
    ``zoh`` ``sinc(f/f_s) e^{-j pi f/f_s}``, ``none``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from ffad_opt.errors import InputError

__all__ = ["HOLDS", "IMAGES", "state_space_frf", "hold_factor", "sampled_frf", "model_output_psd", "ModelFRF",
           "model_frf"]

HOLDS = ("foh", "zoh", "none")
IMAGES = 10
"""Images ``|n| <= IMAGES`` summed in the sampled-data response of :func:`sampled_frf`."""


def state_space_frf(A, B, C, D, f_hz) -> np.ndarray:
    """``C (j 2 pi f I - A)^-1 B + D`` at ``f_hz``: (nf, p, m)."""
    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C, D))
    n = A.shape[0]
    s = 2j * np.pi * np.asarray(f_hz, float)
    eye = np.eye(n)
    X = np.linalg.solve(s[:, None, None] * eye - A, np.broadcast_to(B, (s.size,) + B.shape))
    return np.einsum("ij,fjk->fik", C, X) + D


def hold_factor(f_hz, fs_hz: float, hold: str) -> np.ndarray:
    """The hold's factor at ``f_hz`` (no images): foh ``sinc^2``, zoh ``sinc e^{-j pi f/fs}``, none 1."""
    x = np.asarray(f_hz, float) / fs_hz
    if hold == "foh":
        return np.sinc(x) ** 2 + 0j
    if hold == "zoh":
        return np.sinc(x) * np.exp(-1j * np.pi * x)
    if hold == "none":
        return np.ones_like(x) + 0j
    raise InputError(f"hold {hold!r}: choose one of {', '.join(HOLDS)}")


def sampled_frf(H_of: Callable[[np.ndarray], np.ndarray], f_hz, fs_hz: float, hold: str) -> np.ndarray:
    """The response a record sampled at ``fs_hz`` sees of the continuous ``H_of(f) -> (nf, p, m)``
    driven through ``hold`` from the input samples: ``sum_|n|<=IMAGES H(f + n fs) hold(f + n fs)``
    (``none``: ``H(f)`` itself)."""
    f_hz = np.asarray(f_hz, float)
    if hold == "none":
        return H_of(f_hz)
    out = 0
    for k in range(-IMAGES, IMAGES + 1):
        fk = f_hz + k * fs_hz
        out = out + _at(H_of, fk) * hold_factor(fk, fs_hz, hold)[:, None, None]
    return out


def _at(H_of, f):
    """``H(f)`` for signed ``f`` (real system: ``H(-f) = conj H(f)``)."""
    H = H_of(np.abs(f))
    return np.where((f < 0)[:, None, None], np.conj(H), H)


def model_output_psd(Hm: np.ndarray, Suu: np.ndarray) -> np.ndarray:
    """Auto-spectra of the model outputs driven by inputs of cross-spectral matrix ``Suu``:
    ``diag(H S_uu H^H)``, (nf, p)."""
    return np.einsum("fij,fjk,fik->fi", Hm, Suu, np.conj(Hm)).real


@dataclass(frozen=True)
class ModelFRF:
    """The linear model of a vehicle at a record's condition: ``A, B, C, D`` of the selected
    ``outputs`` (eom names) from the selected ``inputs`` (augmented by the servo / filter states),
    the exact delays (s) per input and output, and what it is (``description``, ``timing``)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple
    outputs: tuple
    input_delay_s: np.ndarray
    output_delay_s: np.ndarray
    description: str
    timing: str
    condition: Mapping

    def response(self, f_hz) -> np.ndarray:
        """Continuous-time response at ``f_hz`` (nf, p, m), delays included."""
        f_hz = np.asarray(f_hz, float)
        H = state_space_frf(self.A, self.B, self.C, self.D, f_hz)
        w = 2 * np.pi * f_hz
        return (H * np.exp(-1j * w[:, None, None] * self.output_delay_s[None, :, None])
                * np.exp(-1j * w[:, None, None] * self.input_delay_s[None, None, :]))

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)


def _describe(pl, delays, values) -> str:
    from ffad_opt import timing

    parts = [] if pl.empty else [timing.describe(pl, values)]
    by = {}
    for e in delays:
        by.setdefault((e.params[0], e.side), []).append(e.target)
    parts += [f"exact delay e^(-j w tau) on {','.join(t)} ({name}={values[name]:g} s)" for (name, _), t in by.items()]
    return "; ".join(parts) or "none"


def model_frf(vehicle, altitude_ft: float, airspeed_fps: float, inputs: Sequence[str], outputs: Sequence[str],
              timing_values: Mapping[str, float] | None = None, commands: bool = False) -> ModelFRF:
    """The linearised ``vehicle`` at its level trim at (``altitude_ft``, ``airspeed_fps``), from the
    surfaces ``inputs`` to the eom outputs ``outputs``, with the timing elements of
    ``timing_values`` (default the vehicle's ``[timing]``; the input ones only when the surface
    columns are ``commands``, as in identify)."""
    import casadi as ca

    from ffad_opt import timing
    from ffad_opt.eom import build_model, layout_of
    from ffad_opt.trim import Trimmer

    lay = layout_of(vehicle)
    bad = [i for i in inputs if i not in vehicle.surfaces]
    if bad:
        raise InputError(f"input(s) {', '.join(bad)} are not surfaces of vehicle {vehicle.name} "
                         f"({', '.join(vehicle.surfaces)})")
    bad = [o for o in outputs if o not in lay.output_names]
    if bad:
        raise InputError(f"output(s) {', '.join(bad)} are not outputs of vehicle {vehicle.name}")
    model = build_model(vehicle)
    op = Trimmer(model, vehicle.elevator).trim(float(altitude_ft), float(airspeed_fps), check_limits=False)
    values = dict(getattr(vehicle, "timing", {}) if timing_values is None else timing_values)
    values = timing.check_values(values, vehicle.surfaces, "timing")
    if not commands:
        values = {k: (0.0 if k.startswith(("servo_", "input_delay")) else v) for k, v in values.items()}
    groups = timing.sensor_groups(outputs)
    full = timing.plan(values, vehicle.surfaces, groups, nyquist_radps=1.0)  # the order is not used
    delays = [e for e in full.elements if e.kind == "delay"]
    pl = timing.Plan(tuple(e for e in full.elements if e.kind != "delay"))
    aug = timing.augment(model.f, model.g, pl, lay.input_names, lay.output_names)
    p = np.concatenate([np.asarray(op.p, float).ravel(), [values[n] for n in pl.param_names]])
    x0 = timing.steady_state(aug, op.x, op.u, p)
    nx = x0.size
    x, uu = ca.SX.sym("x", nx), ca.SX.sym("u", lay.nu)
    jac = ca.Function("frf_jac", [x, uu], [ca.jacobian(aug.f(x, uu, p), x), ca.jacobian(aug.f(x, uu, p), uu),
                                           ca.jacobian(aug.g(x, uu, p), x), ca.jacobian(aug.g(x, uu, p), uu)])
    A, B, C, D = (np.array(M) for M in jac(x0, np.asarray(op.u, float)))
    ii = [lay.input_names.index(i) for i in inputs]
    oi = [lay.output_names.index(o) for o in outputs]
    tau_in = np.array([sum(values[e.params[0]] for e in delays if e.side == "input" and e.target == i)
                       for i in inputs])
    tau_out = np.array([sum(values[e.params[0]] for e in delays if e.side == "output" and e.target == o)
                        for o in outputs])
    desc = (f"{vehicle.name} linearised at the level trim, {op.altitude_ft:g} ft, {op.airspeed_fps:.4g} ft/s "
            f"({nx} states)")
    return ModelFRF(A, B[:, ii], C[oi, :], D[np.ix_(oi, ii)], tuple(inputs), tuple(outputs), tau_in, tau_out,
                    desc, _describe(pl, delays, values),
                    {"altitude_ft": float(op.altitude_ft), "airspeed_fps": float(op.airspeed_fps)})
