"""``ffad_opt.maneuvers``, ``ffad_opt.simulate`` and ``ffad-opt simulate``; the committed logs."""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from ffad_opt import maneuvers
from ffad_opt.cli import main
from ffad_opt.eom import OUTPUT_NAMES
from ffad_opt.errors import InputError
from ffad_opt.flightlog import G0_FPS2, read_log
from ffad_opt.simulate import LOG_COLUMNS, NOISE_STD, SimulationDivergedError, Simulator, simulate

ROOT = Path(__file__).resolve().parents[1]
FLIGHTTEST = ROOT / "data" / "flighttest"
SIDECARS = sorted(p for p in FLIGHTTEST.glob("*.json")   # simulate's sidecars (not the RAPTRS sample's record)
                  if not json.loads(p.read_text(encoding="utf-8")).get("format", "").startswith("RAPTRS"))


@pytest.fixture(scope="module")
def sim50():
    """A reusable simulator of the default vehicle at 50 Hz (built once for speed)."""
    from ffad_opt.eom import build_model
    from ffad_opt.vehicle import load_vehicle

    return Simulator(build_model(load_vehicle("ffad")), 50.0)


# ------------------------------------------------------------------ manoeuvres
T50 = np.arange(0, 20.0 + 1e-9, 0.02)


def test_doublet_shape():
    d = np.degrees(maneuvers.doublet(T50, 2.0, pulse_s=0.2, start_s=1.0))
    assert np.all(d[T50 < 1.0 - 1e-9] == 0)
    assert np.all(d[(T50 >= 1.0 - 1e-9) & (T50 < 1.2 - 1e-9)] == 2.0)
    assert np.all(d[(T50 >= 1.2 - 1e-9) & (T50 < 1.4 - 1e-9)] == -2.0)
    assert np.all(d[T50 >= 1.4 - 1e-9] == 0)
    assert np.count_nonzero(d > 0) == 10 and np.count_nonzero(d < 0) == 10


def test_3211_shape():
    d = np.degrees(maneuvers.three_two_one_one(T50, 1.5, dt_s=0.16, start_s=1.0))
    nz = d[d != 0]
    # 3, 2, 1, 1 units of 8 samples, alternating sign, starting positive
    runs = np.split(nz, np.nonzero(np.diff(np.sign(nz)))[0] + 1)
    assert [len(r) for r in runs] == [24, 16, 8, 8]
    assert np.allclose([r[0] for r in runs], [1.5, -1.5, 1.5, -1.5], rtol=1e-14)
    assert np.all(d[T50 < 1.0 - 1e-9] == 0)


def test_multisine_orthogonal_and_peak():
    s = maneuvers.multisine(T50, 1.0, n_surfaces=3, band_hz=(0.1, 8.0), start_s=1.0)
    assert s.shape == (3, T50.size)
    g = s @ s.T
    norm = np.sqrt(np.diag(g))
    r = g / np.outer(norm, norm)
    assert np.max(np.abs(r - np.eye(3))) < 1e-6
    assert np.allclose(np.max(np.abs(s), axis=1), math.radians(1.0))
    assert np.all(s[:, T50 < 1.0 - 1e-9] == 0)
    assert np.all(np.abs(s[:, np.searchsorted(T50, 1.0 - 1e-9)]) < 1e-12)   # starts at zero, no jump
    ks = maneuvers.multisine_harmonics(3, 19.02, (0.1, 8.0), nyquist_hz=25.0)
    assert not set(ks[0]) & set(ks[1]) and not set(ks[1]) & set(ks[2])


def test_chirp_frequency_sweep():
    for sweep in ("linear", "log"):
        c = maneuvers.chirp(T50, 2.0, 0.2, 4.0, sweep=sweep, start_s=1.0)
        assert np.max(np.abs(c)) <= math.radians(2.0) + 1e-15
        assert c[np.searchsorted(T50, 1.0 - 1e-9)] == 0.0 and np.all(c[T50 < 1 - 1e-9] == 0)
        # zero crossings get denser: count sign changes in the first and last quarter of the window
        w = c[T50 >= 1.0]
        q = w.size // 4
        first, last = (np.count_nonzero(np.diff(np.sign(x)) != 0) for x in (w[:q], w[-q:]))
        assert last > 3 * first


