"""Structure choice (``--auto-structure``, ``ffad_opt.identify.models.aeroelastic.structure_choice``): how often the
likelihood-ratio forward selection chooses the element the truth has, how well it recovers
it, and how often it adds an element to the true model (seeded).

Each run simulates one FFAD log (3000 ft, 60 ft/s, 10 s orthogonal multisine on delta2..4 of
2 deg, sensor noise, the four structural accelerometers, no turbulence, surface *commands*
logged: the log says ``# surface_columns: commands``) and identifies ``C_Q1_alpha, zeta1,
omega1`` (output error) with the structure choice over the six candidates (``servo_tau_s``,
``input_delay_s``, ``output_delay_{body,structural}_s``, ``sensor_filter_{body,structural}_hz``).

* ``servo``: the truth has ``servo_tau_s = 0.02``; printed: the fraction of runs that chose
  exactly ``servo_tau_s``, and of those the fraction whose estimate is within 1.96 of its
  Cramer-Rao standard errors of 0.02 (the choice as ``--auto-structure`` makes it: it stops
  when the verdict with the chosen elements is adequate).
* ``true``: the truth has no element; the choice is run with ``always`` (candidates tried even
  when the adequacy verdict passes), so the figure is the false-choice rate of the test itself;
  also printed how often the adequacy gate would have started the choice at all (the false
  choice rate of ``--auto-structure`` is at most the smaller of both).

Final line ``false_choice_rate: X`` (the ``true`` runs that added any element; the design
level is 1 % per round, Bonferroni over the candidates).

Runs: 7 fits each (the first, six candidates), 10-60 s per fit on the shared 2-core machine.

Usage: python bench/structure_choice.py [--runs 10] [--servo-runs 5] [--seed 0]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

FREE = ("C_Q1_alpha", "zeta1", "omega1")


def one(truth: dict, seed: int, tmp: Path, always: bool):
    from ffad_opt.flightlog import read_log
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs
    from ffad_opt.identify.core.adequacy import ffad_adequacy
    from ffad_opt.identify.models.aeroelastic.structure_choice import candidates, choose_structure
    from ffad_opt.simulate import simulate
    from ffad_opt.vehicle import load_vehicle

    veh = load_vehicle("ffad")
    res = simulate(3000, 60, "multisine", ("delta2", "delta3", "delta4"), 2.0, 10.0, 50.0, noise=True, seed=seed,
                   structural_sensors=True, overrides={"servo_tau_s": 0.0, **truth})
    # the surface columns are commands also when the truth has no element (commands = deflections)
    res.metadata["surface_columns"] = "commands"
    path = tmp / f"log_{seed}.csv"
    res.write(path)
    lg = read_log(path)
    assert lg.metadata.get("surface_columns") == "commands"
    sims: dict = {}

    def fit(free):
        return identify_ffad_logs([lg], veh, free=free, simulators=sims)

    first = fit(FREE)
    verdict = ffad_adequacy(first, {}, reference=veh.params)
    cands = candidates(True, first.result.outputs, FREE, veh.timing)
    _, ch = choose_structure(fit, FREE, cands, first=first, adequacy_of=lambda r: ffad_adequacy(r, {}, reference=veh.params),
                             always=always)
    return verdict.adequate, ch


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="runs with the true model (default 10)")
    ap.add_argument("--servo-runs", type=int, default=5, help="runs with servo_tau_s = 0.02 s (default 5)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        right = covered = 0
        for i in range(args.servo_runs):
            ok, ch = one({"servo_tau_s": 0.02}, 1000 * args.seed + i, tmp, False)
            hit = ch.chosen == ("servo_tau_s",)
            right += hit
            v, s = ch.estimates.get("servo_tau_s", (None, None))
            cov = hit and abs(v - 0.02) <= 1.96 * s
            covered += cov
            print(f"servo run {i}: adequate before {ok}; chosen {list(ch.chosen)}; "
                  + (f"servo_tau_s {v:.5f} +- {s:.5f} s" if v is not None else "") + f" ({time.perf_counter() - t0:.0f} s)",
                  flush=True)
        false = gate = 0
        lr_max = []
        for i in range(args.runs):
            ok, ch = one({}, 1000 * args.seed + 500 + i, tmp, True)
            gate += not ok
            false += bool(ch.chosen)
            lr_max.append(max(c.lr for c in ch.tried if c.round == 1))
            print(f"true run {i}: adequate {ok}; chosen {list(ch.chosen)}; largest round-1 LR {lr_max[-1]:.2f} "
                  f"(threshold {ch.tried[0].threshold:.2f}) ({time.perf_counter() - t0:.0f} s)", flush=True)
    if args.servo_runs:
        print(f"servo 0.02 s: chose exactly servo_tau_s in {right}/{args.servo_runs}; estimate within 1.96 "
              f"stderr in {covered}/{right}")
    if args.runs:
        print(f"true model: adequacy gate failed (choice started) in {gate}/{args.runs}; the test added an "
              f"element in {false}/{args.runs} (always tried)")
        print(f"false_choice_rate: {false / args.runs:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
