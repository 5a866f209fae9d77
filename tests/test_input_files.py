"""Issue 16, "Files and data": every file a command reads is never overwritten, the same data is
never counted twice, and scripts/make_campaign.py writes through the commands' writer.

* Never overwritten, one test per command path: the records a problem file names (columns,
  ``.mat``, ``[[segments]]``, the default FFAD problem's record), a log's JSON sidecar
  (envelope), the ``--identified`` JSON (flutter-boundary), the campaign's base vehicle.  The
  records are synthetic files in tmp_path, or hard links / symlinks in tmp_path to repository
  files: the writer replaces a target by ``os.replace`` of a temporary file, so even a failure of
  the check would replace the link in tmp_path, never the file it points to.
* The same data twice (a file, its symlink, hard link or byte-identical copy; overlapping rows
  of one record) is refused in one line, exit 2; disjoint rows of one record are legitimate.
* make_campaign: two logs with one name, an unwritable OUTDIR, Ctrl-C before or during the write.
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ffad_opt.cli import main
from ffad_opt.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv"
SCRIPT = ROOT / "scripts" / "make_campaign.py"
TRUE = {"Z0": -0.002, "Zalpha": -0.8, "Zq": 0.02, "Zde": -0.15, "M0": 0.05, "Malpha": -3.0, "Mq": -1.2, "Mde": -4.0}
DT = 0.04

HEAD = """
[problem]
name = "sp"
model = "attas-short-period"

[data]
root = "problem"
format = "{fmt}"
dt = 0.04
{file}
[data.inputs]
delta_e = 2
[data.outputs]
alpha = 3
q = 4

[parameters]
Z0 = {{ start = 0.0 }}
Zalpha = {{ start = -0.5 }}
Zq = {{ start = 0.0 }}
Zde = {{ start = -0.1 }}
M0 = {{ start = 0.0 }}
Malpha = {{ start = -2.0 }}
Mq = {{ start = -1.0 }}
Mde = {{ start = -3.0 }}
"""


def signals(n: int, amp: float, seed: int) -> np.ndarray:
    """Columns time, delta_e, alpha, q of the ATTAS short-period model with TRUE (3-2-1-1, noise)."""
    from ffad_opt.identify.models.reference_cases import reference_model

    def attas_short_period_model():
        return reference_model("attas-short-period")
    from ffad_opt.identify.core.simulator import build_simulator

    model = attas_short_period_model()
    t = np.arange(n) * DT
    u = np.zeros(n)
    for a, b, s in ((0.4, 1.0, 1), (1.0, 1.4, -1), (1.4, 1.6, 1), (1.6, 1.8, -1), (6.4, 7.0, 1), (7.0, 7.4, -1)):
        u[(t >= a) & (t < b)] = s * amp
    y = build_simulator(model, DT, n).simulate(np.array([0.05, 0.0]), u[:, None], model.param_vector(TRUE))
    y = y + np.random.default_rng(seed).normal(0, (2e-4, 5e-4), size=y.shape)
    return np.column_stack([t, u, y])


def asc(path: Path, n: int = 300, amp: float = 0.02, seed: int = 1) -> Path:
    np.savetxt(path, signals(n, amp, seed))
    return path


def problem(tmp: Path, file: str | None = "m1.asc", extra: str = "", fmt: str = "columns", name="p.toml") -> Path:
    p = tmp / name
    p.write_text(HEAD.format(fmt=fmt, file=f'file = "{file}"' if file else "") + extra)
    return p


def run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("ffad-opt ") and "Traceback" not in err
    return lines[0]


def alias(target: Path, source: Path, how: str) -> Path:
    """``target`` made the same file as ``source`` (``how``: same, symlink, hardlink)."""
    if how == "same":
        return source
    target.parent.mkdir(parents=True, exist_ok=True)
    if how == "symlink":
        target.symlink_to(source)
    else:
        os.link(source, target)
    return target


# ------------------------------------------------------------------ records never overwritten
@pytest.mark.parametrize("how", ["same", "symlink", "hardlink"])
def test_identify_problem_record_is_never_overwritten(tmp_path, capsys, how):
    """The issue's case: --residuals-out onto the record the problem file names, with --force."""
    rec = asc(tmp_path / "m1.asc")
    p = problem(tmp_path)
    before = rec.read_bytes()
    target = alias(tmp_path / "out" / "r.csv", rec, how)
    code, _, err = run(capsys, ["identify", "--problem", str(p), "--residuals-out", str(target), "--force"])
    assert code == 2 and "output is the input file" in one_line(err) and "--residuals-out" in err
    assert rec.read_bytes() == before


