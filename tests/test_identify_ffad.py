"""FFAD output-error identification: recovery of perturbed coefficients from simulated logs,
the ``ffad-opt identify`` CLI (JSON, plots, bad input), and the HFB-320 path of the command.

The logs are simulated here, independently of :mod:`ffad_opt.identify.models.aeroelastic.family`: the nonlinear
FFAD model (:func:`ffad_opt.eom.build_model`) from trim at 3000 ft, 60 ft/s, integrated with a
fine fixed-step RK4 (20 steps per 0.02 s sample, inputs interpolated linearly between
samples), a 3-2-1-1 on delta3, Gaussian sensor noise with a seed.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ffad_opt import atmosphere
from ffad_opt.cli import main
from ffad_opt.eom import OUTPUT_NAMES, build_model
from ffad_opt.errors import IdentificationError
from ffad_opt.flightlog import read_log, write_log
from ffad_opt.identify.models.aeroelastic.family import OUTPUTS, default_substeps, ffad_model, identify_log
from ffad_opt.trim import Trimmer
from ffad_opt.vehicle import load_vehicle

RATE_HZ = 50.0
DURATION_S = 12.0
AMPLITUDE_DEG = 2.0
FREE = ("CL_alpha", "Cm_alpha", "Cm_q", "CL_delta3", "Cm_delta3")
#: sensor noise (1 sigma), internal units
NOISE = {"airspeed": 0.3, "alpha": math.radians(0.1), "theta": math.radians(0.05),
         "q": math.radians(0.1), "az": 0.3, "altitude": 1.0}
#: truth = default vehicle with these factors (10-20 % off)
TRUTH_FACTORS = {
    0: {"CL_alpha": 1.15, "Cm_alpha": 1.15, "Cm_q": 0.85},
    1: {"CL_alpha": 0.88, "Cm_alpha": 0.82, "Cm_q": 1.12},
}

HFB320_ASC = Path(__file__).resolve().parents[2] / "shared" / "data" / "hfb320" / "hfb320_1_10.asc"


def _3211(t, t0=1.0, unit=0.4, amp=math.radians(AMPLITUDE_DEG)):
    d = np.zeros_like(t)
    start = t0
    for k, s in ((3, 1.0), (2, -1.0), (1, 1.0), (1, -1.0)):
        d[(t >= start - 1e-9) & (t < start + k * unit - 1e-9)] = s * amp
        start += k * unit
    return d


def simulate_log(path, truth: dict, seed: int, duration_s=DURATION_S, noise=True):
    """Write a simulated FFAD log; returns the truth vehicle."""
    vehicle = load_vehicle("ffad").with_params(truth, note="truth")
    model = build_model(vehicle)
    op = Trimmer(model).trim(3000.0, 60.0)
    n = int(round(duration_s * RATE_HZ)) + 1
    t = np.arange(n) / RATE_HZ
    U = np.tile(op.u, (n, 1))
    U[:, 2] += _3211(t)
    nsub, h = 20, 1.0 / RATE_HZ / 20
    x, ua, ub, p = ca.SX.sym("x", 11), ca.SX.sym("ua", 5), ca.SX.sym("ub", 5), ca.SX.sym("p", len(vehicle.vector()))
    xs = x
    for i in range(nsub):
        a, b = ua + (ub - ua) * (i / nsub), ua + (ub - ua) * ((i + 1) / nsub)
        m = 0.5 * (a + b)
        k1 = model.f(xs, a, p)
        k2 = model.f(xs + 0.5 * h * k1, m, p)
        k3 = model.f(xs + 0.5 * h * k2, m, p)
        k4 = model.f(xs + h * k3, b, p)
        xs = xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("truth_step", [x, ua, ub, p], [xs])
    X = np.array(step.mapaccum(n - 1)(op.x, U[:-1].T, U[1:].T, ca.repmat(ca.DM(vehicle.vector()), 1, n - 1)))
    X = np.column_stack([op.x, X])
    Yall = np.array(model.g.map(n)(X, U.T, ca.repmat(ca.DM(vehicle.vector()), 1, n))).T
    Y = {o: Yall[:, OUTPUT_NAMES.index("h" if o == "altitude" else o)] for o in OUTPUTS}
    rng = np.random.default_rng(seed)
    ch = {f"delta{j + 1}": U[:, j] for j in range(4)}
    qbar = 0.5 * atmosphere.density_slugft3(Y["altitude"]) * Y["airspeed"] ** 2
    ch["thrust"] = U[:, 4] * qbar * vehicle.params["S_ft2"]
    for o in NOISE:  # the six rigid-body outputs (no structural accelerometers in these logs)
        ch[o] = Y[o] + (rng.normal(0.0, NOISE[o], n) if noise else 0.0)
    write_log(path, {"time_s": t, **ch}, metadata={"truth": json.dumps(truth), "seed": seed})
    return vehicle


def _truth(case: int) -> dict:
    v = load_vehicle("ffad").params
    return {k: v[k] * f for k, f in TRUTH_FACTORS[case].items()}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("ffad_logs")
    out = {}
    for case in TRUTH_FACTORS:
        path = d / f"ffad_3211_case{case}.csv"
        out[case] = (path, simulate_log(path, _truth(case), seed=100 + case))
    return out


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# ------------------------------------------------------------------------------------------
def test_model_wraps_all_vehicle_parameters():
    from ffad_opt.vehicle import PARAMETER_NAMES

    m = ffad_model()
    assert m.params[:len(PARAMETER_NAMES)] == PARAMETER_NAMES
    assert m.params[len(PARAMETER_NAMES):] == ("thrust_offset",)
    assert m.inputs == ("delta1", "delta2", "delta3", "delta4", "thrust_coef")
    assert m.outputs == OUTPUTS
    assert m.defaults["CL_alpha"] == load_vehicle("ffad").params["CL_alpha"]
    # 146 rad/s mode at 50 Hz needs substeps
    assert default_substeps(load_vehicle("ffad").params, 0.02) >= 4


def test_sensitivities_match_finite_differences(logs):
    """Forward sensitivities (incl. the equilibrium initial state's dx0/dtheta) are exact."""
    from ffad_opt.identify.core.oeproblem import setup
    from ffad_opt.identify.models.aeroelastic.family import build_ffad_simulator, log_data

    v = load_vehicle("ffad")
    d = log_data(read_log(logs[0][0]).window(0.0, 4.0), v)
    m = ffad_model(v, d.thrust_input)  # the logged thrust in lbf is the model input
    free = ("CL_alpha", "Cm_alpha", "C_Q1_alpha", "omega1")
    sim = build_ffad_simulator(m, 0.02, len(d.t), free, 2, substeps=5)
    prob = setup(m, d.t, d.U, d.Z, free, x0=d.trim.x, estimate_x0=("V", "h"), simulator=sim, outputs=d.outputs)
    th = np.array([m.defaults[k] for k in free] + [60.0, 3000.0])
    _, dY = prob.simulate_sens(th)
    for i, name in enumerate(prob.names):
        h = 1e-6 * max(1.0, abs(th[i]))
        tp, tm = th.copy(), th.copy()
        tp[i] += h
        tm[i] -= h
        fd = (prob.simulate(tp) - prob.simulate(tm)) / (2 * h)
        assert np.max(np.abs(fd - dY[:, :, i])) < 1e-5 * np.max(np.abs(fd)), name


@pytest.mark.parametrize("case,start", [(0, "default"), (0, "other"), (1, "default"), (1, "other")])
def test_recovery_within_3_sigma(logs, case, start):
    """Perturbed CL_alpha, Cm_alpha, Cm_q recovered from the default (and another) start."""
    path, truth_vehicle = logs[case]
    default = load_vehicle("ffad").params
    st = None
    if start == "other":  # 10-15 % off the default, in mixed directions
        st = {k: default[k] * f for k, f in zip(FREE, (1.1, 0.9, 1.15, 0.9, 1.1))}
    before = _sha(path)
    r = identify_log(read_log(path), free=FREE, start=st)
    assert _sha(path) == before
    res = r.result
    assert res.converged, res.message
    for k in FREE:
        est, sd, true = res[k].value, res[k].stderr, truth_vehicle.params[k]
        assert abs(est - true) < 3 * sd, (k, est, true, sd)
        assert abs(est - true) < 0.03 * abs(true), (k, est, true)
    # residuals at the noise level
    for o, rms in res.rms.items():
        assert rms < 1.5 * NOISE[o], (o, rms, NOISE[o])


def test_cli_elastic_parameters_by_name(logs, capsys):
    path, _ = logs[1]
    rc = main(["identify", str(path), "--free", "Cm_alpha,C_Q1_eta2,omega1,zeta1", "--max-iter", "3", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == (0 if d["converged"] else 3)   # 3 iterations may stop short: exit 3, report printed
    assert [p["name"] for p in d["parameters"] if p["kind"] == "param"] == ["Cm_alpha", "C_Q1_eta2", "omega1", "zeta1"]
    assert all(p["estimate"] is not None for p in d["parameters"])


def test_compiled_simulator_cached_and_fallback(logs, tmp_path, monkeypatch):
    """--jit: compiled per-sample functions give the same estimate, are cached, and a missing
    compiler falls back to the uncompiled simulator with a note."""
    import shutil

    monkeypatch.setenv("FFAD_CACHE_DIR", str(tmp_path / "cache"))
    log = read_log(logs[0][0]).window(0.0, 6.0)
    free = ("Cm_alpha", "Cm_q")
    plain = identify_log(log, free=free, jit=False).result
    comp = identify_log(log, free=free, jit=True).result
    assert list((tmp_path / "cache").glob("ffad_oe_*.so"))
    np.testing.assert_allclose(comp.values, plain.values, rtol=1e-9)
    monkeypatch.setenv("FFAD_CACHE_DIR", str(tmp_path / "cache2"))
    monkeypatch.setattr(shutil, "which", lambda *a, **k: None)
    r = identify_log(log, free=free, jit=True)
    assert any("no C compiler" in n for n in r.notes)
    np.testing.assert_allclose(r.result.values, plain.values, rtol=1e-12)


def test_unknown_free_name_api():
    with pytest.raises(IdentificationError, match="CL_alfa"):
        identify_log(None, free=("CL_alpha", "CL_alfa"))


# ------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------
def test_cli_json_plot_and_log_unchanged(logs, tmp_path, capsys):
    path, truth_vehicle = logs[0]
    before = _sha(path)
    rc = main(["identify", str(path), "--json", "--plot", str(tmp_path / "plots")])
    out = capsys.readouterr().out
    assert rc == 0
    d = json.loads(out)
    assert {"parameters", "converged", "cost", "iterations", "residual_rms", "warnings"} <= set(d)
    assert d["converged"] is True
    names = [p["name"] for p in d["parameters"] if p["kind"] == "param"]
    assert names == list(FREE)  # the default problem file's free parameters
    assert [p["name"] for p in d["parameters"] if p["kind"] == "x0"] == ["x0_V", "x0_h"]
    for p in d["parameters"][:len(FREE)]:
        assert {"name", "estimate", "stderr", "initial"} <= set(p)
        true = truth_vehicle.params[p["name"]]
        assert abs(p["estimate"] - true) < 3 * p["stderr"]
        assert p["initial"] == pytest.approx(load_vehicle("ffad").params[p["name"]])
    assert set(d["residual_rms"]) == set(NOISE)
    for f in ("identify_fit.png", "identify_residuals.png"):
        assert (tmp_path / "plots" / f).stat().st_size > 1000
    assert _sha(path) == before


def test_cli_text_free_subset(logs, capsys):
    path, _ = logs[0]
    rc = main(["identify", str(path), "--free", "Cm_alpha,Cm_q", "--outputs", "alpha,q,theta", "--max-iter", "20"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "Cm_alpha" in out and "Cm_q" in out and "CL_alpha" not in out.split("residual RMS")[0]
    assert "convergence history" in out and "residual RMS" in out and "CR stderr" in out


@pytest.mark.parametrize("argv,needle", [
    (["--free", "CL_alpha,Cm_alfa"], "Cm_alfa"),
    (["--free", "omega9"], "omega9"),
    (["--outputs", "alpha,beta"], "beta"),
    (["--max-iter", "0"], "--max-iter"),
])
def test_cli_bad_options_one_line_exit_2(logs, capsys, argv, needle):
    path, _ = logs[0]
    before = _sha(path)
    rc = main(["identify", str(path), *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err
    assert _sha(path) == before


@pytest.mark.parametrize("content", [b"", b"\x00\xff\x13garbage\x89PNG", b"time_s,alpha_deg\n0,1\n0,2\n",
                                     b"time_s,alpha_deg,delta3_deg\n0,1,0\n0.02,nan,0\n0.04,1,0\n"])
def test_cli_bad_log_one_line_exit_2(tmp_path, capsys, content):
    path = tmp_path / "bad.csv"
    path.write_bytes(content)
    rc = main(["identify", str(path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err and "bad.csv" in err
    assert path.read_bytes() == content


def test_cli_untrimmable_start_exit_2(tmp_path, capsys):
    """Airspeed mislabelled m/s (60 -> 197 ft/s, past static divergence): one clear line."""
    good = tmp_path / "good.csv"
    simulate_log(good, _truth(0), seed=3, duration_s=2.0)
    text = good.read_text()
    assert "airspeed_fps" in text
    bad = tmp_path / "mps.csv"
    bad.write_text(text.replace("airspeed_fps", "airspeed_mps"))
    rc = main(["identify", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "not trimmable" in err and "divergence" in err and re.search(r", 19[67]\.\d ft/s", err)
    assert "not finite" not in err


def test_too_few_samples_before_building(tmp_path, capsys):
    path = tmp_path / "short.csv"
    simulate_log(path, _truth(0), seed=3, duration_s=0.02)  # 2 samples
    rc = main(["identify", str(path)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "too few data: 2 samples x" in err


def test_cli_missing_file_exit_2(tmp_path, capsys):
    missing = tmp_path / "nope.csv"
    rc = main(["identify", str(missing)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "nope.csv" in err
    assert not missing.exists()


def test_cli_log_without_thrust_held_at_trim(tmp_path, capsys):
    """No thrust column: the held thrust coefficient is estimated (thrust_offset, noted)."""
    path = tmp_path / "nothrust.csv"
    truth = _truth(0)
    simulate_log(path, truth, seed=7, duration_s=8.0)
    log = read_log(path)
    ch = {k: v for k, v in log.channels.items() if k != "thrust"}
    write_log(path, {"time_s": log.time_s, **ch})
    rc = main(["identify", str(path), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert any("thrust" in n for n in d["notes"])
    est = {p["name"]: p for p in d["parameters"]}
    assert "thrust_offset" in est
    for k, true in truth.items():
        assert est[k]["estimate"] == pytest.approx(true, rel=0.02)
        assert abs(est[k]["estimate"] - true) < 3 * est[k]["stderr"]


@pytest.mark.skipif(not HFB320_ASC.is_file(), reason="HFB-320 record not in ../shared")
def test_cli_hfb320_problem(capsys):
    repo = Path(__file__).resolve().parents[1]
    rc = main(["identify", str(HFB320_ASC), "--problem", str(repo / "problems" / "hfb320" / "oem.toml"), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["converged"]
    assert [p["name"] for p in d["parameters"]][:3] == ["CD0", "CDV", "CDalpha"]
    est = {p["name"]: p["estimate"] for p in d["parameters"]}
    assert est["Cmq"] == pytest.approx(-27.06, rel=0.02)
    assert any("correlation" in w for w in d["warnings"])


@pytest.mark.skipif(not HFB320_ASC.is_file(), reason="HFB-320 record not in ../shared")
def test_cli_hfb320_free_and_multistart(capsys):
    repo = Path(__file__).resolve().parents[1]
    prob = str(repo / "problems" / "hfb320" / "oem.toml")
    rc = main(["identify", str(HFB320_ASC), "--problem", prob, "--free", "Cmalpha,Cmq,Cmx"])
    err = capsys.readouterr().err
    assert rc == 2 and "Cmx" in err and err.count("\n") == 1
    rc = main(["identify", str(HFB320_ASC), "--problem", prob, "--multistart", "3", "--seed", "1", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["multistart"]["starts"] == 3
