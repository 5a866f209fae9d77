"""The reference tool's test cases (FVSysID, ``../shared/data/fvsysid``): readers, models,
unstable-plant detection and multiple shooting.

Synthetic tests (always run) recover known parameters from simulated records; the tests on
the shared records skip when ``$FFAD_SHARED/data/fvsysid`` / ``<repo>/../shared/data/fvsysid``
is absent.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from ffad_opt.errors import FlightLogError, InputError
from ffad_opt.identify.core.engine import estimate
from ffad_opt.identify.problem_files.records import Signal, extract_signals, read_mat, read_unstable_asc, signal_from_spec
from ffad_opt.identify.models.reference_cases import DEG, UNSTABLE_TRUTH, closed_loop_record, reference_model
from ffad_opt.identify.methods.multiple_shooting.estimate import estimate_multiple_shooting, run_multiple_shooting
from ffad_opt.identify.core.oeproblem import setup, start_vector
from ffad_opt.identify.core.segments import Segment, build_segmented
from ffad_opt.identify.core.simulator import build_simulator
from ffad_opt.identify.core.stability import eigenvalues, root_check, stability_warnings

# the README's parameter tables (the models are the data files problems/models/*.toml; these
# literals check those files against the README)
TC11_START = {"Z0": -2.52504e-3, "Zalpha": -0.213832, "Zq": 0.0278189, "Zde": 0.166147,
              "M0": 0.271618, "Malpha": -2.73646, "Mq": -1.08034, "Mde": -3.18940}
UNSTABLE_START = {"Zw": -1.22871, "Zq": -1.4768, "Zde": -4.20491, "Mw": 0.116197, "Mq": -2.7067, "Mde": -18.7718}
UNSTABLE_U0 = 44.5695
TC1_START = {"Lp": -3.53744, "Lr": 0.475534, "Lda": -4.93279, "Ldr": 0.73334, "Lbeta": -4.34076,
             "Np": -0.086939, "Nr": -0.169526, "Nda": -0.192049, "Ndr": -0.74855, "Nbeta": 1.55155,
             "Yp": 0.0364, "Yr": 2.130, "Yda": 0.740, "Ydr": 2.279, "Ybeta": -5.193,
             "BX1": 0.02, "BX2": 0.02, "BY1": 0.02, "BY2": 0.02, "BY3": 0.02, "BY4": 0.02, "BY5": 0.02}
LATERAL_PR_PARAMS = ("Lp", "Lr", "Ldla", "Ldlr", "Lbeta", "L0", "Np", "Nr", "Ndla", "Ndlr", "Nbeta", "N0")
TC3_START = {"Lp": -3.53744, "Lr": 0.675534, "Ldla": -4.93279, "Ldlr": 0.73334, "Lbeta": -4.34076,
             "L0": 0.00650204, "Np": -0.086939, "Nr": -0.169526, "Ndla": -0.192049,
             "Ndlr": -0.74855, "Nbeta": 2.05155, "N0": 0.0198767}


def attas_short_period_model():
    return reference_model("attas-short-period")


def attas_lateral_model():
    return reference_model("attas-lateral")


def attas_lateral_pr_model():
    return reference_model("attas-lateral-pr")


def unstable_aircraft_model(u0=None):
    return reference_model("unstable-aircraft", None if u0 is None else {"u0": u0})
from ffad_opt.identify.core.statistics import normal_equations


def _shared() -> Path:
    env = os.environ.get("FFAD_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared"


FVS = _shared() / "data" / "fvsysid"
needs_data = pytest.mark.skipif(not (FVS / "fAttasElv1.mat").is_file(),
                                reason=f"FVSysID records not found in {FVS}")
UNSTABLE_FREE = ("Zw", "Zde", "Mw", "Mq", "Mde")


# --------------------------------------------------------------------------------------------
# readers (no shared data needed)
# --------------------------------------------------------------------------------------------
def _mat(tmp_path, name="rec", variable="rec", data=None):
    import scipy.io as sio

    data = np.arange(60.0).reshape(10, 6) if data is None else data
    path = tmp_path / f"{name}.mat"
    sio.savemat(path, {variable: data})
    return path, data


def test_read_mat_variable_by_name_by_stem_and_missing(tmp_path):
    path, data = _mat(tmp_path, "fAttasElv1", "fAttasElv1")
    assert np.array_equal(read_mat(path), data)
    assert np.array_equal(read_mat(path, "fAttasElv1"), data)
    with pytest.raises(FlightLogError) as exc:
        read_mat(path, "fAttasElv2")
    msg = str(exc.value)
    assert "no variable 'fAttasElv2'" in msg and "fAttasElv1" in msg and "\n" not in msg
    with pytest.raises(FlightLogError, match="not found"):
        read_mat(tmp_path / "nope.mat")
    bad = tmp_path / "bad.mat"
    bad.write_text("not a mat file")
    with pytest.raises(FlightLogError, match="cannot read as a MATLAB .mat file"):
        read_mat(bad)


def test_extract_signals_scale_combination_rows_and_errors(tmp_path):
    path, data = _mat(tmp_path)
    sig = {"a": Signal((3,), (1.0,), 2.0), "d": Signal((5, 4), (0.5, -0.5), DEG)}
    got = extract_signals(path, data, sig, rows=(2, 4))
    assert np.allclose(got[:, 0], 2.0 * data[1:4, 2])
    assert np.allclose(got[:, 1], DEG * 0.5 * (data[1:4, 4] - data[1:4, 3]))
    with pytest.raises(FlightLogError, match=r"column 7 \(a\) does not exist; the file has 6 columns"):
        extract_signals(path, data, {"a": Signal((7,), (1.0,))})
    nan = data.copy()
    nan[4, 2] = np.nan
    with pytest.raises(FlightLogError, match=r"row 5, column 3 \(a\): value is not finite"):
        extract_signals(path, nan, {"a": Signal((3,), (1.0,))})
    # a NaN in a column no signal uses is no error
    assert extract_signals(path, nan, {"b": Signal((2,), (1.0,))}).shape == (10, 1)
    with pytest.raises(FlightLogError, match="rows"):
        extract_signals(path, data, sig, rows=(5, 11))


@pytest.mark.parametrize("spec, msg", [
    ({"column": 3, "columns": [1]}, "exactly one of"),
    ({"columns": [29, 28], "coefficients": [0.5]}, "one per column"),
    ({"column": 0}, "1-based column"),
    ({"column": 3, "gain": 2}, "unknown key 'gain'"),
    ({"column": 3, "scale": "deg"}, "scale must be a finite number"),
])
def test_signal_spec_errors(spec, msg):
    with pytest.raises(InputError, match=msg):
        signal_from_spec(spec, "p.toml: data.inputs.x")


def test_signal_spec_forms():
    assert signal_from_spec(13, "k") == Signal((13,), (1.0,), 1.0)
    assert signal_from_spec({"column": 13, "scale": 0.5}, "k") == Signal((13,), (1.0,), 0.5)
    s = signal_from_spec({"columns": [29, 28], "coefficients": [0.5, -0.5], "scale": DEG}, "k")
    assert s.columns == (29, 28) and s.coefficients == (0.5, -0.5) and s.scale == DEG


def _write_problem(tmp_path, mat_name, variable_line="", column=3):
    text = f"""
