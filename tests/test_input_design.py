"""Input design for the flutter-speed interval (issue 17): the Fisher information of a multisine,
the design against the default, its constraints, the excitation and RAPTRS files, bad input."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from ffad_opt.units import KT_TO_FPS

# An identification of two campaign logs (seed 1, 36 and 40 KTAS, 20 s, filter error): its
# estimates, corrected covariance, residual rms and gust sigma, as identify --json wrote them.
NAMES = ("C_Q1_alpha", "zeta1", "omega1")
EST = (1.1541741566015917, 0.011098903150239958, 32.8636860895135)
COV = [[1.582778775315757e-06, 8.031345750717141e-08, 1.2933373445424762e-06],
       [8.031345750717141e-08, 2.2691069742289824e-07, 9.9920966022414e-09],
       [1.2933373445424762e-06, 9.9920966022414e-09, 0.0001827845218523668]]
RMS = {"airspeed": 0.29499789264821985, "alpha": 0.003533586113042814, "theta": 0.0017560232769956695,
       "q": 0.005626167639432383, "az": 0.7633503326037635, "altitude": 0.9873500540511835,
       "accel_cb_fwd": 0.7533223515252148, "accel_cb_aft": 0.7180861033361919,
       "accel_wing_fwd": 1.327638057946067, "accel_wing_aft": 1.090299345252094}
SIGMA_W = 0.9530482863379373


def id_doc(names=NAMES, est=EST, cov=COV, vehicle="ffad"):
    sd = [math.sqrt(cov[i][i]) for i in range(len(names))]
    return {"model": "ffad", "vehicle": vehicle, "converged": True,
            "parameters": [{"name": n, "estimate": e, "stderr": s, "stderr_corrected": s, "kind": "param"}
                           for n, e, s in zip(names, est, sd)],
            "covariance": {"names": list(names), "cramer_rao": cov, "corrected": cov},
            "residual_rms": RMS, "gust": {"model": "dryden", "sigma_w_fps": SIGMA_W}}


@pytest.fixture(scope="module")
def ident():
    from ffad_opt.flutter.uncertainty import IdentifiedParameters

    return IdentifiedParameters("", "ffad", NAMES, np.array(EST), np.array(COV), "corrected")


@pytest.fixture(scope="module")
def vehicle():
    from ffad_opt.vehicle import load_vehicle

    return load_vehicle("ffad").with_params(dict(zip(NAMES, EST)), note="identified")


def spec(**kw):
    from ffad_opt.design.plan import DesignSpec

    d = dict(airspeed_fps=43 * KT_TO_FPS, altitude_ft=3000.0, surfaces=("delta2", "delta3", "delta4"),
             duration_s=20.0, band_hz=(0.2, 8.0), max_deflection_deg=1.5, max_accel_g=1.0)
    d.update(kw)
    return DesignSpec(**d)


@pytest.fixture(scope="module")
def designed(vehicle, ident):
    from ffad_opt.design.plan import design_input

    return design_input(spec(), vehicle, ident, RMS, SIGMA_W)


def test_response_sensitivities_match_finite_differences(vehicle):
    """dH/dtheta (implicit-function trim derivative included) against central differences of
    re-trimmed, re-linearised models: 1e-6 relative (the differences' truncation error)."""
    from ffad_opt.design.response import point_model

    outs = ("alpha", "q", "az", "accel_wing_fwd")
    w = np.array([3.0, 26.0, 33.0])
    pm = point_model(vehicle, NAMES, 72.0, 3000.0, outs, 50.0)
    _, dH = pm.response(w)
    for k, n in enumerate(NAMES):
        h = 1e-6 * abs(vehicle.params[n])
        Hp, _ = point_model(vehicle.with_params({n: vehicle.params[n] + h}), NAMES, 72.0, 3000.0, outs, 50.0).response(w)
        Hm, _ = point_model(vehicle.with_params({n: vehicle.params[n] - h}), NAMES, 72.0, 3000.0, outs, 50.0).response(w)
        fd = (Hp - Hm) / (2 * h)
        assert np.abs(fd - dH[:, k]).max() <= 1e-6 * np.abs(dH[:, k]).max(), n


def test_fisher_information_against_simulated_sensitivities(vehicle, ident):
    """The per-harmonic information of a three-surface multisine (one harmonic each) against the
    information of output sensitivities from nonlinear simulations at theta +- h (central
    differences, noise-free): the record holds two periods of the excitation and the second is
    used (periodic steady state); its DFT at the excited bins gives
    ``(N/2) Re(S_k^H R^-1 S_k)``.  Agreement within 2 % (the nonlinear model, residual
    transients of the lightly damped phugoid, the sampled outputs)."""
    from ffad_opt.design.excitation import Excitation, window_samples
    from ffad_opt.design.plan import _Context
    from ffad_opt.simulate import simulate

    fs, dur = 50.0, 21.02
    n = window_samples(dur, fs, 1.0)
    assert n % 2 == 0
    P = n / fs
    sp = spec(airspeed_fps=40 * KT_TO_FPS, duration_s=dur, max_accel_g=None)
    bins = {"delta2": 42, "delta3": 10, "delta4": 25}          # harmonics of the half window P/2
    exc = Excitation("ffad", fs, dur, 1.0, P, {s: np.array([2 * k]) for s, k in bins.items()},
                     {s: np.radians([0.3]) for s in bins}, {"delta2": np.array([0.3]), "delta3": np.array([1.0]),
                                                            "delta4": np.array([2.0])})
    rms = {o: RMS[o] for o in ("airspeed", "alpha", "theta", "q", "az", "altitude", "accel_wing_fwd", "accel_wing_aft")}
    ctx = _Context(sp, vehicle, ident, rms, 0.0)
    M_f = ctx.information(exc) / 2                                # one of the two periods

    def outputs(veh):
        c = simulate(3000.0, sp.airspeed_fps, "multisine", ("delta2",), 1.0, dur, fs, vehicle=veh, excitation=exc,
                     structural_sensors=True).clean_log
        return np.column_stack([c["airspeed_fps"], np.radians(c["alpha_deg"]), np.radians(c["theta_deg"]),
                                np.radians(c["q_degps"]), c["nz_g"] * 32.174, c["altitude_ft"],
                                c["accel_wing_fwd_fps2"], c["accel_wing_aft_fps2"]])

    S = []
    for name in NAMES:
        h = 1e-4 * abs(vehicle.params[name])
        S.append((outputs(vehicle.with_params({name: vehicle.params[name] + h}))
                  - outputs(vehicle.with_params({name: vehicle.params[name] - h}))) / (2 * h))
    S = np.stack(S, axis=2)[-n // 2:]                             # (N, outputs, parameters), last period
    N = S.shape[0]
    F = np.fft.fft(S, axis=0) * 2 / N
    Rinv = 1.0 / np.array(list(rms.values())) ** 2
    M_s = sum(0.5 * N * np.einsum("pk,p,pl->kl", F[k].conj(), Rinv, F[k]).real for k in bins.values())
    rel = np.abs(M_s - M_f) / np.sqrt(np.outer(np.diag(M_f), np.diag(M_f)))
    assert rel.max() < 0.02, rel


def test_design_improves_the_criterion_over_the_default(designed, vehicle, ident):
    """The designed log's predicted flutter-speed variance is below the default multisine's at the
    same limits (here by more than 2x in width), and above the relaxed (non-orthogonal) bound."""
    s = designed.summary
    assert designed.width_after_kt < designed.width_before_kt
    assert designed.width_default_kt / designed.width_after_kt > 2.0
    assert s["criterion"]["relaxed"] <= s["criterion"]["orthogonal"] * (1 + 1e-9)
    # the criterion evaluated independently from the excitations' information
    from ffad_opt.design.plan import _Context

    ctx = _Context(spec(), vehicle, ident, RMS, SIGMA_W)
    M0 = np.linalg.inv(np.array(COV))
    g = np.array(list(s["flutter"]["dspeed_ktas_dtheta"].values()))
    v_des = g @ np.linalg.solve(M0 + ctx.information(designed.excitation), g)
    v_def = g @ np.linalg.solve(M0 + ctx.information(designed.default_excitation), g)
    assert v_des < v_def
    assert designed.width_after_kt == pytest.approx(2 * 1.959963984540054 * math.sqrt(v_des), rel=1e-9)


def test_d_and_a_optimal_designs_beat_the_default(vehicle, ident):
    from ffad_opt.design.fisher import criterion
    from ffad_opt.design.plan import _Context, design_input

    ctx = _Context(spec(), vehicle, ident, RMS, SIGMA_W)
    M0 = np.linalg.inv(np.array(COV))
    for obj in ("d-optimal", "a-optimal"):
        r = design_input(spec(objective=obj), vehicle, ident, RMS, SIGMA_W)
        vals = [criterion(obj, M0 + ctx.information(e), np.zeros((0, 3, 3)), np.zeros(0), scale=np.array(EST))[0]
                for e in (r.excitation, r.default_excitation)]
        assert vals[0] < vals[1], obj


def test_constraints_met(designed, vehicle, ident):
    """Peak deflection <= limit on every surface, predicted peak wing acceleration <= limit, one of
    them active (the design is scaled to the limits); the default at the same limits; every
    harmonic on one surface; the excitation inside the window and below the band edge."""
    s = designed.summary
    pk = s["designed"]["peak_deflection_deg"]
    acc = s["designed"]["peak_accel_g"]
    assert max(pk.values()) <= 1.5 + 1e-9 and max(acc.values()) <= 1.0 + 1e-9
    assert max(max(pk.values()) / 1.5, max(acc.values())) == pytest.approx(1.0, abs=1e-9)
    d = s["default"]
    assert max(d["peak_deflection_deg"].values()) <= 1.5 + 1e-9 and max(d["peak_accel_g"].values()) <= 1.0 + 1e-9
    assert max(max(d["peak_deflection_deg"].values()) / 1.5, max(d["peak_accel_g"].values())) == pytest.approx(1, abs=1e-6)
    exc = designed.excitation
    ks = np.concatenate([exc.harmonics[x] for x in exc.surfaces])
    assert ks.size == np.unique(ks).size
    f = ks / exc.period_s
    assert f.min() >= 0.2 - 1e-9 and f.max() <= 8.0 + 1e-9
    t = np.arange(0, 20.0 + 1e-9, 0.02)
    sig = exc.signals(t)
    for x in exc.surfaces:
        assert np.all(sig[x][t < 1.0 - 1e-9] == 0)
        assert np.degrees(np.abs(sig[x]).max()) <= 1.5 + 1e-9


def test_designed_flight_meets_the_limits_in_the_nonlinear_simulation(designed, vehicle):
    """Flown by the nonlinear model (noise-free, no gust), the logged deflections about trim equal
    the design's (peak 1.5 deg at most) and the wing accelerometers' peak response about trim is
    the linear prediction within 15 % (nonlinearity, start transient)."""
    from ffad_opt.simulate import simulate

    r = simulate(3000.0, 43 * KT_TO_FPS, "multisine", ("delta2",), 1.0, 20.0, 50.0, vehicle=vehicle,
                 excitation=designed.excitation, structural_sensors=True)
    c = r.clean_log
    for x in designed.excitation.surfaces:
        d = c[f"{x}_deg"] - c[f"{x}_deg"][0]
        assert np.abs(d).max() == pytest.approx(designed.summary["designed"]["peak_deflection_deg"][x], abs=1e-9)
    for a, pred in designed.summary["designed"]["peak_accel_g"].items():
        y = c[f"{a}_fps2"]
        got = np.abs(y[-500:] - y[0]).max() / 32.174
        assert got == pytest.approx(pred, rel=0.15), a


def test_export_round_trip(designed, tmp_path):
    """EXC.json -> read_excitation and RAPTRS section -> back give the same signal to 1e-12;
    the RAPTRS waveform sum(Amplitude sin(Frequency t + Phase)) from Start-Time is the signal."""
    from ffad_opt.design.excitation import from_raptrs, raptrs_config, read_excitation

    exc = designed.excitation
    p = tmp_path / "exc.json"
    p.write_text(exc.to_json())
    back = read_excitation(p, ("delta1", "delta2", "delta3", "delta4"))
    t = np.arange(0, 20.0 + 1e-9, 0.02)
    s0, s1 = exc.signals(t), back.signals(t)
    cfg = json.loads(json.dumps(raptrs_config(exc)))
    s2 = from_raptrs(cfg, "ffad", 50.0, 20.0).signals(t)
    for x in exc.surfaces:
        assert np.abs(s0[x] - s1[x]).max() < 1e-12 and np.abs(s0[x] - s2[x]).max() < 1e-12
    wd = cfg["Excitation"]["WaveDef"]
    for w in cfg["Excitation"]["ExciteDef"]["FlutterDesign"]["Waveforms"]:
        d = wd[w["Wave"]]
        te = t - w["Start-Time"]
        on = (te >= 0) & (te < d["Duration"] - 1e-9)
        y = np.where(on, (np.array(d["Amplitude"]) * np.sin(np.outer(te, d["Frequency"]) + d["Phase"])).sum(axis=1), 0)
        assert np.abs(y * w["Scale-Factor"] - s0[w["Wave"].split("_")[-1]]).max() < 1e-12


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "ffad_opt.cli", *args], capture_output=True, text=True, cwd=cwd)


