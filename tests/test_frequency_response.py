"""Frequency-response estimates and the model FRF (ffad_opt.frequency_response, ffad_opt.model_frf, ffad-opt frf)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.signal as ss
import scipy.stats

from ffad_opt import frequency_response as fr
from ffad_opt import model_frf as mf
from ffad_opt.cli import main
from ffad_opt.maneuvers import multisine

SHARED = Path(__file__).resolve().parents[2] / "shared"
GERI = SHARED / "data" / "geri" / "flight_segment_raw.csv"

# a 2-input, 2-output FIR truth: its impulse response (3 taps) is far shorter than any segment
FIR = {(0, 0): [0.5, 0.3, -0.2], (0, 1): [0.1, -0.4], (1, 0): [1.0, 0.0, 0.25], (1, 1): [-0.3, 0.2, 0.1]}


def _truth(f):
    H = np.empty((f.size, 2, 2), complex)
    for (i, j), b in FIR.items():
        H[:, i, j] = ss.freqz(b, [1.0], worN=2 * np.pi * f)[1]
    return H


def _respond(u):
    y = np.zeros((u.shape[0], 2))
    for (i, j), b in FIR.items():
        y[:, i] += ss.lfilter(b, [1.0], u[:, j])
    return y


def test_f_quantile_is_scipys():
    # closed form of F(2, d) against scipy.stats (exact expression: 1e-10 relative)
    for d in (2.0, 7.3, 40.0):
        for c in (0.9, 0.95, 0.99):
            assert fr.f_quantile(d, c) == pytest.approx(scipy.stats.f.ppf(c, 2, d), rel=1e-10)


def test_equivalent_averages_hann_half_overlap():
    # Welch (1967) / Harris (1978): Hann at 50 % overlap correlates neighbouring segments by
    # rho_1 = 0.1667 (rho_2 = 0): n_eff = n / (1 + 2 (1 - 1/n) rho_1^2); 512-sample window: 1e-3
    n = 31
    expected = n / (1 + 2 * (1 - 1 / n) * 0.16667 ** 2)
    assert fr.equivalent_averages("hann", 512, 256, n) == pytest.approx(expected, rel=1e-3)
    assert fr.equivalent_averages("boxcar", 512, 512, n) == n       # no overlap: independent


def test_welch_h1_two_inputs_recovers_fir():
    # correlated random inputs (u2 = 0.5 u1 + w), noise-free: H1 = S_yu S_uu^-1 is exact up to the
    # window's leakage, which for a 3-tap response in 256-sample segments is ~1e-3 of |H|
    rng = np.random.default_rng(3)
    w = rng.standard_normal((16384, 2))
    u = np.column_stack([w[:, 0], 0.5 * w[:, 0] + w[:, 1]])
    y = _respond(u)
    est = fr.welch_frf(u, y, 1.0, 256)
    Ht = _truth(est.f_hz)
    scale = np.abs(Ht).max(axis=(1, 2))[:, None, None]
    assert np.max(np.abs(est.H - Ht) / scale) < 5e-3
    assert est.multiple_coherence.min() > 0.99
    # ordinary coherence of a pair is below the multiple coherence (the other input is 'noise')
    assert np.all(est.coherence <= est.multiple_coherence[:, :, None] + 1e-9)


def test_harmonic_exact_for_periodic_steady_state():
    # orthogonal multisines repeated, first period dropped: the response is periodic and the
    # DFT ratio at the excited lines is the FIR's response exactly (circular convolution): 1e-10
    per = 256
    one = multisine(np.arange(per) * 0.02, 5.0, 2, (0.5, 20.0), start_s=0.0).T
    u = np.tile(one, (3, 1))
    est = fr.harmonic_frf(u, _respond(u), 50.0, 0, per, skip_periods=1)
    Ht = _truth(est.f_hz / 50.0)
    for r, j in enumerate(est.input_of_line):
        assert np.allclose(est.H[r, :, j], Ht[r, :, j], rtol=1e-10, atol=1e-12)
        assert np.all(np.isnan(est.H[r, :, 1 - j]))            # the other input is not at this line
    assert set(est.input_of_line) == {0, 1}
    assert est.n_averages == 2 and np.all(np.isfinite(est.radius[np.isfinite(est.H)]))


def test_local_polynomial_removes_the_transient():
    # one period from rest (a transient the plain harmonic estimate leaks into every line):
    # the local polynomial estimate is exact where G and T are polynomial over the window (FIR:
    # G and T are trigonometric polynomials, smooth over the 15 lines); measured median 3.5e-6,
    # 99th percentile 2.5e-3 (the band edges, where the window is one-sided) -> 1e-4 and 1e-2
    # asserted, against the plain one-period harmonic estimate's median 3.1e-3 (asserted > 1e-3)
    per = 1024
    u = multisine(np.arange(per) * 0.02, 5.0, 2, (0.5, 20.0), start_s=0.0).T
    y = _respond(u)
    est = fr.lpm_frf(u, y, 50.0, 0, per)
    plain = fr.harmonic_frf(u, y, 50.0, 0, per)
    def err(e):
        Ht = _truth(e.f_hz / 50.0)
        ok = np.isfinite(e.H)
        return np.abs(e.H - Ht)[ok] / np.abs(Ht)[ok]
    assert np.median(err(est)) < 1e-4 and np.quantile(err(est), 0.99) < 1e-2
    assert np.median(err(plain)) > 1e-3
    assert est.settings["dof"] >= 1 and np.all(np.isfinite(est.radius[np.isfinite(est.H)]))


def test_local_polynomial_any_inputs_whole_record():
    # correlated random inputs (no multisine, no period), one record from rest, noise-free: every
    # line, every input; measured median 3.6e-7, 99th percentile 8.5e-6, max 7.8e-4 (asserted
    # 1e-5, 1e-4, 1e-2): G and the transient of an FIR are smooth over the 15-line window
    rng = np.random.default_rng(1)
    w = rng.standard_normal((2048, 2))
    u = np.column_stack([w[:, 0], 0.5 * w[:, 0] + w[:, 1]])
    est = fr.lpm_frf_record(u, _respond(u), 50.0)
    Ht = _truth(est.f_hz / 50.0)
    assert np.all(np.isfinite(est.H)) and est.settings["dof"] == 6
    err = np.abs(est.H - Ht) / np.abs(Ht)
    assert np.median(err) < 1e-5 and np.quantile(err, 0.99) < 1e-4 and err.max() < 1e-2


def test_harmonic_refuses_overlapping_lines():
    per = 128
    t = np.arange(3 * per)
    s = np.sin(2 * np.pi * 5 * t / per)
    with pytest.raises(Exception, match="not orthogonal"):
        fr.harmonic_frf(np.column_stack([s, s]), s[:, None], 1.0, 0, per)


def test_state_space_frf_is_scipys():
    A = np.array([[0.0, 1.0], [-25.0, -1.0]])
    B, C, D = np.array([[0.0], [25.0]]), np.array([[1.0, 0.0]]), np.array([[0.1]])
    f = np.linspace(0.05, 5, 50)
    _, h = ss.freqresp((A, B, C, D), w=2 * np.pi * f)
    assert np.allclose(mf.state_space_frf(A, B, C, D, f)[:, 0, 0], h, rtol=1e-12)


def test_model_frf_timing_elements_are_their_transfer_functions():
    # Geri's [timing]: second-order servo and 25 ms delay on each flap command, first-order
    # sensor filters.  The model FRF with them over the one without is exactly
    # servo(s) e^{-s tau} filter(s) (independent closed forms; 1e-9)
    from ffad_opt.vehicle import load_vehicle

    v = load_vehicle("geri")
    tv = dict(v.timing)
    if not tv:
        pytest.skip("problems/geri.toml has no [timing] on this branch")
    f = np.array([0.5, 2.0, 7.0, 15.0])
    ins, outs = ["delta_mid"], ["q", "accel_cb_fwd"]
    with_t = mf.model_frf(v, 1000.0, 75.46, ins, outs, tv, commands=True).response(f)
    none = mf.model_frf(v, 1000.0, 75.46, ins, outs, {}, commands=True).response(f)
    s = 2j * np.pi * f
    om, ze = tv["servo_omega_delta_mid_radps"], tv["servo_zeta_delta_mid"]
    servo = om ** 2 / (s ** 2 + 2 * ze * om * s + om ** 2) * np.exp(-s * tv["input_delay_delta_mid_s"])
    for k, (o, grp) in enumerate((("q", "body"), ("accel_cb_fwd", "structural"))):
        wc = 2 * np.pi * tv[f"sensor_filter_{grp}_hz"]
        assert np.allclose(with_t[:, k, 0] / none[:, k, 0], servo * wc / (s + wc), rtol=1e-9)
    # measured surfaces (not commands): the input elements do not act, as in identify
    meas = mf.model_frf(v, 1000.0, 75.46, ins, ["q"], tv, commands=False).response(f)
    wc = 2 * np.pi * tv["sensor_filter_body_hz"]
    assert np.allclose(meas[:, 0, 0] / none[:, 0, 0], wc / (s + wc), rtol=1e-9)


def test_foh_factor_of_a_sampled_record():
    # linear interpolation between samples: a static gain K seen through the samples is
    # K sum_n sinc^2(x + n) = K (Poisson); the images beyond |n| <= IMAGES are missing, at most
    # sin^2(pi x)/pi^2 sum_{|n| > IMAGES} 1/(|n| - x)^2 of K (the test's own bound)
    K = lambda f: np.full((np.size(f), 1, 1), 2.0 + 0j)  # noqa: E731
    f = np.linspace(0.1, 20, 30)
    x = f / 50.0
    n = np.arange(mf.IMAGES + 1, 100000)
    bound = np.sin(np.pi * x) ** 2 / np.pi ** 2 * np.array([np.sum(1 / (n - xi) ** 2 + 1 / (n + xi) ** 2) for xi in x])
    got = mf.sampled_frf(K, f, 50.0, "foh")[:, 0, 0]
    assert np.all(np.abs(got.imag) < 1e-12) and np.all(got.real <= 2.0 + 1e-12)
    assert np.all(2.0 - got.real <= 2.0 * bound * 1.001)
    assert np.all(2.0 - got.real >= 0.9 * 2.0 * bound)          # and the images are summed, not dropped
    assert np.allclose(mf.sampled_frf(K, f, 50.0, "none")[:, 0, 0], 2.0, rtol=0)


@pytest.fixture(scope="module")
def ffad_log(tmp_path_factory):
    # the FFAD at 3000 ft, 60 ft/s, orthogonal multisine on delta2..4, 0.05 deg (linear range), 60 s
    p = tmp_path_factory.mktemp("frf") / "ms.csv"
    assert main(["simulate", "--altitude-ft", "3000", "--airspeed-fps", "60", "--maneuver", "multisine",
                 "--surface", "delta2,delta3,delta4", "--amplitude-deg", "0.05", "--duration-s", "60",
                 "--rate-hz", "50", "--structural-sensors", "--out", str(p)]) == 0
    return p


def test_ffad_estimate_matches_the_linear_model(ffad_log, capsys):
    # Welch H1 of the noise-free nonlinear simulation against the exact linearised FFAD seen
    # through the samples (foh).  Tolerance: median relative error over the coherent lines of
    # the 0.1-8 Hz band below 3 %; the error is the Hann window's leakage of the unstable
    # phugoid's transient and of the one-period multisine (0.067 Hz resolution), and the
    # nonlinearity at 0.05 deg (measured 1.2-2.2 % for these channels)
    assert main(["frf", str(ffad_log), "--outputs", "alpha,q,az,accel_wing_aft", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["estimator"]["name"] == "welch-H1" and d["estimator"]["window"] == "hann"
    assert d["inputs"] == ["delta2", "delta3", "delta4"] and d["band_hz"] == [0.1, 8.0]
    for p in d["frf"]:   # the estimate's phase is on the model's branch: within 180 deg of it
        assert np.all(np.abs(np.array(p["phase_deg"]) - np.array(p["model_phase_deg"])) <= 180 + 1e-9)
    assert d["estimator"]["averages"] == 7
    for p in d["frf"]:
        m, mm = np.array(p["magnitude"]), np.array(p["model_magnitude"])
        ph = np.radians(np.array(p["phase_deg"]) - np.array(p["model_phase_deg"]))
        err = np.abs(m * np.exp(1j * ph) - mm) / mm
        assert np.median(err) < 0.03, (p["output"], p["input"], np.median(err))
        assert p["summary"]["lines_coherent"] == p["summary"]["lines"]
    # without the hold factor the model is off by sinc^2 (8 % at 8 Hz): the foh model is closer
    assert main(["frf", str(ffad_log), "--outputs", "q", "--inputs", "delta3", "--hold", "none", "--json"]) == 0
    e = json.loads(capsys.readouterr().out)["frf"][0]
    q3 = next(p for p in d["frf"] if p["output"] == "q" and p["input"] == "delta3")
    hi = np.array(q3["frequency_hz"]) > 5
    ratio_foh = np.array(q3["magnitude"])[hi] / np.array(q3["model_magnitude"])[hi]
    ratio_none = np.array(e["magnitude"])[hi] / np.array(e["model_magnitude"])[hi]
    assert np.median(np.abs(ratio_foh - 1)) < np.median(np.abs(ratio_none - 1))


def test_ffad_psd_and_plots(ffad_log, tmp_path, capsys):
    out = tmp_path / "plots"
    assert main(["frf", str(ffad_log), "--outputs", "q", "--inputs", "delta3,delta4", "--plot-dir", str(out),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in out.iterdir()) == ["frf_q_delta3.png", "frf_q_delta4.png", "psd_q.png"]
    meas, mod = np.array(d["psd"]["q"]["measured"]), np.array(d["psd"]["q"]["model"])
    # noise-free record driven by the two selected inputs and one more (delta2, orthogonal, not
    # in the model here): the model explains part of the measured power, never more than all of it
    # beyond the leakage (median ratio between 0.3 and 1.1)
    r = np.median(mod / meas)
    assert 0.3 < r < 1.1
    # a second run does not overwrite without --force
    assert main(["frf", str(ffad_log), "--outputs", "q", "--inputs", "delta3", "--plot-dir", str(out)]) == 2


def test_local_polynomial_on_the_simulated_log(ffad_log, capsys):
    # one period with the phugoid transient: the local polynomial estimate against the exact
    # linearised FFAD (foh).  Measured median relative error 0.18-0.50 % (the nonlinearity at
    # 0.05 deg and the polynomial misfit at the sharp lowest lines, where the phugoid sits):
    # median < 1 %, 90th percentile < 10 %
    assert main(["frf", str(ffad_log), "--estimator", "lpm", "--outputs", "alpha,q,az", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["estimator"]["name"] == "local-polynomial" and d["estimator"]["dof"] >= 1
    for p in d["frf"]:
        m, mm = np.array(p["magnitude"]), np.array(p["model_magnitude"])
        err = np.abs(m * np.exp(1j * np.radians(np.array(p["phase_deg"]) - np.array(p["model_phase_deg"]))) - mm) / mm
        assert np.median(err) < 0.01 and np.quantile(err, 0.9) < 0.1, (p["output"], p["input"])


def test_harmonic_on_the_simulated_log(ffad_log, capsys):
    # the log records its multisine window (maneuver.detail): one period, so no band
    assert main(["frf", str(ffad_log), "--estimator", "harmonic", "--outputs", "q", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["estimator"]["name"] == "harmonic" and d["estimator"]["averages"] == 1
    assert any("one period" in n for n in d["notes"])
    p = next(p for p in d["frf"] if p["input"] == "delta3")
    assert all(x is None for x in p["magnitude_lo"])
    # each of the three inputs owns every third harmonic of 1/59.02 s in 0.1-8 Hz
    f = np.array(p["frequency_hz"]) * 59.02
    assert np.allclose(f, np.round(f), atol=1e-6) and np.all(np.diff(np.round(f)) == 3)


def test_identified_model_overlay(tmp_path, capsys):
    # truth omega1 = 30 rad/s, zeta1 = 0.03 (the vehicle file: 34.6, 0.0155); the identified
    # model's response lies in the estimate's 95 % band at more lines than the start vehicle's
    log = tmp_path / "m.csv"
    assert main(["simulate", "--altitude-ft", "3000", "--airspeed-fps", "60", "--maneuver", "multisine",
                 "--surface", "delta2,delta3", "--amplitude-deg", "0.5", "--duration-s", "40", "--rate-hz", "50",
                 "--set", "omega1=30", "--set", "zeta1=0.03", "--noise", "--seed", "2", "--out", str(log)]) == 0
    capsys.readouterr()
    assert main(["identify", str(log), "--free", "C_Q1_alpha,zeta1,omega1", "--json"]) == 0
    (tmp_path / "id.json").write_text(capsys.readouterr().out)
    runs = {}
    for extra in ([], ["--identified", str(tmp_path / "id.json")]):
        assert main(["frf", str(log), "--outputs", "q", "--json", *extra]) == 0
        d = json.loads(capsys.readouterr().out)
        runs[bool(extra)] = np.mean([p["summary"]["model_inside_band_fraction"] for p in d["frf"]])
    assert d["identified"]["estimates_applied"]["omega1"] == pytest.approx(30.0, abs=0.2)
    assert runs[True] > runs[False] + 0.1 and runs[True] > 0.85


@pytest.mark.parametrize("argv, msg", [
    (["--inputs", "delta9"], "not a surface"),
    (["--outputs", "nope"], "not an output channel"),
    (["--band-hz", "5:1"], "LO < HI"),
    (["--confidence", "1.5"], "--confidence"),
    (["--estimator", "welch", "--period-s", "3"], "apply to --estimator harmonic"),
    (["--segment-s", "1e6"], "segment of"),
    (["--window", "kaiser"], "window"),
])
def test_bad_input_one_line_exit_2(ffad_log, capsys, argv, msg):
    assert main(["frf", str(ffad_log), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0] and err[0].startswith("ffad-opt frf: error:")


def test_no_log_nor_problem(capsys, ffad_log):
    assert main(["frf"]) == 2
    assert "give a flight log" in capsys.readouterr().err
    assert main(["frf", str(ffad_log), "--problem", "problems/geri/raw-source-conditioning.toml"]) == 2
    assert "one of them" in capsys.readouterr().err
    assert main(["frf", "--problem", "problems/geri/nope.toml"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not found" in err[0]


@pytest.mark.skipif(not GERI.is_file(), reason="../shared/data/geri not present")
def test_geri_record_problem(capsys, tmp_path):
    # the real record through the problem file (its units, the source's conditioning), the
    # start-coefficient Geri with servo, delay and filters at 23 m/s
    assert main(["frf", "--problem", "problems/geri/raw-source-conditioning.toml", "--band-hz", "0.5:18.5",
                 "--outputs", "q,accel_cb_fwd", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["vehicle"] == "geri" and d["inputs"] == ["delta_mid", "delta_ob"]
    assert d["model"]["surface_columns"] == "commands"
    assert d["model"]["input_delay_s"] == {"delta_mid": 0.025, "delta_ob": 0.025}
    assert abs(d["estimator"]["sample_rate_hz"] - 1 / 0.006591796875) < 1e-9
    mc = np.array(d["multiple_coherence"]["q"], float)
    assert np.all((mc >= 0) & (mc <= 1)) and mc.max() > 0.5     # the record's q is coherent in places
    # the record is not an integer number of multisine periods: harmonic refused, the whole-record
    # local polynomial estimate applies (4x the Welch resolution: 1/12.39 s)
    assert main(["frf", "--problem", "problems/geri/raw-source-conditioning.toml", "--estimator", "lpm",
                 "--band-hz", "0.5:18.5", "--outputs", "q", "--inputs", "delta_mid", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["estimator"]["name"] == "local-polynomial"
    assert d["estimator"]["resolution_hz"] == pytest.approx(1 / (1879 * 0.006591796875), rel=1e-12)
