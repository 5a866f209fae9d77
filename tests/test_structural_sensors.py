"""Structural accelerometer stations: vehicle data, model outputs, simulate columns, log I/O and
the RAPTRS mapping (issue 8 item 1).

Oracles: rigid-body kinematics of a material point (the station's inertial acceleration by
finite differences of its position along a simulated trajectory, minus gravity, along body z);
central finite differences of the output function; the provenance rules of the vehicle files.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import casadi as ca
import h5py
import numpy as np
import pytest

from ffad_opt.cli import main
from ffad_opt.eom import ACCEL_OUTPUTS, NX, OUTPUT_NAMES, STATE_NAMES, build_model
from ffad_opt.errors import VehicleDataError
from ffad_opt.flightlog import STRUCTURAL_CHANNELS, read_log, write_log
from ffad_opt.raptrs import read_raptrs
from ffad_opt.simulate import NOISE_STD, STRUCTURAL_COLUMNS, STRUCTURAL_NOISE_STD, simulate
from ffad_opt.trim import Trimmer
from ffad_opt.units import G0_FPS2
from ffad_opt.vehicle import N_MODES, STATIONS, load_vehicle

MODES = range(1, N_MODES + 1)


@pytest.fixture(scope="module")
def ffad():
    veh = load_vehicle("ffad")
    model = build_model(veh)
    op = Trimmer(model, veh.elevator).trim(3000.0, 60.0)
    return veh, model, op


def test_names_agree_across_modules():
    """One station list: vehicle STATIONS -> eom outputs accel_<s> -> log channels -> columns."""
    assert ACCEL_OUTPUTS == tuple(f"accel_{s}" for s in STATIONS) == STRUCTURAL_CHANNELS
    assert STRUCTURAL_COLUMNS == tuple(f"{c}_fps2" for c in STRUCTURAL_CHANNELS)
    assert set(ACCEL_OUTPUTS) <= set(OUTPUT_NAMES)


# ----------------------------------------------------------------------------- vehicle data
@pytest.mark.parametrize("name", ["ffad", "ffad-as-printed"])
def test_station_data_present_with_provenance(name):
    """Every station has x, y and three mode deflections with units; the paper gives none of
    them in numbers, so each source says 'assumed' and why."""
    v = load_vehicle(name)
    for s in STATIONS:
        keys = [f"accel_{s}_x_aft_ft", f"accel_{s}_y_ft"] + [f"accel_{s}_deflection{i}" for i in MODES]
        for k in keys:
            assert v.units[k] == "ft", k
            assert v.sources[k].lower().startswith("assumed"), (k, v.sources[k])
    assert v.params["accel_cb_fwd_x_aft_ft"] < 0 < v.params["accel_cb_aft_x_aft_ft"]   # fwd / aft of the cg
    assert v.params["accel_wing_fwd_x_aft_ft"] < v.params["accel_wing_aft_x_aft_ft"]
    assert 0 < v.params["accel_wing_fwd_y_ft"] <= v.params["b_ft"] / 2


def test_centre_body_stations_move_with_the_calibrated_cg():
    """The centre-body deflections are, as their sources say, deflection_cg_i + slope_cg_i x_aft
    of the calibrated vehicle (rigid centre body), to the 4 decimals stored (5e-5 ft).  A
    recalibration that moves the cg values makes this fail: update the station data then."""
    v = load_vehicle("ffad")
    for s in ("cb_fwd", "cb_aft"):
        x = v.params[f"accel_{s}_x_aft_ft"]
        for i in MODES:
            expected = v.params[f"deflection_cg{i}"] + v.params[f"slope_cg{i}"] * x
            assert v.params[f"accel_{s}_deflection{i}"] == pytest.approx(expected, abs=5e-5), (s, i)


def test_wing_stations_follow_the_paper_qualitatively():
    """Sec. 4 / the Table 7 discussion: mode 1 bends the wing up (tips up, negative) with the
    leading edge up (forward station above the aft one); mode 2 is almost pure torsion (the
    two wing stations move in opposite directions); the lift-weighted twist CL_eta_i/CL_alpha
    has the sign of the stored fore-aft difference for every mode."""
    v = load_vehicle("ffad")
    f = {i: v.params[f"accel_wing_fwd_deflection{i}"] for i in MODES}
    a = {i: v.params[f"accel_wing_aft_deflection{i}"] for i in MODES}
    assert f[1] < 0 and a[1] < 0 and f[1] < a[1]
    assert f[2] * a[2] < 0
    for i in MODES:
        twist = (a[i] - f[i]) / (v.params["accel_wing_aft_x_aft_ft"] - v.params["accel_wing_fwd_x_aft_ft"])
        assert np.sign(twist) == np.sign(v.params[f"CL_eta{i}"] / v.params["CL_alpha"]), i


def _extending(tmp_path, body: str) -> Path:
    printed = Path(load_vehicle("ffad-as-printed").path).as_posix()
    p = tmp_path / "v.toml"
    p.write_text(f'[vehicle]\nextends = "{printed}"\nname = "test"\n\n[parameters]\n{body}\n')
    return p


def test_loader_rejects_unknown_station_keys_and_off_span_stations(tmp_path):
    p = _extending(tmp_path, 'accel_cb_mid_x_aft_ft = { value = 0.1, unit = "ft", source = "assumed: test of an unknown key" }')
    with pytest.raises(VehicleDataError, match=r"parameters\.accel_cb_mid_x_aft_ft: unknown parameter name"):
        load_vehicle(p)
    p = _extending(tmp_path, 'accel_wing_fwd_y_ft = { value = 5.5, unit = "ft", source = "assumed: off the 10 ft span" }')
    with pytest.raises(VehicleDataError, match=r"accel_wing_fwd_y_ft = 5.5 is off the span") as exc:
        load_vehicle(p)
    assert str(p) in str(exc.value) and "\n" not in str(exc.value)
    p = _extending(tmp_path, 'accel_wing_aft_deflection2 = { value = 0.3, unit = "ft", shape = "x", source = "assumed: bad key in the entry" }')
    with pytest.raises(VehicleDataError, match="unknown key"):
        load_vehicle(p)


# ----------------------------------------------------------------------------- model outputs
def _jac(model, op):
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u", model.f.size1_in(1))
    f, g = model.f(x, u, op.p), model.g(x, u, op.p)
    J = ca.Function("J", [x, u], [ca.jacobian(f, x), ca.jacobian(f, u), ca.jacobian(g, x), ca.jacobian(g, u)])
    return [np.array(m) for m in J(op.x, op.u)]


def test_linearised_outputs_are_the_lever_arm_and_modal_sums(ffad):
    """Exact CasADi C, D rows of accel_s equal C_az + x_aft A_q + sum_i phi_i A_etadot_i (and the
    same with B for D) to 1e-10: the linear form of the definition, at trim."""
    veh, model, op = ffad
    A, B, C, D = _jac(model, op)
    iq, iaz = STATE_NAMES.index("q"), OUTPUT_NAMES.index("az")
    for s in STATIONS:
        r = OUTPUT_NAMES.index(f"accel_{s}")
        xa = veh.params[f"accel_{s}_x_aft_ft"]
        phi = [veh.params[f"accel_{s}_deflection{i}"] for i in MODES]
        rows = [STATE_NAMES.index(f"etadot{i}") for i in MODES]
        Cref = C[iaz] + xa * A[iq] + sum(ph * A[k] for ph, k in zip(phi, rows))
        Dref = D[iaz] + xa * B[iq] + sum(ph * B[k] for ph, k in zip(phi, rows))
        np.testing.assert_allclose(C[r], Cref, rtol=1e-10, atol=1e-10 * np.abs(C[r]).max())
        np.testing.assert_allclose(D[r], Dref, rtol=1e-10, atol=1e-10 * np.abs(D[r]).max())


def test_output_jacobians_match_finite_differences(ffad):
    """CasADi's C, D rows of the accelerometers against central differences of g (relative step
    1e-6 of each variable's scale): agreement to 1e-6 of the row's largest entry (truncation
    O(h^2) and rounding O(eps/h) both below that)."""
    veh, model, op = ffad
    _, _, C, D = _jac(model, op)
    rows = [OUTPUT_NAMES.index(o) for o in ACCEL_OUTPUTS]

    def g(x, u):
        return np.array(model.g(x, u, op.p)).ravel()[rows]

    for M, base, other, is_x in ((C, op.x, op.u, True), (D, op.u, op.x, False)):
        fd = np.zeros((len(rows), base.size))
        for j in range(base.size):
            h = 1e-6 * max(1.0, abs(base[j]))
            e = np.zeros(base.size)
            e[j] = h
            hi = g(base + e, other) if is_x else g(other, base + e)
            lo = g(base - e, other) if is_x else g(other, base - e)
            fd[:, j] = (hi - lo) / (2 * h)
        for k, r in enumerate(rows):
            np.testing.assert_allclose(M[r], fd[k], rtol=0, atol=1e-6 * np.abs(M[r]).max())


def _station_reading_from_trajectory(res, veh, s):
    """z specific force of the material point of station s, from its inertial trajectory:
    cg velocity V (cos gamma, -sin gamma) (x ahead, z down), offset R(theta) (x_fwd, phi.eta),
    central differences, minus gravity, along the body z axis (sin theta, cos theta)."""
    t, X = res.time_s, res.x
    dt = t[1] - t[0]
    V, alpha, theta = X[:, 0], X[:, 1], X[:, 2]
    gamma = theta - alpha
    vx, vz = V * np.cos(gamma), -V * np.sin(gamma)
    x_fwd = -veh.params[f"accel_{s}_x_aft_ft"]
    z_b = sum(veh.params[f"accel_{s}_deflection{i}"] * X[:, 3 + i] for i in MODES)
    rx = x_fwd * np.cos(theta) + z_b * np.sin(theta)
    rz = -x_fwd * np.sin(theta) + z_b * np.cos(theta)
    ax = (vx[2:] - vx[:-2]) / (2 * dt) + (rx[2:] - 2 * rx[1:-1] + rx[:-2]) / dt**2
    az = (vz[2:] - vz[:-2]) / (2 * dt) + (rz[2:] - 2 * rz[1:-1] + rz[:-2]) / dt**2
    th = theta[1:-1]
    return ax * np.sin(th) + (az - G0_FPS2) * np.cos(th)


@pytest.mark.parametrize("elastic", [False, True], ids=["rigid", "elastic"])
def test_station_acceleration_is_the_kinematics_of_the_material_point(elastic):
    """Pure rigid motion (all generalized forces zero: eta stays 0) gives the lever-arm formula
    az + x_aft qdot; with the modes, the point also moves by phi.eta.  Oracle: finite
    differences of the point's inertial position along a 1000 Hz simulation (smooth multisine
    on delta2, delta3 up to 2 Hz).  Central differences err by O(dt^2): measured 1.2e-4 ft/s^2
    (it quarters at half the step); tolerance 5e-4 ft/s^2 against signals of ~10 ft/s^2, where a
    wrong lever-arm sign or missing modal term would be off by ft/s^2.  Neglected q^2 phi eta
    terms are < 1e-6 ft/s^2 here."""
    veh = load_vehicle("ffad")
    if not elastic:
        veh = veh.with_params({n: 0.0 for n in veh.params if n.startswith("C_Q")}, note="rigid test")
    res = simulate(3000, 60, "multisine", "delta2,delta3", 1.0, 4.0, 1000.0, vehicle=veh, f1_hz=2.0,
                   start_s=0.0, structural_sensors=True)
    eta = res.x[:, 4:7]
    assert (np.abs(eta).max() == 0.0) != elastic and (not elastic or np.abs(eta).max() > 1e-3)
    for s in STATIONS:
        model = res.y[1:-1, OUTPUT_NAMES.index(f"accel_{s}")]
        read = _station_reading_from_trajectory(res, veh, s)
        assert np.ptp(model) > 5.0
        np.testing.assert_allclose(model, read, rtol=0, atol=5e-4, err_msg=s)
    if not elastic:   # and the closed lever-arm formula itself
        qdot = np.gradient(res.x[:, 3], res.time_s)
        azc = res.y[:, OUTPUT_NAMES.index("az")]
        for s in STATIONS:
            ref = azc + veh.params[f"accel_{s}_x_aft_ft"] * qdot
            np.testing.assert_allclose(res.y[2:-2, OUTPUT_NAMES.index(f"accel_{s}")], ref[2:-2], atol=5e-3)


def test_station_outputs_in_turbulence_use_the_gust_state_derivative():
    """In turbulence the logged accelerations are az + x_aft qdot + sum phi_i etaddot_i with qdot,
    etaddot from the *gust* dynamics at each sample (the outputs see the same gust as the
    states; 1e-12), and they differ from the calm-air formula by the gust's share."""
    from ffad_opt.eom import build_gust_functions

    veh = load_vehicle("ffad")
    res = simulate(3000, 60, "doublet", "delta3", 0.5, 3.0, 50.0, vehicle=veh, structural_sensors=True,
                   turbulence_sigma_fps=0.5, seed=4)
    fw, _ = build_gust_functions(veh)
    model = build_model(veh)
    iaz = OUTPUT_NAMES.index("az")
    for k in (0, 40, 149):
        xdot = np.array(fw(res.x[k], res.u[k], res.op.p, res.gust_fps[k])).ravel()
        calm = np.array(model.f(res.x[k], res.u[k], res.op.p)).ravel()
        for s in STATIONS:
            phi = [veh.params[f"accel_{s}_deflection{i}"] for i in MODES]
            xa = veh.params[f"accel_{s}_x_aft_ft"]
            ref = res.y[k, iaz] + xa * xdot[3] + sum(ph * xdot[6 + i] for ph, i in zip(phi, MODES))
            assert res.y[k, OUTPUT_NAMES.index(f"accel_{s}")] == pytest.approx(ref, rel=1e-12, abs=1e-12)
            off = res.y[k, iaz] + xa * calm[3] + sum(ph * calm[6 + i] for ph, i in zip(phi, MODES))
            assert abs(off - ref) > 1e-6


