"""Issue 16, "Tracebacks and silent defaults": each bad input is one line on stderr and exit 2
(or, for Ctrl-C, one line and exit 130), each misleading message names what is wrong.

Oracles: the exact line the command must print (or the words it must contain), the exit
status, and for the cluster paths the absence of anything else on stderr (no Dask traceback,
no ``Exception ignored in Client.__del__``) and of any process left behind.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ffad_opt.cli import main

REPO = Path(__file__).resolve().parents[1]
LOG = str(REPO / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv")
CLI = [sys.executable, "-m", "ffad_opt.cli"]


def _one_line(capsys, *argv, code=2):
    got = main(list(argv))
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert got == code, err
    assert len(lines) == 1, err
    return lines[0]


# ----------------------------------------------------------------------------- duplicate names
@pytest.mark.parametrize("argv,option", [
    (["envelope", LOG, "--free", "C_Q1_alpha,C_Q1_alpha"], "--free"),
    (["identify", LOG, "--free", "C_Q1_alpha, zeta1,C_Q1_alpha"], "--free"),
    (["identify", LOG, "--free", "C_Q1_alpha", "--outputs", "q,q"], "--outputs"),
    (["trim", "--altitude-ft", "3000", "--airspeed-fps", "60", "--optimal", "min-drag",
      "--surfaces", "delta1,delta1", "--bounds-deg=-10:10"], "--surfaces"),
    (["flutter-boundary", "--altitudes-ft", "3000,3e3"], "--altitudes-ft"),
    (["flutter-boundary", "--residualize", "2,2"], "--residualize"),
])
def test_a_name_given_twice_is_one_line(capsys, argv, option):
    """envelope --free X,X was a CasADi traceback ("input expressions are not independent");
    trim --surfaces delta1,delta1 an IPOPT "infeasible"; --altitudes-ft 3000,3e3 computed once."""
    line = _one_line(capsys, *argv)
    assert option in line and "given twice" in line and "Traceback" not in line


def test_library_refuses_duplicate_free_names():
    from ffad_opt.errors import InputError
    from ffad_opt.identify.models.aeroelastic.problem import check_problem_names

    with pytest.raises(InputError, match="free parameter C_Q1_alpha given twice"):
        check_problem_names(None, ("C_Q1_alpha", "zeta1", "C_Q1_alpha"))
    check_problem_names(None, ("C_Q1_alpha", "zeta1"))   # distinct names pass


# ----------------------------------------------------------------------------- Dask scheduler
def test_malformed_scheduler_leaves_no_client_behind(tmp_path):
    """A malformed address is refused before a Client exists: nothing else on stderr at exit
    (a half-built Client blocked 10 s in __del__ and printed 'Exception ignored in ...')."""
    code = ("from ffad_opt.distributed import dask_client\n"
            "try:\n"
            "    with dask_client(scheduler='not a url', timeout_s=0.5):\n"
            "        pass\n"
            "except Exception as e:\n"
            "    print(type(e).__name__, e)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("InputError --scheduler 'not a url': not a scheduler address")
    assert r.stderr == ""


def test_scheduler_check_accepts_a_scheduler_and_names_a_worker():
    """The pre-flight identity check passes a real scheduler and refuses a Dask *worker*'s
    address (it answers, but with type Worker)."""
    from distributed import LocalCluster

    from ffad_opt.distributed import check_scheduler
    from ffad_opt.errors import InputError

    with LocalCluster(n_workers=1, processes=False, threads_per_worker=1, dashboard_address=":0",
                      protocol="tcp") as cluster:
        check_scheduler(cluster.scheduler_address, 5.0)
        worker = next(iter(cluster.scheduler_info["workers"]))
        with pytest.raises(InputError, match="is not a Dask scheduler \\(it is a Worker\\)"):
            check_scheduler(worker, 5.0)


@pytest.fixture(scope="module")
def id_json(tmp_path_factory):
    """An identify JSON written by the tool itself (so it follows the current format)."""
    path = tmp_path_factory.mktemp("id") / "ID.json"
    r = subprocess.run([*CLI, "identify", LOG, "--free", "C_Q1_alpha,zeta1,omega1", "--json"],
                       capture_output=True, text=True, timeout=300, cwd=REPO)
    assert r.returncode in (0, 3), r.stderr
    path.write_text(r.stdout)
    return path


def _session_processes(sid: int) -> list[str]:
    out = subprocess.run(["ps", "-ww", "-o", "pid=,args=", "-s", str(sid)], capture_output=True, text=True).stdout
    return [ln for ln in out.splitlines() if ln.strip()]


@pytest.mark.skipif(not hasattr(os, "killpg"), reason="process groups (POSIX)")
def test_ctrl_c_during_monte_carlo_is_one_line(id_json):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while the Monte Carlo
    draws run on a 2-process local cluster: exit 130, exactly one line, no process left.
    Before: every worker printed its KeyboardInterrupt and the scheduler its lost-data and
    closed-comm tracebacks (75-439 lines)."""
    # SIGINT back to its default in the child: a shell's background job (nohup ... &) runs with
    # SIGINT ignored, and ignored signals are inherited (the command would then never see it)
    p = subprocess.Popen([*CLI, "flutter-boundary", "--identified", str(id_json), "--monte-carlo", "100000",
                          "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, cwd=REPO,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        # wait until both worker processes run (the command's python + 2 workers + resource tracker)
        for _ in range(1200):
            if p.poll() is not None or sum("spawn_main" in ln for ln in _session_processes(p.pid)) >= 2:
                break
            time.sleep(0.1)
        assert p.poll() is None, p.communicate()[1]
        time.sleep(1.5)          # the draws are being computed
        os.killpg(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=600)   # a loaded 2-core machine: slow, not hung
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    lines = err.splitlines()   # the cost estimate printed before the draws, then the one line
    assert lines[-1] == "ffad-opt: interrupted" and len(lines) == 2, err
    assert lines[0].startswith("ffad-opt flutter-boundary: --monte-carlo 100000: 100000 draws x 2 point(s)"), err
    for _ in range(100):         # the workers are gone (the cluster was shut down, not orphaned)
        left = [ln for ln in _session_processes(p.pid) if "spawn_main" in ln]
        if not left:
            break
        time.sleep(0.2)
    assert not left, left


# ----------------------------------------------------------------------------- excitation band
@pytest.mark.parametrize("maneuver,extra,words", [
    ("multisine", ["--f1-hz", "40"], "reaches the Nyquist frequency 25 Hz of a 50 Hz record"),
    ("multisine", ["--f1-hz", "25"], "reaches the Nyquist frequency 25 Hz"),
    ("chirp", ["--f1-hz", "40"], "at or above the Nyquist frequency 25 Hz"),
    # a band below 1/T (T = 19.02 s window): no harmonic of the record in it
    ("multisine", ["--f0-hz", "0.01", "--f1-hz", "0.04"], "only 0 harmonic(s) of 1/19.02 s"),
])
def test_excitation_band_outside_the_record_is_refused(capsys, tmp_path, maneuver, extra, words):
    """multisine --f1-hz 40 at 50 Hz was cut at Nyquist without a word and recorded as 40 Hz."""
    out = tmp_path / "log.csv"
    line = _one_line(capsys, "simulate", "--altitude-ft", "3000", "--airspeed-fps", "60", "--maneuver", maneuver,
                     "--surface", "delta3", "--amplitude-deg", "2", "--duration-s", "20", "--rate-hz", "50",
                     *extra, "--out", str(out))
    assert words in line
    assert not out.exists()


def test_multisine_band_just_below_nyquist_is_kept():
    """24.9 Hz at 50 Hz: accepted, and the highest harmonic is the last one below 24.9 Hz."""
    from ffad_opt import maneuvers

    (ks,) = maneuvers.multisine_harmonics(1, 19.02, (0.1, 24.9), nyquist_hz=25.0)
    assert ks[-1] == int(24.9 * 19.02)          # 473 / 19.02 s = 24.87 Hz


# ----------------------------------------------------------------------------- misleading messages
def _edit_log(src, dst, column, row, value):
    """Copy of the CSV log ``src`` with ``column`` of data row ``row`` (1-based) set to ``value``."""
    lines = Path(src).read_text().splitlines()
    h = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    names = lines[h].split(",")
    cells = lines[h + row].split(",")
    cells[names.index(column)] = value
    lines[h + row] = ",".join(cells)
    Path(dst).write_text("\n".join(lines) + "\n")
    return h + row + 1    # file line


def test_implausible_sample_is_named(capsys, tmp_path):
    """q = 1e300 deg/s in one sample: was 'model simulation ... not finite ... try other start values'."""
    bad = tmp_path / "q.csv"
    _edit_log(LOG, bad, "q_degps", 300, "1e300")
    line = _one_line(capsys, "identify", str(bad), "--free", "CL_alpha")
    assert "implausible value 1e+300 in q_degps at sample 300 (t=5.98 s)" in line
    assert "outside -5729.58..5729.58" in line           # +-100 rad/s in deg/s
    # the same log with a large but physical rate is read
    from ffad_opt.flightlog import read_log

    ok = tmp_path / "q_ok.csv"
    _edit_log(LOG, ok, "q_degps", 300, "3000")
    assert read_log(ok).channels["q"][299] == pytest.approx(3000 * 0.017453292519943295, rel=1e-12)


HFB = REPO.parent / "shared" / "data" / "hfb320" / "hfb320_1_10.asc"


@pytest.mark.skipif(not HFB.exists(), reason="needs ../shared/data/hfb320")
def test_hfb_record_without_problem_file_names_the_problem_file(capsys):
    """Was an 800-character 'unknown column' listing the first data row."""
    line = _one_line(capsys, "identify", str(HFB))
    assert "this looks like an HFB-320 record (20 whitespace-separated columns, 601 rows)" in line
    assert "--problem problems/hfb320/oem.toml" in line and len(line) < 300


def _scaled_column(src, dst, column, factor):
    lines = Path(src).read_text().splitlines()
    h = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    k = lines[h].split(",").index(column)
    for i in range(h + 1, len(lines)):
        cells = lines[i].split(",")
        cells[k] = repr(float(cells[k]) * factor)
        lines[i] = ",".join(cells)
    Path(dst).write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("column,words", [
    ("alpha_deg", "alpha_deg spans only 0.04 deg while q spans"),     # 2.29 deg x pi/180
    ("theta_deg", "d(theta)/dt = 0.017"),                              # 1/57.3 x q
])
def test_angle_in_radians_labelled_degrees_is_named(capsys, tmp_path, column, words):
    """alpha in rad under an _deg header only gave "poor fit": the magnitudes contradict the unit.
    The 3211 log's alpha spans 3.67..5.96 deg (2.29 deg) while q spans ~30 deg/s."""
    bad = tmp_path / "rad.csv"
    _scaled_column(LOG, bad, column, 0.017453292519943295)
    line = _one_line(capsys, "identify", str(bad), "--free", "CL_alpha")
    assert words in line
    assert "wrong unit suffix" in line or "looks like radians labelled _deg (rename it alpha_rad)" in line


def test_unit_checks_pass_the_shipped_logs():
    """No false alarm on the project's simulated logs (d(theta)/dt = q within 5 % there)."""
    from ffad_opt.flightlog import read_log
    from ffad_opt.flightlog.schema import unit_slips

    for path in sorted((REPO / "data" / "flighttest").glob("*.csv")):
        assert unit_slips(read_log(path)) == [], path.name


def test_calm_log_with_filter_error_says_why(capsys):
    """A log simulated without turbulence, --method fem: was a bare Riccati error with the random-walk
    gust state. With the Dryden gust state the fit runs, F12_12 goes to its bound 0, and a note
    says why and what to use."""
    code = main(["identify", LOG, "--free", "C_Q1_alpha,zeta1,omega1", "--method", "fem"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert ("--method fem: the gust process noise F12_12 went to its bound 0 (ffad_3000ft_60fps_3211_delta3.csv "
            "records no turbulence)") in out + err
    assert "use --method oem for a calm log" in out + err


def test_calm_fem_message_names_the_log():
    """The Riccati failure of the random-walk form on a calm log is turned into the same advice."""
    from ffad_opt.flightlog import read_log
    from ffad_opt.identify.models.aeroelastic.noise import calm_fem_message

    msg = calm_fem_message([read_log(LOG)], "no stabilizing solution")
    assert msg.startswith("--method fem: ffad_3000ft_60fps_3211_delta3.csv records no turbulence")
    assert "F12_12 is not identifiable" in msg and "use --method oem" in msg


def test_envelope_notes_altitudes_and_dropped_channels(capsys, tmp_path):
    """Logs at 1000 and 3000 ft are predicted at 2000 ft: said in text and JSON. A channel in one
    log only (here an accelerometer added to the 3000 ft log) is named with the log lacking it."""
    import json

    low = str(REPO / "data" / "flighttest" / "ffad_1000ft_60fps_doublet_delta3.csv")
    lines = Path(LOG).read_text().splitlines()
    h = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    lines[h] += ",accel_cb_fwd_fps2"
    lines[h + 1:] = [ln + ",-32.2" for ln in lines[h + 1:]]
    high = tmp_path / "high.csv"
    high.write_text("\n".join(lines) + "\n")
    assert main(["envelope", low, str(high), "--free", "C_Q1_alpha", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["altitude_ft"] == 2000.0
    assert any(n.startswith("the logs were flown at 1000..3000 ft: every prediction is at their mean altitude "
                            "2000 ft") for n in d["notes"]), d["notes"]
    assert ("not in every log, not fitted: accel_cb_fwd (in high; dropped because "
            "ffad_1000ft_60fps_doublet_delta3 lacks it)") in d["notes"], d["notes"]


def test_unused_throttle_column_is_warned_on_stderr(capsys, tmp_path):
    """throttle_nd has no throttle-to-thrust map: the column is not used; said in one stderr line
    (also with --json, where the note was only inside the JSON)."""
    log = tmp_path / "throttle.csv"
    log.write_text(Path(LOG).read_text().replace("thrust_lbf", "throttle_nd"))
    assert main(["identify", str(log), "--free", "CL_alpha", "--json"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "throttle" in ln]
    assert len(err) == 1 and err[0].startswith("ffad-opt identify: warning: the log has no usable throttle_nd")