[problem]
name = "t"
model = "unstable-aircraft"
[data]
file = "{mat_name}"
root = "problem"
format = "mat"
dt = 0.05
{variable_line}
[data.inputs]
delta_e = {{ column = 5, scale = 0.5 }}
[data.outputs]
az = 6
w = {column}
q = {{ columns = [4, 2], coefficients = [1.0, -1.0] }}
[initial_state]
values = {{ w = 0.0, q = 0.0 }}
[parameters]
Zw = -1.2
Zq = {{ start = -1.4768, free = false }}
Zde = -4.2
Mw = 0.1
Mq = -2.7
Mde = -18.0
"""
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


def test_problem_file_mat_format(tmp_path):
    from ffad_opt.identify.problem_files.problem import load_problem, load_problem_data

    rng = np.random.default_rng(0)
    _, data = _mat(tmp_path, "rec", "rec", rng.normal(size=(40, 6)))
    spec = load_problem(_write_problem(tmp_path, "rec.mat"))
    t, u, y = load_problem_data(spec)
    assert np.allclose(t, 0.05 * np.arange(40))
    assert np.allclose(u[:, 0], 0.5 * data[:, 4])
    assert np.allclose(y, np.column_stack([data[:, 5], data[:, 2], data[:, 3] - data[:, 1]]))


def test_cli_mat_errors_are_one_line(tmp_path, capsys):
    """Issue 7 examples: a .mat file without the expected variable and a column index beyond
    the array give one line on stderr and exit status 2."""
    from ffad_opt.cli import main

    mat, _ = _mat(tmp_path, "rec", "other")
    for variable_line, column, expect in (('variable = "rec"', 3, "no variable 'rec'"),
                                          ("", 60, "column 60 (w) does not exist")):
        prob = _write_problem(tmp_path, "rec.mat", variable_line, column)
        code = main(["identify", str(mat), "--problem", str(prob)])
        _, err = capsys.readouterr()
        assert code == 2 and expect in err and len(err.strip().splitlines()) == 1, err


# --------------------------------------------------------------------------------------------
# synthetic unstable aircraft flown closed loop
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def closed_loop():
    """301 samples at 0.05 s of the unstable plant flown closed loop (fvsysid.closed_loop_record:
    one-sample-delay state feedback, pilot 3-2-1-1 and a doublet, sensor noise, seed 7)."""
    model = unstable_aircraft_model()
    t, de, z, _ = closed_loop_record(seed=7)
    prob = setup(model, t, de, z, UNSTABLE_FREE, x0={"w": 0.0, "q": 0.0}, fixed={"Zq": UNSTABLE_TRUTH["Zq"]})
    return model, prob


def test_root_check_of_the_unstable_start(closed_loop):
    """The README's start values give the open-loop plant a real root
    lambda = (tr + sqrt(tr^2 - 4 det)) / 2 with A = [[Zw, u0 + Zq], [Mw, Mq]]: the check finds
    it (exact Jacobian, to 1e-12) and flags it (lambda T = 0.388 * 15 s >> 1)."""
    model, prob = closed_loop
    s = UNSTABLE_START
    tr, det = s["Zw"] + s["Mq"], s["Zw"] * s["Mq"] - (UNSTABLE_U0 + s["Zq"]) * s["Mw"]
    lam = 0.5 * (tr + math.sqrt(tr * tr - 4.0 * det))
    rc = root_check(model, model.param_vector(s), [0.0, 0.0], prob.U, prob.dt, prob.Z, prob.outputs)
    assert rc.eigenvalue.real == pytest.approx(lam, rel=1e-12) and rc.unstable
    assert rc.growth == pytest.approx(math.exp(lam * 15.0), rel=1e-9)


def test_plain_output_error_warns_on_the_unstable_plant(closed_loop):
    """Plain output error from the README's start values integrates an unstable model: the
    one-line warnings name the unstable root and the growing sensitivities."""
    model, prob = closed_loop
    th = start_vector(prob, UNSTABLE_START)
    Y, dY = prob.simulate_sens(th)
    r = np.mean((prob.Z - Y) ** 2, axis=0)
    p = prob.split(th)[0]
    w = stability_warnings(model, p, prob.x0_base, prob.U, prob.dt, where="at the start values",
                           Z=prob.Z, outputs=prob.outputs, dY=dY, r=r, names=prob.names)
    assert len(w) == 2 and all("\n" not in x for x in w)
    assert w[0].startswith("unstable model at the start values: eigenvalue 0.388")
    assert w[1].startswith("sensitivities grow at the start values") and "multiple-shooting" in w[1]


def test_multiple_shooting_recovers_the_unstable_plant(closed_loop):
    """Multiple shooting (node every 10 samples) from the README's start values recovers the
    true unstable plant: every parameter within 4 Cramer-Rao standard errors of the truth
    (a 4-sigma miss has probability ~6e-5 per parameter), the identified root within 5 % of
    the true +0.690 1/s, and the continuity defects at round-off."""
    model, prob = closed_loop
    res = estimate_multiple_shooting(prob, UNSTABLE_START, node_interval=10)
    assert res.converged, res.message
    for k in UNSTABLE_FREE:
        assert abs(res[k].value - UNSTABLE_TRUTH[k]) < 4.0 * res[k].stderr, (k, res[k])
    ev = eigenvalues(model, model.param_vector(dict(res.model_params)), [0, 0], [0])
    true_ev = eigenvalues(model, model.param_vector(UNSTABLE_TRUTH), [0, 0], [0])
    assert ev.real.max() > 0 and ev.real.max() == pytest.approx(true_ev.real.max(), rel=0.05)
    assert float(res.message.split("defect ")[1].rstrip(")")) < 1e-10
    # the estimate is an unstable plant: the note on the Cramer-Rao ellipsoid (one line)
    notes = [w for w in res.warnings if w.startswith("unstable plant at the estimate")]
    assert len(notes) == 1 and "likelihood-ratio" in notes[0] and "\n" not in notes[0]


def test_multiple_shooting_stderr_is_the_output_error_cramer_rao_bound(closed_loop):
    """At the multiple-shooting optimum the condensed Gauss-Newton information equals the
    output-error one (single-shooting sensitivities of the same trajectory): standard errors
    agree to 1e-6 relative, and the Gauss-Newton step of output error from there is below 1e-3
    standard errors (the point is the ML optimum of the output-error cost too)."""
    model, prob = closed_loop
    res = estimate_multiple_shooting(prob, UNSTABLE_START, node_interval=10, tol=1e-9)
    Y, dY = prob.simulate_sens(res.values)
    E = prob.Z - Y
    r = np.mean(E * E, axis=0)
    M, G = normal_equations(dY, E, 1.0 / r)
    assert np.sqrt(np.diag(np.linalg.inv(M))) == pytest.approx(res.stderr, rel=1e-6)
    assert np.max(np.abs(np.linalg.solve(M, G)) / res.stderr) < 1e-3
    assert res.cost == pytest.approx(float(np.prod(r)), rel=1e-10)


def test_multiple_shooting_multistart_on_the_unstable_plant(closed_loop):
    """Four starts, each parameter scaled by a factor drawn from [0.6, 1.4] (seed 3) around the
    README's start values: all reach the same det(R) within 1e-6 relative."""
    model, prob = closed_loop
    base = start_vector(prob, UNSTABLE_START)
    rng = np.random.default_rng(3)
    costs = [estimate_multiple_shooting(prob, dict(zip(prob.names, base * rng.uniform(0.6, 1.4, base.shape))),
                                        node_interval=10, tol=1e-8).cost for _ in range(4)]
    assert max(costs) == pytest.approx(min(costs), rel=1e-6), costs


