"""Issue 16: the identify JSON records which vehicle was identified (``ffad_opt.vehicle_record``)
and ``flutter-boundary --identified`` uses that vehicle or refuses a mismatch in one line.

Oracles and tolerances
----------------------
* The record: file hashes against ``hashlib.sha256`` of the files' bytes (exact); the parameter
  hash against :func:`parameters_sha256` of the vehicle loaded independently (exact); the
  overrides as given on the command line / in the problem file (exact).
* The boundary of an ID made with ``--set omega2=100``: the flutter points of the stock vehicle
  with omega2 = 100 and the ID's estimates put in by hand, solved by ``FlutterSolver`` in the
  test (same solver, same inputs: 1e-9 kt).  That the override matters: the stock vehicle with
  the same estimates has its body-freedom flutter more than 1 kt higher (observed 42.29 vs
  ~46 KTAS at 3000 ft: the lower torsion frequency couples earlier), so applying the estimates
  to the stock vehicle, as before, is caught.
* Mismatches: exit status 2 and one stderr line naming what differs (another vehicle, the
  file changed, the file gone, a hand-edited record).
"""
from __future__ import annotations

import hashlib
import io
import json
import shutil
import sys
from pathlib import Path

import pytest

from ffad_opt.cli import main
from ffad_opt.eom import build_model
from ffad_opt.flutter import FlutterSolver
from ffad_opt.vehicle import load_vehicle
from ffad_opt.vehicle_record import parameters_sha256, vehicle_record

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
LOG = ROOT / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv"
FREE = "CL_alpha,Cm_alpha,Cm_q"
H = 3000.0


def _run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _edited(dirpath: Path, omega2: float = 100.0, comment: str = "") -> Path:
    """problems/ffad.toml copied (with the file it extends) and omega2 set in it."""
    dirpath.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(PROBLEMS / "ffad-as-printed.toml", dirpath / "ffad-as-printed.toml")
    text = (PROBLEMS / "ffad.toml").read_text()
    text = text.replace("[parameters]\n", f"[parameters]\nomega2 = {{ value = {omega2!r}, unit = \"rad/s\", "
                                          f"source = \"edited for a test\" }}{comment}\n", 1)
    (dirpath / "EDITED.toml").write_text(text)
    return dirpath / "EDITED.toml"


@pytest.fixture(scope="module")
def ids(tmp_path_factory):
    """Two identifications of the committed 3-2-1-1 log: the stock vehicle with --set
    omega2=100 and an explicit problem file fixing omega3, and a copied vehicle file with
    omega2 = 100 in it."""
    tmp = tmp_path_factory.mktemp("vrec")
    problem = tmp / "prob.toml"
    text = (PROBLEMS / "ffad-identify.toml").read_text()
    text = text.replace('file = "../data/', f'file = "{ROOT}/data/')
    problem.write_text(text.replace("[parameters]\n", "[parameters]\nomega3 = 150.0\n", 1))
    edited = _edited(tmp / "veh")
    out = {}
    for key, extra in (("set", ["--set", "omega2=100", "--problem", str(problem)]),
                       ("edited", ["--vehicle", str(edited)])):
        buf, old = io.StringIO(), sys.stdout   # (capsys is function-scoped: capture by hand)
        sys.stdout = buf
        try:
            code = main(["identify", str(LOG), "--free", FREE, "--json", *extra])
        finally:
            sys.stdout = old
        assert code == 0
        (tmp / f"ID_{key}.json").write_text(buf.getvalue())
        out[f"id_{key}"] = tmp / f"ID_{key}.json"
    return {"tmp": tmp, "problem": problem, "edited": edited, **out}


def _estimates(path: Path) -> dict:
    doc = json.loads(path.read_text())
    return {p["name"]: p["estimate"] for p in doc["parameters"] if p["name"] in FREE.split(",")}


def _bff_ktas(vehicle) -> float:
    res = FlutterSolver(build_model(vehicle)).boundary([H], (30.0, 120.0))
    return next(p.speed_ktas for p in res.points if p.genesis_mode == "eta1")


