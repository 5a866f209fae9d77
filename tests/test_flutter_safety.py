"""Safety of the flutter answer (issue 16): branches unstable at the range end, unconverged
identifications, Monte Carlo draw counts and costs, suspect delta-method intervals.

Oracles and tolerances
----------------------
* Range limits: the default vehicle's 1st-bending onset is 46.72 KTAS at 3000 ft (Table 6's BFF,
  solved over 30-120 KTAS), below a 50 KTAS floor, so over 50-120 KTAS the branch must be reported
  unstable at the lower limit; its restabilization (102.35 KTAS) is the crossing the record names.
  Over altitude the floor-crossing is checked against the wide-range solve: an altitude gets a
  record exactly when its onset from 30-120 KTAS is below 50 KTAS (10 000 ft: 51.39 KTAS, none).
  The growth rate at the floor is the branch's Re(lambda) at 50 KTAS from an independent
  eigen-decomposition of the trimmed A (``branch_eigenvalue``, 1e-9 1/s).
* zeta1 = -0.2 (negative structural damping): the 1st-bending branch is unstable at every speed,
  so "unstable over the whole range" with no crossing.
* Delta method: the interval scales exactly with the square root of the covariance (x 1e6 ->
  half-width x 1000, 1e-9 relative); the flags follow from the stated limits.
"""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from ffad_opt.cli import main
from ffad_opt.errors import InputError
from ffad_opt.flutter import FlutterSolver
from ffad_opt.flutter.results import LOWER_LIMIT, WHOLE_RANGE
from ffad_opt.flutter.interval_limits import (MC_BYTES_PER_DRAW_POINT, MC_BYTES_PER_TASK, MC_BYTES_PER_WORKER,
                                              min_draws, monte_carlo_estimate)
from ffad_opt.flutter.uncertainty import identified_intervals, read_identified, uncertain_boundary
from ffad_opt.units import KT_TO_FPS

from test_flutter_uncertainty import NAMES, write_id

H = 3000.0


@pytest.fixture(scope="module")
def solver(ffad):
    return FlutterSolver(ffad.model)


# ----------------------------------------------------------------------------- 1. range limits
def test_bff_below_the_range_floor_is_reported_unstable_at_the_lower_limit(solver):
    wide = solver.boundary([H], (30.0, 120.0))
    bff = next(p for p in wide.points if p.genesis_mode == "eta1")
    assert bff.speed_ktas == pytest.approx(46.72, abs=0.01)          # below the 50 kt floor
    assert wide.range_limits == []                                   # 30 kt: nothing unstable yet
    res = solver.boundary([H], (50.0, 120.0))
    assert [p.genesis_mode for p in res.points] == ["eta2"]
    assert len(res.range_limits) == 1
    r = res.range_limits[0]
    assert (r.genesis_mode, r.branch, r.kind, r.speed_ktas) == ("eta1", "1st bending", LOWER_LIMIT, 50.0)
    restab = next(p for p in res.restabilizations if p.genesis_mode == "eta1")
    assert r.first_crossing_ktas == pytest.approx(restab.speed_ktas, abs=1e-9)
    assert restab.speed_ktas == pytest.approx(102.35, abs=0.01)
    lam = solver.branch_eigenvalue(50.0 * KT_TO_FPS, H, bff.eigenvector)
    assert lam.real > 0
    assert r.growth_rate_1ps == pytest.approx(lam.real, abs=1e-9)
    assert r.frequency_radps == pytest.approx(abs(lam.imag), abs=1e-9)
    assert any("already unstable at the lower range limit 50 KTAS" in w for w in res.warnings)
    d = res.as_dict()
    assert d["no_flutter_altitudes_ft"] == []
    assert d["unstable_at_range_limits"][0]["kind"] == "unstable at lower range limit"
    assert "1st bending already unstable at the lower range limit 50 KTAS" in d["message"]