# --------------------------------------------------------------------------------------------
# multiple shooting with segments, biases and estimated x0 on a stable model
# --------------------------------------------------------------------------------------------
TC3_TRUTH = {"Lp": -2.07, "Lr": 1.03, "Ldla": -6.3, "Ldlr": 1.15, "Lbeta": -3.84, "L0": 0.01,
             "Np": -0.18, "Nr": -0.49, "Ndla": -0.39, "Ndlr": -1.76, "Nbeta": 3.03, "N0": 0.035}


def test_multiple_shooting_equals_output_error_on_segments():
    """Two segments of the TC3 model (one with x0 estimated, one with a bias on r): multiple
    shooting and output error (engine.estimate on each single-segment problem would not share
    parameters, so the check is the stationarity of the segmented output-error cost) reach the
    same ML optimum: Gauss-Newton step from the multiple-shooting estimate below 1e-3 standard
    errors, equal standard errors (1e-6), true parameters within 4 standard errors."""
    model = attas_lateral_pr_model()
    p = model.param_vector(TC3_TRUTH)
    rng = np.random.default_rng(5)
    segs = []
    for i, (n, x0) in enumerate(((400, (0.01, -0.002)), (300, (0.02, 0.004)))):
        t = np.arange(n) * 0.04
        u = np.column_stack([0.1 * np.sin(0.9 * t + i) * (t < 6), 0.05 * np.sign(np.sin(0.7 * t)) * (t > 6),
                             0.03 * np.sin(1.3 * t)])
        y = build_simulator(model, 0.04, n).simulate(np.array(x0), u, p)
        if i == 1:
            y[:, 1] += 0.003
        segs.append(Segment(f"s{i + 1}", t, u, y + rng.normal(0.0, [0.004, 0.002], y.shape),
                            x0="estimate" if i == 0 else "fixed", x0_values=dict(zip(model.states, x0)),
                            output_bias=("r",) if i == 1 else ()))
    sp = build_segmented(model, segs, LATERAL_PR_PARAMS)
    res = estimate_multiple_shooting(sp, {k: 0.8 * v for k, v in TC3_TRUTH.items()}, node_interval=10, tol=1e-9)
    assert res.converged, res.message
    Y, dY = sp.simulate_sens(res.values)
    E = sp.Z - Y
    r = np.mean(E * E, axis=0)
    M, G = normal_equations(dY, E, 1.0 / r)
    assert np.sqrt(np.diag(np.linalg.inv(M))) == pytest.approx(res.stderr, rel=1e-6)
    assert np.max(np.abs(np.linalg.solve(M, G)) / res.stderr) < 1e-3
    assert not any(w.startswith("unstable plant") for w in res.warnings)   # a stable plant
    truth = dict(TC3_TRUTH, **{"x0_p[s1]": 0.01, "x0_r[s1]": -0.002, "bias_r[s2]": 0.003})
    for i, nm in enumerate(sp.names):
        assert abs(res.values[i] - truth[nm]) < 4.0 * res.stderr[i], (nm, res.values[i], truth[nm])


