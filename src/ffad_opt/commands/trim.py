"""``ffad-opt trim``: trim at an altitude and airspeed (elevator trim, or optimal trim)."""
from __future__ import annotations

HELP = "trim at a given altitude and airspeed (alpha, theta, surfaces, thrust, static elastic deflections)"


def add_arguments(p) -> None:
    p.add_argument("--altitude-ft", type=float, required=True, help="altitude, ft")
    from ffad_opt.commands._common import add_airspeed

    add_airspeed(p)
    p.add_argument("--gamma-deg", type=float, default=0.0, help="flight-path angle, deg (default 0: level)")
    p.add_argument("--control", default=None,
                   help="trim surface (default: the vehicle's elevator, delta3); not with --optimal")
    p.add_argument("--fix", action="append", metavar="SURFACE=DEG",
                   help="hold another surface at a deflection, deg (with --optimal: held out of the optimisation)")
    p.add_argument("--optimal", choices=("min-drag", "min-deflection"),
                   help="optimal trim over --surfaces with this objective (IPOPT)")
    p.add_argument("--surfaces", default=None,
                   help="with --optimal: surfaces free in the optimal trim (default all four, less any --fix)")
    p.add_argument("--bounds-deg", default=None, metavar="LO:HI",
                   help="with --optimal: deflection bounds, deg (e.g. --bounds-deg -10:10)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a vehicle parameter")
    p.add_argument("--json", action="store_true", help="print JSON")


def run(args) -> int:
    from ffad_opt.commands._common import airspeed_fps, finite, load, parse_assignments, parse_names, print_json
    from ffad_opt.eom import build_model
    from ffad_opt.errors import InputError
    from ffad_opt.trim import Trimmer

    V = airspeed_fps(args)
    finite(args.altitude_ft, "--altitude-ft"); finite(args.gamma_deg, "--gamma-deg")
    if not args.optimal:
        for opt, val in (("--surfaces", args.surfaces), ("--bounds-deg", args.bounds_deg)):
            if val is not None:
                raise InputError(f"{opt} applies to an optimal trim only; add --optimal min-drag|min-deflection")
    elif args.control is not None:
        raise InputError("--control applies to the elevator trim, not to --optimal (choose the free surfaces "
                         "with --surfaces)")
    vehicle = load(args)
    trimmer = Trimmer(build_model(vehicle), args.control or vehicle.elevator)
    if args.optimal:
        bounds = None
        if args.bounds_deg:
            try:
                lo, hi = (float(t) for t in args.bounds_deg.split(":"))
            except ValueError:
                raise InputError(f"--bounds-deg {args.bounds_deg!r} is not LO:HI in degrees") from None
            bounds = (lo, hi)
        fixed = parse_assignments(args.fix, "--fix")
        if args.surfaces is None:   # all of the vehicle's surfaces, less the fixed ones
            surfaces = tuple(s for s in vehicle.surfaces if s not in fixed)
        else:
            surfaces = parse_names(args.surfaces, "--surfaces")
        op = trimmer.optimal(args.altitude_ft, V, surfaces, args.optimal, bounds, args.gamma_deg, fixed_deg=fixed)
    else:
        op = trimmer.trim(args.altitude_ft, V, args.gamma_deg, parse_assignments(args.fix, "--fix"))
    d = op.as_dict()
    if args.json:
        print_json(d)
        return 0
    print(f"{'FFAD' if str(d['vehicle']).startswith('ffad') else str(d['vehicle']).capitalize()} trim ({d['vehicle']}): {d['altitude_ft']:g} ft, {d['airspeed_fps']:.3f} ft/s "
          f"({d['airspeed_kt']:.2f} kt TAS), gamma {d['gamma_deg']:g} deg, qbar {d['dynamic_pressure_psf']:.4f} psf")
    print(f"  alpha_deg   {d['alpha_deg']:10.4f}")
    print(f"  theta_deg   {d['theta_deg']:10.4f}")
    for s, v in d["controls_deg"].items():
        mark = "  (trim)" if s in d["trim_controls"] else "  (fixed)" if s in d.get("fixed_deg", {}) else ""
        print(f"  {s}_deg  {v:10.4f}{mark}")
    print(f"  thrust_lbf  {d['thrust_lbf']:10.5f}   (C_T {d['thrust_coef']:.6f})")
    print(f"  drag_lbf    {d['drag_lbf']:10.5f}")
    for i, e in enumerate(d["eta"], 1):
        print(f"  eta{i}        {e:10.3e}")
    if "objective" in d:
        print(f"  objective {d['objective']}: {d['objective_value']:.6g}  (IPOPT: {d['ipopt_status']})")
        for w in d.get("warnings", []):
            print(f"  note: {w}")
    print("  residuals: " + ", ".join(f"{k} {v:.1e}" for k, v in d["residuals"].items()))
    print(f"  residual_norm {d['residual_norm']:.2e}")
    return 0
