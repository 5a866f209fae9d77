#!/usr/bin/env python3
"""Make the sample RAPTRS HDF5 log ``data/flighttest/ffad_3000ft_60fps_3211_delta3_raptrs.h5``.

A short simulated log (``ffad-opt simulate``: 5 s, 3-2-1-1 on delta3, sensor noise, structural
accelerometers) written in the RAPTRS HDF5 layout by ``ffad_opt.raptrs.write_raptrs`` through the
project's one writer (``ffad_opt.output_files``), so that ``ffad-opt convert`` has a file to
try (README, docs/flight-logs.md).  The sidecar ``..._raptrs.json`` records how it was made:
the simulate command (every option explicit, seed included) and its own sidecar (trim, noise,
truth parameters), the datasets written, the tool version and the SHA-256 of the HDF5 file.

Run from anywhere:  ``python scripts/make_raptrs_sample.py [--check] [--force]``  (``--check``
regenerates into a temporary directory and compares the converted values instead of writing).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT_DIR = Path("data/flighttest")
NAME = "ffad_3000ft_60fps_3211_delta3_raptrs"
DESCRIPTION = ("sample RAPTRS HDF5 log for ffad-opt convert: 3-2-1-1 on the elevator pair (delta3), 2 deg, "
               "unit 0.16 s, 5 s at 50 Hz, 3000 ft, 60 ft/s; sensor noise, structural accelerometers "
               "(both wing sides equal, both sides of every surface pair equal)")
SIMULATE = ["--altitude-ft", "3000", "--airspeed-fps", "60", "--maneuver", "3211", "--surface", "delta3",
            "--amplitude-deg", "2", "--pulse-s", "0.16", "--duration-s", "5", "--rate-hz", "50",
            "--noise", "--seed", "105", "--structural-sensors"]


def make(out_dir: Path, force: bool = False) -> list[Path]:
    """Simulate the log in a temporary directory, write ``NAME.h5`` and ``NAME.json`` to ``out_dir``."""
    from ffad_opt import __version__
    from ffad_opt.cli import main
    from ffad_opt.flightlog import read_log
    from ffad_opt.output_files import OutputFiles
    from ffad_opt.raptrs import raptrs_datasets, write_raptrs

    h5, side = out_dir / f"{NAME}.h5", out_dir / f"{NAME}.json"
    files = OutputFiles(force=force)
    files.check(h5, "HDF5 log")
    files.check(side, "sidecar")
    with tempfile.TemporaryDirectory() as tmp:
        csv, csv_side = Path(tmp) / f"{NAME}.csv", Path(tmp) / f"{NAME}.sim.json"
        if main(["simulate", *SIMULATE, "--out", str(csv), "--sidecar", str(csv_side)]) != 0:
            raise SystemExit("make_raptrs_sample: simulate failed")
        log = read_log(csv)
        simulated = json.loads(csv_side.read_text(encoding="utf-8"))
    attributes = {"generator": f"ffad-opt {__version__} scripts/make_raptrs_sample.py (ffad_opt.raptrs.write_raptrs)",
                  "description": DESCRIPTION}
    datasets = sorted(raptrs_datasets(log))
    with files.writing() as w:
        w.add(h5, lambda tmp: write_raptrs(tmp, log, attributes), "HDF5 log")
    record = {
        "description": DESCRIPTION,
        "log": h5.name,
        "format": "RAPTRS HDF5 (docs/flight-logs.md, 'RAPTRS HDF5 logs'); read by ffad-opt convert",
        "written_by": "scripts/make_raptrs_sample.py: ffad_opt.raptrs.write_raptrs through ffad_opt.output_files",
        "tool_version": __version__,
        "log_sha256": hashlib.sha256(h5.read_bytes()).hexdigest(),
        "datasets": datasets,
        "not_logged": "thrust_lbf of the simulated log (RAPTRS logs the motor command, /Control/cmdMotor_nd)",
        "airspeed": "vIAS_ms = true airspeed * sqrt(sigma(h)) with the log's altitude (convert inverts it)",
        "simulate_command": ["ffad-opt", "simulate", *SIMULATE, "--out", f"{NAME}.csv"],
        "simulated_log": simulated,
    }
    files.write(side, json.dumps(record, indent=2, allow_nan=False) + "\n", "sidecar")
    return [h5, side]


def main_(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="regenerate into a temporary directory and compare")
    ap.add_argument("--force", action="store_true", help="replace the committed sample")
    args = ap.parse_args(argv)
    os.chdir(ROOT)
    if not args.check:
        for p in make(OUT_DIR, force=args.force):
            print(f"wrote {p} ({p.stat().st_size / 1024:.0f} KiB)")
        return 0
    import numpy as np

    from ffad_opt.raptrs import read_raptrs

    with tempfile.TemporaryDirectory() as tmp:
        make(Path(tmp))
        a, b = read_raptrs(OUT_DIR / f"{NAME}.h5"), read_raptrs(Path(tmp) / f"{NAME}.h5")
        same = list(a.channels) == list(b.channels) and np.array_equal(a.time_s, b.time_s)
        diff = max(float(np.max(np.abs(a.channels[c] - b.channels[c]))) for c in a.channels) if same else np.inf
    ok = diff <= 1e-9
    print(f"{NAME}: max difference {diff:.3g} {'ok' if ok else 'MISMATCH'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main_())