# ----------------------------------------------------------------------------- simulate, logs
def test_simulate_writes_the_columns_and_leaves_the_rest_unchanged(tmp_path):
    """structural_sensors=True adds the four columns (the model outputs; noise 0.02 g drawn after
    the other channels), every other column is bit-identical to the run without the option, and
    the default log has none of them.  The CSV round trip keeps them (ft/s^2, 1e-13)."""
    kw = dict(noise=True, seed=9)
    off = simulate(3000, 60, "3211", "delta3", 1.0, 30.0, 50.0, **kw)
    on = simulate(3000, 60, "3211", "delta3", 1.0, 30.0, 50.0, structural_sensors=True, **kw)
    assert not set(STRUCTURAL_COLUMNS) & set(off.log)
    assert list(on.log)[-4:] == list(STRUCTURAL_COLUMNS)
    for col in off.log:
        np.testing.assert_array_equal(on.log[col], off.log[col])
    for col in STRUCTURAL_COLUMNS:
        np.testing.assert_array_equal(on.clean_log[col], on.y[:, OUTPUT_NAMES.index(col[:-5])])
        e = on.log[col] - on.clean_log[col]
        assert np.std(e) == pytest.approx(STRUCTURAL_NOISE_STD[col], rel=0.1)
    assert STRUCTURAL_NOISE_STD[STRUCTURAL_COLUMNS[0]] == pytest.approx(0.02 * G0_FPS2, rel=1e-15)
    assert all(f"{c}=" in on.metadata["noise"] for c in STRUCTURAL_COLUMNS)
    assert set(NOISE_STD) & set(STRUCTURAL_NOISE_STD) == set()
    log = read_log(on.write(tmp_path / "s.csv"))
    for c in STRUCTURAL_CHANNELS:
        assert log.units_in_file[c] == "fps2"
        np.testing.assert_allclose(log.channels[c], on.log[f"{c}_fps2"], rtol=1e-13)
    # level flight: every accelerometer reads about -g (the trim az)
    calm = simulate(3000, 60, "doublet", "delta3", 0.0, 2.0, 50.0, structural_sensors=True)
    for col in STRUCTURAL_COLUMNS:
        assert calm.log[col][0] == pytest.approx(-G0_FPS2 * math.cos(math.radians(calm.op.as_dict()["alpha_deg"])),
                                                 rel=1e-3)


