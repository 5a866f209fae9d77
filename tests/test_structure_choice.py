"""Structure choice (``ffad_opt.identify.models.aeroelastic.structure_choice``, ``--auto-structure``): the
likelihood-ratio arithmetic and the forward selection on synthetic fits, and on simulated FFAD
logs of surface commands: a servo lag of 0.02 s is chosen and recovered, the true model gets
nothing (the false-choice rate over seeds is ``bench/structure_choice.py``)."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from ffad_opt.cli import main
from ffad_opt.identify.models.aeroelastic import structure_choice as sc

FREE = "C_Q1_alpha,zeta1,omega1"


@dataclass
class _P:
    value: float
    stderr: float


@dataclass
class _Res:
    """The parts of an EstimationResult the choice reads."""

    residuals: np.ndarray
    params: dict
    converged: bool = True
    method: str = "oem"

    def __getitem__(self, k):
        return self.params[k]


@dataclass
class _Ident:
    result: _Res


@dataclass
class _Verdict:
    adequate: bool


def test_neg2_log_likelihood_is_n_log_det_of_the_residual_covariance():
    rng = np.random.default_rng(0)
    E = rng.normal(size=(400, 3)) * [1.0, 2.0, 0.5]
    R = E.T @ E / 400
    assert sc.neg2_log_likelihood(_Res(E, {})) == pytest.approx(400 * math.log(np.linalg.det(R)), rel=1e-12)


def test_forward_selection_adds_only_what_is_significant():
    """Synthetic fits: freeing 'a' scales the residuals of output 1 by 0.9 (LR = -N ln 0.81 = 105
    for N = 500), 'b' by 0.999 (LR 1.0, below chi-square(1) at 1 - 0.01/2 = 7.88); after 'a',
    'b' is tried alone against the new structure and refused."""
    rng = np.random.default_rng(1)
    E0 = rng.normal(size=(500, 2))
    scale = {"a": 0.9, "b": 0.999}

    def fit(free):
        E = E0.copy()
        for k in free:
            E[:, 0] *= scale.get(k, 1.0)
        return _Ident(_Res(E, {k: _P(1.0, 0.1) for k in free}))

    ident, ch = sc.choose_structure(fit, ("x",), ("a", "b"), adequacy_of=lambda r: _Verdict(False))
    assert ch.chosen == ("a",) and ch.stopped == "no remaining element is significant"
    r1 = [c for c in ch.tried if c.round == 1]
    assert [c.name for c in r1] == ["a", "b"] and r1[0].accepted and not r1[1].accepted
    assert r1[0].lr == pytest.approx(-500 * math.log(0.81), rel=1e-9)
    assert r1[0].threshold == pytest.approx(stats.chi2.ppf(1 - 0.01 / 2, 1))
    assert r1[0].delta_aic == pytest.approx(2 - r1[0].lr) and r1[0].delta_bic == pytest.approx(math.log(500) - r1[0].lr)
    r2 = [c for c in ch.tried if c.round == 2]
    assert [c.name for c in r2] == ["b"] and r2[0].lr == pytest.approx(-500 * math.log(0.999 ** 2), rel=1e-6)
    assert r2[0].threshold == pytest.approx(stats.chi2.ppf(1 - 0.01, 1)) and not r2[0].accepted
    # an adequate first fit: nothing is tried
    _, ch = sc.choose_structure(fit, ("x",), ("a", "b"), adequacy_of=lambda r: _Verdict(True))
    assert ch.tried == () and ch.chosen == () and "adequate" in ch.stopped
    d = ch.as_dict()
    assert d["chosen"] == [] and "likelihood-ratio" in d["criterion"]


def test_candidates_follow_the_log_kind_and_sensor_groups():
    outs = ("alpha", "q", "accel_wing_fwd")
    assert sc.candidates(True, outs) == ("servo_tau_s", "input_delay_s", "output_delay_body_s",
                                         "sensor_filter_body_hz", "output_delay_structural_s",
                                         "sensor_filter_structural_hz")
    assert sc.candidates(False, ("alpha", "q")) == ("output_delay_body_s", "sensor_filter_body_hz")
    assert "output_delay_body_s" not in sc.candidates(True, outs, free=("output_delay_s",))
    assert "servo_tau_s" not in sc.candidates(True, outs, present={"servo_tau_s": 0.01})


def _simulate(tmp, name, extra):
    out = tmp / f"{name}.csv"
    rc = main(["simulate", "--altitude-ft", "3000", "--airspeed-fps", "60", "--maneuver", "multisine",
               "--surface", "delta2,delta3,delta4", "--amplitude-deg", "2", "--duration-s", "10", "--noise",
               "--seed", "7", "--structural-sensors", "--out", str(out), *extra])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("structure")
    servo = _simulate(tmp, "servo", ["--set", "servo_tau_s=0.02"])
    none = _simulate(tmp, "none", [])
    # a log of commands without an element (commands = deflections): the metadata line added
    text = none.read_text()
    none.write_text(text.replace("\n", "\n# surface_columns: commands\n", 1))
    for p in (servo, none):
        assert "# surface_columns: commands" in p.read_text()[:4000]
    return servo, none


def test_identify_auto_structure_chooses_the_servo(logs, capsys):
    """Servo lag 0.02 s in the truth, commands logged: the first fit is inadequate, servo_tau_s
    has the largest likelihood ratio and is kept, recovered within 3 of its Cramer-Rao standard
    errors (and to 10 %); the verdict with it is adequate, so no second round."""
    rc = main(["identify", str(logs[0]), "--free", FREE, "--auto-structure", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0
    s = d["structure"]
    assert s["adequate_before"] is False and s["chosen"] == ["servo_tau_s"] and s["adequate_after"] is True
    r1 = [c for c in s["tried"] if c["round"] == 1]
    assert len(r1) == 6 and max(r1, key=lambda c: c["lr"])["name"] == "servo_tau_s"
    est = s["element_estimates"]["servo_tau_s"]
    assert abs(est["value"] - 0.02) < 3 * est["stderr"] and est["stderr"] < 0.002
    p = {q["name"]: q for q in d["parameters"]}
    assert p["servo_tau_s"]["estimate"] == est["value"]
    assert d["adequacy"]["adequate"] is True


def test_identify_auto_structure_adds_nothing_to_the_true_model(logs, capsys):
    """No element in the truth: the verdict is adequate, nothing is tried; and with the
    candidates tried anyway (``always``) no likelihood ratio reaches its threshold."""
    rc = main(["identify", str(logs[1]), "--free", FREE, "--auto-structure"])
    text = capsys.readouterr().out
    assert rc == 0 and "structure choice" in text and "nothing tried: the model is adequate" in text
    from ffad_opt.flightlog import read_log
    from ffad_opt.identify.core.adequacy import ffad_adequacy
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs
    from ffad_opt.vehicle import load_vehicle

    veh = load_vehicle("ffad")
    lg = read_log(logs[1])
    sims: dict = {}
    fit = lambda fr: identify_ffad_logs([lg], veh, free=fr, simulators=sims)   # noqa: E731
    _, ch = sc.choose_structure(fit, tuple(FREE.split(",")), sc.candidates(True, ("alpha", "q", "accel_cb_fwd")),
                                always=True, adequacy_of=lambda r: ffad_adequacy(r, {}, reference=veh.params))
    assert ch.chosen == () and all(c.lr < c.threshold for c in ch.tried)


def test_auto_structure_bad_input(tmp_path, capsys):
    """Not for problem-file models, nor with one-log options: one line, exit 2."""
    root = Path(__file__).resolve().parents[1]
    rc = main(["identify", "--problem", str(root / "problems" / "hfb320" / "oem.toml"), "--auto-structure"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--auto-structure" in err[0], err
    log = root / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv"
    rc = main(["identify", str(log), "--free", "CL_alpha", "--auto-structure", "--altitude-ft", "3000"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--auto-structure" in err[0], err


def test_envelope_auto_structure_says_what_it_chose(logs, capsys):
    """``envelope --auto-structure`` on the servo log: step 1's joint fit is inadequate, the
    servo is chosen (text and JSON), and the prediction is made with it as a nuisance parameter."""
    rc = main(["envelope", str(logs[0]), "--free", FREE, "--auto-structure", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0
    s = d["steps"][0]["structure"]
    assert s["chosen"] == ["servo_tau_s"] and d["structure"] == s
    est = s["element_estimates"]["servo_tau_s"]
    assert abs(est["value"] - 0.02) < 3 * est["stderr"]
    assert set(d["steps"][0]["estimates"]) == set(FREE.split(","))   # the element is not a flutter parameter


def test_a_negative_likelihood_ratio_is_explained():
    """An element whose fit is worse than none (its freed range excludes none) is not added and
    the note says why."""
    rng = np.random.default_rng(2)
    E0 = rng.normal(size=(300, 2))

    def fit(free):
        E = E0 * (1.2 if "a" in free else 1.0)
        return _Ident(_Res(E, {k: _P(0.01, 0.001) for k in free}))

    _, ch = sc.choose_structure(fit, ("x",), ("a",), adequacy_of=lambda r: _Verdict(False))
    assert ch.chosen == () and ch.tried[0].lr == pytest.approx(-300 * 2 * math.log(1.44), rel=1e-9)
    assert "does not contain none" in ch.as_dict()["note"] and any("note:" in ln for ln in ch.lines())


def test_envelope_auto_structure_with_design_next_is_refused(logs, capsys):
    rc = main(["envelope", str(logs[0]), "--free", FREE, "--auto-structure", "--design-next"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--design-next cannot be combined with --auto-structure" in err[0], err