def test_generate_errors():
    with pytest.raises(InputError, match="valid maneuvers are doublet, 3211, multisine, chirp"):
        maneuvers.generate("sinewave", T50, ["delta3"], 1.0)
    with pytest.raises(InputError, match="unknown surface"):
        maneuvers.generate("doublet", T50, ["delta7"], 1.0)
    with pytest.raises(InputError, match="use multisine"):
        maneuvers.generate("doublet", T50, ["delta2", "delta3"], 1.0)
    with pytest.raises(InputError, match="after the end of the record"):
        maneuvers.generate("doublet", T50, ["delta3"], 1.0, pulse_s=15.0)
    with pytest.raises(InputError, match="harmonic"):
        maneuvers.generate("multisine", T50, ["delta1", "delta2", "delta3", "delta4"], 1.0, f0_hz=0.1, f1_hz=0.3)
    with pytest.raises(InputError, match="Nyquist"):
        maneuvers.generate("chirp", T50, ["delta3"], 1.0, f0_hz=1.0, f1_hz=30.0)


# ------------------------------------------------------------------ simulation
def test_log_roundtrip(tmp_path, sim50):
    res = simulate(3000, 60, "3211", "delta3", 1.0, 6.0, 50.0, noise=True, seed=7, simulator=sim50)
    path = res.write(tmp_path / "r.csv")
    log = read_log(path)
    assert list(res.log) == list(LOG_COLUMNS)
    assert log.sample_rate_hz == pytest.approx(50.0) and len(log) == 301
    np.testing.assert_array_equal(log.time_s, res.log["time_s"])
    conv = {"delta1": ("delta1_deg", math.pi / 180), "delta3": ("delta3_deg", math.pi / 180),
            "thrust": ("thrust_lbf", 1.0), "airspeed": ("airspeed_fps", 1.0), "alpha": ("alpha_deg", math.pi / 180),
            "theta": ("theta_deg", math.pi / 180), "q": ("q_degps", math.pi / 180), "az": ("nz_g", -G0_FPS2),
            "altitude": ("altitude_ft", 1.0)}
    for ch, (col, f) in conv.items():
        np.testing.assert_allclose(log.channels[ch], res.log[col] * f, rtol=1e-13, atol=1e-15)
    md = log.metadata
    assert md["vehicle"] == "ffad" and md["maneuver"] == "3211" and md["surfaces"] == "delta3"
    assert md["seed"] == "7" and md["set"] == "none" and md["tool_version"]
    assert float(md["altitude_ft"]) == 3000 and float(md["airspeed_fps"]) == 60
    assert "alpha_deg=0.2" in md["noise"]
    # the clean log is the same simulation without noise, and the inputs carry no noise
    np.testing.assert_array_equal(res.log["delta3_deg"], res.clean_log["delta3_deg"])
    assert np.degrees(res.u[0, 2]) == pytest.approx(float(md["trim.delta3_deg"]))


def test_zero_amplitude_stays_at_trim(sim50):
    res = simulate(3000, 60, "doublet", "delta3", 0.0, 60.0, 50.0, simulator=sim50)
    drift = np.max(np.abs(res.x - res.op.x), axis=0)
    assert np.max(drift) < 1e-6, drift
    assert np.allclose(res.clean_log["nz_g"], res.clean_log["nz_g"][0], atol=1e-9)
    # level flight: the accelerometer carries the weight's body-z component, nz = cos(theta)
    assert res.clean_log["nz_g"][0] == pytest.approx(math.cos(res.op.x[2]), abs=1e-9)


def _linear_response(lm, du, dt):
    """Exact discretisation with first-order hold (inputs linear between samples)."""
    n, m = lm.B.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n], M[:n, n:n + m], M[n:n + m, n + m:] = lm.A, lm.B, np.eye(m)
    E = scipy.linalg.expm(M * dt)
    phi, g1, g2 = E[:n, :n], E[:n, n:n + m], E[:n, n + m:]
    x = np.zeros(n)
    ys = []
    for k in range(du.shape[0]):
        ys.append(lm.C @ x + lm.D @ du[k])
        if k + 1 < du.shape[0]:
            x = phi @ x + g1 @ du[k] + g2 @ (du[k + 1] - du[k]) / dt
    return np.array(ys)


