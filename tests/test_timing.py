"""Timing and sensor-filter elements (``ffad_opt.timing``): the Pade delay, exact sensitivities,
zero elements adding nothing, the simulator's truths and their identification, bad input."""
from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ffad_opt import timing
from ffad_opt.cli import main
from ffad_opt.flightlog import read_log

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ the Pade delay
@pytest.mark.parametrize("delay_s,rate_hz", [(0.02, 50.0), (0.01, 50.0), (0.03, 100.0)])
def test_pade_delay_phase_within_tolerance_up_to_nyquist(delay_s, rate_hz):
    """The augmented block's frequency response is all-pass and its phase is -omega tau within the
    order rule's tolerance (1e-2 rad) at every frequency up to Nyquist (the error grows with omega)."""
    wn = math.pi * rate_hz
    n = timing.pade_order(delay_s, wn)
    pl = timing.Plan((timing.Element("delay", "u0", "input", ("input_delay_s",), n),))
    x, u, p = ca.SX.sym("x", 1), ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    f = ca.Function("f", [x, u, p], [-x], ["x", "u", "p"], ["xdot"])
    g = ca.Function("g", [x, u, p], [u], ["x", "u", "p"], ["y"])
    a = timing.augment(f, g, pl, ["u0"], ["y0"])
    X, U, P = ca.SX.sym("X", 1 + n), ca.SX.sym("U", 1), ca.SX.sym("P", 2)
    jac = ca.Function("j", [X, U, P], [ca.jacobian(a.f(X, U, P), X), ca.jacobian(a.f(X, U, P), U),
                                       ca.jacobian(a.g(X, U, P), X), ca.jacobian(a.g(X, U, P), U)])
    A, B, C, D = (np.array(m) for m in jac(np.zeros(1 + n), 0.0, [0.0, delay_s]))
    for w in np.linspace(0.1, wn, 40):
        H = (C @ np.linalg.solve(1j * w * np.eye(1 + n) - A, B) + D)[0, 0]
        assert abs(abs(H) - 1.0) < 1e-12                            # all-pass: gain exact
        assert abs(np.angle(H * np.exp(1j * w * delay_s))) <= timing.PADE_TOL_RAD + 1e-12


def test_order_rule_and_limits():
    assert timing.pade_order(0.02, math.pi * 50) == 4      # omega_N tau = pi
    assert timing.pade_order(0.02, math.pi * 50, timing.SIM_PADE_TOL_RAD) == 5
    with pytest.raises(Exception, match="beyond a Pade approximant"):
        timing.pade_order(1.0, math.pi * 100)


# ------------------------------------------------------------------ zero elements add nothing
def test_empty_plan_returns_the_model_functions():
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    f = ca.Function("f", [x, u, p], [x * p], ["x", "u", "p"], ["xdot"])
    g = ca.Function("g", [x, u, p], [x[0] + u], ["x", "u", "p"], ["y"])
    pl = timing.plan({"servo_tau_s": 0.0, "output_delay_s": 0.0}, ["u0"], {"y0": "body"}, nyquist_radps=157.0)
    assert pl.empty
    a = timing.augment(f, g, pl, ["u0"], ["y0"])
    assert a.f is f and a.g is g


def test_default_vehicle_has_every_element_none_and_linearize_unchanged(tmp_path):
    """The default vehicle documents the elements at 0 ('assumed'); a copy of the vehicle without
    the [timing] table linearizes to the same bytes."""
    from ffad_opt.vehicle import load_vehicle

    v = load_vehicle("ffad")
    assert set(v.timing) >= {"servo_tau_s", "input_delay_s", "output_delay_s", "sensor_filter_hz"}
    assert all(val == 0.0 for val in v.timing.values())
    assert all(s.startswith("assumed") for s in v.timing_sources.values())
    src = (ROOT / "problems" / "ffad-as-printed.toml").read_text()
    (tmp_path / "ffad-as-printed.toml").write_text(src[:src.index("\n# Timing and sensor-filter")] + "\n")
    (tmp_path / "ffad.toml").write_text((ROOT / "problems" / "ffad.toml").read_text())
    outs = []
    for veh in ("ffad", str(tmp_path / "ffad.toml")):
        out = tmp_path / f"lin{len(outs)}.json"
        assert main(["linearize", "--vehicle", veh, "--altitude-ft", "3000", "--airspeed-fps", "60",
                     "--out", str(out)]) == 0
        outs.append(out.read_bytes())
    assert load_vehicle(str(tmp_path / "ffad.toml")).timing == {}
    assert outs[0] == outs[1]


