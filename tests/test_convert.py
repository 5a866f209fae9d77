"""RAPTRS HDF5 -> CSV flight log conversion (``ffad_opt.raptrs`` and ``ffad-opt convert``)."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from ffad_opt.cli import main
from ffad_opt.errors import FlightLogError
from ffad_opt.flightlog import G0_FPS2, read_log
from ffad_opt.raptrs import read_raptrs

N = 100  # 2 s at 50 Hz
T0_US = 123_456_000


def signals(n=N):
    k = np.arange(n)
    s = {
        "/Sensors/Fmu/Time_us": (T0_US + 20_000 * k).astype(np.uint64),
        "/Sensor-Processing/vIAS_ms": 20.0 + 0.01 * k,
        "/Sensor-Processing/alpha_rad": 0.05 + 0.001 * np.sin(k),
        "/Sensor-Processing/Pitch_rad": 0.04 + 0.0005 * k,
        "/Sensor-Processing/GyroY_rads": 0.1 * np.cos(k),
        "/Sensor-Processing/AccelZ_mss": -9.80665 + 0.1 * np.sin(k),
        "/Sensor-Processing/hBaro_m": 100.0 + 0.1 * k,
        "/Control/cmdMotor_nd": np.full(n, 0.55),
        # other datasets a real log carries
        "/Sensors/Fmu/Mpu9250/GyroY_rads": 0.1 * np.cos(k) + 0.01,
        "/Sensors/Fmu/Mpu9250/AccelZ_mss": -9.7 + 0.1 * np.sin(k),
        "/Sensor-Processing/Altitude_m": 250.0 + 0.1 * k,
        "/Control/cmdElev_rad": np.zeros(n),
    }
    for i in range(1, 5):
        s[f"/Control/cmdTE{i}L_rad"] = 0.01 * i + 0.002 * np.sin(k)
        s[f"/Control/cmdTE{i}R_rad"] = 0.01 * i - 0.002 * np.sin(k) + 0.004
    return s


def make_h5(path: Path, drop=(), replace=None, shape_1xn=False) -> Path:
    data = signals()
    data.update(replace or {})
    with h5py.File(path, "w") as fh:
        for name, values in data.items():
            if name in drop:
                continue
            values = np.asarray(values)
            fh.create_dataset(name, data=values.reshape(1, -1) if shape_1xn else values)
    return path


@pytest.fixture
def h5file(tmp_path):
    return make_h5(tmp_path / "flt05.h5")


def test_read_raptrs_values(h5file):
    s = signals()
    log = read_raptrs(h5file)
    assert len(log) == N
    assert log.time_s[0] == pytest.approx(123.456, rel=1e-15)
    assert log.sample_rate_hz == pytest.approx(50.0, rel=1e-9) and log.is_uniform
    ch = log.channels
    assert list(ch) == [
        "delta1", "delta2", "delta3", "delta4", "throttle",
        "airspeed", "alpha", "theta", "q", "az", "altitude",
    ]
    for i in range(1, 5):
        expected = 0.5 * (s[f"/Control/cmdTE{i}L_rad"] + s[f"/Control/cmdTE{i}R_rad"])
        np.testing.assert_allclose(ch[f"delta{i}"], expected, rtol=0, atol=1e-17)
        np.testing.assert_allclose(ch[f"delta{i}"], 0.01 * i + 0.002, rtol=1e-12)
    # indicated -> true airspeed with the logged altitude: TAS = IAS / sqrt(sigma(h))
    from ffad_opt.atmosphere import density_ratio

    sigma = density_ratio(s["/Sensor-Processing/hBaro_m"] / 0.3048)
    np.testing.assert_allclose(ch["airspeed"], s["/Sensor-Processing/vIAS_ms"] / 0.3048 / np.sqrt(sigma), rtol=1e-14)
    assert ch["airspeed"][0] == pytest.approx(65.61679790026247 / math.sqrt(sigma[0]), rel=1e-14)
    assert 1.0048 < math.sqrt(1 / sigma[0]) < 1.0049   # USSA1976 at 100 m: sigma = 0.99044
    assert "IAS/sqrt(sigma(h))" in log.metadata["airspeed_conversion"]
    np.testing.assert_array_equal(ch["alpha"], s["/Sensor-Processing/alpha_rad"])
    np.testing.assert_array_equal(ch["theta"], s["/Sensor-Processing/Pitch_rad"])
    np.testing.assert_array_equal(ch["q"], s["/Sensor-Processing/GyroY_rads"])  # processed, not raw
    assert ch["az"][0] == pytest.approx(-G0_FPS2, rel=1e-15)
    np.testing.assert_allclose(ch["altitude"], s["/Sensor-Processing/hBaro_m"] / 0.3048, rtol=1e-15)
    np.testing.assert_array_equal(ch["throttle"], 0.55)
    assert log.units_in_file["airspeed"] == "mps" and log.units_in_file["az"] == "mps2"
    md = log.metadata
    assert md["source"] == "flt05.h5" and len(md["source_sha256"]) == 64
    assert md["dataset.time_s"] == "/Sensors/Fmu/Time_us"
    assert md["dataset.delta2"] == "mean(/Control/cmdTE2L_rad, /Control/cmdTE2R_rad)"
    assert md["dataset.q"] == "/Sensor-Processing/GyroY_rads"
    assert md["dataset.altitude"] == "/Sensor-Processing/hBaro_m"


def test_convert_cli_round_trip(h5file, tmp_path, capsys):
    before = h5file.read_bytes()
    out = tmp_path / "flt05.csv"
    assert main(["convert", str(h5file), "-o", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert f"wrote {out}: 100 samples" in stdout and "50 Hz" in stdout
    assert h5file.read_bytes() == before
    lines = out.read_text().splitlines()
    header = next(l for l in lines if not l.startswith("#"))
    assert header == (
        "time_s,delta1_deg,delta2_deg,delta3_deg,delta4_deg,throttle_nd,airspeed_fps,"
        "alpha_deg,theta_deg,q_degps,nz_g,altitude_ft"
    )
    assert "# source: flt05.h5" in lines
    assert any(l.startswith("# converter: ffad-opt ") for l in lines)
    first = dict(zip(header.split(","), map(float, lines[lines.index(header) + 1].split(","))))
    assert first["time_s"] == 123.456
    assert first["delta1_deg"] == pytest.approx(math.degrees(0.012), rel=1e-13)
    from ffad_opt.atmosphere import density_ratio

    assert first["airspeed_fps"] == pytest.approx(20.0 / 0.3048 / math.sqrt(density_ratio(100.0 / 0.3048)), rel=1e-14)
    assert first["nz_g"] == pytest.approx(1.0, rel=1e-15)
    assert first["altitude_ft"] == pytest.approx(100.0 / 0.3048, rel=1e-15)
    assert first["q_degps"] == pytest.approx(math.degrees(0.1), rel=1e-15)

    back = read_log(out)
    direct = read_raptrs(h5file)
    np.testing.assert_array_equal(back.time_s, direct.time_s)
    for name, values in direct.channels.items():
        np.testing.assert_allclose(back.channels[name], values, rtol=1e-14, atol=1e-16)
    assert back.metadata["dataset.q"] == "/Sensor-Processing/GyroY_rads"


def test_convert_refuses_existing_output_and_input(h5file, tmp_path, capsys):
    out = tmp_path / "o.csv"
    out.write_text("keep me")
    assert main(["convert", str(h5file), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists; use --force" in err
    assert out.read_text() == "keep me"
    assert main(["convert", str(h5file), "-o", str(out), "--force"]) == 0
    assert read_log(out).channels["alpha"].size == N
    capsys.readouterr()
    before = h5file.read_bytes()
    assert main(["convert", str(h5file), "-o", str(h5file), "--force"]) == 2
    assert "output is the input file" in capsys.readouterr().err
    assert h5file.read_bytes() == before


def test_default_output_name(h5file, capsys):
    assert main(["convert", str(h5file)]) == 0
    assert h5file.with_suffix(".csv").is_file()


def test_missing_required_dataset_named(tmp_path, capsys):
    h5 = make_h5(tmp_path / "a.h5", drop=("/Control/cmdTE3R_rad",))
    with pytest.raises(FlightLogError, match=r"missing required dataset /Control/cmdTE3R_rad"):
        read_raptrs(h5)
    h5 = make_h5(tmp_path / "b.h5", drop=("/Sensors/Fmu/Time_us",))
    with pytest.raises(FlightLogError, match=r"/Sensors/Fmu/Time_us or /Sensors/Fmu/Time_s"):
        read_raptrs(h5)
    h5 = make_h5(tmp_path / "c.h5", drop=("/Sensor-Processing/vIAS_ms",))
    assert main(["convert", str(h5), "-o", str(tmp_path / "c.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing required dataset /Sensor-Processing/vIAS_ms" in err
    assert not (tmp_path / "c.csv").exists()


def test_optional_datasets_and_fallbacks(tmp_path):
    h5 = make_h5(
        tmp_path / "a.h5",
        drop=(
            "/Sensor-Processing/hBaro_m", "/Control/cmdMotor_nd",
            "/Sensor-Processing/GyroY_rads", "/Sensor-Processing/AccelZ_mss",
        ),
    )
    with pytest.raises(FlightLogError, match="indicated airspeed.*no altitude"):
        read_raptrs(h5)
    log = read_raptrs(h5, ias_altitude_ft=0.0)   # sea level: TAS = IAS
    np.testing.assert_allclose(log.channels["airspeed"], signals()["/Sensor-Processing/vIAS_ms"] / 0.3048, rtol=1e-14)
    assert "altitude" not in log.channels and "throttle" not in log.channels
    np.testing.assert_array_equal(log.channels["q"], signals()["/Sensors/Fmu/Mpu9250/GyroY_rads"])
    assert log.metadata["dataset.az"] == "/Sensors/Fmu/Mpu9250/AccelZ_mss"


def test_search_by_name_and_ambiguity(tmp_path):
    s = signals()
    h5 = make_h5(
        tmp_path / "a.h5",
        drop=("/Sensors/Fmu/Time_us", "/Sensor-Processing/GyroY_rads", "/Sensors/Fmu/Mpu9250/GyroY_rads"),
        replace={
            "/Sensors/Clock/Time_s": s["/Sensors/Fmu/Time_us"] * 1e-6,
            "/Sensors/Imu/Left/GyroY_rads": np.zeros(N),
        },
    )
    log = read_raptrs(h5)
    assert log.metadata["dataset.time_s"] == "/Sensors/Clock/Time_s"
    assert log.metadata["dataset.q"] == "/Sensors/Imu/Left/GyroY_rads"
    assert log.time_s[0] == pytest.approx(123.456)
    with h5py.File(h5, "a") as fh:
        fh.create_dataset("/Sensors/Imu/Right/GyroY_rads", data=np.ones(N))
    with pytest.raises(FlightLogError, match=r"ambiguous q: .*--dataset q=PATH"):
        read_raptrs(h5)
    log = read_raptrs(h5, datasets={"q": "/Sensors/Imu/Right/GyroY_rads"})
    np.testing.assert_array_equal(log.channels["q"], 1.0)


def test_dataset_override_cli(h5file, tmp_path, capsys):
    out = tmp_path / "o.csv"
    argv = ["convert", str(h5file), "-o", str(out), "--dataset", "altitude=/Sensor-Processing/Altitude_m"]
    assert main(argv) == 0
    np.testing.assert_allclose(read_log(out).channels["altitude"][0], 250.0 / 0.3048, rtol=1e-15)
    assert main(["convert", str(h5file), "-o", str(out), "--force", "--dataset", "q=/No/Such"]) == 2
    assert "missing dataset /No/Such" in capsys.readouterr().err
    assert main(["convert", str(h5file), "-o", str(out), "--force", "--dataset", "beta=/X"]) == 2
    assert "unknown dataset override 'beta'" in capsys.readouterr().err


def test_window_and_gap(tmp_path):
    t = signals()["/Sensors/Fmu/Time_us"].copy()
    t[60:] += 1_000_000  # 1 s drop-out after sample 60
    h5 = make_h5(tmp_path / "gap.h5", replace={"/Sensors/Fmu/Time_us": t})
    with pytest.raises(FlightLogError, match=r"gap in time_s before sample 61 \(t=125.656 s\).*resample"):
        read_raptrs(h5)
    part = read_raptrs(h5, end_s=124.0)
    assert len(part) == 28 and part.metadata["window_s"] == "..124.0"
    with pytest.raises(FlightLogError, match="0 samples in the window"):
        read_raptrs(h5, start_s=500.0)


def test_shapes_lengths_and_bad_values(tmp_path):
    log = read_raptrs(make_h5(tmp_path / "a.h5", shape_1xn=True))
    assert len(log) == N
    h5 = make_h5(tmp_path / "b.h5", replace={"/Sensor-Processing/Pitch_rad": np.zeros(N - 1)})
    with pytest.raises(FlightLogError, match=r"dataset /Sensor-Processing/Pitch_rad has 99 samples"):
        read_raptrs(h5)
    alpha = signals()["/Sensor-Processing/alpha_rad"].copy()
    alpha[7] = np.nan
    h5 = make_h5(tmp_path / "c.h5", replace={"/Sensor-Processing/alpha_rad": alpha})
    with pytest.raises(FlightLogError, match=r"/Sensor-Processing/alpha_rad has a non-finite value \(nan\) at sample 8"):
        read_raptrs(h5)


def test_not_hdf5(tmp_path, capsys):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises(FlightLogError, match="not an HDF5 file"):
        read_raptrs(junk)
    assert main(["convert", str(junk), "-o", str(tmp_path / "j.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an HDF5 file" in err
    junk_csv = tmp_path / "junk.csv"
    junk_csv.write_bytes(b"\x00\x01garbage" * 10)
    assert main(["convert", str(junk_csv), "-o", str(tmp_path / "j.csv")]) == 2
    assert "binary data" in capsys.readouterr().err  # not HDF5, not .h5: read as a CSV log


def test_command_module_imports_nothing_heavy():
    code = (
        "import sys, ffad_opt.commands.convert as c; "
        "assert c.HELP and callable(c.run) and callable(c.add_arguments); "
        "heavy = [m for m in ('numpy', 'pandas', 'h5py', 'casadi') if m in sys.modules]; "
        "assert not heavy, heavy"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------- the writer and the sample log
REPO = Path(__file__).resolve().parents[1]
SAMPLE_H5 = REPO / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3_raptrs.h5"


def test_write_raptrs_round_trip(h5file, tmp_path):
    """write_raptrs is the inverse of read_raptrs: the read log written and read again gives the
    same channels (tolerance: the IAS <-> TAS factor sqrt(sigma) applied twice, a few ulp)."""
    from ffad_opt.raptrs import raptrs_datasets, write_raptrs

    log = read_raptrs(h5file)
    out = write_raptrs(tmp_path / "again.h5", log, {"generator": "test"})
    back = read_raptrs(out)
    np.testing.assert_array_equal(back.time_s, log.time_s)   # integer microseconds, exact at 50 Hz
    assert list(back.channels) == list(log.channels)
    for name, values in log.channels.items():
        np.testing.assert_allclose(back.channels[name], values, rtol=1e-14, atol=1e-17, err_msg=name)
    with h5py.File(out, "r") as fh:
        assert fh.attrs["generator"] == "test"
        assert fh["/Sensors/Fmu/Time_us"].dtype == np.uint64
        # both sides of a pair hold the symmetric value
        np.testing.assert_array_equal(fh["/Control/cmdTE2L_rad"][()], fh["/Control/cmdTE2R_rad"][()])
    assert set(raptrs_datasets(log)) == {
        "/Sensors/Fmu/Time_us", *(f"/Control/cmdTE{i}{s}_rad" for i in range(1, 5) for s in "LR"),
        "/Control/cmdMotor_nd", "/Sensor-Processing/vIAS_ms", "/Sensor-Processing/alpha_rad",
        "/Sensor-Processing/Pitch_rad", "/Sensor-Processing/GyroY_rads", "/Sensor-Processing/AccelZ_mss",
        "/Sensor-Processing/Alt_m"}


def test_write_raptrs_refuses_a_log_without_a_required_channel(tmp_path):
    from ffad_opt.flightlog import FlightLog
    from ffad_opt.raptrs import write_raptrs

    log = FlightLog(np.arange(3) * 0.02, {"alpha": np.zeros(3), "q": np.zeros(3)})
    with pytest.raises(FlightLogError, match="without delta1, delta2, delta3, delta4, airspeed, theta, az, altitude"):
        write_raptrs(tmp_path / "x.h5", log)
    assert not (tmp_path / "x.h5").exists()


def test_committed_sample_converts_and_matches_its_sidecar(tmp_path):
    """The sample data/flighttest/*_raptrs.h5: its sidecar's hash, 251 samples (5 s at 50 Hz), the
    14 channels, and the simulated values (the sidecar's trim: elevator -3.667 deg before the
    3-2-1-1 at 1 s; airspeed near 60 ft/s after IAS -> TAS)."""
    import hashlib
    import json

    side = json.loads(SAMPLE_H5.with_suffix(".json").read_text())
    assert side["log_sha256"] == hashlib.sha256(SAMPLE_H5.read_bytes()).hexdigest()
    log = read_raptrs(SAMPLE_H5)
    assert len(log) == side["simulated_log"]["samples"] == 251
    assert list(log.channels) == ["delta1", "delta2", "delta3", "delta4", "airspeed", "alpha", "theta", "q", "az",
                                  "altitude", "accel_cb_fwd", "accel_cb_aft", "accel_wing_fwd", "accel_wing_aft"]
    trim_d3 = math.radians(side["simulated_log"]["trim"]["controls_deg"]["delta3"])
    np.testing.assert_allclose(log.channels["delta3"][log.time_s < 1.0], trim_d3, rtol=1e-15)
    assert abs(np.mean(log.channels["airspeed"][log.time_s < 1.0]) - 60.0) < 0.3   # noise 0.3 ft/s per sample
    out = tmp_path / "sample.csv"
    assert main(["convert", str(SAMPLE_H5), "--out", str(out)]) == 0
    back = read_log(out)
    for name, values in log.channels.items():
        np.testing.assert_allclose(back.channels[name], values, rtol=1e-14, atol=1e-16, err_msg=name)


def test_sample_script_reproduces_the_committed_sample():
    """scripts/make_raptrs_sample.py --check regenerates the sample (simulate with its recorded
    seed, write_raptrs) and compares the converted values: identical (max difference 0)."""
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "make_raptrs_sample.py"), "--check"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "max difference 0 ok" in proc.stdout
