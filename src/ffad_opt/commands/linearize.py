"""``ffad-opt linearize``: the paper's 10-state (or 4-state rigid) linear model at trim."""
from __future__ import annotations

HELP = "linearise at trim: state space, modes, transfer functions (paper shorthand), Bode/step plots"


def add_arguments(p) -> None:
    p.add_argument("--altitude-ft", type=float, required=True, help="altitude, ft")
    from ffad_opt.commands._common import add_airspeed

    add_airspeed(p)
    p.add_argument("--gamma-deg", type=float, default=0.0, help="flight-path angle of the trim, deg (default 0: level)")
    p.add_argument("--model", choices=("full", "rigid"), default="full",
                   help="full: rigid + 3 elastic modes (Eqn 7); rigid: undeformed vehicle (Eqn 1)")
    p.add_argument("--residualize", default="", metavar="MODES", help="modes to residualize, e.g. 1,2,3 (Eqns 11-13)")
    p.add_argument("--truncate", default="", metavar="MODES", help="modes to truncate, e.g. 2,3")
    p.add_argument("--tf", action="append", metavar="OUTPUT/INPUT",
                   help="transfer function(s) to print and plot, from the negative input as in the paper, "
                        "gains per deg of input (default theta and a_plunge from the vehicle's elevator, delta3)")
    p.add_argument("--out", metavar="FILE", help="write the model to FILE.json or FILE.mat")
    p.add_argument("--force", action="store_true", help="overwrite existing --out / --plot files")
    p.add_argument("--plot", metavar="DIR",
                   help="write a Bode and a step-response plot of each --tf of the chosen model "
                        "(--model/--residualize/--truncate) to DIR as PNG: bode_OUTPUT_INPUT.png, step_OUTPUT_INPUT.png")
    p.add_argument("--coefficients", action="store_true",
                   help="also print the static-elastic adjusted coefficients at this condition (Table 7, Eqn 13)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a vehicle parameter")
    p.add_argument("--json", action="store_true", help="print JSON")


def build(args, vehicle=None):
    from ffad_opt import reduce
    from ffad_opt.commands._common import airspeed_fps, finite, load, parse_modes
    from ffad_opt.eom import build_model
    from ffad_opt.errors import InputError
    from ffad_opt.linearize import Linearizer

    finite(args.altitude_ft, "--altitude-ft"); finite(args.gamma_deg, "--gamma-deg")
    V = airspeed_fps(args)
    vehicle = load(args) if vehicle is None else vehicle
    res = parse_modes(args.residualize, "--residualize", vehicle.n_modes)
    tru = parse_modes(args.truncate, "--truncate", vehicle.n_modes)
    if args.model == "rigid" and (res or tru):
        raise InputError("--residualize/--truncate apply to --model full (the rigid model has no modes)")
    L = Linearizer(build_model(vehicle))
    op = L.trimmer.trim(args.altitude_ft, V, args.gamma_deg)
    full = L.linearize(op)
    lm = reduce.rigid(full) if args.model == "rigid" else reduce.reduce(full, res, tru)
    return vehicle, op, full, lm


def _tf_specs(args, el: str, vehicle=None) -> list[tuple[str, str]]:
    from ffad_opt.eom import FFAD_LAYOUT, layout_of
    from ffad_opt.errors import InputError
    from ffad_opt.linearize import linear_outputs

    lay = FFAD_LAYOUT if vehicle is None else layout_of(vehicle)
    LINEAR_OUTPUTS, INPUT_NAMES = linear_outputs(lay), lay.input_names  # noqa: N806

    specs = []
    for spec in args.tf or [f"theta/{el}", f"a_plunge/{el}"]:
        if "/" not in spec:
            raise InputError(f"--tf {spec!r} is not OUTPUT/INPUT (e.g. theta/delta3)")
        o, i = (t.strip() for t in spec.split("/", 1))
        for kind, name, names in (("output", o, LINEAR_OUTPUTS), ("input", i, INPUT_NAMES)):
            if name not in names:
                raise InputError(f"--tf {spec!r}: unknown {kind} {name!r}; {kind}s are {', '.join(names)}")
        specs.append((o, i))
    return specs