def test_multiple_shooting_input_errors(closed_loop):
    model, prob = closed_loop
    with pytest.raises(InputError, match="node_interval"):
        estimate_multiple_shooting(prob, UNSTABLE_START, node_interval=0)
    with pytest.raises(InputError, match="exceeds the longest segment"):
        estimate_multiple_shooting(prob, UNSTABLE_START, node_interval=1000)
    with pytest.raises(InputError, match="unknown key"):
        run_multiple_shooting(prob, UNSTABLE_START, {"nodes": 3})
    with pytest.raises(InputError, match="ipopt must be a table"):
        run_multiple_shooting(prob, UNSTABLE_START, {"ipopt": 3})


# --------------------------------------------------------------------------------------------
# the shared records
# --------------------------------------------------------------------------------------------
def _attas(name, outputs):
    data = read_mat(FVS / f"{name}.mat")
    sig = {"delta_a": Signal((29, 28), (0.5, -0.5), DEG), "delta_r": Signal((30,), (1.0,), DEG),
           "beta": Signal((14,), (1.0,), DEG), "delta_e": Signal((22,), (1.0,), DEG)}
    osig = {"alpha": Signal((13,), (1.0,), DEG), "q": Signal((8,), (1.0,), DEG),
            "pdot": Signal((17,), (1.0,), DEG), "rdot": Signal((19,), (1.0,), DEG),
            "ay": Signal((3,), (1.0,)), "p": Signal((7,), (1.0,), DEG), "r": Signal((9,), (1.0,), DEG)}
    return data, extract_signals(name, data, sig), extract_signals(name, data, {k: osig[k] for k in outputs})