BASE = ["--airspeed-kt", "43", "--altitude-ft", "3000", "--duration-s", "20", "--surfaces", "delta2,delta3,delta4"]


def test_cli_design_simulate_and_raptrs(tmp_path):
    idf = tmp_path / "id.json"
    idf.write_text(json.dumps(id_doc()))
    r = _cli("design-input", "--identified", str(idf), *BASE, "--band-hz", "0.2:8", "--max-accel-g", "1",
             "--out", str(tmp_path / "exc.json"), "--raptrs", str(tmp_path / "rap.json"))
    assert r.returncode == 0, r.stderr
    assert "interval width of the BFF speed: now 0.0796 kt" in r.stdout
    assert "after the default multisine" in r.stdout
    rap = json.loads((tmp_path / "rap.json").read_text())
    assert set(rap["Excitation"]["WaveDef"]) <= {f"FlutterDesign_{s}" for s in ("delta2", "delta3", "delta4")}
    r = _cli("simulate", "--excitation", str(tmp_path / "exc.json"), "--altitude-ft", "3000", "--airspeed-kt", "43",
             "--out", str(tmp_path / "log.csv"))
    assert r.returncode == 0, r.stderr
    assert "Simulated excitation on" in r.stdout
    r = _cli("simulate", "--excitation", str(tmp_path / "exc.json"), "--altitude-ft", "3000", "--airspeed-kt", "43",
             "--duration-s", "10", "--out", str(tmp_path / "log2.csv"))
    assert r.returncode == 2 and "designed for 20 s" in r.stderr and not (tmp_path / "log2.csv").exists()


