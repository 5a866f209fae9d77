"""Geri identification (problem model ``vehicle-linear``): recovery of known parameters from
simulated Geri records with servo, delay and sensor filters; the real record's fit table; bad
input on the new paths (one line, exit 2).  Data tests read ../shared/data/geri (skip when absent;
the data are never copied into the project)."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from ffad_opt.cli import main


def _shared() -> Path:
    env = os.environ.get("FFAD_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared"


GERI = _shared() / "data" / "geri"
RAW = GERI / "flight_segment_raw.csv"
ROOT = Path(__file__).resolve().parents[1]
RAW_PROBLEM = ROOT / "problems" / "geri" / "raw-source-conditioning.toml"
needs_data = pytest.mark.skipif(not RAW.is_file(), reason=f"Geri data not found at {GERI}")
DT = 0.006591796875        # facts.json flight_segment.dt_s
FT = 0.3048

COLUMNS = {"theta": "theta_rad", "q": "q_radps", **{f"accel_{s}": f"accel_{s}_mps2" for s in
                                                   ("cb_fwd", "cb_aft", "lwing_fwd", "lwing_aft", "rwing_fwd",
                                                    "rwing_aft")}}


def _problem_text(csv: Path, free: dict, *, fixed: dict | None = None, conditioning: str = "", accel_unit="m/s^2",
                  record="absolute", max_iter=30) -> str:
    outs = "\n".join(f'{k} = {{ column = "{c}", unit = "{"rad" if k == "theta" else "rad/s" if k == "q" else accel_unit}" }}'
                     for k, c in COLUMNS.items())
    pars = "\n".join(f'{k} = {{ start = {v!r} }}' for k, v in free.items())
    pars += "\n" + "\n".join(f'{k} = {{ start = {v!r}, free = false }}' for k, v in (fixed or {}).items())
    return f'''[problem]
name = "geri-test"
model = "vehicle-linear"
[reference]
vehicle = "geri"
airspeed_fps = 75.45931758530183
altitude_ft = 1000.0
record = "{record}"
surface_columns = "commands"
{conditioning}
[data]
file = "{csv}"
root = "absolute"
format = "csv"
dt = {DT!r}
[data.inputs]
delta_mid = {{ column = "cmd_mid_rad", unit = "rad" }}
delta_ob = {{ column = "cmd_ob_rad", unit = "rad" }}
[data.outputs]
{outs}
[outputs]
fit = ["q", "accel_cb_fwd", "accel_cb_aft", "accel_lwing_fwd", "accel_lwing_aft", "accel_rwing_fwd", "accel_rwing_aft"]
[parameters]
{pars}
[estimation]
method = "oem"
max_iter = {max_iter}
tol = 1e-6
'''


TRUTH = {   # perturbed from problems/geri.toml: flap effectiveness, mode-1 stiffness, servo, delay
    "CL_delta_mid": 0.90, "Cm_delta_mid": -0.36, "C_Q1_delta_mid": 0.125, "C_Q1_eta1": -0.30,
    "input_delay_delta_mid_s": 0.022, "servo_omega_delta_ob_radps": 280.0,
}


def _simulate_record(tmp_path: Path, truth: dict, seed: int, noise_frac=0.05) -> Path:
    """A Geri record (the real record's format: SI, absolute, gravity in the accelerometers) from
    the raw record's two commands through the vehicle-linear model with servo, delay and sensor
    filters at ``truth``, plus white noise of ``noise_frac`` of each output's RMS."""
    import pandas as pd

    from ffad_opt.identify.problem_files.problem import load_problem
    from ffad_opt.identify.models.aeroelastic.linear import identify_linear
    from ffad_opt.vehicle import load_vehicle

    raw = pd.read_csv(RAW)
    n = len(raw)
    # a zero-output record only to build the model and simulator of the problem
    frame = pd.DataFrame({"time_s": np.arange(n) * DT, "cmd_mid_rad": raw["cmd_mid_rad"], "cmd_ob_rad": raw["cmd_ob_rad"]})
    frame["theta_rad"] = 0.0349
    frame["q_radps"] = 0.0
    for k, c in COLUMNS.items():
        if k.startswith("accel"):
            frame[c] = -9.80665
    probe = tmp_path / "probe.csv"
    frame.to_csv(probe, index=False)
    ptxt = tmp_path / "probe.toml"
    ptxt.write_text(_problem_text(probe, {k: v for k, v in truth.items()}, max_iter=1))
    spec = load_problem(ptxt)
    li = identify_linear(spec, load_vehicle("geri"))
    prob = li.problem
    p = prob.p_base.copy()
    for k, v in truth.items():
        p[li.model.params.index(k)] = v
    from ffad_opt.identify.core.linear_simulator import build_linear_simulator

    sim = build_linear_simulator(li.model, li.abcd, DT, n, (), 0, li.delays)
    Y = sim.simulate(np.zeros(li.model.nx), prob.U, p)
    rng = np.random.default_rng(seed)
    veh = load_vehicle("geri")
    trim_y = dict(zip(li.model.outputs, _trim_outputs(veh, li)))
    out = frame.copy()
    for j, o in enumerate(li.model.outputs):
        y = Y[:, j]
        y = y + rng.normal(0.0, noise_frac * float(np.sqrt(np.mean(y ** 2))), n)
        y = y + trim_y[o]
        out[COLUMNS[o]] = y * (FT if o.startswith("accel") else 1.0)
    path = tmp_path / f"sim_{seed}.csv"
    out.to_csv(path, index=False)
    return path


def _trim_outputs(veh, li):
    from ffad_opt.eom import build_model, layout_of

    m = build_model(veh)
    y = np.asarray(m.g(li.trim.x, li.trim.u, veh.vector()), float).ravel()
    names = layout_of(veh).output_names
    return [y[names.index({"theta": "theta_cg", "q": "q_cg"}.get(o, o))] for o in li.model.outputs]


@needs_data
def test_recovers_known_parameters_with_servo_delay_and_filters(tmp_path, capsys):
    """Simulated with known flap effectiveness, mode-1 stiffness coefficient, servo frequency and
    delay (servo, delay and both sensor filters active), 5 % white noise: every estimate lies within
    3.5 of its reported Cramer-Rao standard errors of the truth (white noise: CR is the right error;
    3.5 sigma over 6 parameters: a false failure below 0.3 %)."""
    csv = _simulate_record(tmp_path, TRUTH, seed=3)
    from ffad_opt.vehicle import load_vehicle

    veh = load_vehicle("geri")
    start = {k: (veh.params[k] if k in veh.params else veh.timing[k]) for k in TRUTH}
    prob = tmp_path / "fit.toml"
    prob.write_text(_problem_text(csv, start))
    rc = main(["identify", "--problem", str(prob), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["converged"]
    est = {p["name"]: p for p in d["parameters"]}
    for k, v in TRUTH.items():
        z = (est[k]["estimate"] - v) / est[k]["stderr"]
        assert abs(z) < 3.5, (k, est[k]["estimate"], v, est[k]["stderr"])
        assert abs(est[k]["initial"] - v) > 3.5 * est[k]["stderr"], k   # the start was really off
    # the fit table: R^2 of the simulated output near 1 - noise^2 (5 % noise: R^2 ~ 0.997)
    for o, q in d["fit_quality"]["outputs"].items():
        assert q["r2"] > 0.99, (o, q)
        assert 0 <= q["theil"] < 0.05, (o, q)


@needs_data
def test_real_record_fit_table(capsys):
    """The raw record, conditioned as the source did, the source's free set: the fit table is in
    text and JSON; measured values (docs/geri.md): r2_mean 0.609, q 0.723; at the start values
    0.430.  Asserted loosely (0.02) against the documented values (BLAS and iteration order may
    move the last digits)."""
    rc = main(["identify", "--problem", str(RAW_PROBLEM), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0
    fq = d["fit_quality"]
    assert fq["output"] == "simulated"
    assert list(fq["outputs"]) == ["q", "accel_cb_fwd", "accel_cb_aft", "accel_lwing_fwd", "accel_lwing_aft",
                                   "accel_rwing_fwd", "accel_rwing_aft"]
    assert abs(fq["r2_mean"] - 0.609) < 0.02
    assert abs(fq["outputs"]["q"]["r2"] - 0.723) < 0.02
    assert abs(fq["start"]["r2_mean"] - 0.430) < 0.02
    assert fq["r2_mean"] == pytest.approx(np.mean([v["r2"] for v in fq["outputs"].values()]), abs=1e-12)
    assert d["vehicle"] == "geri" and d["surface_columns"] == "commands"


def test_fit_quality_values():
    """R^2 and Theil U against hand values: z = [1, 2, 3], y = [1, 2, 4]: SSE 1, SST 2 -> R^2 0.5;
    U = sqrt(1/3) / (sqrt(14/3) + sqrt(21/3))."""
    from ffad_opt.identify.core.fit_quality import r_squared, theil_u

    assert r_squared([1, 2, 3], [1, 2, 4]) == pytest.approx(0.5, abs=1e-15)
    assert theil_u([1, 2, 3], [1, 2, 4]) == pytest.approx(math.sqrt(1 / 3) / (math.sqrt(14 / 3) + math.sqrt(7)),
                                                          rel=1e-14)


def test_delayed_input_is_an_exact_shift_and_its_derivative():
    """A delay of two samples shifts a sampled input by two samples (first sample held); the
    derivative with respect to the delay is minus the slope (checked by central differences)."""
    from ffad_opt.identify.core.linear_simulator import delayed

    u = np.sin(np.arange(50) * 0.3)
    v, _ = delayed(u, 0.01, 0.02)
    assert np.array_equal(v[2:], u[:-2]) and np.all(v[:2] == u[0])
    tau, h = 0.0137, 1e-7
    v1, dv = delayed(u, 0.01, tau)
    num = (delayed(u, 0.01, tau + h)[0] - delayed(u, 0.01, tau - h)[0]) / (2 * h)
    assert np.allclose(dv[3:], num[3:], atol=1e-6)


@needs_data
@pytest.mark.parametrize("edit, message", [
    ({"fixed": {"input_delay_delta_mid_s": -0.01}}, "input_delay_delta_mid_s = -0.01 must be non-negative"),
    ({"accel_unit": "ft/s^2"}, "is named in m/s^2 but declared 'ft/s^2'"),
])
def test_bad_input_one_line_exit_2(tmp_path, capsys, edit, message):
    """A negative delay and a record declared in the wrong units: one line, exit 2."""
    fixed = edit.get("fixed")
    prob = tmp_path / "bad.toml"
    prob.write_text(_problem_text(RAW, {"CL_delta_mid": 0.759}, fixed=fixed, accel_unit=edit.get("accel_unit", "m/s^2")))
    rc = main(["identify", "--problem", str(prob)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and message in err, err


@needs_data
def test_record_in_wrong_units_exit_2(tmp_path, capsys):
    """Accelerometers in g in a column named m/s^2 (mean about -1 instead of -9.8): one line, exit 2."""
    import pandas as pd

    raw = pd.read_csv(RAW)
    for c in COLUMNS.values():
        if c.startswith("accel"):
            raw[c] = raw[c] / 9.80665
    csv = tmp_path / "in_g.csv"
    raw.to_csv(csv, index=False)
    prob = tmp_path / "g.toml"
    prob.write_text(_problem_text(csv, {"CL_delta_mid": 0.759}))
    rc = main(["identify", "--problem", str(prob)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "a vertical accelerometer in level flight reads about -32.17 ft/s^2" in err and "m/s^2" in err, err


@needs_data
def test_source_conditioning_reproduces_the_source_conditioned_outputs():
    """The source's setting (band-pass 0.5-74 Hz order 5 zero-phase, linear detrend, 5 % taper per
    end) on the raw outputs against the source's conditioned file, middle of the record (the taper
    and filter edges excluded): theta and q correlate above 0.999 (measured 0.9997, 0.9996; the
    accelerometers less, docs/geri.md), the amplitude within 2 % (measured ratio 0.999, 0.990)."""
    import pandas as pd

    from ffad_opt.identify.problem_files.conditioning import condition, parse_conditioning

    raw = pd.read_csv(RAW)
    con = pd.read_csv(GERI / "flight_segment_conditioned.csv")
    cond = parse_conditioning({"bandpass_hz": [0.5, 74.0], "bandpass_order": 5, "detrend": "linear",
                               "taper_fraction": 0.1}, "test")
    cols = ["theta_rad", "q_radps"]
    y = condition(raw[cols].to_numpy(), DT, cond)
    m = slice(300, len(raw) - 300)
    for j, c in enumerate(cols):
        z = con[c].to_numpy()[m]
        assert np.corrcoef(z, y[m, j])[0, 1] > 0.999, c
        assert np.std(y[m, j]) / np.std(z) == pytest.approx(1.0, abs=0.02), c


@pytest.mark.parametrize("table, message", [
    ({"bandpass_hz": [5.0, 1.0]}, "need 0 < low < high"),
    ({"detrend": "quadratic"}, "conditioning.detrend: must be one of none, mean, linear"),
    ({"taper_fraction": 1.5}, "conditioning.taper_fraction: must be a number in [0, 1]"),
    ({"window": 3}, "unknown key 'conditioning.window'"),
])
def test_conditioning_bad_tables(table, message):
    from ffad_opt.errors import InputError
    from ffad_opt.identify.problem_files.conditioning import parse_conditioning

    with pytest.raises(InputError, match=None) as exc:
        parse_conditioning(table, "p.toml")
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_flutter_plot_legends_name_the_vehicles_modes():
    """Geri's V-g-f legends use its mode names; the FFAD's stay the FFAD's."""
    from types import SimpleNamespace

    from ffad_opt.flutter.model import branch_names
    from ffad_opt.flutter.plots import NAMES, _names
    from ffad_opt.vehicle import load_vehicle

    geri = _names(SimpleNamespace(fm=SimpleNamespace(branch_names=branch_names(load_vehicle("geri")))))
    assert geri["eta1"] == "FEM mode 7 (eta1)" and geri["eta6"] == "FEM mode 12 (eta6)"
    ffad = _names(SimpleNamespace(fm=SimpleNamespace(branch_names=branch_names(load_vehicle("ffad")))))
    assert ffad is NAMES


NL_TRUTH = {   # parameters without a static effect (the trim stays the start vehicle's)
    "Cm_q": -1.2, "C_Q1_etadotV1": -0.9, "input_delay_delta_mid_s": 0.020, "servo_omega_delta_ob_radps": 260.0,
}


@needs_data
def test_recovers_parameters_from_the_nonlinear_simulator(tmp_path, capsys):
    """An independent truth: ``ffad-opt simulate --vehicle geri`` (the nonlinear equations, RK4,
    the delay as a Pade approximant at 1e-4 rad, servo and sensor filters of problems/geri.toml)
    with a 0.05 deg two-input multisine, known values of Cm_q, C_Q1_etadotV1, the mid-pair delay
    (20 ms) and the outboard servo frequency (260 rad/s), each 19-25 % from its start value;
    seeded white noise of 3 % of each output's rms added here.  The vehicle-linear identification
    from the six accelerometers recovers each to 2.5 % (measured: 0.5, 1.2, 0.4, 0.7 %).

    Not within its Cramer-Rao error (measured z = 2.8, 8.6, 2.7, 2.4): noise-free, the nonlinear
    log and the vehicle-linear model at the truth differ by 1 - R^2 = 2.5e-5 to 9e-5 per
    accelerometer with the timing elements on, 4e-6 to 7e-6 with them off (that part is the
    nonlinearity: it grows with the amplitude squared, 6e-5 at 0.2 deg, 1.5e-3 at 1 deg), so the
    truth's timing layer (a Pade delay and servo integrated by RK4 at |lambda| h = 0.75) differs
    from the exact one (delay on the samples, exact discretisation, which matches
    scipy.signal.lsim to 1e-15: test below) by about 0.5 % of the amplitude.
    q is not fitted: simulate's ``q_degps`` is the rigid-body rate, while the Geri gyro (README,
    the vehicle-linear output q) is ``q + sum slope_i etadot_i``."""
    import pandas as pd

    log = tmp_path / "sim.csv"
    sets = [a for k, v in NL_TRUTH.items() for a in ("--set", f"{k}={v}")]
    rc = main(["simulate", "--vehicle", "geri", "--altitude-ft", "1000", "--airspeed-fps", "75.45931758530183",
               "--maneuver", "multisine", "--surface", "delta_mid,delta_ob", "--amplitude-deg", "0.05",
               "--duration-s", "10", "--rate-hz", "100", "--structural-sensors", *sets, "--out", str(log)])
    capsys.readouterr()
    assert rc == 0
    f = pd.read_csv(log, comment="#")
    rng = np.random.default_rng(11)
    rec = pd.DataFrame({"time_s": f["time_s"], "cmd_mid_deg": f["delta_mid_deg"], "cmd_ob_deg": f["delta_ob_deg"],
                        "theta_deg": f["theta_deg"]})
    outs = {"q": "q_degps", **{f"accel_{s}": f"accel_{s}_fps2" for s in
                               ("cb_fwd", "cb_aft", "lwing_fwd", "lwing_aft", "rwing_fwd", "rwing_aft")}}
    for o, c in outs.items():
        y = f[c].to_numpy()
        rec[c] = y + rng.normal(0.0, 0.03 * float(np.std(y)), len(y))
    csv = tmp_path / "record.csv"
    rec.to_csv(csv, index=False)
    from ffad_opt.vehicle import load_vehicle

    veh = load_vehicle("geri")
    pars = "\n".join(f'{k} = {{ start = "vehicle" }}' for k in NL_TRUTH)
    data_out = "\n".join(f'{o} = {{ column = "{c}", unit = "{"deg/s" if o == "q" else "ft/s^2"}" }}'
                         for o, c in outs.items())
    prob = tmp_path / "nl.toml"
    prob.write_text(f'''[problem]
name = "geri-nonlinear-truth"
model = "vehicle-linear"
[reference]
vehicle = "geri"
airspeed_fps = 75.45931758530183
altitude_ft = 1000.0
record = "absolute"
surface_columns = "commands"
[data]
file = "{csv}"
root = "absolute"
format = "csv"
dt = 0.01
[data.inputs]
delta_mid = {{ column = "cmd_mid_deg", unit = "deg" }}
delta_ob = {{ column = "cmd_ob_deg", unit = "deg" }}
[data.outputs]
{data_out}
[outputs]
fit = {[o for o in outs if o != "q"]!r}
[parameters]
{pars}
[estimation]
method = "oem"
max_iter = 30
tol = 1e-6
'''.replace("'", '"'))
    rc = main(["identify", "--problem", str(prob), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["converged"]
    est = {p["name"]: p for p in d["parameters"]}
    for k, v in NL_TRUTH.items():
        start = veh.params[k] if k in veh.params else veh.timing[k]
        e = est[k]
        assert abs(e["estimate"] - v) < 0.025 * abs(v), (k, e["estimate"], v, e["stderr"])
        assert abs(start - v) > 0.15 * abs(v), k      # the start was far off


def test_linear_simulator_matches_scipy_lsim():
    """The exact first-order-hold discretisation of the Geri vehicle-linear model (no timing)
    against scipy.signal.lsim (linear interpolation of the input, an independent integrator) for
    two sines from 1 s: agreement to 1e-12 of each output's peak (measured 4e-15)."""
    from scipy import signal

    from ffad_opt.identify.core.linear_simulator import build_linear_simulator
    from ffad_opt.identify.models.aeroelastic.linear import linear_vehicle_model, timed_linear_model
    from ffad_opt.vehicle import load_vehicle

    base, _ = linear_vehicle_model(load_vehicle("geri"), 1000.0, 75.45931758530183)
    tl = timed_linear_model(base, {}, (), 0.01, True)
    p = np.array([tl.model.defaults.get(n, 0.0) for n in tl.model.params])
    t = np.arange(1000) * 0.01
    U = np.column_stack([np.sin(2 * np.pi * 1.3 * t), np.sin(2 * np.pi * 3.1 * t + 0.4)]) * (t > 1)[:, None] * 0.003
    Y = build_linear_simulator(tl.model, tl.abcd, 0.01, len(t), (), 0, ()).simulate(np.zeros(tl.model.nx), U, p)
    A, B, C, D = (np.asarray(m, float) for m in tl.abcd(p))
    _, Y2, _ = signal.lsim((A, B, C, D), U, t, interp=True)
    assert np.all(np.max(np.abs(Y - Y2), axis=0) <= 1e-12 * np.max(np.abs(Y2), axis=0))


def test_linear_filter_record_matches_rk4_recursion_and_finite_differences():
    """The filter-error recursion of the vehicle-linear model by its exact discretisation
    (identify/methods/filter_error/linear.py) against the RK4 recursion of identify/methods/filter_error/recursion.py with 40
    substeps (an independent integrator of the same continuous model; its error at h = dt/40 is
    ~1e-9 of the outputs' peak) for a nonzero gain, and its sensitivities against central
    differences of its own outputs (parameter step 1e-5 relative; along a gain direction D_j step
    1e-7: the closed loop is strongly nonlinear in K, at 1e-5 the truncation error is 1e-3, at 1e-7
    it is 1.3e-7, measured; asserted 1e-5).  Geri
    without the altitude state, with its servo and sensor filters (timing of geri.toml), 300
    samples of two sines; K the steady-state gain for alpha-equation noise 0.03 (the record's F22)."""
    from ffad_opt.identify.methods.filter_error.recursion import build_filter_record
    from ffad_opt.identify.methods.filter_error.linear import linear_filter_record
    from ffad_opt.identify.core.linear_simulator import build_linear_simulator
    from ffad_opt.identify.methods.filter_error.riccati import steady_state_gain
    from ffad_opt.identify.models.aeroelastic.linear import linear_vehicle_model, timed_linear_model
    from ffad_opt.vehicle import load_vehicle

    veh = load_vehicle("geri")
    base, _ = linear_vehicle_model(veh, 1000.0, 75.45931758530183, altitude_state=False)
    assert "h" not in base.states
    free = ("Cm_delta_mid", "CL_eta1", "C_Q1_etadotV1")
    tl = timed_linear_model(base, dict(veh.timing), free, DT, True)
    model = tl.model
    p = np.array([model.defaults.get(n, 0.0) for n in model.params])
    n = 300
    t = np.arange(n) * DT
    U = np.column_stack([np.sin(2 * np.pi * 1.3 * t), np.sin(2 * np.pi * 3.1 * t + 0.4)]) * 0.01
    out_idx = [model.outputs.index(o) for o in ("q", "accel_cb_fwd", "accel_rwing_aft")]
    rng = np.random.default_rng(3)
    Z = rng.normal(size=(n, len(out_idx))) * np.array([0.05, 3.0, 5.0])
    A, _, C, _ = (np.asarray(v, float) for v in tl.abcd(p))
    Q = np.zeros((model.nx, model.nx))
    Q[1, 1] = 0.03 ** 2                                   # alpha-equation noise (the record's F22)
    K = steady_state_gain(A, C[out_idx], Q, np.diag([0.05, 3.0, 5.0]) ** 2, DT).K
    assert np.max(np.abs(K)) > 1e-4                        # a gain that acts
    sim = build_linear_simulator(model, tl.abcd, DT, n, free, 0, ())
    m = len(free) + 1                                     # + one column acting through D only
    rec = linear_filter_record(sim, m, out_idx)
    x0 = np.zeros(model.nx)
    Y = rec.simulate(x0, U, Z, p, K)
    rk = build_filter_record(model, DT, n, wrt=(), out_idx=out_idx, substeps=40, gain_sensitivity=False)
    Y2 = rk.simulate(x0, U, Z, p, K)
    assert np.all(np.max(np.abs(Y - Y2), axis=0) <= 1e-7 * np.max(np.abs(Y2), axis=0))
    D = rng.normal(size=(m, model.nx, len(out_idx))) * 0.01
    Ys, dY = rec.sensitivities(x0, np.zeros((model.nx, m)), U, Z, p, K, D)
    assert np.array_equal(Ys, Y)
    for j, name in enumerate(free):
        i = model.params.index(name)
        h = 1e-5 * max(1.0, abs(p[i]))
        pp, pm = p.copy(), p.copy()
        pp[i] += h
        pm[i] -= h
        fd = (rec.simulate(x0, U, Z, pp, K) - rec.simulate(x0, U, Z, pm, K)) / (2 * h)
        # the gain columns D act too: the parameter's own D[j] shifts K
        fd += (rec.simulate(x0, U, Z, p, K + 1e-7 * D[j]) - rec.simulate(x0, U, Z, p, K - 1e-7 * D[j])) / 2e-7
        assert np.max(np.abs(fd - dY[:, :, j])) <= 1e-5 * np.max(np.abs(dY[:, :, j])), name
    fd = (rec.simulate(x0, U, Z, p, K + 1e-7 * D[-1]) - rec.simulate(x0, U, Z, p, K - 1e-7 * D[-1])) / 2e-7
    assert np.max(np.abs(fd - dY[:, :, -1])) <= 1e-5 * np.max(np.abs(dY[:, :, -1]))


FEM_PROBLEM = ROOT / "problems" / "geri" / "raw-mode1-fem.toml"


@needs_data
def test_real_record_filter_error_converges(capsys):
    """Filter error on the raw record (problems/geri/raw-mode1-fem.toml: flaps + mode 1, process
    noise F22 on the alpha equation).  Measured (docs/geri.md "Filter error"): converged in 13
    iterations, no R freeze, F22 = 0.0329 +- 0.0021 (colour-corrected) rad/sqrt(s), simulated-output
    r2_mean 0.488 (OE on the same set: 0.553), Cm_delta_mid -0.220 +- 0.011.  Asserted: convergence
    without the R freeze within 25 iterations, and the numbers to 0.02 in R^2 / 15 % in F22 (BLAS
    and iteration order move the last digits; the relaxation's stopping point moves F22 most)."""
    rc = main(["identify", "--problem", str(FEM_PROBLEM), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert d["method"] == "fem" and d["converged"] is True
    assert d["r_frozen_after_iteration"] is None and d["iterations"] <= 25
    par = {p["name"]: p for p in d["parameters"]}
    assert par["F22"]["kind"] == "noise"
    assert par["F22"]["estimate"] == pytest.approx(0.0329, rel=0.15)
    assert 0 < par["F22"]["stderr_corrected"] < 0.2 * par["F22"]["estimate"]
    assert par["Cm_delta_mid"]["estimate"] == pytest.approx(-0.220, abs=0.03)
    fq = d["fit_quality"]
    assert fq["output"] == "simulated"
    assert abs(fq["r2_mean"] - 0.488) < 0.02
    assert all(v["r2"] > 0.35 and 0 < v["theil"] < 0.55 for v in fq["outputs"].values())
    assert fq["r2_mean"] > fq["start"]["r2_mean"]