@pytest.mark.parametrize("resweep", ["auto", "always"])
def test_range_limit_records_at_every_altitude_match_the_wide_range_onsets(solver, resweep):
    alts = [0.0, 2000.0, 4000.0, 6000.0, 8000.0, 10000.0]
    wide = solver.boundary(alts, (30.0, 120.0))
    below = {p.altitude_ft for p in wide.points if p.genesis_mode == "eta1" and p.speed_ktas < 50.0}
    assert below == {0.0, 2000.0, 4000.0, 6000.0, 8000.0}           # 10 000 ft: 51.39 KTAS
    res = solver.boundary(alts, (50.0, 120.0), resweep=resweep)
    assert {r.altitude_ft for r in res.range_limits} == below
    assert all(r.genesis_mode == "eta1" and r.kind == LOWER_LIMIT for r in res.range_limits)
    onset = {p.altitude_ft: p for p in res.points if p.genesis_mode == "eta1"}
    assert set(onset) == {10000.0} and onset[10000.0].speed_ktas == pytest.approx(51.39, abs=0.01)
    ref = next(p for p in wide.points if p.genesis_mode == "eta1")
    for r in res.range_limits:      # continued altitudes: the same numbers as a sweep gives
        lam = solver.branch_eigenvalue(50.0 * KT_TO_FPS, r.altitude_ft, ref.eigenvector)
        assert r.growth_rate_1ps == pytest.approx(lam.real, abs=1e-9) and lam.real > 0


def _negative_zeta1_file(tmp_path):
    p = tmp_path / "neg.toml"
    p.write_text('[vehicle]\nname = "ffad-zeta1-neg"\ndescription = "zeta1 = -0.2"\nextends = "ffad"\n\n'
                 '[parameters]\nzeta1 = { value = -0.2, source = "assumed: test of a branch unstable everywhere" }\n')
    return p


def test_negative_damping_unstable_over_the_whole_range_in_text_json_csv_plot(tmp_path, capsys):
    veh = _negative_zeta1_file(tmp_path)
    code = main(["flutter-boundary", "--vehicle", str(veh), "--json", "--csv", str(tmp_path / "b.csv"),
                 "--plot", str(tmp_path / "plots")])
    out, err = capsys.readouterr()
    assert code == 0, err
    d = json.loads(out)
    assert [p["genesis_mode"] for p in d["points"]] == ["eta2"]
    (r,) = d["unstable_at_range_limits"]
    assert r["kind"] == WHOLE_RANGE and r["genesis_mode"] == "eta1" and r["speed_ktas"] == 30.0
    assert r["first_crossing_ktas"] is None and r["growth_rate_1ps"] > 0
    assert any("unstable over the whole range 30-120 KTAS" in w for w in d["warnings"])
    assert "1st bending unstable over the whole range" in d["message"]
    rows = list(csv.DictReader(open(tmp_path / "b.csv")))
    assert [(x["genesis_mode"], x["direction"]) for x in rows] == [("eta1", WHOLE_RANGE), ("eta2", "destabilizing")]
    assert float(rows[0]["speed_ktas"]) == 30.0
    for f in ("flutter-vgf.png", "flutter-boundary.png"):
        assert (tmp_path / "plots" / f).stat().st_size > 1000
    code = main(["flutter-boundary", "--vehicle", str(veh)])
    text = capsys.readouterr().out
    assert code == 0 and "unstable over the whole range" in text and "1st bending" in text