@pytest.mark.parametrize("maneuver", ["doublet", "3211"])
def test_small_input_matches_linear_model(sim50, maneuver):
    from ffad_opt.linearize import Linearizer

    res = simulate(3000, 60, maneuver, "delta3", 0.1, 8.0, 50.0, simulator=sim50)
    lm = Linearizer(sim50.model).linearize(res.op)
    ylin = _linear_response(lm, res.u - res.op.u, 0.02)
    pairs = {"u": "airspeed", "alpha": "alpha", "theta": "theta", "q": "q", "az": "az", "nz": "nz"}
    for lin_name, nl_name in pairs.items():
        j, i = lm.outputs.index(lin_name), OUTPUT_NAMES.index(nl_name)
        ynl = res.y[:, i] - res.y[0, i]
        peak = np.max(np.abs(ynl))
        assert peak > 0
        err = np.max(np.abs(ynl - ylin[:, j]))
        assert err < 0.02 * peak, (lin_name, err / peak)


def test_multisine_surfaces_orthogonal_in_log(sim50):
    res = simulate(3000, 60, "multisine", "delta2,delta3,delta4", 1.0, 20.0, 50.0, simulator=sim50)
    s = np.array([res.log[f"{c}_deg"] - res.log[f"{c}_deg"][0] for c in ("delta2", "delta3", "delta4")])
    g = s @ s.T
    r = g / np.sqrt(np.outer(np.diag(g), np.diag(g)))
    assert np.max(np.abs(r - np.eye(3))) < 1e-6
    assert np.all(res.log["delta1_deg"] == 0)
    assert np.allclose(np.max(np.abs(s), axis=1), 1.0)
    assert res.metadata["surfaces"] == "delta2,delta3,delta4"


def test_noise_std_and_seed(sim50):
    kw = dict(noise=True, simulator=sim50)
    a = simulate(3000, 60, "doublet", "delta3", 0.0, 200.0, 50.0, seed=11, **kw)
    for col, std in NOISE_STD.items():
        e = a.log[col] - a.clean_log[col]
        assert np.std(e) == pytest.approx(std, rel=0.1), col
        assert abs(np.mean(e)) < 4 * std / math.sqrt(e.size)
    b = simulate(3000, 60, "doublet", "delta3", 0.0, 200.0, 50.0, seed=11, **kw)
    c = simulate(3000, 60, "doublet", "delta3", 0.0, 200.0, 50.0, seed=12, **kw)
    for col in NOISE_STD:
        np.testing.assert_array_equal(a.log[col], b.log[col])
        assert not np.array_equal(a.log[col], c.log[col])
    s = simulate(3000, 60, "doublet", "delta3", 0.0, 200.0, 50.0, seed=11, noise_scale=2.0, **kw)
    e = s.log["q_degps"] - s.clean_log["q_degps"]
    assert np.std(e) == pytest.approx(2 * NOISE_STD["q_degps"], rel=0.1)
    # without a seed one is drawn and recorded; it reproduces the noise
    d = simulate(3000, 60, "doublet", "delta3", 0.0, 10.0, 50.0, **kw)
    assert d.seed is not None and d.metadata["seed"] == str(d.seed)
    d2 = simulate(3000, 60, "doublet", "delta3", 0.0, 10.0, 50.0, seed=d.seed, **kw)
    np.testing.assert_array_equal(d.log["alpha_deg"], d2.log["alpha_deg"])


def test_set_override_changes_truth(sim50):
    base = simulate(3000, 60, "doublet", "delta3", 1.0, 4.0, 50.0, simulator=sim50)
    pert = simulate(3000, 60, "doublet", "delta3", 1.0, 4.0, 50.0, overrides={"Cm_alpha": -0.36})
    assert pert.parameters["Cm_alpha"] == -0.36 and base.parameters["Cm_alpha"] != -0.36
    assert pert.metadata["set"] == "Cm_alpha=-0.36"
    assert not np.allclose(base.log["q_degps"], pert.log["q_degps"])


def test_divergence_above_flutter_speed():
    with pytest.raises(SimulationDivergedError, match="unstable mode.*flutter") as exc:
        simulate(3000, 90, "doublet", "delta3", 0.5, 20.0, 50.0)
    assert isinstance(exc.value, InputError) and "\n" not in str(exc.value)


def test_surface_limit():
    with pytest.raises(InputError, match="surface limit"):
        simulate(3000, 60, "doublet", "delta3", 19.0, 5.0, 50.0)


# ------------------------------------------------------------------ CLI
BASE = ["simulate", "--altitude-ft", "3000", "--airspeed-fps", "60", "--amplitude-deg", "1", "--duration-s", "3"]


