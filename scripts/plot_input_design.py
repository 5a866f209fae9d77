"""Figures of docs/input-design.md: a design's spectrum beside the default multisine's, and the
predicted vs achieved widths of an input-design study.

    python scripts/plot_input_design.py --excitation exc.json --bench docs/figures/input_design_bench.json --out DIR

writes ``DIR/input-design-spectrum.png`` (from ``--excitation``, a ``design-input --out`` file:
the default multisine at the amplitude its design recorded) and ``DIR/input-design-widths.png``
(from ``--bench``, the ``--json`` records of ``bench/input_design.py``).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--excitation", default=None, help="design-input --out file")
    ap.add_argument("--bench", default=None, help="bench/input_design.py --json records")
    ap.add_argument("--out", required=True, help="directory of the PNG files")
    args = ap.parse_args(argv)
    from ffad_opt.design.excitation import read_excitation
    from ffad_opt.design.plan import DesignSpec, default_multisine
    from ffad_opt.design.plots import bff_frequency_hz, plot_spectrum, plot_widths

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.excitation:
        exc = read_excitation(args.excitation)
        d = exc.info.get("design", {}).get("default", {})
        spec = DesignSpec(airspeed_fps=1.0, altitude_ft=0.0, surfaces=exc.surfaces, duration_s=exc.duration_s,
                          rate_hz=exc.rate_hz, start_s=exc.start_s, band_hz=tuple(d.get("band_hz", (0.1, 8.0))))
        dflt = default_multisine(spec, float(d.get("amplitude_deg", 1.5)))
        print(plot_spectrum(exc, dflt, out / "input-design-spectrum.png", bff_frequency_hz(exc)))
    if args.bench:
        print(plot_widths(json.loads(Path(args.bench).read_text()), out / "input-design-widths.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