def test_identified_path_gives_no_interval_to_a_branch_unstable_at_the_floor(tmp_path, ffad, capsys):
    vneg = ffad.vehicle.with_params({"zeta1": -0.2})
    p = write_id(tmp_path / "neg-id.json", vneg, NAMES[:3], [0.03, 0.10, 0.005])
    code = main(["flutter-boundary", "--identified", str(p), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    d = json.loads(out)
    (r,) = d["unstable_at_range_limits"]
    assert r["kind"] == WHOLE_RANGE and r["speed_ktas_interval"] is None and "no interval" in r["interval_note"]
    assert [p_["genesis_mode"] for p_ in d["points"]] == ["eta2"]
    code = main(["flutter-boundary", "--identified", str(p)])
    text = capsys.readouterr().out
    assert "no interval: unstable over the whole range 30 KTAS" in text


# ----------------------------------------------------------------------------- 2. not converged
def test_unconverged_identification_refused_unless_accepted(tmp_path, ffad, capsys):
    p = write_id(tmp_path / "nc.json", ffad.vehicle, NAMES[:3], [0.03, 0.10, 0.005], converged=False,
                 message="maximum number of iterations reached")
    with pytest.raises(InputError, match="did not converge .maximum number of iterations reached") as exc:
        read_identified(p, "ffad")
    assert "\n" not in str(exc.value) and "--accept-unconverged" in str(exc.value)
    code = main(["flutter-boundary", "--identified", str(p)])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1 and "did not converge" in err
    code = main(["flutter-boundary", "--identified", str(p), "--accept-unconverged", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    d = json.loads(out)
    assert any("did not converge" in w and "--accept-unconverged" in w for w in d["warnings"])
    assert d["identified"]["warnings"] and len(d["points"]) == 2
    # a converged file: no warning; a file without the flag: a warning that says so
    ok = write_id(tmp_path / "ok.json", ffad.vehicle, NAMES[:3], [0.03, 0.10, 0.005], converged=True)
    assert read_identified(ok, "ffad").warnings == ()
    bare = write_id(tmp_path / "bare.json", ffad.vehicle, NAMES[:3], [0.03, 0.10, 0.005])
    assert "does not record whether the identification converged" in read_identified(bare, "ffad").warnings[0]
    code = main(["flutter-boundary", "--accept-unconverged"])
    assert code == 2 and "apply to --identified" in capsys.readouterr().err
    code = main(["flutter-boundary", "--consider-mode", "fixed"])
    assert code == 2 and "--consider-mode apply to --identified" in capsys.readouterr().err


# ----------------------------------------------------------------------------- 3. Monte Carlo
def test_minimum_draws_follow_from_five_draws_beyond_each_quantile():
    assert (min_draws(0.95), min_draws(0.90), min_draws(0.99), min_draws(0.5)) == (200, 100, 1000, 20)


@pytest.mark.parametrize("n", ["0", "1", "2", "199", "-5"])
def test_too_few_draws_refused_in_one_line(tmp_path, ffad, capsys, n):
    p = write_id(tmp_path / "id.json", ffad.vehicle, NAMES[:3], [0.03, 0.10, 0.005], converged=True)
    code = main(["flutter-boundary", "--identified", str(p), "--monte-carlo", n])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1
    assert f"--monte-carlo {n}:" in err and "at least 200 draws" in err


def test_cost_estimate_refuses_a_huge_run_and_announces_a_long_one(tmp_path, ffad, capsys, monkeypatch):
    e = monte_carlo_estimate(1_000_000, 2, 2)
    # 1e6 draws x (6e-4 + 2 x 2e-4) s / 2 workers + 40000 tasks x 5 ms / 2 + 5 s cluster start
    assert e["tasks"] == 40000 and e["seconds"] == pytest.approx(605.0, rel=1e-12)
    assert e["memory_bytes"] == 1_000_000 * 2 * MC_BYTES_PER_DRAW_POINT + 40000 * MC_BYTES_PER_TASK \
        + 2 * MC_BYTES_PER_WORKER
    p = write_id(tmp_path / "id.json", ffad.vehicle, NAMES[:3], [0.03, 0.10, 0.005], converged=True)
    code = main(["flutter-boundary", "--identified", str(p), "--monte-carlo", "10000000", "--workers", "0"])
    out, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and "estimated" in err and "--accept-long-run" in err
    # a run estimated above a minute is announced on stderr, and runs
    import ffad_opt.flutter.interval_limits as lim

    monkeypatch.setattr(lim, "MC_SECONDS_PER_DRAW", 0.5)
    code = main(["flutter-boundary", "--identified", str(p), "--monte-carlo", "200", "--workers", "0", "--json"])
    out, err = capsys.readouterr()
    assert code == 0 and "--monte-carlo 200: 200 draws x 2 point(s) on this process: estimated 100 s" in err
    assert json.loads(out)["identified"]["monte_carlo"]["estimate"]["seconds"] == pytest.approx(200 * (0.5 + 2 * 2e-4))


def test_workers_beyond_the_cpus_are_clamped_with_a_note(small_solved, monkeypatch):
    import ffad_opt.distributed as dist

    solver, result, ident = small_solved
    monkeypatch.setattr(dist, "default_workers", lambda: 1)
    said = []
    ub = identified_intervals(solver, result, ident, 0.95, 200, seed=1, workers=64, notify=said.append)
    assert ub.monte_carlo["workers"] == 1
    assert len(said) == 1 and "--workers 64" in said[0] and "runs 1 worker process" in said[0]
    assert any("--workers 64" in w for w in ub.as_dict()["warnings"])
    ref = identified_intervals(solver, result, ident, 0.95, 200, seed=1, workers=0)
    for a, b in zip(ub.intervals, ref.intervals):       # the worker count changes nothing
        assert a.monte_carlo["speed_ktas_interval"] == b.monte_carlo["speed_ktas_interval"]


@pytest.fixture(scope="module")
def small_solved(ffad, tmp_path_factory, solver):
    p = write_id(tmp_path_factory.mktemp("id") / "id.json", ffad.vehicle, NAMES[:3], [0.03, 0.10, 0.005],
                 converged=True)
    return solver, solver.boundary([H], (30.0, 120.0)), read_identified(p, "ffad")


# ----------------------------------------------------------------------------- 4. delta method
def test_delta_interval_past_the_floor_and_divergence_is_flagged(tmp_path, ffad, small_solved, capsys):
    solver, result, ident = small_solved
    small = uncertain_boundary(solver, result, ident, 0.95)
    assert all(not iv.suspect for iv in small.intervals)
    p = write_id(tmp_path / "big.json", ffad.vehicle, NAMES[:3], [0.03, 0.10, 0.005], converged=True)
    doc = json.loads(p.read_text())
    doc["covariance"]["corrected"] = (np.array(doc["covariance"]["corrected"]) * 1e6).tolist()
    p.write_text(json.dumps(doc))
    big = uncertain_boundary(solver, result, read_identified(p, "ffad"), 0.95)
    for pt, a, b in zip(result.points, small.intervals, big.intervals):
        ha = 0.5 * (a.speed_ktas_interval[1] - a.speed_ktas_interval[0])
        hb = 0.5 * (b.speed_ktas_interval[1] - b.speed_ktas_interval[0])
        assert hb == pytest.approx(1000.0 * ha, rel=1e-9)
        assert b.suspect and any("% of the speed" in w for w in b.warnings)
    bff = big.intervals[[q.genesis_mode for q in result.points].index("eta1")]
    lo, hi = bff.speed_ktas_interval
    assert lo < 30.0 and hi > 62.18
    assert any("below the search floor 30 KTAS" in w for w in bff.warnings)
    assert any("past the static divergence speed 62.18 KTAS" in w for w in bff.warnings)
    code = main(["flutter-boundary", "--identified", str(p), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and all(q["interval_suspect"] for q in d["points"])
    assert any("below the search floor 30 KTAS" in w for w in d["warnings"])
    code = main(["flutter-boundary", "--identified", str(p)])
    text = capsys.readouterr().out
    assert "[!] see warning" in text and "the first-order (delta-method) interval is not meaningful" in text


def _with_stderr_fields(path):
    doc = json.loads(path.read_text())
    names = doc["covariance"]["names"]
    for q in doc["parameters"]:
        i = names.index(q["name"])
        q["stderr"] = math.sqrt(doc["covariance"]["cramer_rao"][i][i])
        q["stderr_corrected"] = math.sqrt(doc["covariance"]["corrected"][i][i])
    path.write_text(json.dumps(doc))
    return doc


def test_covariance_names_cross_checked_against_the_parameter_list(tmp_path, ffad):
    p = write_id(tmp_path / "id.json", ffad.vehicle, NAMES[:3], [0.03, 0.10, 0.005], converged=True)
    doc = _with_stderr_fields(p)
    ref = read_identified(p, "ffad")
    # the parameters in another order: reindexed by name, the same result
    doc["parameters"] = doc["parameters"][::-1]
    p.write_text(json.dumps(doc))
    again = read_identified(p, "ffad")
    assert again.names == ref.names
    np.testing.assert_array_equal(again.estimates, ref.estimates)
    np.testing.assert_array_equal(again.covariance, ref.covariance)
    # covariance.names permuted (matrix not): the standard errors do not match -> refused
    bad = json.loads(json.dumps(doc))
    n = bad["covariance"]["names"]
    n[0], n[1] = n[1], n[0]
    p.write_text(json.dumps(bad))
    with pytest.raises(InputError, match="does not match covariance.names") as exc:
        read_identified(p, "ffad")
    assert "\n" not in str(exc.value)
    # an estimated vehicle parameter without a covariance row -> refused
    extra = json.loads(json.dumps(doc))
    extra["parameters"].append({"name": "Cm_alpha", "estimate": -25.0, "kind": "param"})
    p.write_text(json.dumps(extra))
    with pytest.raises(InputError, match="'Cm_alpha' has an estimate in 'parameters' but no row"):
        read_identified(p, "ffad")