def test_identify_mat_record_is_never_overwritten(tmp_path, capsys):
    """An ATTAS-style .mat record (data.format = "mat"): --plot files hard-linked to it too."""
    import scipy.io as sio

    rec = tmp_path / "fSp.mat"
    sio.savemat(rec, {"fSp": signals(300, 0.02, 1)})
    p = problem(tmp_path, "fSp.mat", fmt="mat")
    before = rec.read_bytes()
    code, _, err = run(capsys, ["identify", "--problem", str(p), "--residuals-out", str(rec), "--force"])
    assert code == 2 and "output is the input file" in one_line(err)
    plots = tmp_path / "plots"
    alias(plots / "identify_fit.png", rec, "hardlink")
    code, _, err = run(capsys, ["identify", "--problem", str(p), "--plot", str(plots), "--force"])
    assert code == 2 and "output is the input file" in one_line(err) and "--plot" in err
    assert rec.read_bytes() == before


def test_identify_every_segment_record_is_never_overwritten(tmp_path, capsys):
    """[[segments]] with their own files (one under another root), and a record the problem names but
    the command line replaces (DATA): all are inputs."""
    (tmp_path / "sub").mkdir()
    a, b = asc(tmp_path / "m1.asc"), asc(tmp_path / "sub" / "m2.asc", seed=2)
    p = problem(tmp_path, None, f'[[segments]]\nfile = "m1.asc"\n[[segments]]\nfile = "{b}"\nroot = "absolute"\n')
    for rec in (a, b):
        before = rec.read_bytes()
        code, _, err = run(capsys, ["identify", "--problem", str(p), "--residuals-out", str(rec), "--force"])
        assert code == 2 and "output is the input file" in one_line(err), rec
        assert rec.read_bytes() == before
    other = asc(tmp_path / "other.asc", seed=3)
    single = problem(tmp_path, "m1.asc", name="single.toml")
    before = a.read_bytes()
    code, _, err = run(capsys, ["identify", "--problem", str(single), str(other), "--residuals-out", str(a), "--force"])
    assert code == 2 and "output is the input file" in one_line(err)
    assert a.read_bytes() == before


def test_identify_default_problem_record_is_never_overwritten(tmp_path, capsys):
    """problems/ffad-identify.toml names data/flighttest/ffad_3000ft_60fps_3211_delta3.csv: a hard
    link to it in tmp_path is refused as --residuals-out even when another log is identified."""
    from ffad_opt.identify.problem_files.problem import load_problem, problems_dir

    named = load_problem(Path(problems_dir()) / "ffad-identify.toml").record_paths()
    assert [p.resolve() for p in named] == [LOG.resolve()]
    other = shutil.copyfile(LOG, tmp_path / "other.csv")
    link = alias(tmp_path / "link.csv", LOG, "hardlink")
    before = LOG.read_bytes()
    code, _, err = run(capsys, ["identify", str(other), "--residuals-out", str(link), "--force"])
    assert code == 2 and "output is the input file" in one_line(err)
    assert LOG.read_bytes() == before and link.read_bytes() == before


def test_record_paths_skip_a_missing_shared_directory(tmp_path, monkeypatch):
    """data.root = "shared" without a shared directory: no path (the run names the problem), no error."""
    from ffad_opt.identify.problem_files.problem import load_problem

    p = problem(tmp_path)
    p.write_text(p.read_text().replace('root = "problem"', 'root = "shared"'))
    monkeypatch.setenv("FFAD_SHARED", str(tmp_path / "shared"))
    assert load_problem(p).record_paths() == (tmp_path / "shared" / "m1.asc",)
    monkeypatch.delenv("FFAD_SHARED")
    alone = tmp_path / "alone"
    alone.mkdir()
    p2 = alone / "p.toml"
    shutil.copyfile(p, p2)
    spec = load_problem(p2)
    from ffad_opt.identify.problem_files import problem as pm

    monkeypatch.setattr(pm, "shared_dir", lambda near=None: None)
    assert spec.record_paths() == ()


@pytest.mark.parametrize("how", ["symlink", "hardlink"])
def test_envelope_sidecar_is_never_overwritten(tmp_path, capsys, how):
    """envelope reads each log's JSON sidecar (truth, turbulence): a plot file that is the sidecar is refused."""
    log = shutil.copyfile(LOG, tmp_path / "a.csv")
    side = tmp_path / "a.json"
    side.write_text('{"turbulence": {"sigma_w_fps": 0.0}}\n')
    before = side.read_bytes()
    alias(tmp_path / "plots" / "envelope.svg", side, how)
    code, _, err = run(capsys, ["envelope", str(log), "--free", "C_Q1_alpha", "--plot", str(tmp_path / "plots"),
                                "--force"])
    assert code == 2 and "output is the input file" in one_line(err)
    assert side.read_bytes() == before