@pytest.mark.parametrize("extra, doc, needle", [
    (["--band-hz", "0.2:30"], None, "Nyquist"),
    (["--max-deflection-deg", "0"], None, "amplitude limit must be positive"),
    (["--max-accel-g", "0"], None, "acceleration limit must be positive"),
    (["--surfaces", "delta2,delta9"], None, "unknown surface"),
    (["--objective", "e-optimal"], None, "--objective"),
    ([], {"names": ("CD_delta1",), "est": (0.001027,), "cov": [[1e-8]]}, "no effect on the BFF speed"),
    ([], {"vehicle": "geri"}, "not 'ffad'"),
    (["--airspeed-kt", "50"], None, "at or above the predicted BFF speed"),
])
def test_cli_bad_input_one_line_exit_2(tmp_path, extra, doc, needle):
    idf = tmp_path / "id.json"
    idf.write_text(json.dumps(id_doc(**(doc or {}))))
    before = idf.read_bytes()
    args = list(BASE)
    for i in range(0, len(extra), 2):
        if extra[i] in args:
            args[args.index(extra[i]) + 1] = extra[i + 1]
        else:
            args += extra[i:i + 2]
    r = _cli("design-input", "--identified", str(idf), *args, "--out", str(tmp_path / "exc.json"))
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "exc.json").exists() and idf.read_bytes() == before


