"""``ffad-opt envelope`` (``ffad_opt.envelope``): predictions from the first k logs.

Oracle: a seeded two-log campaign (``ffad_opt.campaign``: truth C_Q1_alpha +15 %, zeta1 -30 %,
omega1 -5 %; 36 and 43 KTAS at 3000 ft, 10 s multisines on delta2..4, sensor noise, no
turbulence so that the output-error estimate is unbiased) whose truth BFF (44.86 KTAS) is
known from the sidecars.  Tolerances: the prediction within 1.5 kt of the truth (issue 8; the
start vehicle is 1.86 kt off), the 95 % interval covering it (seeded, so deterministic; the
delta-method interval is checked against Monte Carlo in test_flutter_uncertainty.py).  The
classical extrapolations need two test points: None with one log, numbers with two.
"""
from __future__ import annotations

import json

import pytest

from ffad_opt.campaign import CampaignSpec, write_campaign
from ffad_opt.cli import main

FREE = "C_Q1_alpha,zeta1,omega1"


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign")
    m = write_campaign(CampaignSpec(seed=3, speeds_kt=(36.0, 43.0), duration_s=10.0, turbulence_sigma_fps=0.0), out)
    return out, m, [str(out / x["log"]) for x in m["logs"]]


@pytest.fixture(scope="module")
def env_json(campaign, tmp_path_factory):
    out, m, logs = campaign
    plot = tmp_path_factory.mktemp("plot")
    code = main(["envelope", *logs, "--free", FREE, "--json", "--plot", str(plot)])
    assert code == 0
    return plot