def test_cli_structural_sensors_and_sidecar(tmp_path, capsys):
    out = tmp_path / "a.csv"
    assert main(["simulate", "--altitude-ft", "3000", "--airspeed-fps", "60", "--maneuver", "doublet",
                 "--amplitude-deg", "1", "--duration-s", "3", "--structural-sensors", "--out", str(out),
                 "--sidecar", str(tmp_path / "a.json")]) == 0
    capsys.readouterr()
    header = next(line for line in out.read_text().splitlines() if not line.startswith("#"))
    assert header.split(",")[-4:] == list(STRUCTURAL_COLUMNS)
    import json

    rec = json.loads((tmp_path / "a.json").read_text())
    assert rec["structural_sensors"] is True and "--structural-sensors" in rec["command"]


def test_flightlog_accepts_si_and_refuses_g(tmp_path):
    t = np.arange(5) * 0.02
    write_log(tmp_path / "a.csv", {"time_s": t, "accel_wing_aft_mps2": np.full(5, -9.80665), "q_degps": t})
    log = read_log(tmp_path / "a.csv")
    assert log.channels["accel_wing_aft"][0] == pytest.approx(-G0_FPS2, rel=1e-15)
    assert "accel_wing_aft_fps2" in (tmp_path / "a.csv").read_text()
    (tmp_path / "b.csv").write_text("time_s,accel_cb_fwd_g\n0,1\n0.02,1\n")
    with pytest.raises(Exception, match=r"unknown unit suffix '_g' for accel_cb_fwd; accepted: _fps2, _mps2"):
        read_log(tmp_path / "b.csv")
    # a log with only structural outputs is a valid log (they are outputs)
    write_log(tmp_path / "c.csv", {"time_s": t, "accel_cb_aft_fps2": -t})
    assert list(read_log(tmp_path / "c.csv").outputs()) == ["accel_cb_aft"]