@needs_data
def test_readers_match_the_readme_ranges():
    """Shapes and the converted ranges printed in the README (3 significant digits): they
    check the unit conversion and the aileron sign convention."""
    d1, u1, y1 = _attas("fAttasElv1", ("alpha", "q"))
    assert d1.shape == (626, 45)
    assert (y1[:, 0].min(), y1[:, 0].max()) == pytest.approx((-0.0127, 0.0913), abs=6e-5)
    assert (u1[:, 3].min(), u1[:, 3].max()) == pytest.approx((-0.0101, 0.0855), abs=6e-5)
    d, u, y = _attas("fAttasAilRud1", ("pdot", "rdot", "ay", "p", "r"))
    assert d.shape == (1502, 45)
    assert (u[:, 0].min(), u[:, 0].max()) == pytest.approx((-0.223, 0.257), abs=6e-4)
    assert (y[:, 0].min(), y[:, 0].max()) == pytest.approx((-2.43, 2.22), abs=6e-3)
    rec = read_unstable_asc(FVS / "unStabAC_sim.asc")
    hdr = read_unstable_asc(FVS / "unStabAC_sim_header.asc")
    assert rec.y.shape == (251, 3) and np.array_equal(rec.y, hdr.y) and np.array_equal(rec.u, hdr.u)
    assert np.abs(rec.y).max(axis=0) == pytest.approx((4.80, 2.95, 0.228), abs=6e-3)
    assert np.all(rec.y[:21] == 0.0) and rec.u[21, 0] != 0.0