def test_simulate_with_zero_elements_is_bitwise_the_default():
    from ffad_opt.simulate import simulate

    a = simulate(3000, 60, "doublet", "delta3", 1.0, 2.0, 50.0, noise=True, seed=4)
    b = simulate(3000, 60, "doublet", "delta3", 1.0, 2.0, 50.0, noise=True, seed=4,
                 overrides={"servo_tau_s": 0.0, "output_delay_s": 0.0, "sensor_filter_hz": 0.0})
    assert a.metadata.keys() - {"set"} == b.metadata.keys() - {"set"} and "surface_columns" not in b.metadata
    for k in a.log:
        assert np.array_equal(a.log[k], b.log[k]), k


# ------------------------------------------------------------------ exact sensitivities
def test_sensitivities_match_central_differences():
    """d y / d theta of the identification simulator (exact CasADi derivatives of the RK4 step of
    the servo, the Pade delay and the filter, through the equilibrium initial state) against
    central differences of its own simulation (step 1e-4 relative; agreement 1e-5 of the
    largest sensitivity per channel: FD truncation ~1e-8 and rounding ~1e-7 of it, the altitude
    channel, 3000 ft, limiting)."""
    from ffad_opt.identify.models.aeroelastic.family import build_ffad_simulator, ffad_model, log_data
    from ffad_opt.identify.models.aeroelastic.timing import timing_setup, with_timing
    from ffad_opt.simulate import simulate
    from ffad_opt.vehicle import SURFACES, load_vehicle

    veh = load_vehicle("ffad")
    res = simulate(3000, 60, "doublet", "delta3", 2.0, 1.5, 50.0, structural_sensors=True)
    from ffad_opt.flightlog import FlightLog

    lg = read_log_from(res, tmp=None)
    data = log_data(lg, veh)
    free = ("servo_tau_s", "output_delay_body_s", "sensor_filter_structural_hz", "zeta1")
    dt = float(data.t[1] - data.t[0])
    ts = timing_setup(veh, SURFACES, data.outputs, free, dt, True,
                      start={"servo_tau_s": 0.02, "output_delay_body_s": 0.015, "sensor_filter_structural_hz": 15.0})
    model, steady = with_timing(ffad_model(veh, "lbf", data.outputs), ts)
    sim = build_ffad_simulator(model, dt, len(data.t), free, 0, substeps=ts.substeps(dt), steady=steady)
    p = np.array([model.defaults.get(n, 0.0) for n in model.params])
    x0 = np.concatenate([data.trim.x, np.zeros(model.nx - 11)])
    S0 = np.zeros((model.nx, len(free)))
    _, dY = sim.sensitivities(x0, S0, data.U, p)
    dY = np.asarray(dY)
    for j, name in enumerate(free):
        i = model.params.index(name)
        h = 1e-4 * abs(p[i])
        pp, pm = p.copy(), p.copy()
        pp[i] += h
        pm[i] -= h
        fd = (np.asarray(sim.simulate(x0, data.U, pp)) - np.asarray(sim.simulate(x0, data.U, pm))) / (2 * h)
        scale = np.abs(dY[:, :, j]).max(axis=0)
        assert np.any(scale > 0), name
        # an element of one sensor group leaves the other group's channels exactly alone
        struct = np.array([o.startswith("accel_") for o in data.outputs])
        if name == "output_delay_body_s":
            assert np.all(scale[struct] == 0) and np.all(scale[~struct] > 0)
        if name == "sensor_filter_structural_hz":
            assert np.all(scale[~struct] == 0) and np.all(scale[struct] > 0)
        on = scale > 0
        # zeta1 (a reference column; step 1.6e-6) is limited by the equilibrium root-finder's noise
        tol = 2e-4 if name == "zeta1" else 1e-5
        assert np.max(np.abs(fd - dY[:, :, j])[:, on] / scale[on]) < tol, name
        assert np.max(np.abs(fd[:, ~on]), initial=0.0) < 1e-9, name