def test_flutter_boundary_identified_json_is_never_overwritten(tmp_path, capsys):
    ident = tmp_path / "ID.json"
    ident.write_text("{}\n")
    link = alias(tmp_path / "b.csv", ident, "symlink")
    code, _, err = run(capsys, ["flutter-boundary", "--identified", str(ident), "--altitudes-ft", "3000",
                                "--csv", str(link), "--force"])
    assert code == 2 and "output is the input file" in one_line(err)
    assert ident.read_text() == "{}\n"


# ------------------------------------------------------------------ the same data twice
@pytest.mark.parametrize("how", ["same", "symlink", "hardlink", "copy"])
def test_identify_the_same_log_twice_is_refused(tmp_path, capsys, how):
    a = shutil.copyfile(LOG, tmp_path / "a.csv")
    b = shutil.copyfile(a, tmp_path / "b.csv") if how == "copy" else alias(tmp_path / "b.csv", a, how)
    code, out, err = run(capsys, ["identify", str(a), str(b), "--free", "C_Q1_alpha", "--json"])
    line = one_line(err)
    assert code == 2 and out == "" and "given twice" in line and "sqrt 2" in line


def test_envelope_refuses_a_byte_identical_copy(tmp_path, capsys):
    a = shutil.copyfile(LOG, tmp_path / "a.csv")
    b = shutil.copyfile(a, tmp_path / "b.csv")
    code, _, err = run(capsys, ["envelope", str(a), str(b), "--free", "C_Q1_alpha"])
    assert code == 2 and "given twice" in one_line(err)


@pytest.mark.parametrize("segments, needle", [
    ('[[segments]]\nname = "a"\nfile = "m1.asc"\n[[segments]]\nname = "b"\nfile = "m1.asc"\n',
     "segments 'a' and 'b' read the same data"),
    ('[[segments]]\nname = "a"\nfile = "m1.asc"\n[[segments]]\nname = "b"\nfile = "link.asc"\n',
     "segments 'a' and 'b' read the same data"),
    ('[[segments]]\nname = "a"\nfile = "m1.asc"\nrows = [1, 160]\n[[segments]]\nname = "b"\nfile = "m1.asc"\n'
     'rows = [150, 300]\n', "rows 150-160"),
    ('[[segments]]\nname = "a"\nfile = "m1.asc"\nrows = [100, 120]\n[[segments]]\nname = "b"\nfile = "copy.asc"\n',
     "rows 100-120"),
])
def test_identify_overlapping_segments_of_one_record_are_refused(tmp_path, capsys, segments, needle):
    rec = asc(tmp_path / "m1.asc")
    os.link(rec, tmp_path / "link.asc")
    shutil.copyfile(rec, tmp_path / "copy.asc")
    p = problem(tmp_path, None, segments)
    code, _, err = run(capsys, ["identify", "--problem", str(p)])
    line = one_line(err)
    assert code == 2 and needle in line and "sqrt 2" in line


def test_identify_the_same_record_twice_on_the_command_line_is_refused(tmp_path, capsys):
    rec = asc(tmp_path / "m1.asc")
    p = problem(tmp_path)
    code, _, err = run(capsys, ["identify", "--problem", str(p), str(rec), str(rec)])
    assert code == 2 and "read the same data" in one_line(err)


def test_disjoint_segments_of_one_record_are_estimated(tmp_path, capsys):
    """Two disjoint row ranges of one record (a 3-2-1-1 in each half) are legitimate segments: the
    estimate converges with 150 + 150 samples and the truth within 4 standard errors of each."""
    import json

    asc(tmp_path / "m1.asc", n=300)
    p = problem(tmp_path, None, '[[segments]]\nname = "a"\nfile = "m1.asc"\nrows = [1, 150]\n'
                                '[[segments]]\nname = "b"\nfile = "m1.asc"\nrows = [151, 300]\n')
    code, out, err = run(capsys, ["identify", "--problem", str(p), "--json"])
    assert code == 0, err
    d = json.loads(out)
    assert d["converged"] and [s["samples"] for s in d["segments"]] == [150, 150]
    est = {q["name"]: q for q in d["parameters"]}
    for k, v in TRUE.items():   # seeded noise: within 4 Cramer-Rao errors (2.2 for Z0, the largest)
        assert abs(est[k]["estimate"] - v) < 4 * est[k]["stderr"], (k, est[k])


