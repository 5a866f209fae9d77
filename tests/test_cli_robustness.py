"""Issue 10: no file lost, no traceback, consistent CLI.

File-safety matrix: every command that writes a file x {output = an input (same path, symlink,
hard link), existing without --force, an unwritable place, SIGINT during the write}.  The
SIGINT cases run the CLI in a subprocess that holds just before committing its files
(FFAD_OPT_TEST_HOLD_BEFORE_COMMIT, ffad_opt.output_files): the test waits for the marker, checks
that the temporary files exist, sends SIGINT, and then checks exit status 130, the target
unchanged and nothing left behind.  No sleeps, no timing races.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ffad_opt.cli import main

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
LOG = ROOT / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv"
COND = ["--altitude-ft", "3000", "--airspeed-fps", "60"]
SIM = COND + ["--maneuver", "doublet", "--amplitude-deg", "1", "--duration-s", "2"]


def make_vehicle(path: Path) -> Path:
    """The ffad vehicle as a local file (whatever its name), with the file it extends next to it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    base = path.parent / "ffad-as-printed.toml"
    if not base.exists():
        shutil.copyfile(PROBLEMS / "ffad-as-printed.toml", base)
    shutil.copyfile(PROBLEMS / "ffad.toml", path)
    return path


def make_log(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(LOG, path)
    return path


# writer name -> (target path relative to tmp, kind of input file, argv(tmp, input, target))
WRITERS = {
    "simulate --out": ("out.csv", make_vehicle,
                       lambda t, i, o: ["simulate", "--vehicle", str(i), *SIM, "--out", str(o)]),
    "simulate --sidecar": ("out.json", make_vehicle,
                           lambda t, i, o: ["simulate", "--vehicle", str(i), *SIM, "--out", str(t / "log.csv"),
                                            "--sidecar", str(o)]),
    "convert --out": ("out.csv", make_log, lambda t, i, o: ["convert", str(i), "--out", str(o)]),
    "linearize --out": ("out.json", make_vehicle,
                        lambda t, i, o: ["linearize", "--vehicle", str(i), *COND, "--out", str(o)]),
    "linearize --plot": ("plots/bode_theta_delta3.png", make_vehicle,
                         lambda t, i, o: ["linearize", "--vehicle", str(i), *COND, "--tf", "theta/delta3",
                                          "--plot", str(o.parent)]),
    "identify --plot": ("iplots/identify_fit.png", make_log,
                        lambda t, i, o: ["identify", str(i), "--plot", str(o.parent)]),
    "identify --residuals-out": ("res.csv", make_log, lambda t, i, o: ["identify", str(i), "--residuals-out", str(o)]),
    "frf --plot-dir": ("frplots/frf_q_delta3.png", make_log,
                       lambda t, i, o: ["frf", str(i), "--outputs", "q", "--plot-dir", str(o.parent)]),
    "flutter-boundary --csv": ("out.csv", make_vehicle,
                               lambda t, i, o: ["flutter-boundary", "--vehicle", str(i), "--altitudes-ft", "3000",
                                                "--speed-range-kt", "40:60", "--csv", str(o)]),
    "flutter-boundary --plot": ("fplots/flutter-vgf.png", make_vehicle,
                                lambda t, i, o: ["flutter-boundary", "--vehicle", str(i), "--altitudes-ft", "3000",
                                                 "--speed-range-kt", "40:60", "--plot", str(o.parent)]),
}


def run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("ffad-opt ") and "Traceback" not in err
    return lines[0]


def default_input(tmp_path, make):
    return make(tmp_path / "in" / ("v.toml" if make is make_vehicle else "in.csv"))


@pytest.mark.parametrize("alias", ["same", "symlink", "hardlink"])
@pytest.mark.parametrize("writer", list(WRITERS))
def test_output_is_an_input_refused_even_with_force(tmp_path, capsys, writer, alias):
    name, make, argv = WRITERS[writer]
    target = tmp_path / name
    if alias == "same":
        inp = make(target)
    else:
        inp = make(tmp_path / "real" / target.name)
        target.parent.mkdir(parents=True, exist_ok=True)
        if alias == "symlink":
            target.symlink_to(inp)
        else:
            os.link(inp, target)
    before = inp.read_bytes()
    code, _, err = run(capsys, argv(tmp_path, inp, target) + ["--force"])
    assert code == 2
    assert "output is the input file" in one_line(err)
    assert inp.read_bytes() == before


def test_vehicle_base_file_is_an_input_too(tmp_path, capsys):
    """The file a vehicle `extends` is read as well: writing over it is refused."""
    v = make_vehicle(tmp_path / "v.toml")
    base = tmp_path / "ffad-as-printed.toml"
    before = base.read_bytes()
    code, _, err = run(capsys, ["simulate", "--vehicle", str(v), *SIM, "--out", str(base), "--force"])
    assert code == 2 and "output is the input file" in one_line(err)
    assert base.read_bytes() == before


@pytest.mark.parametrize("writer", list(WRITERS))
def test_existing_output_needs_force(tmp_path, capsys, writer):
    name, make, argv = WRITERS[writer]
    inp = default_input(tmp_path, make)
    target = tmp_path / name
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_bytes(b"keep me\n")
    code, _, err = run(capsys, argv(tmp_path, inp, target))
    assert code == 2 and "output exists; use --force" in one_line(err)
    assert target.read_bytes() == b"keep me\n"
    code, _, err = run(capsys, argv(tmp_path, inp, target) + ["--force"])
    assert code == 0, err
    assert target.read_bytes() != b"keep me\n" and target.stat().st_size > 100
    leftovers = [p.name for p in target.parent.iterdir() if ".partial" in p.name or ".tmp" in p.name]
    assert leftovers == []


def _unwritable_targets(tmp_path, name):
    afile = tmp_path / "afile"
    afile.write_text("x")
    out = [afile / name]
    if os.path.isdir("/proc/self"):      # Linux: /proc takes no new files, even for root
        out.append(Path("/proc") / "ffad-opt-test" / name)
    return out


@pytest.mark.parametrize("writer", list(WRITERS))
def test_unwritable_place_one_line(tmp_path, capsys, writer):
    name, make, argv = WRITERS[writer]
    inp = default_input(tmp_path, make)
    for target in _unwritable_targets(tmp_path, name):
        code, _, err = run(capsys, argv(tmp_path, inp, target))
        assert code == 2, err
        line = one_line(err)
        assert "cannot write" in line or "cannot create" in line, line


def test_read_only_directory_one_line(tmp_path, capsys):
    """chmod 555: only meaningful when not root (root writes anyway), so skipped as root."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as root: a mode-555 directory is writable")
        v = make_vehicle(tmp_path / "v.toml")
        code, _, err = run(capsys, ["simulate", "--vehicle", str(v), *SIM, "--out", str(ro / "x.csv")])
        assert code == 2 and "cannot write" in one_line(err)
        code, _, err = run(capsys, ["convert", str(make_log(tmp_path / "in.csv")), "--out", str(ro / "x.csv")])
        assert code == 2 and "cannot write" in one_line(err)
    finally:
        ro.chmod(0o755)


def _sigint_during_write(tmp_path, argv, target: Path):
    (tmp_path / "hook").mkdir(exist_ok=True)
    marker = tmp_path / "hook" / "staged.txt"
    env = dict(os.environ, FFAD_OPT_TEST_HOLD_BEFORE_COMMIT=str(marker))
    proc = subprocess.Popen([sys.executable, "-m", "ffad_opt.cli", *argv], env=env, cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, proc.communicate()
        while not marker.read_text().endswith("\n"):   # written in one call; wait for its end
            time.sleep(0.01)
        staged = [Path(p) for p in marker.read_text().split()]
        assert staged and all(p.exists() for p in staged)            # mid-write: temporaries exist
        assert any(p.parent == target.parent and p.name.startswith(f".{target.name}.") for p in staged)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err, staged


@pytest.mark.parametrize("writer", list(WRITERS))
def test_sigint_during_write_leaves_target_and_exits_130(tmp_path, writer):
    name, make, argv = WRITERS[writer]
    inp = default_input(tmp_path, make)
    target = tmp_path / name
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_bytes(b"keep me\n")
    (tmp_path / "hook").mkdir()
    before = sorted(p.name for p in target.parent.iterdir())
    code, err, staged = _sigint_during_write(tmp_path, argv(tmp_path, inp, target) + ["--force"], target)
    assert code == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert target.read_bytes() == b"keep me\n"
    assert not any(p.exists() for p in staged)
    assert sorted(p.name for p in target.parent.iterdir()) == before


def test_sigint_removes_a_plot_directory_it_created(tmp_path):
    v = make_vehicle(tmp_path / "v.toml")
    plots = tmp_path / "new" / "plots"
    code, err, staged = _sigint_during_write(
        tmp_path, ["linearize", "--vehicle", str(v), *COND, "--tf", "theta/delta3", "--plot", str(plots)],
        plots / "bode_theta_delta3.png")
    assert code == 130, err
    assert not (tmp_path / "new").exists()


# ------------------------------------------------------------------ tracebacks / stderr
def test_bare_command_prints_usage_on_stderr_exit_2():
    proc = subprocess.run([sys.executable, "-m", "ffad_opt.cli"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == "" and proc.stderr.startswith("usage: ffad-opt")


def test_no_warning_lines_before_the_one_line_error(capsys):
    """1e-300 ft/s: numpy's divide-by-zero RuntimeWarning and CasADi's 'NaN detected' WARNING
    used to precede the error; now the error is the only line."""
    code, out, err = run(capsys, ["trim", "--altitude-ft", "3000", "--airspeed-fps", "1e-300"])
    assert code == 2 and out == ""
    line = one_line(err)
    assert "RuntimeWarning" not in err and "CasADi" not in err and "1e-300" in line


def test_held_diagnostics_pass_other_stderr_text_through():
    """The stderr stand-in holds CasADi lines only; other text (progress) goes through at once;
    held lines are shown after a successful run."""
    import io

    from ffad_opt.cli import _HeldDiagnostics

    buf = io.StringIO()
    h = _HeldDiagnostics(buf)
    h.write("\r 10% done")
    assert buf.getvalue() == "\r 10% done"
    h.write("CasADi - 2026 WARN")
    h.write("ING(\"x\")\nnext line\n")
    assert buf.getvalue() == "\r 10% donenext line\n" and h.held == ['CasADi - 2026 WARNING("x")\n']
    h.finish(show=True)
    assert buf.getvalue().endswith('CasADi - 2026 WARNING("x")\n')


# ------------------------------------------------------------------ consistency
def test_bounds_deg_negative_without_equals(capsys):
    code, out, err = run(capsys, ["trim", *COND, "--optimal", "min-deflection", "--surfaces", "delta2,delta3",
                                  "--bounds-deg", "-5:5", "--json"])
    assert code == 0, err
    import json

    d = json.loads(out)
    assert d["bounds_deg"] == [-5.0, 5.0]
    assert all(-5 - 1e-9 <= d["controls_deg"][s] <= 5 + 1e-9 for s in ("delta2", "delta3"))


@pytest.mark.parametrize("flag", ["--out", "-o", "--output"])
def test_convert_out_and_aliases(tmp_path, capsys, flag):
    out = tmp_path / "c.csv"
    code, _, err = run(capsys, ["convert", str(make_log(tmp_path / "in.csv")), flag, str(out)])
    assert code == 0, err
    assert out.read_text().count("\n") > 1000


@pytest.mark.parametrize("extra, message", [
    (["--start", "nan"], "--start=nan must be a finite number"),
    (["--end", "inf"], "--end=inf must be a finite number"),
    (["--altitude-ft", "nan"], "--altitude-ft=nan must be a finite number"),
    (["--altitude-ft", "3000"], "--altitude-ft applies to HDF5 logs only"),
])
def test_convert_bad_numbers_and_hdf5_only_options(tmp_path, capsys, extra, message):
    """Review K: --altitude-ft nan on a CSV log was silently ignored (exit 0), --start nan said
    'keeps 0 samples'; now one line, exit 2, nothing written."""
    out = tmp_path / "c.csv"
    code, _, err = run(capsys, ["convert", str(make_log(tmp_path / "in.csv")), "--out", str(out), *extra])
    assert code == 2
    assert message in one_line(err)
    assert not out.exists()


def test_linearize_airspeed_kt_and_gamma(capsys):
    """--airspeed-kt 35.548 is --airspeed-fps 60 (1 kt = 1.68781 ft/s, to 1e-4 relative from the
    rounding of 35.548); --gamma-deg 2 trims with theta - alpha = 2 deg (to 1e-9 deg)."""
    import json

    from ffad_opt.units import KT_TO_FPS

    code, out, err = run(capsys, ["linearize", "--altitude-ft", "3000", "--airspeed-kt", "35.548",
                                  "--gamma-deg", "2", "--json"])
    assert code == 0, err
    d = json.loads(out)
    assert d["trim"]["airspeed_fps"] == pytest.approx(35.548 * KT_TO_FPS, rel=1e-12)
    assert d["trim"]["airspeed_fps"] == pytest.approx(60.0, rel=1e-4)
    assert d["trim"]["theta_deg"] - d["trim"]["alpha_deg"] == pytest.approx(2.0, abs=1e-9)
    assert d["condition"]["gamma_deg"] == pytest.approx(2.0) and "gamma 2 deg" in d["description"]


@pytest.mark.parametrize("extra,n_states", [(["--model", "rigid"], 4), (["--truncate", "2,3"], 6),
                                            (["--residualize", "1,2,3"], 4), ([], 10)])
def test_linearize_plot_uses_the_chosen_model_and_tf(tmp_path, capsys, monkeypatch, extra, n_states):
    """--plot draws the model selected by --model/--truncate/--residualize, for the --tf channel,
    per deg of input (scale pi/180 for ft/s^2 per rad), with the flight condition in the title."""
    import math

    from ffad_opt import plots

    calls = []
    monkeypatch.setattr(plots, "bode", lambda models, o, i, path, **kw: (calls.append(("bode", models, o, i, kw)),
                                                                          Path(path).write_bytes(b"png")))
    monkeypatch.setattr(plots, "step", lambda models, o, i, path, **kw: (calls.append(("step", models, o, i, kw)),
                                                                          Path(path).write_bytes(b"png")))
    code, out, err = run(capsys, ["linearize", *COND, *extra, "--tf", "a_plunge_cg/delta2", "--plot",
                                  str(tmp_path / "p")])
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["bode_a_plunge_cg_delta2.png",
                                                                  "step_a_plunge_cg_delta2.png"]
    assert [c[0] for c in calls] == ["bode", "step"]
    for _, models, o, i, kw in calls:
        (lm,) = models.values()
        assert len(lm.states) == n_states and (o, i) == ("a_plunge_cg", "delta2")
        assert kw["scale"] == pytest.approx(math.pi / 180) and "3000 ft, 60 ft/s" in kw["title"]
    assert calls[0][4]["units"] == "ft/s^2/deg"


def test_rigid_header_and_units_per_deg(capsys):
    """The rigid model is not called full-order; transfer-function gains are per deg of input,
    as in reproduce: theta/-delta3 of the rigid model at 1000 ft, 60 ft/s (Eqn 1) is the same
    number reproduce prints (deg/deg, ~105), and a_plunge per deg is pi/180 of the per-rad gain."""
    import json
    import math

    from ffad_opt import transfer
    from ffad_opt.linearize import Linearizer

    code, out, err = run(capsys, ["linearize", "--altitude-ft", "1000", "--airspeed-fps", "60", "--model", "rigid"])
    assert code == 0, err
    head = out.splitlines()[0]
    assert "full-order" not in head and "rigid" in head
    assert "(deg/deg)" in out and "(ft/s^2/deg)" in out and "per rad)" not in out
    code, out, err = run(capsys, ["linearize", "--altitude-ft", "1000", "--airspeed-fps", "60", "--model", "rigid",
                                  "--json"])
    d = json.loads(out)
    th, ap = d["transfer_functions"]
    assert th["unit"] == "deg/deg" and ap["unit"] == "ft/s^2/deg"
    assert th["gain"] == pytest.approx(105.0, rel=0.03)      # Eqn 1's 105 deg/deg, calibration band
    from ffad_opt import reduce
    from ffad_opt.eom import build_model
    from ffad_opt.vehicle import load_vehicle

    L = Linearizer(build_model(load_vehicle("ffad")))
    lm = reduce.rigid(L.linearize(L.trimmer.trim(1000.0, 60.0)))
    per_rad = transfer.siso(*lm.siso("a_plunge", "delta3", -1.0)).gain
    assert ap["gain"] == pytest.approx(per_rad * math.pi / 180, rel=1e-12)


def test_bode_phase_starts_within_180():
    """A response whose unwrapped phase starts at +390 deg is shown from +30 deg (same curve,
    shifted by one turn)."""
    import numpy as np

    from ffad_opt.plots import phase_deg

    w = np.logspace(-2, 2, 50)
    H = np.exp(1j * np.radians(370.0 - 10 * np.log10(w)))
    ph = phase_deg(H)
    assert -180 < ph[0] <= 180 and ph[0] == pytest.approx(390 - 360, abs=1e-9)


# ------------------------------------------------------------------ misleading / silently accepted
def test_problem_files_are_not_listed_as_vehicles(capsys):
    from ffad_opt.vehicle import available_vehicles

    names = available_vehicles()
    assert "ffad" in names and "ffad-as-printed" in names and "ffad-identify" not in names
    code, _, err = run(capsys, ["trim", "--vehicle", "nosuch", *COND])
    assert code == 2 and "ffad-identify" not in one_line(err)


def test_copied_vehicle_names_the_missing_extends(tmp_path, capsys):
    v = tmp_path / "mine.toml"
    shutil.copyfile(PROBLEMS / "ffad.toml", v)      # without the file it extends
    code, _, err = run(capsys, ["trim", "--vehicle", str(v), *COND])
    line = one_line(err)
    assert code == 2 and "vehicle.extends = 'ffad-as-printed.toml'" in line and str(v) in line


@pytest.mark.parametrize("extra,needle", [
    (["--surfaces", "delta2,delta3"], "--surfaces applies to an optimal trim only"),
    (["--bounds-deg", "-5:5"], "--bounds-deg applies to an optimal trim only"),
    (["--optimal", "min-drag", "--control", "delta2"], "--control applies to the elevator trim"),
])
def test_trim_options_that_need_another_option(capsys, extra, needle):
    code, _, err = run(capsys, ["trim", *COND, *extra])
    assert code == 2 and needle in one_line(err)


def test_raptrs_override_unit_and_negative_ias(tmp_path, capsys):
    """--dataset q=..._rad is refused (q is rad/s: _rads); a negative indicated airspeed is refused."""
    h5py = pytest.importorskip("h5py")
    from test_convert import make_h5

    h5 = make_h5(tmp_path / "a.h5")
    code, _, err = run(capsys, ["convert", str(h5), "--out", str(tmp_path / "b.csv"),
                                "--dataset", "q=/Sensor-Processing/alpha_rad"])
    assert code == 2 and "q needs a dataset in _rads" in one_line(err)
    code, _, err = run(capsys, ["convert", str(h5), "--out", str(tmp_path / "b.csv"),
                                "--dataset", "q=/Sensors/Fmu/Mpu9250/GyroY_rads"])
    assert code == 0, err
    with h5py.File(h5, "r+") as fh:
        d = fh["/Sensor-Processing/vIAS_ms"]
        v = d[...]
        v[3] = -5.0
        d[...] = v
    code, _, err = run(capsys, ["convert", str(h5), "--out", str(tmp_path / "c.csv")])
    assert code == 2 and "negative airspeed (-5.0 m/s) at sample 4" in one_line(err)


# ------------------------------------------------------------------ trim --optimal --fix
def test_optimal_trim_honours_fix(capsys):
    """--fix delta1=3 with --optimal holds delta1 at 3 deg (to 1e-9 deg) and optimises the other
    three; a constrained optimum cannot have less drag than the free one (1e-9 lbf slack), and
    fixing delta1 at 0 is the same problem as leaving it out of --surfaces (1e-6 lbf: IPOPT
    tolerance 1e-12 on the same NLP)."""
    import json

    def trim(*extra):
        code, out, err = run(capsys, ["trim", *COND, "--optimal", "min-drag", *extra, "--json"])
        assert code == 0, err
        return json.loads(out)

    fixed = trim("--fix", "delta1=3")
    assert fixed["controls_deg"]["delta1"] == pytest.approx(3.0, abs=1e-9)
    assert fixed["fixed_deg"] == {"delta1": 3.0} and fixed["residual_norm"] < 1e-9
    free = trim()
    assert fixed["drag_lbf"] >= free["drag_lbf"] - 1e-9
    assert free["controls_deg"]["delta1"] != pytest.approx(3.0, abs=1e-3)
    zero = trim("--fix", "delta1=0")
    left_out = trim("--surfaces", "delta2,delta3,delta4")
    assert zero["drag_lbf"] == pytest.approx(left_out["drag_lbf"], abs=1e-6)
    code, _, err = run(capsys, ["trim", *COND, "--optimal", "min-drag", "--fix", "delta1=3", "--surfaces",
                                "delta1,delta3"])
    assert code == 2 and "delta1 is free in the optimal trim and cannot also be fixed" in one_line(err)


# ------------------------------------------------------------------ 1e300 ft/s
@pytest.mark.parametrize("argv", [
    ["trim", "--altitude-ft", "3000", "--airspeed-fps", "1e300"],
    ["linearize", "--altitude-ft", "3000", "--airspeed-fps", "1e300"],
    ["simulate", "--altitude-ft", "3000", "--airspeed-fps", "1e300", "--maneuver", "doublet", "--amplitude-deg", "1",
     "--out", "{tmp}/x.csv"],
    ["identify", str(LOG), "--airspeed-fps", "1e300"],
    ["identify", "{tmp}/big.csv"],
])
def test_huge_airspeed_one_line(tmp_path, capsys, argv):
    """1e300 ft/s (given, or in every row of a log) is refused as at/above the speed of sound
    (the model is incompressible) -- it used to overflow V**2 with a traceback.  In a log the
    value is refused earlier, as outside the physical range of its channel (naming the column)."""
    lines = LOG.read_text().splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.startswith("time_s"))
    k = lines[head].split(",").index("airspeed_fps")
    rows = [ln.split(",") for ln in lines[head + 1:]]
    for r in rows:
        r[k] = "1e300"
    (tmp_path / "big.csv").write_text("\n".join(lines[:head + 1] + [",".join(r) for r in rows]) + "\n")
    code, out, err = run(capsys, [a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert code == 2
    line = one_line(err)
    if argv[1].endswith("big.csv"):
        assert "implausible value 1e+300 in airspeed_fps at sample 1" in line
    else:
        assert "speed of sound" in line
    assert not (tmp_path / "x.csv").exists()


# ------------------------------------------------------------------ identify exit status, singular M, units
def test_identify_not_converged_exit_3(capsys):
    """--max-iter 1 stops before convergence: the report is printed (JSON converged false), one
    stderr line says so, exit status 3 (README, docs/identification.md)."""
    import json

    code, out, err = run(capsys, ["identify", str(LOG), "--max-iter", "1", "--json"])
    assert code == 3
    d = json.loads(out)
    assert d["converged"] is False and d["iterations"] == 1
    assert "not converged" in one_line(err) and "exit status 3" in err
    code, out, err = run(capsys, ["identify", str(LOG), "--json"])
    assert code == 0 and json.loads(out)["converged"] is True and err == ""


def test_identify_singular_information_names_the_parameters(capsys):
    """weight_lbf and mass_scale enter the FFAD model only as their product (m g = W
    mass_scale): the information matrix is singular; one line names both, exit 2 -- it used
    to print 'converged' with infinite standard errors and exit 0."""
    code, out, err = run(capsys, ["identify", str(LOG), "--free", "weight_lbf,mass_scale"])
    assert code == 2 and out == ""
    line = one_line(err)
    assert "information matrix is singular" in line and "weight_lbf" in line and "mass_scale" in line
    assert "cannot be identified" in line


def test_null_directions_of_a_singular_information_matrix():
    """Columns 2 and 3 of the sensitivity matrix equal: one null direction, (0, +-0.71, -+0.71)."""
    import numpy as np

    from ffad_opt.identify.core.statistics import null_directions

    rng = np.random.default_rng(3)
    S = rng.standard_normal((50, 3))
    S[:, 2] = 2.0 * S[:, 1]
    (d,) = null_directions(S.T @ S, ["a", "b", "c"])
    assert "a" not in d.split() and "+0.71 b" in d.replace("-0.71 b", "+0.71 b") and "0.71 c" in d
    assert null_directions(np.eye(3), ["a", "b", "c"]) == []


def test_unknown_state_hint_lists_states(capsys):
    code, _, err = run(capsys, ["identify", str(LOG), "--estimate-x0", "zz"])
    line = one_line(err)
    assert code == 2 and "state names are V, alpha, theta, q" in line and "CL_alpha" not in line


HFB = ROOT.parent / "shared" / "data" / "hfb320" / "hfb320_1_10.asc"


@pytest.mark.skipif(not HFB.exists(), reason="HFB-320 record (shared/) not present")
def test_hfb320_residual_rms_has_units(capsys):
    code, out, err = run(capsys, ["identify", str(HFB), "--problem", str(PROBLEMS / "hfb320" / "oem.toml")])
    assert code == 0, err
    block = out.split("residual RMS per output:")[1].split("\n\n")[0].strip().splitlines()
    units = dict(ln.split()[::2] for ln in block)
    assert units == {"V": "m/s", "alpha": "rad", "theta": "rad", "q": "rad/s", "qdot": "rad/s^2", "ax": "m/s^2",
                     "az": "m/s^2"}


def test_reproduce_json_and_markdown_refused(capsys):
    code, out, err = run(capsys, ["reproduce", "--json", "--markdown", "--no-flutter"])
    assert code == 2 and out == "" and "choose one" in one_line(err)


def test_identify_problem_file_given_as_data(capsys):
    """Review K: ``identify problems/hfb320/oem.toml`` read the TOML as a CSV log and said
    "unknown column '[problem]'"; it now names --problem."""
    from ffad_opt.identify.problem_files.problem import problems_dir

    toml = str(Path(problems_dir()) / "hfb320" / "oem.toml")
    code, out, err = run(capsys, ["identify", toml, "--free", "CL_alpha"])
    assert code == 2 and out == ""
    assert f"give it as --problem {toml}" in one_line(err)
