"""Flutter-speed sensitivities and intervals (``ffad_opt.flutter.sensitivity`` / ``.uncertainty``).

Oracles and tolerances
----------------------
* Sensitivities: central finite differences of the *re-solved* boundary (a new vehicle with the
  parameter moved by +-1e-4 of its value, a new model, ``FlutterSolver.boundary`` from scratch),
  to 1e-6 relative (issue 8).  Why that is reachable: the boundary is solved to an airspeed step
  below 1e-8 ft/s with quadratic convergence (error ~1e-14 ft/s), so the FD rounding error is
  ~1e-14 / 1e-4 relative to V' ~ 1, and the truncation error (h^2/6) V'''/V' ~ 1e-8.
* Re-solves (Monte Carlo): the batched Newton re-solve at a parameter draw against the full
  boundary solve of that drawn vehicle, 1e-7 ft/s (both converged to 1e-8 ft/s steps).
* Delta method: the interval is ``V +- z sqrt(g^T C g)`` with ``g`` from the finite differences
  above (independent of the code under test) and ``z = 1.959964`` for 95 %, to 1e-6 relative.
* Monte Carlo: bitwise identical for 0 (in-process), 1 and 2 worker processes (same per-draw
  seeds); quantiles of 400 draws agree with the delta interval to 10 % of its width for a
  small covariance (sampling error of a 2.5 % quantile from 400 draws ~0.17 sigma, i.e. 4 % of
  the 3.92-sigma width; the nonlinearity over a few % parameter spread is smaller).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ffad_opt.cli import main
from ffad_opt.distributed import dask_client
from ffad_opt.eom import build_model
from ffad_opt.errors import InputError
from ffad_opt.flutter import FlutterSolver
from ffad_opt.flutter.sensitivity import BoundarySensitivity
from ffad_opt.flutter.uncertainty import (draw_parameters, monte_carlo, read_identified, uncertain_boundary)
from ffad_opt.flutter.sensitivity import ResolveProblem
from ffad_opt.identify.core.consider import considered_names
from ffad_opt.units import FPS_TO_KT

H = 3000.0
SPEEDS = (30.0, 120.0)
NAMES = ("C_Q1_alpha", "zeta1", "omega1", "Cm_alpha", "modal_force_scale")


def _solve(vehicle, alts=(H,), residualize=()):
    solver = FlutterSolver(build_model(vehicle), residualize=residualize)
    return solver, solver.boundary(list(alts), SPEEDS)


def _by_branch(result):
    return {(p.altitude_ft, p.genesis_mode): p for p in result.points}


def _central_differences(vehicle, names, residualize=(), rel=1e-4):
    """{(h, branch): (dV/dtheta, domega/dtheta)} by re-solving the boundary at theta +- step."""
    out = {}
    for k, n in enumerate(names):
        v0 = vehicle.params[n]
        d = rel * abs(v0)
        plus = _by_branch(_solve(vehicle.with_params({n: v0 + d}), residualize=residualize)[1])
        minus = _by_branch(_solve(vehicle.with_params({n: v0 - d}), residualize=residualize)[1])
        for key in plus:
            gv, gw = out.setdefault(key, (np.zeros(len(names)), np.zeros(len(names))))
            gv[k] = (plus[key].speed_fps - minus[key].speed_fps) / (2 * d)
            gw[k] = (plus[key].frequency_radps - minus[key].frequency_radps) / (2 * d)
    return out


@pytest.fixture(scope="module")
def nominal(ffad):
    solver, result = _solve(ffad.vehicle)
    return solver, result


@pytest.fixture(scope="module")
def fd(ffad):
    return _central_differences(ffad.vehicle, NAMES)


def test_sensitivities_agree_with_central_differences_of_the_resolved_boundary(nominal, fd):
    solver, result = nominal
    assert {p.genesis_mode for p in result.points} == {"eta1", "eta2"}     # BFF and BT
    sens = BoundarySensitivity(solver.fm, NAMES).all(result.points)
    worst = 0.0
    for p, s in zip(result.points, sens):
        gv, gw = fd[(p.altitude_ft, p.genesis_mode)]
        assert s.speed_fps == pytest.approx(p.speed_fps, abs=1e-9)
        np.testing.assert_allclose(s.dspeed_fps, gv, rtol=1e-6)
        np.testing.assert_allclose(s.dfrequency_radps, gw, rtol=1e-6)
        worst = max(worst, float(np.max(np.abs(s.dspeed_fps - gv) / np.abs(gv))))
    # the derivatives are not trivially small: the BFF speed moves by several ft/s per unit
    bff = sens[[p.genesis_mode for p in result.points].index("eta1")]
    assert abs(bff.dspeed_fps[NAMES.index("zeta1")]) > 10.0
    assert worst < 1e-6


def test_sensitivities_of_a_residualized_model(ffad):
    names = ("C_Q1_alpha", "zeta1")
    solver, result = _solve(ffad.vehicle, residualize=(2, 3))
    fdr = _central_differences(ffad.vehicle, names, residualize=(2, 3))
    sens = BoundarySensitivity(solver.fm, names).all(result.points)
    assert sens
    for p, s in zip(result.points, sens):
        gv, gw = fdr[(p.altitude_ft, p.genesis_mode)]
        np.testing.assert_allclose(s.dspeed_fps, gv, rtol=1e-6)
        np.testing.assert_allclose(s.dfrequency_radps, gw, rtol=1e-6)


def test_unknown_parameter_name(nominal):
    with pytest.raises(InputError, match="CL_alfa.*did you mean CL_alpha"):
        BoundarySensitivity(nominal[0].fm, ["CL_alfa"])


def test_resolve_equals_full_boundary_solve_of_the_drawn_vehicle(ffad):
    alts = (0.0, 5000.0, 10000.0)
    solver, result = _solve(ffad.vehicle, alts)
    bs = BoundarySensitivity(solver.fm, NAMES[:3])
    sens = bs.all(result.points)
    rng = np.random.default_rng(5)
    thetas = bs.theta * (1 + np.array([0.05, 0.15, 0.01]) * rng.standard_normal((3, 3)))
    V, W = bs.resolve(sens, thetas)
    for j, th in enumerate(thetas):
        ref = _by_branch(_solve(ffad.vehicle.with_params(dict(zip(bs.names, th))), alts)[1])
        for k, p in enumerate(result.points):
            r = ref[(p.altitude_ft, p.genesis_mode)]
            assert V[j, k] == pytest.approx(r.speed_fps, abs=1e-7)
            assert W[j, k] == pytest.approx(r.frequency_radps, abs=1e-7)
            assert abs(V[j, k] - p.speed_fps) > 1e-3      # the draw really moved the point


# ----------------------------------------------------------------------------- ID files
def write_id(path, vehicle, names, rel_stderr, corr=None, nuisance=True, vehicle_name=None, **override):
    est = [vehicle.params[n] for n in names]
    sd = np.abs(est) * np.asarray(rel_stderr)
    R = np.eye(len(names)) if corr is None else np.asarray(corr)
    C = R * np.outer(sd, sd)
    allnames = list(names)
    params = [{"name": n, "estimate": e, "kind": "param"} for n, e in zip(names, est)]
    if nuisance:
        allnames.append("x0_V")
        params.append({"name": "x0_V", "estimate": 60.0, "kind": "x0"})
        C2 = np.zeros((len(allnames), len(allnames)))
        C2[:-1, :-1] = C
        C2[-1, -1] = 0.3
        C2[0, -1] = C2[-1, 0] = 0.1 * sd[0] * math.sqrt(0.3)
        C = C2
    doc = {"model": "ffad", "vehicle": vehicle_name or vehicle.name, "parameters": params,
           "covariance": {"names": allnames, "cramer_rao": (C / 4).tolist(), "corrected": C.tolist()}}
    doc.update(override)
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def small_id(tmp_path, ffad):
    corr = np.array([[1.0, 0.3, -0.2], [0.3, 1.0, 0.0], [-0.2, 0.0, 1.0]])
    return write_id(tmp_path / "id.json", ffad.vehicle, NAMES[:3], [0.03, 0.10, 0.005], corr)


def test_read_identified_marginalises_nuisance_quantities(small_id, ffad):
    ident = read_identified(small_id, "ffad")
    assert ident.names == NAMES[:3] and ident.nuisance == ("x0_V",) and ident.kind == "corrected"
    doc = json.loads(small_id.read_text())
    np.testing.assert_array_equal(ident.covariance, np.array(doc["covariance"]["corrected"])[:3, :3])
    cr = read_identified(small_id, "ffad", kind="cramer-rao")
    np.testing.assert_allclose(cr.covariance, ident.covariance / 4)
    L = ident.factor()
    np.testing.assert_allclose(L @ L.T, ident.covariance, rtol=1e-12, atol=1e-20)


@pytest.mark.parametrize("case, pattern", [
    ("vehicle", "identified on vehicle 'ffad-as-printed', not 'ffad'"),
    ("not_psd", "not positive semi-definite"),
    ("asym", "not symmetric"),
    ("unknown", "free parameter 'CL_bogus' is not a parameter of vehicle 'ffad'"),
    ("nocov", "no 'covariance' object"),
    ("shape", "is 2x2, expected 3x3"),
    ("noest", "no finite estimate of 'zeta1'"),
    ("model", "identified on model 'hfb320'"),
])
def test_bad_id_files(tmp_path, ffad, case, pattern):
    p = write_id(tmp_path / "id.json", ffad.vehicle, NAMES[:3], [0.03, 0.1, 0.005], nuisance=False,
                 vehicle_name="ffad-as-printed" if case == "vehicle" else None)
    doc = json.loads(p.read_text())
    C = np.array(doc["covariance"]["corrected"])
    if case == "not_psd":
        C[0, 1] = C[1, 0] = 2.0 * math.sqrt(C[0, 0] * C[1, 1])        # correlation 2
        doc["covariance"]["corrected"] = C.tolist()
    elif case == "asym":
        C[0, 1] += 0.5 * math.sqrt(C[0, 0] * C[1, 1])
        doc["covariance"]["corrected"] = C.tolist()
    elif case == "unknown":
        doc["covariance"]["names"][2] = "CL_bogus"
        doc["parameters"][2]["name"] = "CL_bogus"
    elif case == "nocov":
        del doc["covariance"]
    elif case == "shape":
        doc["covariance"]["corrected"] = C[:2, :2].tolist()
    elif case == "noest":
        doc["parameters"] = [q for q in doc["parameters"] if q["name"] != "zeta1"]
    elif case == "model":
        doc["model"] = "hfb320"
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=pattern) as exc:
        read_identified(p, "ffad")
    assert "\n" not in str(exc.value)


# ----------------------------------------------------------------------------- intervals
def test_delta_interval_matches_finite_difference_gradient(nominal, fd, small_id):
    solver, result = nominal
    ident = read_identified(small_id, "ffad")
    ub = uncertain_boundary(solver, result, ident, confidence=0.95)
    z = 1.959963984540054
    for p, iv in zip(result.points, ub.intervals):
        gv, gw = fd[(p.altitude_ft, p.genesis_mode)]
        sv = math.sqrt(gv[:3] @ ident.covariance @ gv[:3]) / 1.6878098571011957     # ft/s -> kt
        sw = math.sqrt(gw[:3] @ ident.covariance @ gw[:3])
        assert iv.speed_ktas_stderr == pytest.approx(sv, rel=1e-6)
        assert iv.speed_ktas_interval == pytest.approx([p.speed_ktas - z * sv, p.speed_ktas + z * sv], rel=1e-9)
        assert iv.frequency_radps_interval == pytest.approx([p.frequency_radps - z * sw, p.frequency_radps + z * sw],
                                                            rel=1e-9)
        assert set(iv.speed_ktas_sensitivity) == set(NAMES[:3])


@pytest.fixture(scope="module")
def process_clients():
    """Worker *processes* (as the CLI uses them): 1 and 2 workers."""
    with dask_client(workers=1) as c1, dask_client(workers=2) as c2:
        yield {1: c1, 2: c2}


def test_monte_carlo_identical_for_any_worker_count_and_close_to_delta(nominal, small_id, process_clients):
    solver, result = nominal
    ident = read_identified(small_id, "ffad")
    bs = BoundarySensitivity(solver.fm, ident.names)
    prob = ResolveProblem.of(bs, bs.all(result.points))
    V0, W0 = monte_carlo(prob, ident, 400, seed=11, client=None)
    assert np.isfinite(V0).all()
    for n, client in process_clients.items():
        V, W = monte_carlo(prob, ident, 400, seed=11, client=client)
        assert np.array_equal(V, V0) and np.array_equal(W, W0), f"{n} worker(s) differ from in-process"
    # draw j is the same whatever the chunking (seeded by its index)
    th = draw_parameters(ident.estimates, ident.factor(), 11, [7, 123])
    np.testing.assert_array_equal(th, draw_parameters(ident.estimates, ident.factor(), 11, range(400))[[7, 123]])
    ub = uncertain_boundary(solver, result, ident, 0.95)
    for k, iv in enumerate(ub.intervals):
        lo, hi = iv.speed_ktas_interval
        q = np.quantile(V0[:, k] / 1.6878098571011957, [0.025, 0.975])
        assert max(abs(q[0] - lo), abs(q[1] - hi)) < 0.10 * (hi - lo)
        wlo, whi = iv.frequency_radps_interval
        qw = np.quantile(W0[:, k], [0.025, 0.975])
        assert max(abs(qw[0] - wlo), abs(qw[1] - whi)) < 0.10 * (whi - wlo)


# ----------------------------------------------------------------------------- command line
def _cli(capsys, *argv):
    code = main(["flutter-boundary", "--altitudes-ft", "3000", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_identified_intervals_json(capsys, small_id, nominal):
    code, out, err = _cli(capsys, "--identified", str(small_id), "--json", "--monte-carlo", "200",
                          "--workers", "0", "--seed", "3")
    assert code == 0, err
    d = json.loads(out)
    ident = read_identified(small_id, "ffad")
    ref = uncertain_boundary(nominal[0], nominal[1], ident, 0.95)     # the estimates are the nominal values
    assert len(d["points"]) == 2
    # the considered parameters (the vehicle's priors, not estimated; no 'consider' block in the
    # file, so their direct effect only): sum_j (dV/dc_j sd_j)^2 from the exact sensitivities
    veh = ffad_vehicle_with(ident)
    cons = considered_names(veh, ident.names)
    sc = BoundarySensitivity(nominal[0].fm, cons).all(nominal[1].points)
    sd = np.array([veh.priors[c] for c in cons])
    assert "direct effect only" in " ".join(d["warnings"])
    for p, iv, s in zip(d["points"], ref.intervals, sc):
        lo, hi = p["speed_ktas_interval"]
        assert lo < p["speed_ktas"] < hi
        assert p["speed_ktas_interval_estimated"] == pytest.approx(iv.speed_ktas_interval, rel=1e-9)
        var_c = float(np.sum((s.dspeed_fps * FPS_TO_KT * sd) ** 2))
        v = p["variance"]["speed_ktas2"]
        assert v["estimated"] == pytest.approx(iv.speed_ktas_stderr ** 2, rel=1e-9)
        assert v["considered"] == pytest.approx(var_c, rel=1e-9)
        assert hi - lo == pytest.approx(2 * 1.959963985 * np.sqrt(v["estimated"] + var_c), rel=1e-8)
        assert p["adequacy"]["adequate"] is None and "adequacy unknown" in p["adequacy"]["note"]
        assert set(p["speed_ktas_sensitivity"]) == set(NAMES[:3])
        assert p["monte_carlo"]["solved"] == 200 and len(p["speed_ktas_mc_interval"]) == 2
        mlo, mhi = p["speed_ktas_mc_interval"]
        assert mlo < p["speed_ktas"] < mhi and not p["interval_suspect"] and p["interval_warnings"] == []
    assert d["identified"]["covariance"] == "corrected" and d["identified"]["marginalised"] == ["x0_V"]
    assert d["identified"]["monte_carlo"]["draws"] == 200 and d["identified"]["monte_carlo"]["workers"] == 0
    assert d["identified"]["monte_carlo"]["minimum_draws"] == 200


def ffad_vehicle_with(ident):
    from ffad_opt.vehicle import load_vehicle

    return load_vehicle("ffad").with_params(dict(zip(ident.names, map(float, ident.estimates))))


def test_cli_identified_no_consider_is_the_estimated_interval(capsys, small_id, nominal):
    code, out, err = _cli(capsys, "--identified", str(small_id), "--json", "--no-consider")
    assert code == 0, err
    d = json.loads(out)
    ref = uncertain_boundary(nominal[0], nominal[1], read_identified(small_id, "ffad"), 0.95)
    for p, iv in zip(d["points"], ref.intervals):
        assert p["speed_ktas_interval"] == pytest.approx(iv.speed_ktas_interval, rel=1e-9)
        assert p["frequency_radps_interval"] == pytest.approx(iv.frequency_radps_interval, rel=1e-9)
        assert "variance" not in p


def test_cli_identified_table(capsys, small_id):
    code, out, err = _cli(capsys, "--identified", str(small_id), "--covariance", "cramer-rao", "--confidence", "0.9")
    assert code == 0, err
    assert "90 % KTAS (delta)" in out and "cramer-rao covariance" in out and "1st bending" in out


@pytest.mark.parametrize("case, pattern", [
    ("vehicle", "identified on vehicle 'ffad-as-printed', not 'ffad'"),
    ("not_psd", "not positive semi-definite"),
    ("unknown", "free parameter 'CL_bogus' is not a parameter"),
    ("scheduler", "cannot reach the Dask scheduler"),
    ("mc_alone", "need --identified"),
    ("workers_alone", "give --monte-carlo N too"),
    ("confidence", "--confidence 1.5"),
])
def test_cli_bad_input_one_line_exit_2(capsys, tmp_path, ffad, monkeypatch, case, pattern):
    import ffad_opt.distributed as dist

    monkeypatch.setattr(dist, "CONNECT_TIMEOUT_S", 0.5)
    p = write_id(tmp_path / "id.json", ffad.vehicle, NAMES[:2], [0.03, 0.1],
                 vehicle_name="ffad-as-printed" if case == "vehicle" else None)
    doc = json.loads(p.read_text())
    if case == "not_psd":
        C = np.array(doc["covariance"]["corrected"])
        C[1, 1] = -C[1, 1]
        doc["covariance"]["corrected"] = C.tolist()
    if case == "unknown":
        doc["covariance"]["names"][1] = doc["parameters"][1]["name"] = "CL_bogus"
    p.write_text(json.dumps(doc))
    argv = {"scheduler": ["--identified", str(p), "--monte-carlo", "200", "--scheduler", "tcp://127.0.0.1:9"],
            "mc_alone": ["--monte-carlo", "10"],
            "workers_alone": ["--identified", str(p), "--workers", "2"],
            "confidence": ["--identified", str(p), "--confidence", "1.5"]}.get(case, ["--identified", str(p)])
    code, out, err = _cli(capsys, *argv)
    assert code == 2
    assert err.count("\n") == 1 and pattern in err and "Traceback" not in err


def test_unsolved_monte_carlo_draws_are_warned_about():
    """Quantiles over only the solved draws can be too narrow: more than 1 % unsolved draws
    get a one-line warning that says so; none or a few do not."""
    from ffad_opt.flutter.uncertainty import unsolved_warning

    assert unsolved_warning(1000, 1000) is None
    assert unsolved_warning(1000, 990) is None          # exactly 1 %: no warning
    msg = unsolved_warning(1000, 950)
    assert msg is not None and "50 of 1000" in msg and "5.0 %" in msg and "\n" not in msg