def _fails(capsys, argv, match):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("ffad-opt simulate: error: ")
    assert match in lines[0], lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("extra,match", [
    (["--maneuver", "sine"], "unknown maneuver 'sine'; valid maneuvers are doublet, 3211, multisine, chirp"),
    (["--maneuver", "doublet", "--surface", "delta9"], "unknown surface(s) 'delta9'"),
    (["--maneuver", "multisine", "--surface", "delta2,elevon"], "unknown surface(s) 'elevon'"),
    (["--maneuver", "doublet", "--set", "CL_alfa=4.4"], "unknown vehicle parameter(s) CL_alfa"),
    (["--maneuver", "doublet", "--set", "CL_alpha"], "is not NAME=VALUE"),
    (["--maneuver", "doublet", "--duration-s", "-2"], "--duration-s=-2 must be positive"),
    (["--maneuver", "doublet", "--rate-hz", "0"], "rate_hz=0 must be between"),
    (["--maneuver", "doublet", "--seed", "-1", "--noise"], "--seed=-1"),
    (["--maneuver", "doublet", "--amplitude-deg", "nan"], "must be a finite number"),
])
def test_cli_bad_input(tmp_path, capsys, extra, match):
    out = tmp_path / "x.csv"
    _fails(capsys, BASE + ["--out", str(out)] + extra, match)
    assert not out.exists()


def test_cli_existing_output(tmp_path, capsys):
    out = tmp_path / "x.csv"
    out.write_text("keep me\n")
    _fails(capsys, BASE + ["--maneuver", "doublet", "--out", str(out)], "output exists; use --force")
    assert out.read_text() == "keep me\n"


def test_cli_divergence_one_line(tmp_path, capsys):
    out = tmp_path / "x.csv"
    argv = ["simulate", "--altitude-ft", "3000", "--airspeed-fps", "95", "--maneuver", "doublet",
            "--amplitude-deg", "0.5", "--duration-s", "20", "--out", str(out)]
    _fails(capsys, argv, "left the model's validity range")
    assert not out.exists()


def test_cli_writes_log_summary_and_sidecar(tmp_path, capsys):
    out, side = tmp_path / "m.csv", tmp_path / "m.json"
    argv = BASE + ["--maneuver", "multisine", "--surface", "delta2,delta4", "--f0-hz", "0.5", "--f1-hz", "6",
                   "--noise", "--seed", "3", "--set", "Cm_q=-4.3", "--out", str(out), "--sidecar", str(side)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert len(text.strip().splitlines()) == 1 and "Simulated multisine on delta2, delta4" in text
    log = read_log(out)
    assert log.metadata["set"] == "Cm_q=-4.3" and log.metadata["seed"] == "3"
    rec = json.loads(side.read_text())
    assert rec["seed"] == 3 and rec["overrides"] == {"Cm_q": -4.3}
    assert rec["truth_parameters"]["Cm_q"] == -4.3
    assert rec["log_sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()
    assert rec["noise"]["std"] == NOISE_STD
    # --force overwrites
    assert main(argv + ["--force"]) == 0


# ------------------------------------------------------------------ committed logs
def test_committed_logs_present():
    assert 3 <= len(SIDECARS) <= 6
    for side in SIDECARS:
        csv = side.with_suffix(".csv")
        assert csv.exists() and csv.stat().st_size < 1_000_000


@pytest.mark.parametrize("side", SIDECARS, ids=[p.stem for p in SIDECARS])
def test_sidecar_reproduces_log(tmp_path, side, capsys):
    rec = json.loads(side.read_text(encoding="utf-8"))
    csv = side.with_suffix(".csv")
    assert rec["log"] == csv.name
    assert rec["log_sha256"] == hashlib.sha256(csv.read_bytes()).hexdigest()
    committed = read_log(csv)
    md = committed.metadata
    assert md["seed"] == str(rec["seed"]) and md["tool_version"] == rec["tool_version"]
    for k, v in rec["overrides"].items():
        assert rec["truth_parameters"][k] == v and f"{k}={v!r}" in md["set"]
    if rec["noise"]["enabled"]:
        assert all(f"{k}={v:g}" in md["noise"] for k, v in rec["noise"]["std"].items())
    cmd = list(rec["command"])
    assert cmd[:2] == ["ffad-opt", "simulate"]
    i = cmd.index("--out")
    cmd[i + 1] = str(tmp_path / csv.name)
    assert main(cmd[1:]) == 0
    capsys.readouterr()
    again = read_log(tmp_path / csv.name)
    assert list(again.channels) == list(committed.channels)
    np.testing.assert_array_equal(again.time_s, committed.time_s)
    for ch in committed.channels:
        np.testing.assert_allclose(again.channels[ch], committed.channels[ch], rtol=0, atol=1e-9, err_msg=ch)
    assert again.metadata == committed.metadata
