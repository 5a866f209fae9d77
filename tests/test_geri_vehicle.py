"""Geri (UMN mAEWing1) as a data file (issue 13, item 1).

The acceptance test derives the linear model of the start-coefficient Geri at 23 m/s and 1000 ft
BY HAND from ``../shared/data/geri/facts.json``: an independent numpy assembly of the analytic
partial derivatives of the stated equations (docs/geri.md, ``ffad_opt.eom``'s module doc), with
the facts mapped to the model's coefficients here (not read from problems/geri.toml, apart from
the two entries the record does not give and the file marks "assumed": CD0 and the trim of the
mid flap pair, which is the record's mean command, recomputed here).  No ``ffad_opt.eom`` code is
used; the only package function used is the US 1976 density at 1000 ft (facts.json's rho_slugft3
is the same to 5 digits).  It is compared with ``ffad-opt linearize --vehicle geri --json``.

Data tests skip when ../shared/data/geri is absent.
"""
from __future__ import annotations

import json
import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ffad_opt.cli import main


def _shared() -> Path:
    env = os.environ.get("FFAD_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared"


GERI = _shared() / "data" / "geri"
FACTS = GERI / "facts.json"
RAW = GERI / "flight_segment_raw.csv"
ROOT = Path(__file__).resolve().parents[1]
needs_data = pytest.mark.skipif(not FACTS.is_file() or not RAW.is_file(), reason=f"Geri data not found at {GERI}")
G0 = 32.17404855643044      # ft/s^2, standard gravity (9.80665 m/s^2 / 0.3048)
ALT_FT = 1000.0
STATIONS = ("cb_fwd", "cb_aft", "lwing_fwd", "lwing_aft", "rwing_fwd", "rwing_aft")


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _hand_model():
    """(A, B, C, D, trim) of Geri at 23 m/s, 1000 ft, by hand from facts.json."""
    from ffad_opt.atmosphere import density_slugft3

    f = json.loads(FACTS.read_text())
    sc = f["start_coefficients_3_modes"]
    assumed = tomllib.loads((ROOT / "problems" / "geri.toml").read_text())["parameters"]
    assert assumed["CD0"]["source"].startswith("assumed")
    CD0 = assumed["CD0"]["value"]
    with open(RAW) as fh:
        head = fh.readline().strip().split(",")
        k = head.index("cmd_mid_rad")
        d0 = float(np.mean([float(r.split(",")[k]) for r in fh if r.strip()]))
    n, ns = len(f["modes"]), 2
    na = len(sc["CZ_eta_i"])
    m, Iyy = f["mass_slug"], f["Iyy_slugft2"]
    S, c = f["S_ft2"], f["cbar_ft"]
    V, a0 = f["flight_condition"]["airspeed_fps"], f["flight_condition"]["alpha_trim_rad"]
    rho = float(density_slugft3(ALT_FT))
    assert rho == pytest.approx(f["flight_condition"]["rho_slugft3"], rel=1e-5)
    qb = 0.5 * rho * V**2
    qS, qSc = qb * S, qb * S * c
    # coefficients: lift = -Z (body Z force, small angle), moments and generalized forces as given
    CLa, CLq = -sc["CZ_alpha"], -sc["CZ_q"]
    CLd = -np.array(sc["CZ_Li"])
    CLe, CLed = np.zeros(n), np.zeros(n)
    CLe[:na], CLed[:na] = -np.array(sc["CZ_eta_i"]), -np.array(sc["CZ_etadt_i"])
    Cma, Cmq, Cmd = sc["Cm_alpha"], sc["Cm_q"], np.array(sc["Cm_Li"])
    Cme, Cmed = np.zeros(n), np.zeros(n)
    Cme[:na], Cmed[:na] = sc["Cm_eta_i"], sc["Cm_etadt_i"]
    CQa, CQq = np.zeros(n), np.zeros(n)
    CQa[:na], CQq[:na] = sc["CQ_alpha"], sc["CQ_q"]
    CQe, CQed, CQd = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, ns))
    CQe[:na, :na], CQed[:na, :na], CQd[:na] = sc["CQ_eta_i"], sc["CQ_etadot_i"], sc["CQ_Li_long"]
    w = np.array(f["modal_frequency_radps"])
    z = np.array(f["modal_damping_ratio"])
    Mg = f["generalized_mass_slugft2"]
    slope = np.array([md["pitch_slope_at_centre_line_rad"] for md in f["modes"]])
    xcg, xref = f["cg_from_nose_in"], f["centre_line_reference_node_from_nose_in"]
    defl_cg = np.array([md["plunge_at_centre_line_ft"] for md in f["modes"]]) + (xcg - xref) / 12.0 * slope
    x_aft = {s: (f["sensors"][s]["x_from_nose_in"] - xcg) / 12.0 for s in STATIONS}
    defl = {s: np.array([md["deflection_at_accelerometer_ft"][s] for md in f["modes"]]) for s in STATIONS}

    # trim (level, q = eta = etadot = 0): T cos a = D, L = W - T sin a, Cm = 0, CQ = 0
    W = m * G0
    CT = CD0 / math.cos(a0)
    T, D = CT * qS, CD0 * qS
    L = W - T * math.sin(a0)
    ca_, sa = math.cos(a0), math.sin(a0)

    nx = 4 + 2 * n
    iV, ia, it, iq = 0, 1, 2, 3
    ie, ied = 4, 4 + n
    A = np.zeros((nx, nx))
    B = np.zeros((nx, ns + 1))
    # Vdot = (T cos a - D - m g sin(theta - a)) / m
    A[iV, iV] = (2 * T / V * ca_ - 2 * D / V) / m
    A[iV, ia] = (-T * sa + m * G0) / m
    A[iV, it] = -G0
    B[iV, ns] = qS * ca_ / m
    # alphadot = (-T sin a - L + m g cos(theta - a) + m V q) / (m V)
    A[ia, iV] = (-2 * T / V * sa - 2 * L / V) / (m * V)
    A[ia, ia] = (-T * ca_ - qS * CLa) / (m * V)
    A[ia, iq] = (-qS * CLq * c / (2 * V) + m * V) / (m * V)
    A[ia, ie:ie + n] = -qS * CLe / (m * V)
    A[ia, ied:ied + n] = -qS * CLed / V / (m * V)
    B[ia, :ns] = -qS * CLd / (m * V)
    B[ia, ns] = -qS * sa / (m * V)
    # thetadot = q
    A[it, iq] = 1.0
    # qdot = qbar S c Cm / Iyy   (Cm = 0 at trim: no speed term)
    A[iq, ia] = qSc * Cma / Iyy
    A[iq, iq] = qSc * Cmq * c / (2 * V) / Iyy
    A[iq, ie:ie + n] = qSc * Cme / Iyy
    A[iq, ied:ied + n] = qSc * Cmed / V / Iyy
    B[iq, :ns] = qSc * Cmd / Iyy
    # modes: etaddot_i = -2 zeta w etadot - w^2 eta + qbar S c CQ_i / M   (CQ_i = 0 at trim)
    for i in range(n):
        A[ie + i, ied + i] = 1.0
        r = ied + i
        A[r, ia] = qSc * CQa[i] / Mg
        A[r, iq] = qSc * CQq[i] / V / Mg
        A[r, ie:ie + n] = qSc * CQe[i] / Mg
        A[r, ied:ied + n] = qSc * CQed[i] / V / Mg
        A[r, ie + i] -= w[i] ** 2
        A[r, ied + i] -= 2 * z[i] * w[i]
        B[r, :ns] = qSc * CQd[i] / Mg
    # outputs
    rows_C, rows_D = [], []

    def unit(k):
        e = np.zeros(nx)
        e[k] = 1.0
        return e

    # az = (-L cos a - D sin a) / m   (thrust along body x)
    az = np.zeros(nx)
    az[iV] = (-2 * L / V * ca_ - 2 * D / V * sa) / m
    az[ia] = (-qS * CLa * ca_ + L * sa - D * ca_) / m
    az[iq] = -qS * CLq * c / (2 * V) * ca_ / m
    az[ie:ie + n] = -qS * CLe * ca_ / m
    az[ied:ied + n] = -qS * CLed / V * ca_ / m
    az_d = np.concatenate([-qS * CLd * ca_ / m, [0.0]])
    ap, ap_d = V * (A[ia] - unit(iq)), V * B[ia]
    for C_row, D_row in (
            (unit(iV), 0), (unit(ia), 0), (unit(it), 0), (unit(iq), 0), (az, az_d), (-az / G0, -az_d / G0),
            (unit(it) + np.concatenate([[0] * 4, slope, [0] * n]), 0),
            (unit(iq) + np.concatenate([[0] * 4, [0] * n, slope]), 0),
            (ap, ap_d), (ap + defl_cg @ A[ied:], ap_d + defl_cg @ B[ied:])):
        rows_C.append(C_row)
        rows_D.append(np.zeros(ns + 1) + D_row)
    for s in STATIONS:
        rows_C.append(az + x_aft[s] * A[iq] + defl[s] @ A[ied:])
        rows_D.append(az_d + x_aft[s] * B[iq] + defl[s] @ B[ied:])
    return A, B, np.array(rows_C), np.array(rows_D), {"alpha": a0, "delta_mid": d0, "CT": CT, "V": V}