def run(args) -> int:
    import dataclasses
    import json
    from pathlib import Path

    from ffad_opt import modes as modal
    from ffad_opt import transfer
    from ffad_opt.commands._common import load, outputs, print_json
    from ffad_opt.errors import InputError
    from ffad_opt.units import per_deg

    vehicle = load(args)
    files = outputs(args, *vehicle.files)
    specs = _tf_specs(args, vehicle.elevator, vehicle)
    if args.out:
        if Path(args.out).suffix not in (".json", ".mat"):
            raise InputError(f"--out {args.out!r}: use a .json or .mat file name")
        files.check(args.out, "--out")
    plot_files = []
    if args.plot:
        pdir = Path(args.plot)
        if pdir.exists() and not pdir.is_dir():
            raise InputError(f"--plot {args.plot!r}: cannot create the directory (a file of that name exists)")
        for o, i in specs:
            for kind in ("bode", "step"):
                path = pdir / f"{kind}_{o}_{i}.png"
                plot_files.append((kind, o, i, files.check(path, "--plot", make_dirs=True)))
    vehicle, op, full, lm = build(args, vehicle)
    tfs = []
    for o, i in specs:
        tf = transfer.siso(*lm.siso(o, i, -1.0), output=o, input=i)
        factor, unit = per_deg(lm.output_units[lm.index("output", o)], lm.input_units[lm.index("input", i)])
        tf = dataclasses.replace(tf, gain=tf.gain * factor)
        tfs.append({"output": o, "input": f"-{i}", "unit": unit, "shorthand": tf.shorthand(),
                    "gain": tf.gain, "zeros": [[z.real, z.imag] for z in tf.zeros],
                    "poles": [[p.real, p.imag] for p in tf.poles], "_factor": factor})
    ms = modal.modes(lm)
    d = lm.to_dict()
    d["modes"] = ms
    d["transfer_functions"] = [{k: v for k, v in t.items() if k != "_factor"} for t in tfs]
    d["trim"] = op.as_dict()
    if args.coefficients:
        from ffad_opt.calibrate import static_elastic_coefficients

        d["static_elastic_coefficients_per_rad"] = static_elastic_coefficients(vehicle, op.altitude_ft,
                                                                             op.airspeed_fps)
    with files.writing() as w:
        if args.out:
            if Path(args.out).suffix == ".json":
                w.add(args.out, json.dumps(d, indent=2, allow_nan=False) + "\n", "--out")
            else:
                w.add(args.out, lambda tmp: _savemat(tmp, lm, op), "--out")
        if plot_files:
            from ffad_opt import plots

            title = lm.description
            for kind, o, i, path in plot_files:
                t = next(t for t in tfs if t["output"] == o and t["input"] == f"-{i}")
                if kind == "bode":
                    w.add(path, lambda tmp, o=o, i=i, t=t: plots.bode(
                        {lm.description: lm}, o, i, tmp, units=t["unit"], scale=t["_factor"], title=title),
                        "--plot", make_dirs=True)
                else:
                    w.add(path, lambda tmp, o=o, i=i, t=t: plots.step(
                        {lm.description: lm}, o, i, tmp, scale=t["_factor"], title=title,
                        ylabel=f"{o} ({t['unit'].rsplit('/deg', 1)[0]}) per deg of -{i}"
                        if t["unit"].endswith("/deg") else f"{o} ({t['unit']}) per unit -{i}"),
                        "--plot", make_dirs=True)
    if args.json:
        print_json(d)
        return 0
    print(f"{lm.description}: {len(lm.states)} states ({', '.join(lm.states)})")
    print(f"inputs {', '.join(f'{n} [{u}]' for n, u in zip(lm.inputs, lm.input_units))} "
          "(state-space matrices per rad; transfer functions below per deg)")
    print("modes:")
    for m in ms:
        if m["oscillatory"]:
            print(f"  {m['name']:22s} [zeta {m['damping']:+.3f}, wn {m['frequency_radps']:8.3f} rad/s]  {m['frequency_hz']:7.3f} Hz")
        else:
            print(f"  {m['name']:22s} root {m['eigenvalue'][0]:+.4f} 1/s")
    print("transfer functions (paper shorthand: K [a] = (s+a), [zeta,wn] with wn in rad/s; root-locus gain K):")
    for t in tfs:
        print(f"  {t['output']}/{t['input']} ({t['unit']}): {t['shorthand']}")
    if args.coefficients:
        print("static-elastic adjusted coefficients (per rad; q and alphadot per cbar/2V), rigid -> adjusted:")
        for k, v in d["static_elastic_coefficients_per_rad"].items():
            print(f"  {k:12s} {vehicle.params[k]:10.4f} -> {v:10.4f}")
    if args.out:
        print(f"wrote {args.out}")
    if args.plot:
        print(f"wrote {len(plot_files)} plots to {args.plot}/: {', '.join(p.name for *_, p in plot_files)}")
    return 0


def _savemat(path, lm, op) -> None:
    import numpy as np
    import scipy.io

    obj = lambda names: np.array(list(names), dtype=object)  # noqa: E731
    scipy.io.savemat(path, {"A": lm.A, "B": lm.B, "C": lm.C, "D": lm.D,
                            "states": obj(lm.states), "inputs": obj(lm.inputs),
                            "outputs": obj(lm.outputs), "state_units": obj(lm.state_units),
                            "input_units": obj(lm.input_units), "output_units": obj(lm.output_units),
                            "altitude_ft": op.altitude_ft, "airspeed_fps": op.airspeed_fps,
                            "gamma_deg": op.as_dict()["gamma_deg"],
                            "vehicle": op.vehicle, "description": lm.description})