@needs_data
def test_tc8_multiple_shooting_finds_an_unstable_plant_plain_oem_a_stable_one():
    """TC8 data.  Plain output error from the README's start converges to a *stable* plant
    and warns that the model it integrated was unstable; multiple shooting finds an unstable
    plant with a det(R) more than 1e10 times smaller, and output error started there stays
    there (it is an optimum of the same cost)."""
    model = unstable_aircraft_model()
    rec = read_unstable_asc(FVS / "unStabAC_sim.asc")
    prob = setup(model, rec.t, rec.u, rec.y, UNSTABLE_FREE, x0={"w": 0.0, "q": 0.0},
                 fixed={"Zq": UNSTABLE_START["Zq"]})
    oem = estimate(model, rec.t, rec.u, rec.y, UNSTABLE_FREE, start=UNSTABLE_START, problem=prob)
    ev_oem = eigenvalues(model, model.param_vector(dict(oem.model_params)), [0, 0], [0])
    assert oem.converged and ev_oem.real.max() < 0
    th = start_vector(prob, UNSTABLE_START)
    Y, dY = prob.simulate_sens(th)
    w = stability_warnings(model, prob.split(th)[0], prob.x0_base, prob.U, prob.dt, where="at the start values",
                           Z=prob.Z, outputs=prob.outputs, dY=dY, r=np.mean((prob.Z - Y) ** 2, axis=0))
    assert any(x.startswith("unstable model at the start values") for x in w)
    ms = estimate_multiple_shooting(prob, UNSTABLE_START, node_interval=10)
    ev = eigenvalues(model, model.param_vector(dict(ms.model_params)), [0, 0], [0])
    assert ms.converged and ev.real.max() > 0.3
    assert ms.cost < 1e-10 * oem.cost
    again = estimate(model, rec.t, rec.u, rec.y, UNSTABLE_FREE, start=ms.best_values, problem=prob, tol=1e-10)
    assert again.cost == pytest.approx(ms.cost, rel=1e-4)
    assert np.max(np.abs(again.values - ms.values) / ms.stderr) < 0.1


@needs_data
def test_tc1_converges_to_one_optimum_from_perturbed_starts():
    """TC1 (22 parameters): the README start and two starts with every parameter scaled by a
    factor from [0.7, 1.3] (seed 1) reach the same det(R) within 1e-6 relative and the same
    estimates within 0.01 standard errors (tol 1e-8)."""
    model = attas_lateral_model()
    _, u, y = _attas("fAttasAilRud1", ("pdot", "rdot", "ay", "p", "r"))
    u = u[:, :3]
    t = 0.04 * np.arange(len(u))
    free = tuple(TC1_START)
    prob = setup(model, t, u, y, free, x0={"p": 0.0, "r": 0.0})
    rng = np.random.default_rng(1)
    starts = [TC1_START] + [{k: v * rng.uniform(0.7, 1.3) for k, v in TC1_START.items()} for _ in range(2)]
    res = [estimate(model, t, u, y, free, start=s, problem=prob, tol=1e-8) for s in starts]
    assert all(r.converged for r in res)
    costs = [r.cost for r in res]
    assert max(costs) == pytest.approx(min(costs), rel=1e-6), costs
    for r in res[1:]:
        assert np.max(np.abs(r.values - res[0].values) / res[0].stderr) < 1e-2
    assert stability_warnings(model, model.param_vector(dict(res[0].model_params)), [0, 0], u, 0.04,
                              where="at the estimate") == []


def test_problem_stability_warnings_one_and_several_segments(closed_loop):
    """The problem-level check gives the same warnings for the one-record problem and for a
    two-segment problem made of the record twice (worst over segments, no duplicates), and
    none for a stable model (det A > 0, trace A < 0)."""
    from ffad_opt.identify.core.stability import problem_stability_warnings

    model, prob = closed_loop
    th = start_vector(prob, UNSTABLE_START)
    Y, dY = prob.simulate_sens(th)
    r = np.mean((prob.Z - Y) ** 2, axis=0)
    one = problem_stability_warnings(prob, th, dY, r, where="at the start values")
    t = prob.dt * np.arange(len(prob.U))
    segs = [Segment(nm, t, prob.U, prob.Z, x0="fixed", x0_values={"w": 0.0, "q": 0.0}) for nm in ("a", "b")]
    sp = build_segmented(model, segs, UNSTABLE_FREE, fixed={"Zq": UNSTABLE_TRUTH["Zq"]})
    ths = sp.start_vector(UNSTABLE_START)
    Ys, dYs = sp.simulate_sens(ths)
    two = problem_stability_warnings(sp, ths, dYs, r, where="at the start values")
    assert len(one) == 2 and len(two) == 2
    assert two[0] == one[0].replace("(x0, u_1)", "(x0, u_1) of segment a")
    assert two[1] == one[1]
    stable = dict(UNSTABLE_START, Mw=-0.05)   # det(A) > 0, trace < 0
    ths = sp.start_vector(stable)
    Ys, dYs = sp.simulate_sens(ths)
    assert problem_stability_warnings(sp, ths, dYs, np.mean((sp.Z - Ys) ** 2, axis=0),
                                      where="at the estimate") == []


