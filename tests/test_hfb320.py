"""HFB-320 test case 4 (Jategaonkar 2nd ed., ch. 4) on the real DLR flight record.

The record is not part of the project: it is read from ``$FFAD_SHARED/data/hfb320`` or
``<repo>/../shared/data/hfb320``; the data-dependent tests skip when it is absent.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from ffad_opt.errors import FlightLogError, IdentificationError, InputError
from ffad_opt.identify.core.engine import estimate, evaluate_cost, multistart
from ffad_opt.identify.core.oeproblem import setup
from ffad_opt.identify.methods.equation_error.estimate import equation_error_start, regress, robust_estimate
from ffad_opt.identify.problem_files.records import read_asc
from ffad_opt.identify.models.reference_cases import HFB320_X0 as BOOK_X0
from ffad_opt.identify.models.reference_cases import reference_model

# the book's test case 4 as printed (the model is the data file problems/models/hfb320.toml;
# these literals check that file against the book)
CONSTANTS = {"g": 9.80665, "S_by_m": 4.0280e-3, "Sc_by_Iy": 8.0027e-4, "FEIYLT": -7.0153e-6, "V0": 104.67,
             "m": 7472.0, "sigma_T": 0.0524, "rho": 0.7920, "cbarH": 1.215}
OUTPUTS = ("V", "alpha", "theta", "q", "qdot", "ax", "az")
PARAMS = ("CD0", "CDV", "CDalpha", "CL0", "CLV", "CLalpha", "Cm0", "CmV", "Cmalpha", "Cmq", "Cmde")
BOOK_START = {"CD0": 0.00567516, "CDV": 0.00772612, "CDalpha": 0.674256, "CL0": -0.318267, "CLV": 0.260317,
              "CLalpha": 5.37576, "Cm0": 0.0498218, "CmV": 0.0189182, "Cmalpha": -0.498586, "Cmq": -25.8439,
              "Cmde": -0.990687}


def hfb320_model(constants=None):
    return reference_model("hfb320", constants)
from ffad_opt.identify.core.simulator import build_simulator
from ffad_opt.identify.problem_files.problem import load_problem, problems_dir, run_problem


def _shared() -> Path:
    env = os.environ.get("FFAD_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared"


SHARED = _shared()
DATA = SHARED / "data" / "hfb320" / "hfb320_1_10.asc"
DATA_HDR = SHARED / "data" / "hfb320" / "hfb320_1_10_withHeader.asc"
needs_data = pytest.mark.skipif(not DATA.is_file(), reason=f"HFB-320 record not found at {DATA}")

#: full convergence (relative det(R) change < 1e-10) from the book's start values:
#: name -> (estimate, Cramer-Rao standard error)
OPTIMUM = {
    "CD0": (0.1177763316, 0.003226319075),
    "CDV": (-0.05177293462, 0.002799625404),
    "CDalpha": (0.2349530776, 0.006384293407),
    "CL0": (-0.2044937141, 0.01961144335),
    "CLV": (0.3634045713, 0.01723889399),
    "CLalpha": (3.211689798, 0.03939877791),
    "Cm0": (0.1343938115, 0.005113485294),
    "CmV": (-0.01389543903, 0.004723368209),
    "Cmalpha": (-1.002316616, 0.008670307996),
    "Cmq": (-27.06310651, 0.6812580414),
    "Cmde": (-1.437191134, 0.01743406417),
}
OPT_COST = 3.0161391051e-24
OPT_RMS = {"V": 0.57062, "alpha": 2.2750e-3, "theta": 1.2049e-2, "q": 2.6334e-3,
           "qdot": 7.8998e-3, "ax": 2.4574e-2, "az": 0.21718}


@pytest.fixture(scope="module")
def rec():
    if not DATA.is_file():
        pytest.skip(f"HFB-320 record not found at {DATA}")
    return read_asc(DATA)


@pytest.fixture(scope="module")
def model():
    return hfb320_model()


@pytest.fixture(scope="module")
def prob(model, rec):
    return setup(model, rec.t, rec.u, rec.y, PARAMS, x0=BOOK_X0)


@pytest.fixture(scope="module")
def full(model, rec, prob):
    return estimate(model, rec.t, rec.u, rec.y, PARAMS, start=BOOK_START, problem=prob, tol=1e-10,
                    max_iter=100)


# ----------------------------------------------------------------------------------------
# reader
# ----------------------------------------------------------------------------------------
@needs_data
def test_reader_both_formats(rec):
    assert rec.u.shape == (601, 2) and rec.y.shape == (601, 7)
    assert rec.t[-1] == pytest.approx(60.0) and rec.dt == 0.1
    assert -10.5 < np.mean(rec.y[:, 6]) < -9.0  # column 11 is az (about -9.9 m/s^2), not ay
    if DATA_HDR.is_file():
        hdr = read_asc(DATA_HDR)
        assert len(hdr.header) >= 2 and "THRUST" in " ".join(hdr.header)
        assert np.array_equal(hdr.data, rec.data)


def _write(path: Path, rows, header=()):
    path.write_text("\n".join(list(header) + [" ".join(map(str, r)) for r in rows]) + "\n")
    return path


def _rows(n=5, ncol=20):
    return [[0.1 * k] + [1.0 + j for j in range(ncol - 1)] for k in range(n)]


def test_reader_errors(tmp_path):
    with pytest.raises(FlightLogError, match="cannot read"):
        read_asc(tmp_path / "missing.asc")
    with pytest.raises(FlightLogError, match="no data rows"):
        read_asc(_write(tmp_path / "empty.asc", [], header=["T DELV"]))
    rows = _rows()
    rows[3] = rows[3][:-1]
    with pytest.raises(FlightLogError, match=r"row 4 has 19 columns, expected 20"):
        read_asc(_write(tmp_path / "ragged.asc", rows))
    rows = [[str(v) for v in r] for r in _rows()]
    rows[2][5] = "abc"
    with pytest.raises(FlightLogError, match=r"row 5, column 6: not a number: 'abc'"):
        read_asc(_write(tmp_path / "nan.asc", rows, header=["T DELV", "s rad"]))
    with pytest.raises(FlightLogError, match=r"missing column\(s\) 11 \(az\)"):
        read_asc(_write(tmp_path / "narrow.asc", _rows(ncol=10)))
    rows = _rows()
    rows[2][0] = 0.5
    with pytest.raises(FlightLogError, match=r"row 3, column 1 \(t\): time step"):
        read_asc(_write(tmp_path / "time.asc", rows))
    ok = read_asc(_write(tmp_path / "ok.asc", _rows(), header=["title", "T DELV PDYN"]))
    assert ok.header == ("title", "T DELV PDYN") and ok.n == 5


# ----------------------------------------------------------------------------------------
# model
# ----------------------------------------------------------------------------------------
def test_model_definition(model):
    assert model.states == ("V", "alpha", "theta", "q")
    assert model.inputs == ("delta_e", "F")
    assert model.outputs == OUTPUTS and model.params == PARAMS
    assert dict(model.constants) == CONSTANTS
    x = [106.0, 0.11, 0.10, 0.01]
    u = [-0.005, 11600.0]
    p = [BOOK_START[n] for n in PARAMS]
    xdot = np.asarray(model.f(x, u, p)).ravel()
    y = np.asarray(model.g(x, u, p)).ravel()
    assert xdot[2] == x[3]
    assert y[4] == pytest.approx(xdot[3])  # qdot output = qdot state equation
    # hand evaluation of Vdot
    qbar = 0.5 * 0.792 * 106.0**2
    CD = p[0] + p[1] * 106.0 / 104.67 + p[2] * 0.11
    vdot = -4.028e-3 * qbar * CD + 11600.0 * math.cos(0.11 + 0.0524) / 7472 + 9.80665 * math.sin(0.01)
    assert xdot[0] == pytest.approx(vdot, rel=1e-12)


@needs_data
def test_sensitivities_against_finite_differences(model, rec):
    sim = build_simulator(model, rec.dt, 200, wrt=("CLalpha", "Cmq", "CDV"))
    x0 = np.array([BOOK_X0[s] for s in model.states])
    p = np.array([OPTIMUM[n][0] for n in PARAMS])
    Y, dY = sim.sensitivities(x0, np.zeros((4, 3)), rec.u[:200], p)
    for j, name in enumerate(("CLalpha", "Cmq", "CDV")):
        i = PARAMS.index(name)
        h = 1e-6 * abs(p[i])
        pp, pm = p.copy(), p.copy()
        pp[i] += h
        pm[i] -= h
        fd = (sim.simulate(x0, rec.u[:200], pp) - sim.simulate(x0, rec.u[:200], pm)) / (2 * h)
        assert np.allclose(dY[:, :, j], fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())


# ----------------------------------------------------------------------------------------
# estimation
# ----------------------------------------------------------------------------------------
@needs_data
def test_cost_at_book_start(model, rec, prob):
    c = evaluate_cost(model, rec.t, rec.u, rec.y, BOOK_START, problem=prob)
    assert c == pytest.approx(1.146164e-18, rel=1e-5)


@needs_data
def test_converges_from_book_start_with_book_criterion(model, rec, prob):
    res = estimate(model, rec.t, rec.u, rec.y, PARAMS, start=BOOK_START, problem=prob)  # tol 1e-4
    assert res.converged and res.iterations == 5
    assert res.cost == pytest.approx(OPT_COST, rel=1e-5)
    for name, (value, sd) in OPTIMUM.items():
        # stopping at the book's criterion moves the estimates by < 0.05 sigma
        assert abs(res[name].value - value) < 0.05 * sd, name
        assert res[name].stderr == pytest.approx(sd, rel=1e-3)


@needs_data
def test_full_convergence_pinned(full):
    assert full.converged
    assert full.cost == pytest.approx(OPT_COST, rel=1e-8)
    for name, (value, sd) in OPTIMUM.items():
        assert full[name].value == pytest.approx(value, rel=1e-4), name
        assert full[name].stderr == pytest.approx(sd, rel=1e-4), name
        assert full[name].initial == BOOK_START[name]
    for k, v in OPT_RMS.items():
        assert full.rms[k] == pytest.approx(v, rel=1e-3)
    pairs = {w for w in full.warnings if w.startswith("high correlation")}
    assert any("CD0 and CDV" in w for w in pairs)
    assert any("CL0 and CLV" in w for w in pairs)
    assert any("Cm0 and CmV" in w for w in pairs)
    assert len(pairs) == 3
    assert not any("poor fit" in w or "ill-conditioned" in w for w in full.warnings)


@needs_data
def test_weighted_output_converges(model, rec):
    # review case: weight 100 on V used to stop "step halving failed" (det R 2.28e-23)
    prob = setup(model, rec.t, rec.u, rec.y, PARAMS, x0=BOOK_X0, weights={"V": 100.0})
    res = estimate(model, rec.t, rec.u, rec.y, PARAMS, start=BOOK_START, problem=prob)
    assert res.converged, res.message
    assert all(h2.cost <= h1.cost for h1, h2 in zip(res.history, res.history[1:]))
    r = np.diag(res.R)
    assert math.log(res.cost) == pytest.approx(100.0 * math.log(r[0]) + np.log(r[1:]).sum(),
                                               rel=1e-10)
    full = estimate(model, rec.t, rec.u, rec.y, PARAMS, start=BOOK_START, problem=prob, tol=1e-10,
                    max_iter=100)
    assert full.converged
    assert full["CLalpha"].value == pytest.approx(2.3737, rel=1e-3)
    assert abs(res["CLalpha"].value - full["CLalpha"].value) < 0.1 * full["CLalpha"].stderr


@needs_data
def test_levenberg_marquardt_same_optimum(model, rec, prob, full):
    res = estimate(model, rec.t, rec.u, rec.y, PARAMS, start=BOOK_START, problem=prob,
                   method="levenberg-marquardt", tol=1e-10, max_iter=100)
    assert res.converged
    assert np.allclose(res.values, full.values, rtol=1e-5)


@needs_data
def test_jit_simulator_same_result(model, rec, full):
    sim = build_simulator(model, rec.dt, rec.n, wrt=PARAMS, jit=True)
    res = estimate(model, rec.t, rec.u, rec.y, PARAMS, start=BOOK_START, x0=BOOK_X0, simulator=sim,
                   tol=1e-10, max_iter=100)
    assert np.allclose(res.values, full.values, rtol=1e-7)


# ----------------------------------------------------------------------------------------
# robust start
# ----------------------------------------------------------------------------------------
def test_regress_exact():
    x = np.linspace(0, 1, 50)
    reg = regress(2.0 + 3.0 * x, {"a": np.ones_like(x), "b": x})
    assert np.allclose(reg.estimates, [2.0, 3.0]) and reg.r_squared == pytest.approx(1.0)


@needs_data
def test_equation_error_start(model, rec, prob, full):
    ee = equation_error_start(model, rec.u, rec.y)
    assert set(ee) == set(PARAMS)
    # right signs and magnitudes, independent of any guess
    assert 2.0 < ee["CLalpha"] < 6.0 and ee["Cmalpha"] < 0 and ee["Cmq"] < 0 and ee["Cmde"] < 0
    c_ee = evaluate_cost(model, rec.t, rec.u, rec.y, ee, problem=prob)
    assert c_ee < evaluate_cost(model, rec.t, rec.u, rec.y, BOOK_START, problem=prob)
    res = estimate(model, rec.t, rec.u, rec.y, PARAMS, start=ee, problem=prob, tol=1e-10)
    assert np.allclose(res.values, full.values, rtol=1e-5)


@needs_data
def test_robust_estimate_from_a_bad_start(model, rec, prob, full):
    bad = {**{k: v for k, (v, _) in OPTIMUM.items()}, "Cmalpha": 0.5}  # statically unstable start
    plain = estimate(model, rec.t, rec.u, rec.y, PARAMS, start=bad, problem=prob)
    assert plain.cost > 1e3 * OPT_COST
    assert any("poor fit" in w for w in plain.warnings)
    res = robust_estimate(model, rec.t, rec.u, rec.y, PARAMS, start=bad, problem=prob)
    assert res.cost == pytest.approx(OPT_COST, rel=1e-5)
    assert "equation-error" in res.warnings[-1]


@needs_data
def test_multistart(model, rec, prob, full):
    boxes = {k: (0.0, 2.0 * v) for k, (v, _) in OPTIMUM.items()}  # +-100 % of the optimum
    ms = multistart(model, rec.t, rec.u, rec.y, PARAMS, boxes, n=6, seed=0, problem=prob)
    assert ms.best.cost == pytest.approx(OPT_COST, rel=1e-5)
    assert 0 < ms.fraction <= 1 and len(ms.results) == 6


# ----------------------------------------------------------------------------------------
# problem file
# ----------------------------------------------------------------------------------------
def test_problem_file_loads():
    spec = load_problem("hfb320/oem")
    assert spec.model == "hfb320" and spec.free == PARAMS
    assert spec.start == BOOK_START
    assert dict(spec.x0) == BOOK_X0
    assert spec.outputs == OUTPUTS and spec.tol == 1e-4
    # the legacy method name is output error with that optimizer
    assert spec.method == "oem" and spec.optimizer == "gauss-newton"
    assert spec.data.inputs == {"delta_e": 2, "F": 4}
    assert spec.data.outputs["az"] == 11
    for name, (value, _) in OPTIMUM.items():
        lo, hi = spec.bounds[name]
        assert lo < value < hi  # bounds do not bind at the optimum
    assert load_problem(problems_dir() / "hfb320" / "oem.toml") == spec


@needs_data
def test_run_problem_matches_direct_call(full):
    res = run_problem("hfb320/oem", shared=SHARED / "", tol=1e-10, max_iter=100)
    assert np.allclose(res.values, full.values, rtol=1e-8)
    rob = run_problem("hfb320/oem", shared=SHARED, start_mode="robust")
    assert rob.cost == pytest.approx(OPT_COST, rel=1e-5)


def _edit(tmp_path, old, new):
    src = (problems_dir() / "hfb320" / "oem.toml").read_text()
    assert old in src
    p = tmp_path / "p.toml"
    p.write_text(src.replace(old, new))
    return p


def test_problem_file_validation(tmp_path):
    p = _edit(tmp_path, "tol = 1e-4", "tol = 1e-4\ntolerance = 1")
    with pytest.raises(InputError, match=r"p\.toml: unknown key 'estimation\.tolerance'"):
        load_problem(p)
    p = _edit(tmp_path, "CD0     = { start", "CD0     = { strat = 1, start")
    with pytest.raises(InputError, match=r"p\.toml: unknown key 'parameters\.CD0\.strat'"):
        load_problem(p)
    p = _edit(tmp_path, "[problem]", "[problems]\nx = 1\n[problem]")
    with pytest.raises(InputError, match=r"unknown key 'problems'"):
        load_problem(p)
    p = _edit(tmp_path, 'model = "hfb320"\n', "")
    with pytest.raises(InputError, match=r"missing required key 'problem\.model'"):
        load_problem(p)
    p = _edit(tmp_path, 'method = "gauss-newton"', 'method = "newton"')
    with pytest.raises(InputError, match=r"estimation\.method: unknown method 'newton'; valid: oem, fem"):
        load_problem(p)
    p = _edit(tmp_path, "delta_e = 2", 'delta_e = "two"')
    with pytest.raises(InputError, match=r"data\.inputs\.delta_e: must be an integer"):
        load_problem(p)
    p = _edit(tmp_path, "bounds = [-1.0, 1.0], unit = \"-\" }\nCDV", "bounds = [1.0, -1.0], unit = \"-\" }\nCDV")
    with pytest.raises(InputError, match=r"parameters\.CD0\.bounds: lower"):
        load_problem(p)
    with pytest.raises(InputError, match="not found"):
        load_problem(tmp_path / "nope.toml")
    # an empty fit list was a numpy ValueError traceback at load time of the data (review K)
    p = _edit(tmp_path, 'fit = ["V", "alpha", "theta", "q", "qdot", "ax", "az"]', "fit = []")
    with pytest.raises(InputError, match=r"outputs\.fit: empty list"):
        load_problem(p)


def test_problem_unknown_model_and_parameter(tmp_path):
    p = _edit(tmp_path, 'model = "hfb320"', 'model = "nosuchmodel"')
    with pytest.raises(InputError, match="unknown model 'nosuchmodel'; known: .*attas-short-period.*ffad.*hfb320"):
        run_problem(p)
    p = _edit(tmp_path, 'model = "hfb320"', 'model = "ffad"')
    with pytest.raises(InputError, match="model 'ffad' is the aeroelastic vehicle family"):
        run_problem(p)
    # a parameter the model file does not have: refused when the problem file is read
    p = _edit(tmp_path, "CD0     = {", "CDzero  = {")
    p2 = tmp_path / "q.toml"
    p2.write_text(p.read_text())
    with pytest.raises(InputError, match=r"parameters\.CDzero: model 'hfb320' has no parameter 'CDzero'; its parameters: CD0, CDV"):
        load_problem(p2)


def test_problem_data_relative_to_file(tmp_path):
    if not DATA.is_file():
        pytest.skip("needs the record")
    try:
        os.symlink(DATA, tmp_path / "rec.asc")  # a link, not a copy of the record
    except OSError:
        pytest.skip("cannot create a symbolic link")
    p = _edit(tmp_path, 'file = "data/hfb320/hfb320_1_10.asc"\nroot = "shared"',
              'file = "rec.asc"\nroot = "problem"')
    spec = load_problem(p)
    assert spec.data_path() == (tmp_path / "rec.asc").resolve()
    res = run_problem(spec, max_iter=2)
    assert res.iterations == 2