# ----------------------------------------------------------------------------- RAPTRS
N = 60


def _h5(path, imus):
    k = np.arange(N)
    data = {
        "/Sensors/Fmu/Time_us": (10_000_000 + 20_000 * k).astype(np.uint64),
        "/Sensor-Processing/vIAS_ms": np.full(N, 20.0),
        "/Sensor-Processing/alpha_rad": np.full(N, 0.05),
        "/Sensor-Processing/Pitch_rad": np.full(N, 0.04),
        "/Sensor-Processing/GyroY_rads": np.zeros(N),
        "/Sensor-Processing/AccelZ_mss": np.full(N, -9.80665),
        "/Sensor-Processing/hBaro_m": np.full(N, 100.0),
    }
    for i in range(1, 5):
        for side in "LR":
            data[f"/Control/cmdTE{i}{side}_rad"] = np.zeros(N)
    for name, values in imus.items():
        data[f"/Sensors/Imu/{name}/AccelZ_mss"] = values
        data[f"/Sensors/Imu/{name}/GyroY_rads"] = np.zeros(N)
    with h5py.File(path, "w") as fh:
        for name, values in data.items():
            fh.create_dataset(name, data=np.asarray(values))
    return path


def test_convert_maps_the_imu_accelerometers(tmp_path, capsys):
    """CenterFwd/CenterAft map one to one; the wing stations are the mean of LeftX and RightX
    (the symmetric part); m/s^2 -> ft/s^2; the metadata names the datasets; convert writes the
    columns; a log without the IMUs has no structural channels."""
    k = np.arange(N)
    imus = {"CenterFwd": -9.8 + 0.1 * np.sin(k), "CenterAft": -9.7 + 0.0 * k,
            "LeftFwd": -9.0 + 0.2 * np.cos(k), "RightFwd": -10.0 - 0.2 * np.cos(k),
            "LeftAft": -9.5 + 0.01 * k, "RightAft": -9.5 - 0.01 * k, "LeftMid": np.zeros(N)}
    h5 = _h5(tmp_path / "flt.h5", imus)
    log = read_raptrs(h5)
    ft = 1 / 0.3048
    ch = log.channels
    np.testing.assert_allclose(ch["accel_cb_fwd"], imus["CenterFwd"] * ft, rtol=1e-15)
    np.testing.assert_allclose(ch["accel_cb_aft"], imus["CenterAft"] * ft, rtol=1e-15)
    np.testing.assert_allclose(ch["accel_wing_fwd"], np.full(N, -9.5 * ft), rtol=1e-14)
    np.testing.assert_allclose(ch["accel_wing_aft"], np.full(N, -9.5 * ft), rtol=1e-14)
    md = log.metadata
    assert md["dataset.accel_cb_fwd"] == "/Sensors/Imu/CenterFwd/AccelZ_mss"
    assert md["dataset.accel_wing_fwd"] == "mean(/Sensors/Imu/LeftFwd/AccelZ_mss, /Sensors/Imu/RightFwd/AccelZ_mss)"
    assert log.units_in_file["accel_wing_aft"] == "mps2"
    assert main(["convert", str(h5), "-o", str(tmp_path / "flt.csv")]) == 0
    capsys.readouterr()
    back = read_log(tmp_path / "flt.csv")
    for c in STRUCTURAL_CHANNELS:
        np.testing.assert_allclose(back.channels[c], ch[c], rtol=1e-14)
    # one wing side only: that side alone, and said so
    h5 = _h5(tmp_path / "one.h5", {"RightAft": np.full(N, -9.0)})
    one = read_raptrs(h5)
    assert list(c for c in one.channels if c.startswith("accel")) == ["accel_wing_aft"]
    assert one.metadata["dataset.accel_wing_aft"] == "/Sensors/Imu/RightAft/AccelZ_mss"
    # no IMUs: no structural channels
    none = read_raptrs(_h5(tmp_path / "none.h5", {}))
    assert not any(c.startswith("accel") for c in none.channels)
    # override by key
    h5 = _h5(tmp_path / "other.h5", {"Nose": np.full(N, -9.1)})
    log = read_raptrs(h5, datasets={"accel_cb_fwd": "/Sensors/Imu/Nose/AccelZ_mss"})
    assert log.channels["accel_cb_fwd"][0] == pytest.approx(-9.1 * ft, rel=1e-15)
    assert re.search("accel_wing_fwd_L", str(pytest.raises(Exception, read_raptrs, h5, datasets={"accel_x": "/a"}).value))