def read_log_from(res, tmp):
    """The FlightLog of a simulation (through the CSV writer and reader, as a user has it)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "log.csv"
        res.write(path)
        return read_log(path)


# ------------------------------------------------------------------ identification of a truth
@pytest.mark.parametrize("element,truth,other", [
    ("servo_tau_s", 0.02, {}),
    ("input_delay_s", 0.015, {}),
    ("output_delay_s", 0.015, {}),
    ("sensor_filter_hz", 20.0, {}),
])
def test_identify_recovers_the_element(element, truth, other):
    """A 10 s multisine log (noise, structural sensors) made with the element recovers it within
    3 Cramer-Rao standard errors, beside C_Q1_alpha, zeta1, omega1 (issue 14)."""
    from ffad_opt.identify.models.aeroelastic.family import identify_log
    from ffad_opt.simulate import simulate

    res = simulate(3000, 60, "multisine", ("delta2", "delta3", "delta4"), 2.0, 10.0, 50.0, noise=True, seed=7,
                   structural_sensors=True, overrides={element: truth, **other})
    lg = read_log_from(res, None)
    free = ("C_Q1_alpha", "zeta1", "omega1", element)
    start = {"input_delay_s": 0.012, "output_delay_s": 0.012}.get(element)
    ident = identify_log(lg, free=free, start={element: start} if start else None)
    r = ident.result
    assert r.converged
    k = list(r.names).index(element)
    est, se = float(r.values[k]), float(r.stderr[k])
    assert abs(est - truth) < 3 * se, (est, se)
    assert se < 0.1 * truth   # and the log determines it well


def test_freed_sensor_filter_converges_with_the_sampled_gain():
    """Filter error with the exactly sampled gain (the FFAD default) on a 10 s campaign log (40
    KTAS, Dryden turbulence 1 ft/s, noise) whose truth has a 20 Hz filter on every response
    channel, ``sensor_filter_hz`` freed from none (start 12.5 Hz): the relaxation reaches ``R =
    cov(innovations)`` (converged, R never frozen) and the cut-off is recovered within 3
    Cramer-Rao errors and 1 Hz (seeds 1-5: 19.50-20.20 Hz, se 0.30-0.33 Hz).  Every output is
    then a filter state, so no output measures the gust state directly: with the book's ``F``
    compensation (factor 1 for it) the adopted R had no sampled filter ("F too large for this
    R") and R stayed at its output-error start, 4.6-6 (log) away from the innovation variances:
    not converged, or R frozen (:func:`~ffad_opt.identify.methods.filter_error.relaxation.compensation_weights`)."""
    from dataclasses import replace

    from ffad_opt.campaign import CampaignSpec, flight_log, simulate_campaign, truth_vehicle
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs
    from ffad_opt.vehicle import load_vehicle

    spec = CampaignSpec(seed=1, duration_s=10.0, speeds_kt=(40.0,))
    truth = replace(truth_vehicle(spec), timing={"sensor_filter_hz": 20.0})
    logs = [flight_log(r) for r in simulate_campaign(spec, truth)]
    ident = identify_ffad_logs(logs, load_vehicle(spec.base_vehicle), method="fem",
                               free=("C_Q1_alpha", "zeta1", "omega1", "sensor_filter_hz"))
    r = ident.result
    assert r.converged and r.r_frozen_after is None, r.message
    assert not any(w.startswith("not converged") for w in r.warnings), r.warnings
    est, se = r["sensor_filter_hz"].value, r["sensor_filter_hz"].stderr
    assert abs(est - 20.0) < min(3 * se, 1.0), (est, se)
    assert se < 0.05 * 20.0


def test_measured_deflections_do_not_get_input_elements(tmp_path, capsys):
    """A log without '# surface_columns: commands' (every existing log) refuses a freed servo."""
    log = ROOT / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv"
    rc = main(["identify", str(log), "--free", "CL_alpha,servo_tau_s"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "measured deflections" in err[0], err


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("argv,match", [
    (["simulate", "--set", "input_delay_s=-0.01"], "input_delay_s = -0.01 must be non-negative"),
    (["simulate", "--set", "servo_tau_s=-0.02"], "servo_tau_s = -0.02 must be non-negative"),
    (["simulate", "--set", "servo_omega_radps=60"], "needs a positive damping servo_zeta"),
    (["simulate", "--set", "servo_tau_d3_s=0.02"], "unknown vehicle parameter"),
])
def test_bad_timing_input_one_line_exit_2(tmp_path, capsys, argv, match):
    base = ["--altitude-ft", "3000", "--airspeed-fps", "60", "--maneuver", "doublet", "--amplitude-deg", "1",
            "--duration-s", "2", "--out", str(tmp_path / "x.csv")]
    rc = main(argv[:1] + base + argv[1:])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and match in err[0], err
    assert not (tmp_path / "x.csv").exists()


def test_bad_vehicle_timing_and_unknown_free_name(tmp_path, capsys):
    veh = tmp_path / "v.toml"
    veh.write_text(f'[vehicle]\nextends = "{ROOT / "problems" / "ffad.toml"}"\nname = "v"\n'
                   '[timing]\nsensor_filter_hz = { value = -5.0, unit = "Hz", source = "test" }\n')
    rc = main(["linearize", "--vehicle", str(veh), "--altitude-ft", "3000", "--airspeed-fps", "60"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "sensor_filter_hz = -5.0 must be non-negative" in err[0], err
    log = ROOT / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv"
    rc = main(["identify", str(log), "--free", "CL_alpha,servo_tau"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "servo_tau" in err[0] and "did you mean" in err[0], err
