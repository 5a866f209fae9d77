"""What a log's pitch attitude and pitch rate measure follows the vehicle file ([vehicle] imu):
the FFAD's are the mean-axes theta and q (its paper's model, unchanged); Geri's IMU sits on
the centre body, so its gyro reads q + sum slope_cg_i etadot_i (../shared/data/geri/README.md,
"Outputs"), in simulate's logs and in the identification model alike."""

from __future__ import annotations

import numpy as np
import pytest

from ffad_opt.errors import VehicleDataError
from ffad_opt.vehicle import IMU_KINDS, load_vehicle


def _geri_flight():
    from ffad_opt.simulate import simulate

    return simulate(1000.0, 75.46, "doublet", ("delta_mid",), 1.0, duration_s=2.0, rate_hz=100.0,
                    start_s=0.5, pulse_s=0.2, noise=False, vehicle="geri")


def test_vehicles_declare_their_imu():
    assert load_vehicle("ffad").imu == "mean-axes" and load_vehicle("geri").imu == "centre-body"
    assert IMU_KINDS["centre-body"] == ("theta_cg", "q_cg")


def test_geri_log_pitch_rate_is_the_gyro_signal():
    """The log's q_degps = degrees(q + sum_i slope_cg_i etadot_i) from the simulated states, to
    1e-9 deg/s (the same numbers, written and read back as floats); the modal part is not small
    (so the test can fail): above 1 % of the rigid q range during the doublet."""
    r = _geri_flight()
    veh = load_vehicle("geri")
    n = veh.n_modes
    q, etadot = r.x[:, 3], r.x[:, 4 + n:4 + 2 * n]
    slopes = np.array([veh.params[f"slope_cg{i}"] for i in range(1, n + 1)])
    gyro = q + etadot @ slopes
    np.testing.assert_allclose(r.clean_log["q_degps"], np.degrees(gyro), rtol=0, atol=1e-9)
    theta_imu = r.x[:, 2] + r.x[:, 4:4 + n] @ slopes
    np.testing.assert_allclose(r.clean_log["theta_deg"], np.degrees(theta_imu), rtol=0, atol=1e-9)
    assert np.max(np.abs(etadot @ slopes)) > 0.01 * np.ptp(q)


def test_identification_model_uses_the_vehicle_imu():
    """identify's FFAD-family model maps the log channels theta, q to the vehicle's IMU outputs."""
    import casadi as ca

    from ffad_opt.identify.models.aeroelastic.family import ffad_model

    veh = load_vehicle("geri")
    m = ffad_model(veh, outputs=("theta", "q"))
    x = np.zeros(len(m.states))
    x[2], x[3] = 0.01, 0.02
    n = veh.n_modes
    x[4:4 + n] = 0.001 * np.arange(1, n + 1)
    x[4 + n:4 + 2 * n] = 0.01 * np.arange(1, n + 1)
    p = [m.defaults[k] for k in m.params]
    y = np.array(ca.DM(m.g(x, np.zeros(len(m.inputs)), p))).ravel()
    slopes = np.array([veh.params[f"slope_cg{i}"] for i in range(1, n + 1)])
    assert y[0] == pytest.approx(0.01 + x[4:4 + n] @ slopes, abs=1e-15)
    assert y[1] == pytest.approx(0.02 + x[4 + n:4 + 2 * n] @ slopes, abs=1e-15)


def test_unknown_imu_is_one_error(tmp_path):
    src = load_vehicle("geri").path     # a vehicle file that extends nothing
    text = open(src, encoding="utf-8").read()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('imu = "centre-body"', 'imu = "wingtip"', 1))
    with pytest.raises(VehicleDataError, match=r"vehicle.imu = 'wingtip': choose 'mean-axes' or 'centre-body'"):
        load_vehicle(bad)