def test_identify_json_records_vehicle_files_hashes_and_overrides(ids):
    rec = json.loads(ids["id_set"].read_text())["vehicle_record"]
    stock = load_vehicle("ffad")
    assert rec["name"] == "ffad" and rec["given"] == "ffad"
    assert rec["file"] == str((PROBLEMS / "ffad.toml").resolve())
    assert [f["path"] for f in rec["files"]] == [str((PROBLEMS / n).resolve()) for n in ("ffad.toml",
                                                                                           "ffad-as-printed.toml")]
    for f in rec["files"]:
        assert f["sha256"] == hashlib.sha256(Path(f["path"]).read_bytes()).hexdigest()
    assert rec["parameters_sha256"] == parameters_sha256(stock)
    # --set first, then the problem file's fixed values (free ones are estimated, not overrides)
    assert rec["overrides"][0] == {"name": "omega2", "value": 100.0, "from": "--set"}
    fixed = {o["name"]: o["value"] for o in rec["overrides"][1:]}
    assert all(o["from"] == f"problem {ids['problem']}" for o in rec["overrides"][1:])
    assert fixed["omega3"] == 150.0 and not set(fixed) & set(FREE.split(","))
    assert rec["identified_sha256"] == parameters_sha256(
        stock.with_params({"omega2": 100.0}).with_params(fixed))
    ed = json.loads(ids["id_edited"].read_text())["vehicle_record"]
    assert ed["file"] == str(ids["edited"].resolve()) and ed["given"] == str(ids["edited"])
    assert ed["overrides"] == [] and ed["identified_sha256"] == ed["parameters_sha256"]
    assert ed["parameters_sha256"] == parameters_sha256(load_vehicle(ids["edited"]))
    assert ed["parameters_sha256"] != rec["parameters_sha256"]


def test_parameter_hash_ignores_comments_and_copies_but_not_values(tmp_path):
    a = load_vehicle(_edited(tmp_path / "a"))
    b = load_vehicle(_edited(tmp_path / "b", comment="   # a comment"))
    assert parameters_sha256(a) == parameters_sha256(b)            # an edit that changes no value
    base = tmp_path / "c"
    _edited(base)
    p = base / "ffad-as-printed.toml"                             # a value in the extended file
    p.write_text(p.read_text().replace("omega3 = { value = 145.6", "omega3 = { value = 146.5"))
    assert load_vehicle(base / "EDITED.toml").params["omega3"] == 146.5
    assert parameters_sha256(load_vehicle(base / "EDITED.toml")) != parameters_sha256(a)
    r = vehicle_record(a, "x", [("--set", {"omega1": 30.0, "thrust_offset": 1.0})])
    assert r["overrides"] == [{"name": "omega1", "value": 30.0, "from": "--set"}]   # vehicle parameters only
    assert r["identified_sha256"] == parameters_sha256(a.with_params({"omega1": 30.0}))


def test_flutter_boundary_applies_the_recorded_overrides(capsys, ids):
    code, out, err = _run(capsys, ["flutter-boundary", "--altitudes-ft", "3000", "--identified", str(ids["id_set"]),
                                   "--json"])
    assert code == 0, err
    d = json.loads(out)
    rec = json.loads(ids["id_set"].read_text())["vehicle_record"]
    fixed = {o["name"]: o["value"] for o in rec["overrides"]}
    truth = load_vehicle("ffad").with_params(fixed).with_params(_estimates(ids["id_set"]))
    bff = next(p for p in d["points"] if p["genesis_mode"] == "eta1")
    assert bff["speed_ktas"] == pytest.approx(_bff_ktas(truth), abs=1e-9)
    stock = _bff_ktas(load_vehicle("ffad").with_params(_estimates(ids["id_set"])))
    assert abs(bff["speed_ktas"] - stock) > 1.0          # the override matters: not the stock vehicle
    vr = d["identified"]["vehicle_record"]
    assert vr["verified"] is True and vr["overrides"][0] == {"name": "omega2", "value": 100.0, "from": "--set"}


def test_the_edited_vehicle_file_is_used_when_given_and_refused_when_not(capsys, ids):
    code, out, err = _run(capsys, ["flutter-boundary", "--altitudes-ft", "3000", "--identified", str(ids["id_edited"])])
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert f"identified on vehicle 'ffad' from {ids['edited'].resolve()}, not on --vehicle ffad" in err
    assert "omega2 = 100 vs 117.8" in err and f"give --vehicle {ids['edited'].resolve()}" in err
    code, out, err = _run(capsys, ["flutter-boundary", "--altitudes-ft", "3000", "--identified", str(ids["id_edited"]),
                                   "--vehicle", str(ids["edited"])])
    assert code == 0, err
    truth = load_vehicle(ids["edited"]).with_params(_estimates(ids["id_edited"]))
    row = next(ln for ln in out.splitlines() if "1st bending" in ln and "eta1" in ln)
    assert float(row.split()[4]) == pytest.approx(_bff_ktas(truth), abs=5e-4)   # printed to 3 decimals
    assert f"identified vehicle verified ({ids['edited'].resolve()}" in out and "no overrides" in out