# --------------------------------------------------------------------------------------------
# every case: the ML optimum from perturbed starts (shared records)
# --------------------------------------------------------------------------------------------
def _segments(names, outputs, x0):
    """Segments of the ATTAS files ``names``; ``x0``: "book" (all from the first sample of the
    first file, TC11) or "first-sample"."""
    segs, first = [], None
    for nm in names:
        _, u, y = _attas(nm, outputs)
        u = u[:, 3:] if outputs == ("alpha", "q") else u[:, :3]
        if first is None:
            first = dict(zip(outputs, y[0]))
        kw = dict(x0="fixed", x0_values=first) if x0 == "book" else dict(x0="first-sample")
        segs.append(Segment(nm, 0.04 * np.arange(len(u)), u, y, **kw))
    return segs


def _multistart(prob, start, n=3, spread=0.3, seed=0, **kw):
    """The run from ``start`` and ``n`` runs from starts with every estimated quantity scaled
    by a factor from [1 - spread, 1 + spread]."""
    from ffad_opt.identify.core.engine import multistart_problem

    th = prob.start_vector(start)
    boxes = {nm: tuple(sorted((v * (1 - spread), v * (1 + spread)))) for nm, v in zip(prob.names, th)}
    ms = multistart_problem(prob, boxes, n=n, seed=seed, start=start, cost_rtol=1e-6, **kw)
    from ffad_opt.identify.core.engine import estimate_problem

    return estimate_problem(prob, start, **kw), ms


@needs_data
@pytest.mark.parametrize("setup_, cost", [("book", 2.16458e-11), ("first-sample", 2.81735e-11)])
def test_tc11_two_segments_one_optimum_from_perturbed_starts(setup_, cost):
    """TC11 (two segments, 8 parameters), both x0 set-ups: the README start and three starts
    perturbed by up to +-30 % (seed 0) all reach the same det(R) within 1e-6 relative (tol 1e-8),
    multiple shooting reaches it too (1e-6), and the values are those measured when this
    case was set up (4 digits; docs/identification.md)."""
    model = attas_short_period_model()
    prob = build_segmented(model, _segments(("fAttasElv1", "fAttasElv2"), ("alpha", "q"), setup_),
                           tuple(TC11_START))
    res, ms = _multistart(prob, TC11_START, tol=1e-8)
    assert res.converged and ms.fraction == 1.0, ms.costs
    assert res.cost == pytest.approx(cost, rel=1e-4)
    assert np.max(ms.costs) == pytest.approx(res.cost, rel=1e-6)
    shoot = estimate_multiple_shooting(prob, TC11_START, tol=1e-8)
    assert shoot.cost == pytest.approx(res.cost, rel=1e-6)
    assert np.max(np.abs(shoot.values - res.values) / res.stderr) < 1e-2


@needs_data
def test_tc3_two_segments_one_optimum_from_perturbed_starts():
    """TC3 (two 1502-sample segments, each from its own first sample, 12 parameters): the
    README start and three +-30 % perturbed starts (seed 0) reach one det(R) within 1e-6."""
    model = attas_lateral_pr_model()
    prob = build_segmented(model, _segments(("fAttasAilRud1", "fAttasAilRud2"), ("p", "r"), "first-sample"),
                           LATERAL_PR_PARAMS)
    res, ms = _multistart(prob, TC3_START, tol=1e-8)
    assert res.converged and ms.fraction == 1.0, ms.costs
    assert res.cost == pytest.approx(1.32175e-09, rel=1e-4)


@needs_data
def test_tc8_multiple_shooting_one_optimum_from_perturbed_starts():
    """TC8 data, multiple shooting (node every 10 samples): three starts perturbed by up to
    +-40 % (seed 2) around the README start reach the unstable optimum of the README start
    (det(R) within 1e-6 relative)."""
    model = unstable_aircraft_model()
    rec = read_unstable_asc(FVS / "unStabAC_sim.asc")
    prob = setup(model, rec.t, rec.u, rec.y, UNSTABLE_FREE, x0={"w": 0.0, "q": 0.0},
                 fixed={"Zq": UNSTABLE_START["Zq"]})
    th = prob.start_vector(UNSTABLE_START)
    rng = np.random.default_rng(2)
    costs = [estimate_multiple_shooting(prob, dict(zip(prob.names, th * f)), tol=1e-8).cost
             for f in [np.ones(len(th))] + [rng.uniform(0.6, 1.4, len(th)) for _ in range(3)]]
    assert max(costs) == pytest.approx(min(costs), rel=1e-6), costs


