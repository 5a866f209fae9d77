#!/usr/bin/env python3
"""Build a simulated envelope-expansion campaign (``ffad_opt.campaign``): truth vehicle + logs.

The truth is the default vehicle with C_Q1_alpha +15 %, zeta1 -30 %, omega1 -5 % (issue 8), so
its body-freedom flutter is at 44.86 KTAS at 3000 ft against the default model's 46.72 KTAS.
The logs are flown below it at 3000 ft, 36, 40 and 43 KTAS: orthogonal multisines on
delta2..delta4, light Dryden turbulence, sensor noise, structural accelerometers.  Each log
gets a JSON sidecar (how it was made, truth values); ``campaign.json`` records the spec, the
logs in flight order, the truth's changes and its BFF/BT, and the default model's prediction.
The files go through the commands' writer (ffad_opt.output_files): an existing file needs
--force, two logs with one name (--speeds-kt 40,40) or an unwritable OUTDIR are refused in one
line (exit 2) before anything is simulated, and a failure or Ctrl-C (exit 130) leaves no file
half-written and no directory behind.

Usage: python scripts/make_campaign.py OUTDIR [--seed 1] [--speeds-kt 36,40,43] [--altitude-ft 3000]
       [--turbulence 1.0] [--amplitude-deg 1.5] [--duration-s 20] [--noise-scale 1] [--force]
Then:  ffad-opt envelope OUTDIR/campaign_*.csv --free C_Q1_alpha,zeta1,omega1
"""
from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    from ffad_opt.campaign import CampaignSpec, write_campaign
    from ffad_opt.errors import FfadError

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir")
    d = CampaignSpec()
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--speeds-kt", default=",".join(f"{v:g}" for v in d.speeds_kt),
                    help="true airspeeds of the logs in flight order, kt")
    ap.add_argument("--altitude-ft", type=float, default=d.altitude_ft)
    ap.add_argument("--turbulence", type=float, default=d.turbulence_sigma_fps, metavar="SIGMA_W_FPS")
    ap.add_argument("--amplitude-deg", type=float, default=d.amplitude_deg)
    ap.add_argument("--duration-s", type=float, default=d.duration_s)
    ap.add_argument("--noise-scale", type=float, default=d.noise_scale)
    ap.add_argument("--force", action="store_true", help="overwrite existing files")
    args = ap.parse_args(argv)
    try:
        speeds = tuple(float(s) for s in args.speeds_kt.split(","))
    except ValueError:
        print(f"make_campaign: error: --speeds-kt {args.speeds_kt!r}: expected a comma list of knots", file=sys.stderr)
        return 2
    try:
        spec = CampaignSpec(seed=args.seed, altitude_ft=args.altitude_ft, speeds_kt=speeds,
                            turbulence_sigma_fps=args.turbulence, amplitude_deg=args.amplitude_deg,
                            duration_s=args.duration_s, noise_scale=args.noise_scale)
        m = write_campaign(spec, args.outdir, force=args.force)
    except FfadError as exc:
        print(f"make_campaign: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:   # the writer has removed its temporary files and any directory it made
        print("make_campaign: interrupted", file=sys.stderr)
        return 130
    t, dflt = m["truth"]["flutter"], m["default_prediction"]["flutter"]
    print(f"wrote {len(m['logs'])} logs to {args.outdir}: {', '.join(x['log'] for x in m['logs'])}")
    for g in ("eta1", "eta2"):
        if g in t:
            print(f"truth {t[g]['branch']}: {t[g]['speed_ktas']:.3f} KTAS, {t[g]['frequency_radps']:.3f} rad/s; "
                  f"default model {dflt[g]['speed_ktas']:.3f} KTAS (error {dflt[g]['speed_ktas'] - t[g]['speed_ktas']:+.3f} kt)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