def _close(ours, hand, what):
    """Entry-wise |ours - hand| <= 1e-9 * max(1, |hand|): 1e-9 absolute on the O(1) entries,
    relative on the large stiffness terms (omega^2 up to 4.2e4 1/s^2)."""
    ours, hand = np.asarray(ours, float), np.asarray(hand, float)
    assert ours.shape == hand.shape, (what, ours.shape, hand.shape)
    err = np.abs(ours - hand) / np.maximum(1.0, np.abs(hand))
    k = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= 1e-9, f"{what}{list(k)}: ours {ours[k]!r} hand {hand[k]!r}"


@needs_data
def test_geri_toml_is_the_scripts_output():
    """The committed problems/geri.toml is what scripts/make_geri_vehicle.py writes from the facts."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "make_geri_vehicle.py"), "--check",
                        "--facts", str(FACTS), "--record", str(RAW)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


@needs_data
def test_linearize_geri_matches_the_hand_derivation(capsys):
    """Acceptance (issue 13): linearize --vehicle geri at 23 m/s, 1000 ft = the hand assembly to 1e-9."""
    A, B, C, D, trim = _hand_model()
    code, out, err = run(capsys, "linearize", "--vehicle", "geri", "--altitude-ft", "1000",
                         "--airspeed-fps", repr(trim["V"]), "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["states"] == ["u", "alpha", "theta", "q"] + [f"eta{i}" for i in range(1, 7)] + \
        [f"etadot{i}" for i in range(1, 7)]
    assert d["inputs"] == ["delta_mid", "delta_ob", "thrust_coef"]
    assert d["outputs"][-6:] == [f"accel_{s}" for s in STATIONS]
    # trim: alpha_trim_rad, the mid pair at the record's mean command, eta = 0 (jig shape)
    t = d["trim"]
    assert math.radians(t["alpha_deg"]) == pytest.approx(trim["alpha"], abs=1e-10)
    assert math.radians(t["controls_deg"]["delta_mid"]) == pytest.approx(trim["delta_mid"], abs=1e-10)
    assert t["controls_deg"]["delta_ob"] == 0.0
    assert t["thrust_coef"] == pytest.approx(trim["CT"], abs=1e-12)
    assert max(abs(e) for e in t["eta"]) < 1e-12
    _close(d["A"], A, "A")
    _close(d["B"], B, "B")
    _close(d["C"], C, "C")
    _close(d["D"], D, "D")


@needs_data
def test_geri_modes_and_flutter(capsys):
    """Geri's modes at 23 m/s (stable: short period and mode 1 damped) and its body-freedom flutter
    branch labelled by genesis among six modes (the start coefficients put it near 65 KTAS at
    1000 ft; numbers in docs/geri.md, checked to 0.5 kt / 0.5 rad/s as a regression)."""
    code, out, err = run(capsys, "linearize", "--vehicle", "geri", "--altitude-ft", "1000",
                         "--airspeed-fps", "75.45931758530183", "--json")
    assert code == 0, err
    modes = [m for m in json.loads(out)["modes"] if m["oscillatory"] and m["frequency_radps"] > 5]
    assert all(m["damping"] > 0 for m in modes)
    assert len(modes) == 7      # short period + six elastic modes
    code, out, err = run(capsys, "flutter-boundary", "--vehicle", "geri", "--altitudes-ft", "1000",
                         "--speed-range-kt", "20:150", "--json")
    assert code == 0, err
    pts = json.loads(out)["points"]
    assert [p["genesis_mode"] for p in pts] == ["eta1"]
    p = pts[0]
    assert p["branch"] == "FEM mode 7"
    assert p["genesis_frequency_radps"] == pytest.approx(49.06110893138589)
    assert abs(p["speed_ktas"] - 65.37) < 0.5 and abs(p["frequency_radps"] - 35.29) < 0.5


@needs_data
@pytest.mark.parametrize("argv", [
    ("trim", "--altitude-ft", "1000", "--airspeed-fps", "75.46", "--json"),
    ("simulate", "--altitude-ft", "1000", "--airspeed-fps", "75.46", "--maneuver", "doublet",
     "--surface", "delta_ob", "--amplitude-deg", "1", "--duration-s", "2", "--rate-hz", "100",
     "--structural-sensors"),
])
def test_geri_commands_run(capsys, tmp_path, argv):
    """trim and simulate take --vehicle geri; the log carries its surfaces and six accelerometers."""
    extra = ("--out", str(tmp_path / "geri.csv")) if argv[0] == "simulate" else ()
    code, out, err = run(capsys, argv[0], "--vehicle", "geri", *argv[1:], *extra)
    assert code == 0, err
    if argv[0] == "trim":
        d = json.loads(out)
        assert list(d["controls_deg"]) == ["delta_mid", "delta_ob"] and len(d["eta"]) == 6
    else:
        from ffad_opt.flightlog import read_log

        log = read_log(tmp_path / "geri.csv")
        assert list(log.channels)[:3] == ["delta_mid", "delta_ob", "thrust"]
        assert [c for c in log.channels if c.startswith("accel_")] == [f"accel_{s}" for s in STATIONS]
        # the outboard doublet (1 deg from 1 s, 0.2 s pulses) reaches the log in rad
        assert np.max(np.abs(log.channels["delta_ob"])) == pytest.approx(math.radians(1.0), rel=1e-9)


# ---------------------------------------------------------------- bad input on the new paths
def _vehicle(tmp_path, head: str, params: str = "") -> Path:
    p = tmp_path / "v.toml"
    p.write_text(f'[vehicle]\nextends = "{ROOT / "problems" / "ffad.toml"}"\nname = "bad"\n{head}\n'
                 f"[parameters]\n{params}")
    return p


@pytest.mark.parametrize("head, params, message", [
    ("modes = 0", "", "vehicle.modes must be an integer >= 1"),
    ("modes = 4", "", "missing parameter(s) omega4"),
    ('stations = ["cb_fwd", "tail"]', "", "missing parameter(s) accel_tail_x_aft_ft"),
    ('surfaces = ["delta1", "delta2", "delta3", "flap5"]', "", "missing parameter(s) CL_flap5"),
    ('surfaces = ["delta1", "delta1"]', "", "vehicle.surfaces lists delta1 more than once"),
    ('elevator = "delta9"', "", "vehicle.elevator must be one of delta1, delta2, delta3, delta4"),
    ("", 'accel_cb_fwd_deflection4 = { value = 0.1, source = "x" }', "accel_cb_fwd_deflection4: unknown parameter name"),
])
def test_bad_layout_one_line_exit_2(capsys, tmp_path, head, params, message):
    """A vehicle with 0 modes, mode data missing for a mode or a sensor, an unknown surface name:
    one line on stderr naming it, exit 2."""
    path = _vehicle(tmp_path, head, params)
    code, out, err = run(capsys, "trim", "--vehicle", str(path), "--altitude-ft", "3000", "--airspeed-fps", "60")
    assert code == 2
    assert message in err and err.count("\n") == 1, err


@needs_data
def test_geri_missing_sensor_mode_data_exit_2(capsys, tmp_path):
    """Geri with one accelerometer's mode-4 deflection removed: the missing name in one line, exit 2."""
    text = (ROOT / "problems" / "geri.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("accel_lwing_aft_deflection4 ")]
    p = tmp_path / "geri.toml"
    p.write_text("\n".join(lines) + "\n")
    code, out, err = run(capsys, "linearize", "--vehicle", str(p), "--altitude-ft", "1000", "--airspeed-fps", "75")
    assert code == 2 and "missing parameter(s) accel_lwing_aft_deflection4" in err and err.count("\n") == 1, err


@needs_data
@pytest.mark.parametrize("argv, message", [
    (("trim", "--control", "delta3"), "trim control 'delta3' is not a surface; choose one of delta_mid, delta_ob"),
    (("trim", "--fix", "delta3=1"), "unknown surface 'delta3'; surfaces are delta_mid, delta_ob"),
    (("linearize", "--truncate", "7"), "unknown mode 7 (modes are 1, 2, 3, 4, 5, 6)"),
    (("linearize", "--tf", "theta/delta3"), "unknown input 'delta3'"),
])
def test_geri_unknown_names_exit_2(capsys, argv, message):
    code, out, err = run(capsys, argv[0], "--vehicle", "geri", "--altitude-ft", "1000", "--airspeed-fps", "75",
                         *argv[1:])
    assert code == 2 and message in err and err.count("\n") == 1, err