# --------------------------------------------------------------------------------------------
# the problem files
# --------------------------------------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems" / "fvsysid"


@needs_data
@pytest.mark.parametrize("name, n_free, cost", [
    ("attas-short-period", 8, 2.16458e-11), ("attas-short-period-natural", 8, 2.81735e-11),
    ("attas-lateral-pr", 12, 1.32175e-09), ("attas-lateral", 22, 9.17020e-20),
    ("unstable-aircraft", 5, 3.11718e-05)])
def test_problem_files_reproduce_the_direct_set_up(name, n_free, cost):
    """Each problem file runs (oem) to the det(R) of the direct set-up of the tests above
    (5 digits); the parameter names are the README's."""
    from ffad_opt.identify.problem_files.problem import load_problem, run_problem

    spec = load_problem(PROBLEMS / f"{name}.toml")
    assert len(spec.free) == n_free
    res = run_problem(spec)
    assert res.converged and res.cost == pytest.approx(cost, rel=1e-5)
    assert tuple(res.names[:n_free]) == spec.free


@needs_data
def test_cli_unstable_aircraft_oem_warns_multiple_shooting_finds_the_unstable_plant(capsys):
    """Acceptance (issue 7): plain oem on the unstable aircraft gives the unstable-model
    warning; --method multiple-shooting estimates an unstable plant (JSON estimates ->
    A = [[Zw, u0 + Zq], [Mw, Mq]] has a root > 0.3 1/s)."""
    import json

    from ffad_opt.cli import main

    asc, toml = str(FVS / "unStabAC_sim.asc"), str(PROBLEMS / "unstable-aircraft.toml")
    assert main(["identify", asc, "--problem", toml, "--json"]) == 0
    out, err = capsys.readouterr()
    d = json.loads(out)
    assert any(w.startswith("unstable model at the start values") for w in d["warnings"])
    # ... and on stderr, one line each (unstable root, growing sensitivities)
    lines = err.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("ffad-opt identify: warning: unstable model at the start")
    assert main(["identify", asc, "--problem", toml, "--method", "multiple-shooting", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["method"] == "multiple-shooting" and d["converged"]
    est = {p["name"]: p["estimate"] for p in d["parameters"]}
    A = np.array([[est["Zw"], UNSTABLE_U0 + UNSTABLE_START["Zq"]], [est["Mw"], est["Mq"]]])
    assert np.linalg.eigvals(A).real.max() > 0.3
    assert not any(w.startswith("unstable model") for w in d["warnings"])


def test_multiple_shooting_refuses_an_initial_state_computed_from_the_parameters(capsys):
    """FFAD logs with the default x0 mode (the equilibrium of the parameters): multiple shooting
    cannot fix node 0 to a function of theta and says so in one line (exit 2)."""
    from ffad_opt.cli import main

    log = ROOT / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv"
    code = main(["identify", str(log), "--method", "multiple-shooting", "--free", "Cm_alpha"])
    _, err = capsys.readouterr()
    assert code == 2 and "--x0-mode trim" in err and len(err.strip().splitlines()) == 1


@needs_data
def test_cli_parameters_carry_the_problem_file_units(capsys):
    """Every estimated quantity names its unit: the README's units per parameter in the
    problem file ([parameters] name = {unit = ...}), in the JSON and the text table."""
    import json

    from ffad_opt.cli import main

    toml = str(PROBLEMS / "attas-short-period.toml")
    assert main(["identify", "--problem", toml, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    units = {p["name"]: p["unit"] for p in d["parameters"]}
    assert units == {"Z0": "rad/s", "Zalpha": "1/s", "Zq": "-", "Zde": "1/s", "M0": "rad/s^2",
                     "Malpha": "1/s^2", "Mq": "1/s", "Mde": "1/s^2"}
    assert main(["identify", "--problem", toml]) == 0
    table = capsys.readouterr().out
    assert any(ln.split()[:1] == ["Malpha"] and ln.rstrip().endswith("1/s^2") for ln in table.splitlines())