def test_envelope_predicts_the_truth_bff(campaign, capsys):
    out, m, logs = campaign
    code = main(["envelope", *logs, "--free", FREE, "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0
    truth = m["truth"]["flutter"]["eta1"]["speed_ktas"]
    assert d["truth"]["eta1"]["speed_ktas"] == pytest.approx(truth, abs=1e-6)
    assert d["default_error_kt"] == pytest.approx(m["default_prediction"]["flutter"]["eta1"]["speed_ktas"] - truth)
    assert [s["k"] for s in d["steps"]] == [1, 2]
    last = d["steps"][-1]["prediction"]["eta1"]
    lo, hi = last["speed_ktas_interval"]
    assert abs(last["speed_ktas"] - truth) < 1.5 and lo <= truth <= hi
    assert d["errors_kt"][-1]["model_interval_covers_truth"] is True
    # the estimated part of the interval narrows with more data
    first = d["steps"][0]["prediction"]["eta1"]["speed_ktas_interval_estimated"]
    elo, ehi = last["speed_ktas_interval_estimated"]
    assert ehi - elo < first[1] - first[0]
    # issue 14: every step and point carries the adequacy verdict (the truth is in the model
    # family: adequate), and the intervals include the considered parameters (the vehicle's 27
    # priors less the free zeta1, omega1), their variance split and largest contributors
    assert len(d["considered"]) == 25 and "zeta1" not in d["considered"]
    for st in d["steps"]:
        assert st["adequacy"]["adequate"] is True
        assert {t["name"] for t in st["adequacy"]["tests"]} == {"input_cross_correlation", "whiteness", "residual_rms",
                                                             "physical_estimates", "convergence"}
        for g in ("eta1", "eta2"):
            p = st["prediction"][g]
            assert p["adequacy"] == st["adequacy"]
            v = p["variance"]["speed_ktas2"]
            assert v["total"] == pytest.approx(v["estimated"] + v["considered"], rel=1e-12)
            assert p["speed_ktas_stderr"] == pytest.approx(v["total"] ** 0.5, rel=1e-12)
            w = p["speed_ktas_interval"][1] - p["speed_ktas_interval"][0]
            assert w == pytest.approx(2 * 1.959963985 * v["total"] ** 0.5, rel=1e-8)
            assert p["variance"]["if_known"][-1]["group"] == "all considered parameters"
            top = p["variance"]["largest_considered"]
            assert 1 <= len(top) <= 5 and all(t["name"] in d["considered"] for t in top)
    assert d["errors_kt"][-1]["model_adequate"] is True
    # the considered parameters are updated by the data (the default): each step records the
    # prediction's vehicle, the data narrow some priors five-fold and widen none; the verdict is the
    # envelope's own, so no "adequacy unknown" note
    assert d["consider_mode"] == "update"
    for st in d["steps"]:
        cu = st["considered_update"]
        assert cu["converged"] and set(cu["values"]) == set(d["considered"])
        # (a parameter the data barely inform keeps its prior sd: the sandwich with the observed
        # Hessian can put it a little above, 1.2 % for zeta3 here)
        assert all(cu["posterior_sd"][c] <= cu["prior_sd"][c] * 1.05 for c in cu["values"])
        assert min(cu["posterior_sd"][c] / cu["prior_sd"][c] for c in cu["values"]) < 0.2
    assert not any("adequacy unknown" in n for n in d["notes"])
    # classical predictions: nothing to extrapolate from one point; two points give a line
    c1, c2 = d["steps"][0]["classical"], d["steps"][1]["classical"]
    assert c1["damping_linear"]["speed_ktas"] is None and "two" in c1["damping_linear"]["note"]
    assert c2["damping_linear"]["speed_ktas"] is not None and c2["flutter_margin"]["speed_ktas"] is not None
    assert c2["damping_quadratic"]["speed_ktas"] is None           # needs three points
    tp = d["steps"][1]["test_points"]
    assert [round(t["airspeed_ktas"], 6) for t in tp] == [36.0, 43.0]
    assert tp[0]["zeta"] > tp[1]["zeta"] > 0                       # damping falls towards flutter


def test_envelope_table_and_plot(campaign, env_json, capsys):
    out, m, logs = campaign
    assert (env_json / "envelope.png").stat().st_size > 1000 and (env_json / "envelope.svg").exists()
    code = main(["envelope", *logs, "--free", FREE])
    text = capsys.readouterr().out
    assert code == 0 and "BFF KTAS" in text and "truth (sidecars)" in text and "ZW" in text
    assert "considered parameters (vehicle priors, updated by the data" in text and "adequacy unknown" not in text
    # per branch, what would narrow its last interval (flutter.narrowing)
    import re

    assert len(re.findall(r"speed stderr \d\.\d{3} kt; if known exactly: [a-z ]+ \d\.\d{3}, .*"
                          r"all considered parameters \d\.\d{3} kt", text)) == 2


@pytest.mark.parametrize("argv, pattern", [
    (["/nonexistent/log.csv", "--free", FREE], "no such flight log"),
    (["LOG", "--free", "CL_bogus"], "CL_bogus"),
    (["LOG", "--free", FREE, "--confidence", "2"], "--confidence 2"),
])
def test_envelope_bad_input(campaign, capsys, argv, pattern):
    logs = campaign[2]
    argv = [logs[0] if a == "LOG" else a for a in argv]
    code = main(["envelope", *argv])
    err = capsys.readouterr().err
    assert code == 2 and pattern in err and err.count("\n") == 1


def _repo_log(name):
    from pathlib import Path

    return str(Path(__file__).resolve().parents[1] / "data" / "flighttest" / name)


def test_envelope_refuses_a_log_given_twice(tmp_path, capsys):
    """The same log twice (also through a hard link) would count its data twice and narrow the
    intervals: refused in one line before any identification."""
    import os

    log = _repo_log("ffad_3000ft_60fps_3211_delta3.csv")
    link = tmp_path / "again.csv"
    os.link(log, link)
    for args in ([log, log], [log, str(link)]):
        assert main(["envelope", *args, "--free", "C_Q1_alpha"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "given twice" in err[0]


def test_envelope_directory_and_existing_plot(tmp_path, capsys):
    """A directory given as a log is named as such; an existing envelope.png is not overwritten
    without --force (checked before any computation)."""
    log = _repo_log("ffad_3000ft_60fps_3211_delta3.csv")
    assert main(["envelope", str(tmp_path), "--free", "C_Q1_alpha"]) == 2
    assert "is a directory" in capsys.readouterr().err
    (tmp_path / "envelope.png").write_bytes(b"keep")
    assert main(["envelope", log, "--free", "C_Q1_alpha", "--plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "use --force" in err and (tmp_path / "envelope.png").read_bytes() == b"keep"


def test_envelope_refuses_an_unconverged_identification_unless_accepted(campaign, capsys):
    """``--max-iter 1`` cannot converge: one line, exit 2, no prediction; with
    ``--accept-unconverged`` the prediction carries a warning per unconverged identification."""
    logs = campaign[2]
    code = main(["envelope", *logs, "--free", FREE, "--max-iter", "1"])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "did not converge" in err and "--accept-unconverged" in err
    code = main(["envelope", *logs, "--free", FREE, "--max-iter", "1", "--accept-unconverged", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    d = json.loads(out)
    assert all(s["converged"] is False for s in d["steps"])
    warned = [n for n in d["notes"] if n.startswith("warning: the identification from") and "did not converge" in n]
    assert len(warned) == 3            # each log alone (k = 1 and the test points), logs 1..2


def test_envelope_modal_estimates_from_the_record(campaign, capsys):
    """``--classical-from record``: each test point carries the record's model-free estimates
    (``ffad_opt.modal_estimation``) beside its model's; eta1 is within 5 % (frequency) and 0.04
    (damping ratio) of the truth's linear-model root at the log's condition (36 and 43 KTAS), its
    95 % jackknife intervals cover it (seeded), and the classical damping extrapolation is made
    from the record's damping ratios (its BFF speed within 1.5 kt of the truth's 44.86 KTAS, as the
    model-based prediction of issue 8)."""
    from ffad_opt.campaign import CampaignSpec, truth_vehicle
    from ffad_opt.eom import build_model
    from ffad_opt.flutter import FlutterModel
    from ffad_opt.flutter.classical import branch_roots

    out, m, logs = campaign
    code = main(["envelope", *logs, "--free", FREE, "--classical-from", "record", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["classical_from"] == "record"
    fm = FlutterModel(build_model(truth_vehicle(CampaignSpec())))
    tps = d["steps"][-1]["test_points"]
    for tp in tps:
        lam = branch_roots(fm, tp["altitude_ft"], [tp["airspeed_fps"]], ("eta1",))["eta1"][0]
        w0, z0 = abs(lam.imag), -lam.real / abs(lam)
        e = tp["modal_estimate"]["modes"]["eta1"]
        assert abs(e["frequency_radps"] / w0 - 1) < 0.05 and abs(e["damping_ratio"] - z0) < 0.04, (e, w0, z0)
        lo, hi = e["frequency_radps_interval"]
        zl, zh = e["damping_ratio_interval"]
        assert lo <= w0 <= hi and zl <= z0 <= zh
        assert tp["modal_estimate"]["model"]["eta1"]["damping_ratio"] == pytest.approx(tp["damping_ratio"]["eta1"], rel=1e-12)
    lin = d["steps"][-1]["classical"]["damping_linear"]
    assert lin["data"]["value"] == [t["modal_estimate"]["modes"]["eta1"]["damping_ratio"] for t in tps]
    assert abs(lin["speed_ktas"] - m["truth"]["flutter"]["eta1"]["speed_ktas"]) < 1.5
    # the short period is not resolved from a 10 s record: no margin from the record, said so
    assert d["steps"][-1]["classical"]["flutter_margin"]["speed_ktas"] is None
    assert "model-free estimate not found" in d["steps"][-1]["classical"]["flutter_margin"]["note"]
    code = main(["envelope", *logs, "--free", FREE, "--modal-estimates"])
    text = capsys.readouterr().out
    assert code == 0 and "model-free modal estimates" in text and "not found" in text


def test_envelope_flags_a_late_response_in_json_table_and_plot(campaign, tmp_path, capsys):
    """The campaign's logs with every response column one sample (20 ms) late: a delay the model
    lacks; every step is flagged (the residual-input test, with the delay advice) in the JSON,
    the table ([!] and a warning line) and the plot; --no-consider gives the estimated interval."""
    import numpy as np

    from ffad_opt.flightlog import read_log, write_log

    out, m, logs = campaign
    late = []
    for lg in logs:
        log = read_log(lg)
        ch = {k: (v if k.startswith("delta") or k == "thrust" else np.concatenate([v[:1], v[:-1]]))
              for k, v in log.channels.items()}
        from ffad_opt.flightlog import FlightLog

        p = tmp_path / (str(lg).rsplit("/", 1)[-1])
        write_log(p, FlightLog(log.time_s, ch, metadata=dict(log.metadata)))
        late.append(str(p))
    plot = tmp_path / "plot"
    code = main(["envelope", *late, "--free", FREE, "--json", "--no-consider", "--plot", str(plot)])
    d = json.loads(capsys.readouterr().out)
    assert code == 0
    assert d["considered"] == {}
    for st in d["steps"]:
        a = st["adequacy"]
        assert a["adequate"] is False
        cc = next(t for t in a["tests"] if t["name"] == "input_cross_correlation")
        assert not cc["passed"] and cc["statistic"] > 3 and "residuals lag the inputs" in cc["advice"]
        assert "variance" not in st["prediction"]["eta1"]
    assert (plot / "envelope.png").stat().st_size > 0
    code = main(["envelope", *late, "--free", FREE, "--no-consider"])
    text = capsys.readouterr().out
    assert code == 0
    assert text.count("[!] model inadequate") == 4          # 2 steps x 2 branches
    assert "warning: k = 2: model inadequate: input_cross_correlation: residuals lag the inputs" in text
