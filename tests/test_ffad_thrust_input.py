"""The FFAD identification model takes the logged thrust in lbf as its input (issue 7 item 1):
it is never divided by a dynamic pressure from the measured, noisy airspeed; the model turns
it into C_T with its own state."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ffad_opt.flightlog import FlightLog, read_log
from ffad_opt.identify.models.aeroelastic.family import ffad_model, log_data
from ffad_opt.vehicle import load_vehicle

LOG = Path(__file__).resolve().parents[1] / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv"


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("ffad")


@pytest.fixture(scope="module")
def log():
    return read_log(LOG)


def test_logged_thrust_is_the_input_whatever_the_airspeed_noise(vehicle, log):
    d = log_data(log, vehicle)
    assert d.thrust_input == "lbf" and d.thrust_logged
    np.testing.assert_array_equal(d.U[:, 4], log.channels["thrust"])
    # a second copy with much noisier airspeed: the inputs do not change at all
    ch = dict(log.channels)
    ch["airspeed"] = ch["airspeed"] + np.random.default_rng(0).normal(0, 3.0, len(log))
    d2 = log_data(FlightLog(log.time_s, ch, dict(log.units_in_file)), vehicle,
                  altitude_ft=d.altitude_ft, airspeed_fps=d.airspeed_fps)
    np.testing.assert_array_equal(d2.U, d.U)


def test_lbf_model_applies_the_logged_force_with_its_own_dynamic_pressure(vehicle):
    from ffad_opt import atmosphere
    from ffad_opt.eom import STATE_NAMES

    m_lbf = ffad_model(vehicle, "lbf")
    m_coef = ffad_model(vehicle, "coef")
    assert m_lbf.inputs[-1] == "thrust_lbf" and m_coef.inputs[-1] == "thrust_coef"
    p = np.array([m_lbf.defaults[k] for k in m_lbf.params], float)
    rng = np.random.default_rng(1)
    for _ in range(3):
        x = np.zeros(len(STATE_NAMES))
        x[STATE_NAMES.index("V")] = rng.uniform(50, 75)
        x[STATE_NAMES.index("alpha")] = rng.uniform(0.02, 0.1)
        x[STATE_NAMES.index("theta")] = rng.uniform(0.0, 0.1)
        x[STATE_NAMES.index("h")] = rng.uniform(1000, 4000)
        T = rng.uniform(0.3, 0.8)
        u = np.array([0, 0, -0.06, 0, T])
        qbar = 0.5 * float(atmosphere.density_slugft3(x[-1])) * x[0] ** 2
        uc = u.copy()
        uc[4] = T / (qbar * vehicle.params["S_ft2"])
        # same state derivative and outputs to round-off (the conversion is the only difference)
        np.testing.assert_allclose(np.asarray(m_lbf.f(x, u, p)).ravel(), np.asarray(m_coef.f(x, uc, p)).ravel(),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.asarray(m_lbf.g(x, u, p)).ravel(), np.asarray(m_coef.g(x, uc, p)).ravel(),
                                   rtol=1e-12, atol=1e-12)


def test_log_without_thrust_keeps_the_held_coefficient(vehicle, log):
    ch = {k: v for k, v in log.channels.items() if k != "thrust"}
    d = log_data(FlightLog(log.time_s, ch, dict(log.units_in_file)), vehicle)
    assert d.thrust_input == "coef" and not d.thrust_logged
    assert np.all(d.U[:, 4] == 0.0)