def test_excitation_file_refusals(designed, tmp_path):
    """A harmonic on two surfaces, a harmonic at Nyquist, a period that is not the record's window,
    another format: each one InputError line naming the problem."""
    from ffad_opt.design.excitation import read_excitation
    from ffad_opt.errors import InputError

    d = designed.excitation.as_dict()
    cases = []
    a = json.loads(json.dumps(d))
    k = a["surfaces"]["delta4"]["harmonics"][0]
    for s in ("delta2", "delta3"):
        a["surfaces"][s] = {"harmonics": [k], "amplitudes_deg": [0.1], "phases_rad": [0.0]}
    cases.append((a, "would not be orthogonal"))
    b = json.loads(json.dumps(d))
    b["surfaces"]["delta3"] = {"harmonics": [476], "amplitudes_deg": [0.1], "phases_rad": [0.0]}
    cases.append((b, "Nyquist"))
    c = json.loads(json.dumps(d))
    c["period_s"] = 19.0
    cases.append((c, "is not the window"))
    cases.append(({"format": "something"}, "not an excitation file"))
    for i, (doc, needle) in enumerate(cases):
        p = tmp_path / f"e{i}.json"
        p.write_text(json.dumps(doc))
        with pytest.raises(InputError, match=needle):
            read_excitation(p)


def test_envelope_design_options_need_design_next(tmp_path):
    r = _cli("envelope", str(tmp_path / "a.csv"), "--free", "zeta1", "--design-out", str(tmp_path / "x.json"))
    assert r.returncode == 2 and "--design-out applies to --design-next only" in r.stderr