# ----------------------------------------------------------------------------- identification
def test_identify_fits_structural_sensors_when_present(tmp_path):
    """A seeded 12 s multisine log (delta2..4, 1 deg, noise, structural sensors) of a truth
    vehicle with omega1 -5 %, zeta1 -30 %, C_Q1_alpha +15 %: identify fits the four
    accelerometers (they are in the fitted outputs and residuals), recovers the three within 3
    Cramer-Rao sigma, and the accelerometers halve the standard errors of omega1 and zeta1
    against the same log without them (measured 0.021 vs 0.042 rad/s, 0.00075 vs 0.0015)."""
    from ffad_opt.flightlog import FlightLog
    from ffad_opt.identify.models.aeroelastic.family import identify_log

    v = load_vehicle("ffad")
    truth = {"omega1": v.params["omega1"] * 0.95, "zeta1": v.params["zeta1"] * 0.7,
             "C_Q1_alpha": v.params["C_Q1_alpha"] * 1.15}
    res = simulate(3000, 60, "multisine", "delta2,delta3,delta4", 1.0, 12.0, 50.0, overrides=truth, noise=True,
                   seed=3, structural_sensors=True)
    log = read_log(res.write(tmp_path / "s.csv"))
    free = tuple(truth)
    with_acc = identify_log(log, v, free)
    assert set(STRUCTURAL_CHANNELS) <= set(with_acc.data.outputs)
    e = with_acc.result
    for i, k in enumerate(free):
        assert abs(e.values[i] - truth[k]) < 3 * e.stderr[i], (k, e.values[i], truth[k], e.stderr[i])
    rigid = FlightLog(log.time_s, {k: x for k, x in log.channels.items() if k not in STRUCTURAL_CHANNELS},
                      log.units_in_file, None, log.metadata)
    without = identify_log(rigid, v, free)
    assert not set(STRUCTURAL_CHANNELS) & set(without.data.outputs)
    for k in ("omega1", "zeta1"):
        i = free.index(k)
        assert e.stderr[i] < 0.7 * without.result.stderr[i], k


