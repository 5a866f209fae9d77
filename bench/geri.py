"""Geri (UMN mAEWing1) identified from its real flight record, and its body-freedom flutter speed.

Runs ``ffad-opt identify --problem problems/geri/raw-mode1.toml --json`` (the raw record, SI,
conditioned as the source conditioned it: band-pass 0.5-74 Hz order 5 zero-phase, linear
detrend, 5 % cosine taper per end; servo, 25 ms delay and sensor filters in the model; free: the
flap effectiveness and the mode-1 coefficients) and ``ffad-opt flutter-boundary --vehicle geri --identified ID.json
--altitudes-ft 1000`` (the record's altitude), and prints

    <output>: R2 X  Theil U  (one line per fitted output: q and the six accelerometers)
    identify_s: X (identification time after the build; build_s: the model build)
    start_bff_ktas: X (the start-coefficient vehicle)
    identified_bff_ktas: X [LO, HI]   (95 % delta-method interval of the identified vehicle)
    source_set_r2_mean / source_set_bff_ktas: the same with the source's free set
                                      (problems/geri/raw-source-conditioning.toml)
    r2_mean: X

The body-freedom-flutter branch is the crossing whose genesis is the first symmetric elastic
mode (eta1, FEM mode 7) or the short period; if the identified vehicle has none in 30-120 KTAS,
the lowest crossing is printed with its branch name and the line says so.  BLAS runs on one
thread (``OPENBLAS_NUM_THREADS=1``: the record's small matrices are slower multi-threaded on a
shared machine).  Needs ``../shared/data/geri``.  Usage: ``python bench/geri.py [--free NAMES]``.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "geri" / "raw-mode1.toml"
SOURCE_SET = ROOT / "problems" / "geri" / "raw-source-conditioning.toml"
ALT_FT = 1000.0   # facts.json flight_condition.altitude_ft_assumed_by_source


def _run(argv, env):
    p = subprocess.run([sys.executable, "-m", "ffad_opt.cli", *argv], capture_output=True, text=True, env=env,
                       cwd=ROOT)
    if p.returncode not in (0, 3):
        sys.exit(f"bench/geri: {' '.join(argv[:3])} failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    return json.loads(p.stdout)


def _bff(points):
    sym = [p for p in points if p.get("genesis_mode") in ("eta1", "short_period", "short-period")
           and p.get("frequency_radps", 0.0) > 1.0]     # oscillatory (not a static crossing)
    if sym:
        return min(sym, key=lambda p: p["speed_ktas"]), ""
    if points:
        p = min(points, key=lambda p: p["speed_ktas"])
        return p, f"  (no eta1/short-period crossing: lowest crossing, branch {p['branch']})"
    return None, "  (no crossing in 30-120 KTAS)"


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    extra = argv
    with tempfile.TemporaryDirectory() as tmp:
        sj = Path(tmp) / "geri_source_set.json"
        ds = _run(["identify", "--problem", str(SOURCE_SET), "--json"], env)
        sj.write_text(json.dumps(ds))
        fs2 = _run(["flutter-boundary", "--vehicle", "geri", "--identified", str(sj), "--altitudes-ft",
                    f"{ALT_FT:g}", "--json", "--accept-unconverged"], env)
        ps, notes = _bff(fs2["points"])
        print(f"source_set_r2_mean: {ds['fit_quality']['r2_mean']:.4f} (identify_s {ds['identify_s']:.2f}, "
              f"{ds['iterations']} iterations)")
        print(f"source_set_bff_ktas: {ps['speed_ktas']:.2f} [{ps['speed_ktas_interval'][0]:.2f}, "
              f"{ps['speed_ktas_interval'][1]:.2f}]{notes}" if ps else f"source_set_bff_ktas: none{notes}")
        idj = Path(tmp) / "geri_id.json"
        d = _run(["identify", "--problem", str(PROBLEM), "--json", *extra], env)
        idj.write_text(json.dumps(d))
        fit = d["fit_quality"]
        for o, v in fit["outputs"].items():
            print(f"{o}: R2 {v['r2']:.4f}  Theil U {v['theil']:.4f}  (start {fit['start']['outputs'][o]['r2']:.4f})")
        print(f"identify_s: {d['identify_s']:.2f} (build_s {d['build_s']:.2f}; {d['iterations']} iterations, "
              f"converged {d['converged']})")
        fs = _run(["flutter-boundary", "--vehicle", "geri", "--altitudes-ft", f"{ALT_FT:g}", "--json"], env)
        p0, note0 = _bff(fs["points"])
        print(f"start_bff_ktas: {p0['speed_ktas']:.2f}{note0}" if p0 else f"start_bff_ktas: none{note0}")
        fi = _run(["flutter-boundary", "--vehicle", "geri", "--identified", str(idj), "--altitudes-ft",
                   f"{ALT_FT:g}", "--json", "--accept-unconverged"], env)
        p, note = _bff(fi["points"])
        if p is None:
            print(f"identified_bff_ktas: none{note}")
        else:
            lo, hi = p["speed_ktas_interval"]
            print(f"identified_bff_ktas: {p['speed_ktas']:.2f} [{lo:.2f}, {hi:.2f}]{note}")
    print(f"r2_mean: {fit['r2_mean']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
