"""Write problems/geri.toml (the UMN mAEWing1 "Geri" vehicle file) from ../shared/data/geri/facts.json.

    python scripts/make_geri_vehicle.py [--facts PATH] [--record PATH] [--out problems/geri.toml] [--check]

Every entry names where it comes from: the facts.json key (and the conversion to the tool's
units, docs/conventions.md), or "assumed" and why.  Built from the facts only (the README of
../shared/data/geri: no code of the source).  ``--check`` compares with the committed file and
exits 1 when it differs (nothing is written).

Mapping (README "Vehicle facts" to ffad_opt.eom):
* body-axis Z force coefficients -> lift: CL_x = -CZ_x (small-angle identification at the
  2 deg trim; the model's lift is in wind axes), moment coefficients as they are;
* the mode-i generalized force qS cbar (CQ_...) / M_gen is the model's k_Q qbar S c C_Qi / M_i
  with k_Q = modal_force_scale = 1 and M_i the generalized mass; its q term is per q/V (the
  model's C_Qi_qV), the etadot terms per etadot/V (C_Qi_etadotV<j>);
* CZ_q, Cm_q per q cbar/2V as in the model; CZ_etadt_i, Cm_etadt_i per etadot/V (CL_etadotV<i>);
* the six FEM modes are modes 1-6; the start coefficient set covers modes 1-3 and the mid and
  outboard flap pairs only, so modes 4-6 carry structure (frequency, damping, generalized mass,
  deflections) and zero aerodynamic coupling (assumed).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FACTS = ROOT.parent / "shared" / "data" / "geri" / "facts.json"
DEFAULT_RECORD = ROOT.parent / "shared" / "data" / "geri" / "flight_segment_raw.csv"
DEFAULT_OUT = ROOT / "problems" / "geri.toml"

SURFACES = ("delta_mid", "delta_ob")        # IputIx = [3, 4]: mid and outboard symmetric flap pairs
STATIONS = ("cb_fwd", "cb_aft", "lwing_fwd", "lwing_aft", "rwing_fwd", "rwing_aft")
TRIM_ALTITUDE_FT = 1000.0                   # flight_condition.altitude_ft_assumed_by_source
CD0 = 0.025
ALPHA_MAX_DEG = 12.0
DELTA_MAX_DEG = 25.0
CT_MAX = 0.5


def _mean_mid_command(record: Path) -> float:
    """Mean of cmd_mid_rad over the raw record (the mid pair carries its trim)."""
    with open(record) as fh:
        head = fh.readline().strip().split(",")
        k = head.index("cmd_mid_rad")
        vals = [float(line.split(",")[k]) for line in fh if line.strip()]
    return sum(vals) / len(vals)


def build(facts: dict, delta_mid0: float) -> tuple[dict, list]:
    """(vehicle table, [(name, value, unit, source)]) of the Geri vehicle file."""
    from ffad_opt import atmosphere
    from ffad_opt.units import G0_FPS2, LB_IN2_TO_SLUG_FT2

    sc = facts["start_coefficients_3_modes"]
    modes = facts["modes"]
    n = len(modes)
    na = len(sc["CZ_eta_i"])                  # modes with aerodynamic coefficients (3)
    fc = facts["flight_condition"]
    V, a0 = fc["airspeed_fps"], fc["alpha_trim_rad"]
    rho = float(atmosphere.density_slugft3(TRIM_ALTITUDE_FT))
    qbar = 0.5 * rho * V**2
    S, c = facts["S_ft2"], facts["cbar_ft"]
    m = facts["mass_slug"]
    x_cg, x_ref = facts["cg_from_nose_in"], facts["centre_line_reference_node_from_nose_in"]
    rows: list = []

    def add(name, value, unit, source):
        rows.append((name, float(value), unit, source))

    SC = "facts.json start_coefficients_3_modes"
    add("weight_lbf", m * G0_FPS2, "lbf", f"facts.json mass_slug {m:.6g} x g0 {G0_FPS2} ft/s^2")
    add("Iyy_lbin2", facts["Iyy_slugft2"] / LB_IN2_TO_SLUG_FT2, "lb*in^2",
        f"facts.json Iyy_slugft2 {facts['Iyy_slugft2']:.6g} x g0 x 144")
    add("xcg_in", x_cg, "in", "facts.json cg_from_nose_in (informational)")
    add("S_ft2", S, "ft^2", "facts.json S_ft2")
    add("b_ft", facts["b_ft"], "ft", "facts.json b_ft")
    add("cbar_ft", c, "ft", "facts.json cbar_ft")
    add("AR", facts["b_ft"] ** 2 / S, "-", "b_ft^2 / S_ft2 from facts.json (informational)")
    cl = {"alpha": -sc["CZ_alpha"], "q": -sc["CZ_q"]}
    cls = [-v for v in sc["CZ_Li"]]
    cms = list(sc["Cm_Li"])
    # trim at the record's condition: level flight, alpha = alpha_trim, mid pair at its mean
    # command, outboard 0, eta = 0, thrust = drag (T cos a = D, L = W - T sin a)
    cl_trim = m * G0_FPS2 / (qbar * S) - CD0 * math.tan(a0)
    cl0 = cl_trim - cl["alpha"] * a0 - cls[0] * delta_mid0
    cm0 = -(sc["Cm_alpha"] * a0 + cms[0] * delta_mid0)
    trim_note = (f"level trim at {V:.4f} ft/s (facts.json flight_condition.airspeed_fps), {TRIM_ALTITUDE_FT:g} ft "
                 f"(altitude_ft_assumed_by_source; US 1976 density {rho:.7f} slug/ft^3, facts rho_slugft3 "
                 f"{fc['rho_slugft3']}) at alpha_trim_rad {a0:.6f} with delta_mid at the record's mean command "
                 f"{delta_mid0:.6f} rad (flight_segment_raw.csv), delta_ob 0, eta 0")
    add("CL0", cl0, "-", f"assumed (the record gives no trim lift coefficient): set so that the {trim_note}; "
        f"CL_trim = W/(qbar S) - CD0 tan(alpha) = {cl_trim:.6f}")
    add("CL_alpha", cl["alpha"], "1/rad", f"-CZ_alpha of {SC} (body Z force as lift, small angle)")
    add("Cm_alpha", sc["Cm_alpha"], "1/rad", f"Cm_alpha of {SC}")
    add("CL_q", cl["q"], "1/rad (per q*cbar/2V)", f"-CZ_q of {SC} (per q cbar/2V)")
    add("Cm_q", sc["Cm_q"], "1/rad (per q*cbar/2V)", f"Cm_q of {SC} (per q cbar/2V)")
    add("CL_alphadot", 0.0, "1/rad (per alphadot*cbar/2V)", "assumed 0: the source's model has no alpha-dot terms (README)")
    add("Cm_alphadot", 0.0, "1/rad (per alphadot*cbar/2V)", "assumed 0: the source's model has no alpha-dot terms (README)")
    add("Cm0", cm0, "-", f"assumed (not given): set so that Cm = 0 at the {trim_note}")
    for k, s in enumerate(SURFACES):
        add(f"CL_{s}", cls[k], "1/rad", f"-CZ_Li[{k}] of {SC} (IputIx {sc['IputIx'][k]:g})")
        add(f"Cm_{s}", cms[k], "1/rad", f"Cm_Li[{k}] of {SC} (IputIx {sc['IputIx'][k]:g})")
    add("CD0", CD0, "-", "assumed: no drag data (README); a typical parasite drag of a small flying wing; "
        "enters the trim thrust only (with constant C_T the thrust and drag speed effects cancel, X_u = 0 as in the source)")
    add("CD_alpha", 0.0, "1/rad", "assumed 0: no drag data (README)")
    for k, s in enumerate(SURFACES):
        add(f"CD_{s}", 0.0, "1/rad", "assumed 0: no drag data (README)")
    for k, s in enumerate(SURFACES, 1):
        add(f"CD_deltasq{k}", 0.0, "1/rad^2", f"assumed 0: no drag data (README); {s}")
    add("thrust_incidence_deg", 0.0, "deg", "assumed: thrust along body x (not given)")
    add("thrust_offset_z_ft", 0.0, "ft", "assumed: thrust line through the cg (not given)")
    for i, md in enumerate(modes, 1):
        add(f"omega{i}", facts["modal_frequency_radps"][i - 1], "rad/s",
            f"facts.json modal_frequency_radps[{i - 1}] (FEM mode {md['fem_mode']})")
        add(f"zeta{i}", facts["modal_damping_ratio"][i - 1], "-", f"facts.json modal_damping_ratio[{i - 1}]")
        add(f"M{i}", facts["generalized_mass_slugft2"], "slug*ft^2", "facts.json generalized_mass_slugft2")
    no_aero = "assumed 0: the start coefficient set covers modes 1-3 only (flexI)"
    for i in range(1, n + 1):
        r = i - 1
        aero = i <= na
        add(f"CL_eta{i}", -sc["CZ_eta_i"][r] if aero else 0.0, "-",
            f"-CZ_eta_i[{r}] of {SC}" if aero else no_aero)
        add(f"CL_etadotV{i}", -sc["CZ_etadt_i"][r] if aero else 0.0, "ft (per etadot/V)",
            f"-CZ_etadt_i[{r}] of {SC} (per etadot/V)" if aero else no_aero)
        add(f"Cm_eta{i}", sc["Cm_eta_i"][r] if aero else 0.0, "-", f"Cm_eta_i[{r}] of {SC}" if aero else no_aero)
        add(f"Cm_etadotV{i}", sc["Cm_etadt_i"][r] if aero else 0.0, "ft (per etadot/V)",
            f"Cm_etadt_i[{r}] of {SC} (per etadot/V)" if aero else no_aero)
        cqa = sc["CQ_alpha"][r] if aero else 0.0
        cqs = [sc["CQ_Li_long"][r][k] if aero else 0.0 for k in range(len(SURFACES))]
        c_q0 = -(cqa * a0 + cqs[0] * delta_mid0)
        add(f"C_Q{i}_0", c_q0, "-", f"assumed jig shape: eta = 0 in the {trim_note} (the source's linear model "
            "has no generalized-force speed derivative); -(C_Q_alpha alpha + C_Q_delta_mid delta_mid)"
            if aero else f"{no_aero}; jig shape 0")
        add(f"C_Q{i}_alpha", cqa, "1/rad", f"CQ_alpha[{r}] of {SC}" if aero else no_aero)
        add(f"C_Q{i}_qV", sc["CQ_q"][r] if aero else 0.0, "ft (per q/V)",
            f"CQ_q[{r}] of {SC} (per q/V, README)" if aero else no_aero)
        for k, s in enumerate(SURFACES):
            add(f"C_Q{i}_{s}", cqs[k], "1/rad", f"CQ_Li_long[{r}][{k}] of {SC}" if aero else no_aero)
        for j in range(1, n + 1):
            both = aero and j <= na
            add(f"C_Q{i}_eta{j}", sc["CQ_eta_i"][r][j - 1] if both else 0.0, "-",
                f"CQ_eta_i[{r}][{j - 1}] of {SC}" if both else no_aero)
        for j in range(1, n + 1):
            both = aero and j <= na
            add(f"C_Q{i}_etadotV{j}", sc["CQ_etadot_i"][r][j - 1] if both else 0.0, "ft (per etadot/V)",
                f"CQ_etadot_i[{r}][{j - 1}] of {SC} (per etadot/V)" if both else no_aero)
    for i, md in enumerate(modes, 1):
        add(f"slope_cg{i}", md["pitch_slope_at_centre_line_rad"], "rad",
            f"facts.json modes[{i - 1}].pitch_slope_at_centre_line_rad (rigid centre body: the pitch-rate gyro's slope)")
    for i, md in enumerate(modes, 1):
        d = md["plunge_at_centre_line_ft"] + (x_cg - x_ref) / 12.0 * md["pitch_slope_at_centre_line_rad"]
        add(f"deflection_cg{i}", d, "ft", f"facts.json modes[{i - 1}]: plunge_at_centre_line_ft + (cg_from_nose_in - "
            "centre_line_reference_node_from_nose_in)/12 x pitch_slope_at_centre_line_rad (README's centre-body rule)")
    add("alpha_max_deg", ALPHA_MAX_DEG, "deg", "assumed: linear-range alpha limit for trim (not given)")
    add("delta_max_deg", DELTA_MAX_DEG, "deg", "assumed: surface limit for trim/simulation (not given; the record's "
        "mid command reaches about -12 deg: trim -6.2 deg plus the 0.1 rad multisine)")
    add("CT_max", CT_MAX, "-", "assumed: thrust-coefficient limit for trim (propulsion not given)")
    add("mass_scale", 1.0, "-", "no calibration (facts.json mass used as given)")
    add("inertia_scale", 1.0, "-", "no calibration (facts.json Iyy used as given)")
    add("modal_force_scale", 1.0, "-", "README: generalized force = qS cbar (CQ ...) / generalized mass, i.e. k_Q = 1")
    for s in STATIONS:
        sen = facts["sensors"][s]
        add(f"accel_{s}_x_aft_ft", (sen["x_from_nose_in"] - x_cg) / 12.0, "ft",
            f"facts.json sensors.{s}.x_from_nose_in {sen['x_from_nose_in']} - cg_from_nose_in {x_cg}, /12")
        add(f"accel_{s}_y_ft", sen["y_in"] / 12.0, "ft", f"facts.json sensors.{s}.y_in / 12 (informational: the model is symmetric)")
        for i, md in enumerate(modes, 1):
            add(f"accel_{s}_deflection{i}", md["deflection_at_accelerometer_ft"][s], "ft",
                f"facts.json modes[{i - 1}].deflection_at_accelerometer_ft.{s}")
    head = {
        "name": "geri",
        "description": "UMN mAEWing1 'Geri' flexible flying wing: rigid longitudinal body + 6 FEM modes (7-12), "
                       "start coefficients of the source's identification (modes 1-3, mid and outboard flaps)",
        "reference": facts["source"],
        "elevator": "delta_mid",
        "thrust_model": "constant-thrust-coefficient",
        "modes": n,
        "surfaces": list(SURFACES),
        "stations": list(STATIONS),
        "mode_names": [f"FEM mode {md['fem_mode']}" + (" (mostly antisymmetric)" if i == 2 else "")
                       for i, md in enumerate(modes, 1)],
        # README "Outputs": the pitch-rate gyro measures q + sum slope_i etadot_i (the IMU on the centre body)
        "imu": "centre-body",
    }
    return head, rows


def _tf_coeffs(text: str, order: int) -> list[float]:
    """Coefficients of a transfer function stated as ``K / (s^2 + a s + b)`` or ``K / (s + a)``."""
    import re

    nums = [float(x) for x in re.findall(r"[0-9]+(?:\.[0-9]+)?", text.replace("s^2", "s"))]
    if order == 2 and len(nums) == 3:      # K, a, b
        return nums
    if order == 1 and len(nums) == 2:      # K, a
        return nums
    raise SystemExit(f"make_geri_vehicle: cannot read the transfer function {text!r}")


def timing_rows(facts: dict) -> list:
    """The [timing] entries (name, value, unit, source) from facts.json actuator / sensor_dynamics:
    a second-order servo and a pure delay per flap pair (the same facts for both pairs), first-order
    sensor filters for the pitch-rate gyro (sensor group body) and the accelerometers (structural)."""
    act, sen = facts["actuator"], facts["sensor_dynamics"]
    k, a, b = _tf_coeffs(act["surface_servo_tf"], 2)
    if abs(k - b) > 1e-9 * b:
        raise SystemExit("make_geri_vehicle: the servo has a static gain other than 1; the timing servo has unit gain")
    omega = math.sqrt(b)
    zeta = a / (2.0 * omega)
    rows = []
    for surf in ("delta_mid", "delta_ob"):
        rows += [
            (f"servo_omega_{surf}_radps", omega, "rad/s",
             f"facts.json actuator.surface_servo_tf {act['surface_servo_tf']}: omega = sqrt({b:g})"),
            (f"servo_zeta_{surf}", zeta, "-",
             f"facts.json actuator.surface_servo_tf {act['surface_servo_tf']}: zeta = {a:g} / (2 omega)"),
            (f"input_delay_{surf}_s", float(act["command_to_deflection_delay_s"]), "s",
             "facts.json actuator.command_to_deflection_delay_s (command to deflection)"),
        ]
    kq, aq = _tf_coeffs(sen["imu_rate_tf"], 1)
    ka, aa = _tf_coeffs(sen["accelerometer_tf"], 1)
    rows += [
        ("sensor_filter_body_hz", aq / (2.0 * math.pi), "Hz",
         f"facts.json sensor_dynamics.imu_rate_tf {sen['imu_rate_tf']}: f_c = {aq:g} / (2 pi); group body = q "
         "and theta (assumed: the facts give no attitude filter; theta is filtered like q)"),
        ("sensor_filter_structural_hz", aa / (2.0 * math.pi), "Hz",
         f"facts.json sensor_dynamics.accelerometer_tf {sen['accelerometer_tf']}: f_c = {aa:g} / (2 pi); "
         "group structural = the six accelerometers"),
    ]
    return rows


def _q(text: str) -> str:
    return json.dumps(text)


def render(head: dict, rows: list, facts: dict) -> str:
    out = ["# Geri (UMN mAEWing1) vehicle file, WRITTEN by scripts/make_geri_vehicle.py from",
           "# ../shared/data/geri/facts.json (do not edit by hand: rerun the script).  Every entry cites its",
           "# facts.json key and the conversion, or says \"assumed\" and why (docs/geri.md).",
           "# Units: US customary (ft, slug, lbf, s, rad) unless the key says otherwise.", "",
           "[vehicle]"]
    for k, v in head.items():
        if k == "imu":
            out.append("# imu: README 'Outputs': pitch-rate gyro q + sum slope_i etadot_i, the IMU on the centre body")
        out.append(f"{k} = {json.dumps(v)}" if not isinstance(v, str) else f"{k} = {_q(v)}")
    out += ["", "[parameters]"]
    for name, value, unit, source in rows:
        out.append(f"{name} = {{ value = {value!r}, unit = {_q(unit)}, source = {_q(source)} }}")
    out += ["", "# Timing elements (ffad_opt.timing; docs/geri.md \"Timing\"): the record's surface columns are",
            "# COMMANDS; between command and deflection the servo and the delay, between the sensed signal",
            "# and the record the sensor filters.", "[timing]"]
    for name, value, unit, source in timing_rows(facts):
        out.append(f"{name} = {{ value = {value!r}, unit = {_q(unit)}, source = {_q(source)} }}")
    out.append("")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--facts", default=str(DEFAULT_FACTS))
    ap.add_argument("--record", default=str(DEFAULT_RECORD), help="raw record (its mean mid command is the trim)")
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--check", action="store_true", help="compare with --out; exit 1 if it differs")
    a = ap.parse_args(argv)
    for p in (a.facts, a.record):
        if not Path(p).is_file():
            print(f"make_geri_vehicle: {p} not found (the Geri data are read from ../shared/data/geri)", file=sys.stderr)
            return 2
    facts = json.loads(Path(a.facts).read_text())
    head, rows = build(facts, _mean_mid_command(Path(a.record)))
    text = render(head, rows, facts)
    if a.check:
        same = Path(a.out).is_file() and Path(a.out).read_text() == text
        print(f"{a.out}: {'up to date' if same else 'differs from the facts'}")
        return 0 if same else 1
    Path(a.out).write_text(text)
    print(f"wrote {a.out} ({len(rows)} parameters)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
