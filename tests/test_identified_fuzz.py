"""Issue 16: bad ``--identified ID.json`` files (the identify JSON read by ``flutter-boundary``).

Every case is a mutation of one valid ID file (three flutter parameters of the stock vehicle,
an initial-state nuisance quantity, both covariances, the vehicle record): truncated or
non-JSON text, wrong types, NaN / infinite / huge numbers, missing keys, names that do not
match the covariance, a wrong vehicle record.  Each must give exactly one line on stderr
starting ``ffad-opt flutter-boundary: error:``, exit status 2 and no traceback, and the line
must name what is wrong (the ``needle``).  The valid file itself is solved (exit 0), so the
mutations, not the base file, are what is refused.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ffad_opt.cli import main
from ffad_opt.vehicle import load_vehicle
from ffad_opt.vehicle_record import vehicle_record

NAMES = ("C_Q1_alpha", "zeta1", "omega1")
REL_SD = (0.03, 0.10, 0.005)


def valid_doc() -> dict:
    v = load_vehicle("ffad")
    est = [v.params[n] for n in NAMES]
    sd = np.abs(est) * np.array(REL_SD)
    C = np.zeros((4, 4))
    C[:3, :3] = np.diag(sd ** 2)
    C[3, 3] = 0.3
    params = [{"name": n, "estimate": e, "stderr": s, "kind": "param"} for n, e, s in zip(NAMES, est, sd)]
    params.append({"name": "x0_V", "estimate": 60.0, "stderr": math.sqrt(0.3), "kind": "x0"})
    return {"model": "ffad", "vehicle": v.name, "vehicle_record": vehicle_record(v, "ffad"),
            "parameters": params, "converged": True,
            "covariance": {"names": [*NAMES, "x0_V"], "cramer_rao": (C / 4).tolist(), "corrected": C.tolist()}}


def _set(doc, path, value):
    *head, last = path
    for k in head:
        doc = doc[k]
    doc[last] = value


def _del(doc, path):
    *head, last = path
    for k in head:
        doc = doc[k]
    del doc[last]


def mutate(kind, arg):
    """(text of the file) for a mutation ``kind`` with argument ``arg``."""
    doc = valid_doc()
    if kind == "text":
        return arg(json.dumps(doc))
    if kind == "set":
        path, value = arg
        _set(doc, path, value)
    elif kind == "del":
        _del(doc, arg)
    elif kind == "call":
        arg(doc)
    return json.dumps(doc, allow_nan=True)


def _other_vehicle_record(doc):
    doc["vehicle_record"] = vehicle_record(load_vehicle("ffad").with_params({"omega2": 100.0}), "ffad")


def _edited_override(doc):
    rec = vehicle_record(load_vehicle("ffad"), "ffad", [("--set", {"omega2": 100.0})])
    rec["overrides"][0]["value"] = 101.0
    doc["vehicle_record"] = rec


def _negative_override(doc):
    doc["vehicle_record"]["overrides"] = [{"name": "omega2", "value": -5.0, "from": "--set"}]


def _permuted_names_and_estimate_missing(doc):
    doc["covariance"]["names"][0], doc["covariance"]["names"][3] = "x0_V", "C_Q1_alpha"
    doc["parameters"] = [p for p in doc["parameters"] if p["name"] != "zeta1"]


def _ragged(doc):
    doc["covariance"]["corrected"][1] = doc["covariance"]["corrected"][1][:2]


CASES = {
    # text that is no JSON object
    "truncated": (("text", lambda t: t[: len(t) // 2]), "not a JSON file"),
    "empty": (("text", lambda t: ""), "not a JSON file"),
    "binary": (("text", lambda t: b"\x89PNG\r\n\x1a\n\x00\xff\xfe"), "not a JSON file"),
    "list": (("text", lambda t: "[" + t + "]"), "expected the JSON object"),
    "string": (("text", lambda t: '"hello"'), "expected the JSON object"),
    "deeply_nested": (("text", lambda t: "[" * 100000 + "]" * 100000), "not a JSON file"),
    # missing keys
    "no_parameters": (("del", ("parameters",)), "no 'parameters' list"),
    "no_covariance": (("del", ("covariance",)), "no 'covariance' object"),
    "no_names": (("del", ("covariance", "names")), "covariance.names must be a non-empty list"),
    "no_corrected": (("del", ("covariance", "corrected")), "no covariance.corrected matrix"),
    "no_estimate": (("del", ("parameters", 1, "estimate")), "no finite estimate of 'zeta1'"),
    # wrong types
    "parameters_dict": (("set", (("parameters",), {"a": 1})), "no 'parameters' list"),
    "covariance_list": (("set", (("covariance",), [1, 2])), "no 'covariance' object"),
    "names_numbers": (("set", (("covariance", "names"), [1, 2, 3, 4])), "covariance.names must be"),
    "names_empty": (("set", (("covariance", "names"), [])), "covariance.names must be"),
    "names_repeat": (("set", (("covariance", "names"), ["zeta1", "zeta1", "omega1", "x0_V"])), "repeats a name"),
    "matrix_strings": (("set", (("covariance", "corrected"), "big")), "covariance.corrected"),
    "matrix_ragged": (("call", _ragged), "covariance.corrected is not a numeric matrix"),
    "matrix_null_entry": (("set", (("covariance", "corrected", 0, 0), None)), "covariance.corrected"),
    "estimate_string": (("set", (("parameters", 0, "estimate"), "1.0")), "no finite estimate of 'C_Q1_alpha'"),
    "estimate_bool": (("set", (("parameters", 0, "estimate"), True)), "no finite estimate of 'C_Q1_alpha'"),
    "estimate_null": (("set", (("parameters", 2, "estimate"), None)), "no finite estimate of 'omega1'"),
    "vehicle_number": (("set", (("vehicle",), 5)), "identified on vehicle 5"),
    "model_other": (("set", (("model",), "hfb320")), "identified on model 'hfb320'"),
    # NaN, infinite, huge numbers
    "estimate_nan": (("set", (("parameters", 0, "estimate"), float("nan"))), "no finite estimate of 'C_Q1_alpha'"),
    "estimate_inf": (("text", lambda t: t.replace('"estimate": 34.6', '"estimate": 1e999')),
                     "no finite estimate of 'omega1'"),
    "estimate_negative_frequency": (("set", (("parameters", 2, "estimate"), -34.6)), "omega1 must be positive"),
    "matrix_nan": (("set", (("covariance", "corrected", 1, 1), float("nan"))), "non-finite entries"),
    "matrix_inf": (("set", (("covariance", "corrected", 1, 1), float("inf"))), "non-finite entries"),
    "matrix_huge": (("call", lambda d: d["covariance"].update(
        corrected=(np.array(d["covariance"]["corrected"]) * 1e300).tolist())), "beyond any variance"),
    "matrix_negative_variance": (("set", (("covariance", "corrected", 1, 1), -1.0)), "not positive semi-definite"),
    # names that do not match
    "unknown_name": (("call", lambda d: (d["covariance"]["names"].__setitem__(1, "zeta_1"),
                                         d["parameters"][1].__setitem__("name", "zeta_1"))),
                     "free parameter 'zeta_1' is not a parameter of vehicle 'ffad'"),
    "names_vs_parameters": (("call", _permuted_names_and_estimate_missing), "no finite estimate of 'zeta1'"),
    "shape_vs_names": (("set", (("covariance", "names"), list(NAMES))), "is 4x4, expected 3x3"),
    # the vehicle record
    "record_string": (("set", (("vehicle_record",), "ffad")), "vehicle_record must be an object"),
    "record_null": (("set", (("vehicle_record",), None)), "vehicle_record must be an object"),
    "record_hash_short": (("set", (("vehicle_record", "parameters_sha256"), "abc")),
                          "vehicle_record.parameters_sha256 must be a SHA-256"),
    "record_hash_number": (("set", (("vehicle_record", "identified_sha256"), 12)),
                           "vehicle_record.identified_sha256 must be a SHA-256"),
    "record_no_overrides": (("del", ("vehicle_record", "overrides")), "vehicle_record.overrides must be a list"),
    "record_override_unknown": (("set", (("vehicle_record", "overrides"), [{"name": "omega9", "value": 1.0,
                                                                             "from": "--set"}])),
                                "overrides[0].name 'omega9' is not a vehicle parameter"),
    "record_override_nan": (("set", (("vehicle_record", "overrides"), [{"name": "omega2", "value": float("nan"),
                                                                         "from": "--set"}])),
                            "overrides[0].value of omega2 must be a finite number"),
    "record_override_extra_key": (("set", (("vehicle_record", "overrides"), [{"name": "omega2", "value": 1.0,
                                                                               "from": "--set", "x": 1}])),
                                  "overrides[0] must be an object with exactly name, value, from"),
    "record_override_negative": (("call", _negative_override), "omega2 must be positive"),
    "record_override_edited": (("call", _edited_override), "do not reproduce the identified vehicle"),
    "record_files_wrong": (("set", (("vehicle_record", "files"), "ffad.toml")), "vehicle_record.files must be a list"),
    "record_name_number": (("set", (("vehicle_record", "file"), 7)), "vehicle_record.file must be a string"),
    "record_other_vehicle": (("call", _other_vehicle_record), "has changed since the identification"),
    "estimate_overdamped": (("set", (("parameters", 1, "estimate"), 1e6)), "zeta1 = 1000000.0: a modal damping ratio"),
    "estimate_huge": (("set", (("parameters", 2, "estimate"), 1e300)),
                      "the vehicle with its estimates (C_Q1_alpha = 1.0025, zeta1 = 0.0155, omega1 = 1e+300) cannot be solved"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_identified_file_one_line_exit_2(tmp_path, capsys, case):
    (kind, arg), needle = CASES[case]
    p = tmp_path / "id.json"
    text = mutate(kind, arg)
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    before = p.read_bytes()
    code = main(["flutter-boundary", "--altitudes-ft", "3000", "--identified", str(p)])
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, (case, err[-2000:])
    assert len(lines) == 1 and "Traceback" not in err, err[-2000:]
    assert lines[0].startswith("ffad-opt flutter-boundary: error: ") and f"--identified {p}" in lines[0], lines[0]
    assert needle in lines[0], lines[0]
    assert len(lines[0]) < 600, lines[0]
    assert p.read_bytes() == before                     # the input is never changed


def test_the_valid_base_file_is_solved(tmp_path, capsys):
    p = tmp_path / "id.json"
    p.write_text(json.dumps(valid_doc()))
    code = main(["flutter-boundary", "--altitudes-ft", "3000", "--identified", str(p), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    d = json.loads(out)
    bff = next(q for q in d["points"] if q["genesis_mode"] == "eta1")
    # the stock vehicle's own body-freedom flutter (the estimates are its values): 46.72 KTAS
    # at 3000 ft (docs/flutter-prediction.md, campaign default), to the printed 0.01 kt
    assert bff["speed_ktas"] == pytest.approx(46.72, abs=0.01)
    assert d["identified"]["vehicle_record"]["verified"] is True and "warning" not in err



@pytest.mark.parametrize("zeta", ["1.0", "-1.5", "1e6"])
def test_overdamped_mode_in_a_vehicle_file_is_refused(tmp_path, zeta):
    """The same bound for a vehicle file (before: a math-domain traceback in the genesis
    labels of flutter-boundary for |zeta| >= 1)."""
    import shutil
    from pathlib import Path

    from ffad_opt.errors import VehicleDataError

    problems = Path(__file__).resolve().parents[1] / "problems"
    shutil.copyfile(problems / "ffad-as-printed.toml", tmp_path / "ffad-as-printed.toml")
    text = (problems / "ffad.toml").read_text().replace(
        "[parameters]\n", f'[parameters]\nzeta1 = {{ value = {zeta}, unit = "-", source = "test" }}\n', 1)
    (tmp_path / "v.toml").write_text(text)
    with pytest.raises(VehicleDataError, match=r"parameters\.zeta1 = .*a modal damping ratio must be between -1 and 1"):
        load_vehicle(tmp_path / "v.toml")
    assert load_vehicle("ffad").with_params({"zeta1": -0.2}).params["zeta1"] == -0.2   # negative damping is allowed