def test_check_distinct_data_mat_variables(tmp_path):
    """One .mat file, two variables: different data (legitimate); the same variable twice: refused."""
    import scipy.io as sio

    from ffad_opt.identify.problem_files.problem import load_problem
    from ffad_opt.identify.problem_files.segments import check_distinct_data

    sio.savemat(tmp_path / "two.mat", {"e1": signals(100, 0.02, 1), "e2": signals(100, 0.03, 2)})
    seg = '[[segments]]\nname = "{}"\nfile = "two.mat"\nvariable = "{}"\n'
    ok = problem(tmp_path, None, seg.format("a", "e1") + seg.format("b", "e2"), fmt="mat")
    check_distinct_data(load_problem(ok))
    bad = problem(tmp_path, None, seg.format("a", "e1") + seg.format("b", "e1"), fmt="mat", name="bad.toml")
    with pytest.raises(InputError, match=r"segments 'a' and 'b' read the same data"):
        check_distinct_data(load_problem(bad))


# ------------------------------------------------------------------ make_campaign through the writer
def _script():
    spec = importlib.util.spec_from_file_location("make_campaign_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_make_campaign_duplicate_log_names_refused(tmp_path, capsys):
    out = tmp_path / "camp"
    assert _script().main([str(out), "--speeds-kt", "40,40.000001", "--duration-s", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "would both be written to campaign_3000ft_40kt.csv" in err[0]
    assert not out.exists()


def test_make_campaign_unwritable_outdir_one_line_no_directory(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    targets = [afile / "camp"] + ([Path("/proc") / "ffad-opt-test" / "camp"] if os.path.isdir("/proc/self") else [])
    for out in targets:
        assert _script().main([str(out), "--speeds-kt", "36", "--duration-s", "2"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("make_campaign: error:") and "cannot" in err[0], err
        assert not out.exists()


@pytest.mark.parametrize("which", ["v.toml", "ffad-as-printed.toml"])
def test_make_campaign_base_vehicle_is_never_overwritten(tmp_path, which):
    """campaign.json hard-linked to the base vehicle file or the file it extends (copies in
    tmp_path: the writer before this fix wrote through the link): refused even with force."""
    from ffad_opt.campaign import CampaignSpec, write_campaign

    vdir = tmp_path / "veh"
    vdir.mkdir()
    shutil.copyfile(ROOT / "problems" / "ffad-as-printed.toml", vdir / "ffad-as-printed.toml")
    shutil.copyfile(ROOT / "problems" / "ffad.toml", vdir / "v.toml")
    before = (vdir / which).read_bytes()
    alias(tmp_path / "camp" / "campaign.json", vdir / which, "hardlink")
    spec = CampaignSpec(speeds_kt=(36.0,), duration_s=2.0, base_vehicle=str(vdir / "v.toml"))
    with pytest.raises(InputError, match=r"campaign\.json: output is the input file"):
        write_campaign(spec, tmp_path / "camp", force=True)
    assert (vdir / which).read_bytes() == before


def test_make_campaign_ctrl_c_before_the_write(tmp_path, capsys, monkeypatch):
    """Ctrl-C while simulating: exit 130, one line, nothing written and no directory made."""
    import ffad_opt.campaign as campaign

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(campaign, "simulate_campaign", interrupted)
    out = tmp_path / "new" / "camp"
    assert _script().main([str(out), "--speeds-kt", "36", "--duration-s", "2"]) == 130
    assert capsys.readouterr().err == "make_campaign: interrupted\n"
    assert not (tmp_path / "new").exists()


def test_make_campaign_ctrl_c_during_the_write(tmp_path):
    """SIGINT once every file is staged (the writer's test hook): exit 130, no traceback, no
    temporary file, no directory (it did not exist before)."""
    marker = tmp_path / "staged.txt"
    out = tmp_path / "new" / "camp"
    env = dict(os.environ, FFAD_OPT_TEST_HOLD_BEFORE_COMMIT=str(marker))
    proc = subprocess.Popen([sys.executable, str(SCRIPT), str(out), "--speeds-kt", "36,40", "--duration-s", "2"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, proc.communicate()
        while not marker.read_text().endswith("\n"):
            time.sleep(0.01)
        staged = [Path(p) for p in marker.read_text().split()]
        assert len(staged) == 5 and all(p.exists() and p.parent == out for p in staged)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err == "make_campaign: interrupted\n"
    assert not (tmp_path / "new").exists()
