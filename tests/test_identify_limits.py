"""Identification that grows linearly with the record, and its stated limits (issue 10).

* the uncompiled whole-record evaluators run in ``mapaccum`` chunks (state and sensitivities
  carried across chunk boundaries) and give exactly the single-call result;
* ``--substeps`` beyond :data:`~ffad_opt.identify.core.sensitivity.MAX_SUBSTEPS` and a problem
  beyond :data:`~ffad_opt.identify.core.engine.MAX_SENSITIVITY_VALUES` are refused with one line
  naming the limit and the way round;
* ``identify --start-s/--end-s`` gives the same estimate as a log cut beforehand, and
  ``--decimate K`` the same as a log of every K-th sample.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from ffad_opt.flightlog import read_log
from ffad_opt.identify.core import simulator as simmod
from ffad_opt.identify.models.aeroelastic.family import build_ffad_simulator, ffad_model

LOG = "data/flighttest/ffad_3000ft_60fps_3211_delta3.csv"


@pytest.fixture(scope="module")
def model():
    return ffad_model(thrust_input="lbf")  # the log's thrust (lbf) is the model input


@pytest.fixture(scope="module")
def record():
    from pathlib import Path

    from ffad_opt.identify.models.aeroelastic.family import log_data
    from ffad_opt.vehicle import load_vehicle

    root = Path(__file__).resolve().parents[1]
    return log_data(read_log(root / LOG), load_vehicle("ffad"))


def test_uncompiled_chunks_equal_one_call(model, record, monkeypatch):
    """Chunks of 9 samples (a remainder chunk too) give the single-mapaccum result bit for bit:
    the same per-sample functions in the same order."""
    d = record
    n = len(d.t)
    free = ("CL_alpha", "Cm_q")
    p = np.array([model.defaults[k] for k in model.params], float)
    S0 = np.zeros((model.nx, 3))
    S0[0, 2] = 1.0                                  # one initial-state column (x0_V)
    results = []
    for chunk in (n, 9):
        monkeypatch.setattr(simmod, "CHUNK_SAMPLES", chunk)
        sim = build_ffad_simulator(model, float(d.t[1]), n, free, 1, substeps=3, equilibrium=False)
        assert sim.native is None and sim.sim_fn.size2_in(1) == min(n, chunk)
        results.append((sim.simulate(d.trim.x, d.U, p), *sim.sensitivities(d.trim.x, S0, d.U, p)))
    assert n % 9 != 0                               # the last chunk is shorter
    for a, b in zip(*results):
        np.testing.assert_array_equal(a, b)
    assert np.all(np.isfinite(results[0][2])) and np.abs(results[0][2]).max() > 0


# ------------------------------------------------------------------ stated limits
ROOT_LOG = __import__("pathlib").Path(__file__).resolve().parents[1] / LOG


def _identify(argv, capsys):
    from ffad_opt.cli import main

    rc = main(["identify", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_substeps_beyond_the_maximum_refused(capsys, model):
    from ffad_opt.errors import InputError
    from ffad_opt.identify.core.sensitivity import MAX_SUBSTEPS

    rc, out, err = _identify([str(ROOT_LOG), "--substeps", "100000000"], capsys)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and f"more than the maximum {MAX_SUBSTEPS}" in err and "--substeps" in err
    with pytest.raises(InputError, match="maximum 100"):
        build_ffad_simulator(model, 0.02, 10, ("CL_alpha",), substeps=MAX_SUBSTEPS + 1)
    build_ffad_simulator(model, 0.02, 10, ("CL_alpha",), substeps=MAX_SUBSTEPS, equilibrium=False)  # the limit itself runs


def test_problem_beyond_the_size_limit_refused_with_the_way_round(capsys, monkeypatch):
    """A limit of 500 samples for this problem (6 outputs x 7 estimated): the 1001-sample log
    is refused in one line naming the limit and the ways round; a 500-sample window runs."""
    from ffad_opt.identify.core import engine

    monkeypatch.setattr(engine, "MAX_SENSITIVITY_VALUES", 500 * 6 * 7)
    rc, out, err = _identify([str(ROOT_LOG)], capsys)
    assert rc == 2 and out == "" and err.count("\n") == 1
    assert "1001 samples x 6 outputs x 7 estimated quantities" in err
    assert "at most 500 samples" in err and "--decimate" in err and "--start-s" in err
    rc, out, err = _identify([str(ROOT_LOG), "--end-s", "9.98", "--max-iter", "2", "--json"], capsys)
    assert rc in (0, 3), err                        # 3: not converged in 2 iterations, still estimated
    assert json.loads(out)["samples"] == 500
    with pytest.raises(engine.IdentificationError, match="more than the limit"):
        engine.check_problem_size(501, 6, 7)


def test_window_and_decimate_equal_a_log_cut_beforehand(tmp_path, capsys):
    """--start-s/--end-s (and --decimate) estimate exactly what a pre-cut (pre-decimated) log gives."""
    from ffad_opt.flightlog import write_log

    log = read_log(ROOT_LOG)
    cut = write_log(tmp_path / "cut.csv", log.window(0.4, 12.0))
    dec = write_log(tmp_path / "dec.csv", log.window(0.4, 12.0).decimate(2))
    runs = {}
    for key, argv in (("window", [str(ROOT_LOG), "--start-s", "0.4", "--end-s", "12"]),
                      ("cut", [str(cut)]),
                      ("window+decimate", [str(ROOT_LOG), "--start-s", "0.4", "--end-s", "12", "--decimate", "2"]),
                      ("decimated", [str(dec)])):
        rc, out, err = _identify(argv + ["--json"], capsys)
        assert rc == 0, err
        d = json.loads(out)
        runs[key] = (d["samples"], {p["name"]: p["estimate"] for p in d["parameters"]})
    assert runs["window"][0] == 581 and runs["window+decimate"][0] == 291
    # the same numbers in, the same arithmetic: equal to round-off (the log text round-trips)
    for a, b in (("window", "cut"), ("window+decimate", "decimated")):
        assert runs[a][0] == runs[b][0]
        for k, v in runs[a][1].items():
            assert v == pytest.approx(runs[b][1][k], rel=1e-12, abs=1e-12), (a, k)
    # the window fit recovers the truth of the log (default vehicle): stderr 0.018 and 0.043 here
    est = runs["window"][1]
    assert abs(est["CL_alpha"] - 4.074) < 0.1 and abs(est["Cm_q"] - (-3.83)) < 0.15


def test_window_options_are_ffad_only_and_checked(capsys):
    rc, out, err = _identify([str(ROOT_LOG), "--start-s", "5", "--end-s", "2"], capsys)
    assert rc == 2 and "--start-s 5 must be before --end-s 2" in err and err.count("\n") == 1
    rc, out, err = _identify([str(ROOT_LOG), "--decimate", "0"], capsys)
    assert rc == 2 and "--decimate must be >= 1" in err
    rc, out, err = _identify([str(ROOT_LOG), "--start-s", "100"], capsys)
    assert rc == 2 and "keeps 0 samples" in err and err.count("\n") == 1