def test_changed_and_missing_vehicle_files_are_named(capsys, ids, tmp_path):
    veh = tmp_path / "veh"
    edited = _edited(veh)
    idp = tmp_path / "id.json"
    doc = json.loads(ids["id_edited"].read_text())
    doc["vehicle_record"] = vehicle_record(load_vehicle(edited), str(edited))
    idp.write_text(json.dumps(doc))
    base = veh / "ffad-as-printed.toml"
    base.write_text(base.read_text().replace("omega3 = { value = 145.6", "omega3 = { value = 140.0"))
    code, out, err = _run(capsys, ["flutter-boundary", "--identified", str(idp), "--vehicle", str(edited)])
    assert code == 2 and err.count("\n") == 1
    assert f"the vehicle file {edited.resolve()} has changed since the identification" in err
    assert "changed: ffad-as-printed.toml" in err
    shutil.rmtree(veh)
    code, out, err = _run(capsys, ["flutter-boundary", "--identified", str(idp)])
    assert code == 2 and err.count("\n") == 1
    assert f"from {edited.resolve()}, which no longer exists" in err and "--vehicle ffad" in err


def test_old_id_file_without_record_is_applied_with_a_warning(capsys, ids, tmp_path):
    doc = json.loads(ids["id_edited"].read_text())
    del doc["vehicle_record"]
    idp = tmp_path / "old.json"
    idp.write_text(json.dumps(doc))
    code, out, err = _run(capsys, ["flutter-boundary", "--altitudes-ft", "3000", "--identified", str(idp), "--json"])
    assert code == 0, err
    assert "warning:" in err and "has no vehicle_record" in err and "cannot verify" in err
    d = json.loads(out)
    assert d["identified"]["vehicle_record"]["verified"] is False
    bff = next(p for p in d["points"] if p["genesis_mode"] == "eta1")
    # as before the record existed: the estimates in the stock vehicle
    assert bff["speed_ktas"] == pytest.approx(_bff_ktas(load_vehicle("ffad").with_params(_estimates(idp))), abs=1e-9)


def test_envelope_predicts_with_the_vehicle_it_identified_and_records_it(capsys, ids):
    """envelope identifies and applies the estimates in one run: with --vehicle EDITED.toml the
    prediction is EDITED.toml's with the estimates (the same solver by hand, 1e-9 kt), not the
    stock vehicle's (>1 kt away: omega2 100 instead of 117.8 rad/s), and its JSON records it."""
    code, out, err = _run(capsys, ["envelope", str(LOG), "--free", "CL_alpha", "--max-iter", "2",
                                   "--accept-unconverged", "--json", "--vehicle", str(ids["edited"])])
    assert code == 0, err
    d = json.loads(out)
    upd = d["steps"][0]["considered_update"]   # the prediction's vehicle: the estimates and the updated priors
    bff = d["steps"][0]["prediction"]["eta1"]["speed_ktas"]
    est = {**upd["values"], **upd["free_values"]}
    assert bff == pytest.approx(_bff_ktas(load_vehicle(ids["edited"]).with_params(est)), abs=1e-9)
    # with the considered parameters held fixed the edited file's omega2 stays: >1 kt from the stock vehicle
    code, out_f, err = _run(capsys, ["envelope", str(LOG), "--free", "CL_alpha", "--max-iter", "2",
                                     "--accept-unconverged", "--json", "--vehicle", str(ids["edited"]),
                                     "--consider-mode", "fixed"])
    assert code == 0, err
    df = json.loads(out_f)
    est = df["steps"][0]["estimates"]
    bff = df["steps"][0]["prediction"]["eta1"]["speed_ktas"]
    assert "considered_update" not in df["steps"][0]
    # each step says how its considered parameters entered (held fixed: D's linearisation;
    # output error: the observed tangent)
    assert df["steps"][0]["considered_effect"] == {"mode": "fixed", "linearisation": "observed"}
    assert d["steps"][0]["considered_effect"] == {"mode": "update"}
    assert bff == pytest.approx(_bff_ktas(load_vehicle(ids["edited"]).with_params(est)), abs=1e-9)
    assert abs(bff - _bff_ktas(load_vehicle("ffad").with_params(est))) > 1.0
    rec = d["vehicle_record"]
    assert rec["file"] == str(ids["edited"].resolve()) and rec["overrides"] == []
    assert rec["parameters_sha256"] == parameters_sha256(load_vehicle(ids["edited"]))