def test_identify_cli_fits_them_by_default_and_is_quiet_without(tmp_path, capsys):
    """`ffad-opt identify LOG` (the default problem file) fits the accelerometers of a log that
    has them (residual_rms lists them, ft/s^2) and says nothing about them for a log without."""
    import json

    res = simulate(3000, 60, "3211", "delta3", 1.0, 8.0, 50.0, noise=True, seed=5, structural_sensors=True)
    path = res.write(tmp_path / "a.csv")
    assert main(["identify", str(path), "--free", "Cm_alpha,omega1", "--json"]) in (0, 3)
    d = json.loads(capsys.readouterr().out)
    assert set(STRUCTURAL_CHANNELS) <= set(d["residual_rms"])
    for c in STRUCTURAL_CHANNELS:   # about the 0.02 g sensor noise at the optimum
        assert d["residual_rms"][c] == pytest.approx(0.02 * G0_FPS2, rel=0.2)
        assert d["residual_rms_units"][c] == "ft/s^2"
    plain = simulate(3000, 60, "3211", "delta3", 1.0, 8.0, 50.0, noise=True, seed=5)
    path = plain.write(tmp_path / "b.csv")
    assert main(["identify", str(path), "--free", "Cm_alpha", "--json"]) in (0, 3)
    d = json.loads(capsys.readouterr().out)
    assert not set(STRUCTURAL_CHANNELS) & set(d["residual_rms"])
    assert not any("accel" in n for n in d["notes"])
