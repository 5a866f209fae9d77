"""A simulated envelope-expansion campaign: a truth vehicle and its subcritical flight logs.

The truth's aeroelastic data differ from the default vehicle's (issue 8's suggested changes,
:data:`TRUTH_FACTORS`: ``C_Q1_alpha`` +15 %, ``zeta1`` -30 %, ``omega1`` -5 %), so that the
default model mispredicts the truth's body-freedom flutter (BFF) speed by about 1.8 kt.  The
logs are flown below the truth's BFF at one altitude (default 3000 ft; 36, 40 and 43 KTAS):
a multisine on ``delta2..delta4`` (orthogonal signals) from level trim, light Dryden
turbulence, sensor noise, structural accelerometers (:func:`ffad_opt.simulate.simulate`).

Seeds: log ``k`` of the campaign with seed ``s`` uses the integer drawn from
``SeedSequence(s, spawn_key=(k,))`` (:func:`ffad_opt.distributed.task_seed`) for its noise and
turbulence, so campaigns are reproducible and independent of how they are scheduled.

:func:`truth_flutter` gives the truth's (or any vehicle's) BFF/BT speed and frequency at the
campaign altitude, the reference the predictions are scored against.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ffad_opt.errors import InputError
from ffad_opt.units import KT_TO_FPS

__all__ = ["DEFAULT_FREE", "TRUTH_FACTORS", "CampaignSpec", "campaign_logs", "flight_log", "coverage_task", "log_seed", "log_stems", "predict_campaign",
           "simulate_campaign", "truth_flutter", "truth_vehicle", "write_campaign"]

TRUTH_FACTORS = {"C_Q1_alpha": 1.15, "zeta1": 0.70, "omega1": 0.95}
"""Truth = default x factor (issue 8 acceptance: C_Q1_alpha +15 %, zeta1 -30 %, omega1 -5 %)."""


@dataclass(frozen=True)
class CampaignSpec:
    """How a campaign is flown (units in the names)."""

    seed: int = 1
    altitude_ft: float = 3000.0
    speeds_kt: tuple = (36.0, 40.0, 43.0)
    surfaces: tuple = ("delta2", "delta3", "delta4")
    amplitude_deg: float = 1.5
    duration_s: float = 20.0
    rate_hz: float = 50.0
    f0_hz: float = 0.2
    f1_hz: float = 8.0
    turbulence_sigma_fps: float = 1.0
    """light turbulence for a 10 ft, 12 lb UAV (assumed: sigma_w 1 ft/s, gust alpha ~1 deg at 40 kt)"""
    noise_scale: float = 1.0
    structural_sensors: bool = True
    base_vehicle: str = "ffad"
    truth_factors: dict = field(default_factory=lambda: dict(TRUTH_FACTORS))

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"campaign seed {self.seed!r} must be a non-negative integer")
        if not self.speeds_kt or any(not (math.isfinite(v) and v > 0) for v in self.speeds_kt):
            raise InputError(f"campaign speeds {self.speeds_kt!r} kt must be positive")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["speeds_kt"] = list(self.speeds_kt)
        d["surfaces"] = list(self.surfaces)
        return d


def truth_vehicle(spec: CampaignSpec, base=None):
    """The campaign's truth: the base vehicle with ``truth_factors`` applied (named ``<base>-campaign-truth``)."""
    from ffad_opt.vehicle import load_vehicle

    veh = base if base is not None else load_vehicle(spec.base_vehicle)
    unknown = [n for n in spec.truth_factors if n not in veh.params]
    if unknown:
        raise InputError(f"truth factors name unknown vehicle parameter(s) {', '.join(unknown)}")
    changes = {n: veh.params[n] * float(f) for n, f in spec.truth_factors.items()}
    truth = veh.with_params(changes, note="campaign truth: " + ", ".join(
        f"{n} x {f:g}" for n, f in spec.truth_factors.items()))
    return replace(truth, name=f"{veh.name}-campaign-truth")


def log_seed(seed: int, k: int) -> int:
    """Integer noise/turbulence seed of log ``k`` of the campaign with ``seed``."""
    from ffad_opt.distributed import task_seed

    return int(task_seed(seed, k).generate_state(1)[0])


def simulate_campaign(spec: CampaignSpec, truth=None, simulator=None) -> list:
    """The campaign's logs (:class:`ffad_opt.simulate.SimulationResult`, flight order)."""
    from ffad_opt.eom import build_model
    from ffad_opt.simulate import GustModel, Simulator, simulate

    truth = truth if truth is not None else truth_vehicle(spec)
    if simulator is None:                       # one model build for all logs
        model = build_model(truth)
        simulator = Simulator(GustModel.of(model) if spec.turbulence_sigma_fps > 0 else model, spec.rate_hz)
    out = []
    for k, kt in enumerate(spec.speeds_kt):
        res = simulate(spec.altitude_ft, kt * KT_TO_FPS, "multisine", spec.surfaces, spec.amplitude_deg,
                       spec.duration_s, spec.rate_hz, vehicle=truth, f0_hz=spec.f0_hz, f1_hz=spec.f1_hz,
                       noise=spec.noise_scale > 0, noise_scale=spec.noise_scale, seed=log_seed(spec.seed, k),
                       structural_sensors=spec.structural_sensors, turbulence_sigma_fps=spec.turbulence_sigma_fps,
                       simulator=simulator)
        out.append(res)
    return out


def flight_log(result):
    """One result of :func:`simulate_campaign` (a simulated log) as a
    :class:`~ffad_opt.flightlog.FlightLog` in model units (what reading its written CSV gives)."""
    from ffad_opt.flightlog import FlightLog, parse_column

    ch = {}
    for col, vals in result.log.items():
        if col != "time_s":
            name, _, factor = parse_column(col)
            ch[name] = np.asarray(vals) * factor
    return FlightLog(result.log["time_s"], ch, metadata=dict(result.metadata))


def campaign_logs(spec: CampaignSpec, truth=None) -> list:
    """The logs of :func:`simulate_campaign` as :class:`~ffad_opt.flightlog.FlightLog` s
    (:func:`flight_log`), without writing them."""
    return [flight_log(r) for r in simulate_campaign(spec, truth)]


def truth_flutter(vehicle, altitude_ft: float, speed_range_kt=(30.0, 120.0)) -> dict:
    """{'eta1': {...}, 'eta2': {...}}: BFF and BT (speed KTAS/KEAS/ft/s, frequency rad/s) at ``altitude_ft``."""
    from ffad_opt.flutter import flutter_boundary

    res = flutter_boundary(vehicle, [float(altitude_ft)], speed_range_kt)
    return {p.genesis_mode: {"branch": p.branch, "speed_ktas": p.speed_ktas, "speed_keas": p.speed_keas,
                             "speed_fps": p.speed_fps, "frequency_radps": p.frequency_radps}
            for p in res.points}


def log_stems(spec: CampaignSpec) -> list[str]:
    """File stems of the campaign's logs (``campaign_3000ft_40kt``), in flight order; two logs
    whose names coincide (``--speeds-kt 40,40``) are refused in one line."""
    stems = [f"campaign_{spec.altitude_ft:g}ft_{kt:g}kt" for kt in spec.speeds_kt]
    for k, stem in enumerate(stems):
        if stem in stems[:k]:
            first = stems.index(stem)
            raise InputError(f"campaign speeds {', '.join(f'{v:g}' for v in spec.speeds_kt)} kt: logs {first + 1} "
                             f"and {k + 1} ({spec.speeds_kt[first]:g} and {spec.speeds_kt[k]:g} kt) would both be "
                             f"written to {stem}.csv; give distinct speeds")
    return stems


def write_campaign(spec: CampaignSpec, outdir, force: bool = False, option: str = "OUTDIR") -> dict:
    """Write the logs (CSV + JSON sidecar each) and ``campaign.json`` into ``outdir``.

    ``campaign.json``: the spec, the log files in flight order, the truth's parameter changes and
    its BFF/BT at the campaign altitude, and the default (base) vehicle's prediction.

    Files go through the commands' writer (:class:`ffad_opt.output_files.OutputFiles`): every
    target is checked before the simulation (an existing file needs ``force``; the base
    vehicle's files are never overwritten; ``outdir`` must be creatable and writable), then all
    are staged and moved into place together, so an error or Ctrl-C leaves nothing half-written
    and removes ``outdir`` again when this call created it.  ``option``: how the messages name
    the place.
    """
    from ffad_opt.output_files import OutputFiles
    from ffad_opt.vehicle import load_vehicle

    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise InputError(f"{outdir}: exists and is not a directory")
    stems = log_stems(spec)
    base = load_vehicle(spec.base_vehicle)
    truth = truth_vehicle(spec, base)
    writes = OutputFiles(force=force, reads=base.files)
    targets = [outdir / f"{s}.{e}" for s in stems for e in ("csv", "json")] + [outdir / "campaign.json"]
    for f in targets:
        writes.check(f, option, make_dirs=True)
    logs = simulate_campaign(spec, truth)
    files = [{"log": f"{stem}.csv", "sidecar": f"{stem}.json", "airspeed_kt": kt, "seed": res.seed}
             for kt, stem, res in zip(spec.speeds_kt, stems, logs)]
    manifest = {
        "spec": spec.as_dict(),
        "logs": files,
        "truth": {"vehicle": truth.name, "base": base.name,
                  "changes": {n: {"base": base.params[n], "truth": truth.params[n], "factor": f}
                              for n, f in spec.truth_factors.items()},
                  "flutter": truth_flutter(truth, spec.altitude_ft)},
        "default_prediction": {"vehicle": base.name, "flutter": truth_flutter(base, spec.altitude_ft)},
    }
    with writes.writing() as w:   # staged, then moved into place together
        for stem, res in zip(stems, logs):
            w.add(outdir / f"{stem}.csv", res.write, option, make_dirs=True)
            w.add(outdir / f"{stem}.json", json.dumps(res.provenance(), indent=2, default=float) + "\n", option,
                  make_dirs=True)
        w.add(outdir / "campaign.json", json.dumps(manifest, indent=2) + "\n", option, make_dirs=True)
    return manifest


DEFAULT_FREE = ("C_Q1_alpha", "zeta1", "omega1")
"""Parameters the campaign's identification estimates (the ones the truth changes)."""


def predict_campaign(spec: CampaignSpec, free=DEFAULT_FREE, confidence: float = 0.95,
                     covariance: str = "corrected", truth_bff=None, method: str | None = None) -> dict:
    """Fly the campaign (simulate), identify ``free`` jointly from all its logs, predict the BFF at
    the campaign altitude with its delta-method interval, and score it against the truth.

    The logs go through the CSV format (written to and read back from a temporary directory),
    as a flight-test team's would.  Returns a JSON-able dict: seed, estimates and standard
    errors, predicted BFF speed and interval (KTAS), truth BFF, error, whether the interval covers
    the truth, and the seconds spent simulating and predicting (identification included).
    ``method``: the identification method (``"oem"`` / ``"fem"``; default ``"fem"`` when the
    campaign has turbulence, else ``"oem"``).
    """
    import tempfile
    import time

    from ffad_opt.flightlog import read_log
    from ffad_opt.flutter.uncertainty import identified_from_result, uncertain_boundary
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs
    from ffad_opt.vehicle import load_vehicle

    t0 = time.perf_counter()
    base = load_vehicle(spec.base_vehicle)
    truth = truth_vehicle(spec, base)
    sims = simulate_campaign(spec, truth)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        logs = []
        for kt, res in zip(spec.speeds_kt, sims):
            path = Path(tmp) / f"campaign_{spec.altitude_ft:g}ft_{kt:g}kt.csv"
            res.write(path)
            logs.append(read_log(path))
        t2 = time.perf_counter()
        method = method or ("fem" if spec.turbulence_sigma_fps > 0 else "oem")
        r = identify_ffad_logs(logs, base, free=tuple(free), method=method)
    ident = identified_from_result(r.result, base.name, covariance, source=f"campaign seed {spec.seed}")
    from ffad_opt.eom import build_model
    from ffad_opt.flutter import FlutterSolver

    solver = FlutterSolver(build_model(base.with_params(dict(zip(ident.names, ident.estimates)), note="identified")))
    res = solver.boundary([spec.altitude_ft])
    ub = uncertain_boundary(solver, res, ident, confidence)
    t3 = time.perf_counter()
    bff = [(p, iv) for p, iv in zip(res.points, ub.intervals) if p.genesis_mode == "eta1"]
    tb = truth_bff if truth_bff is not None else truth_flutter(truth, spec.altitude_ft)["eta1"]["speed_ktas"]
    out = {"seed": spec.seed, "method": method, "estimates": dict(zip(ident.names, map(float, ident.estimates))),
           "stderr": dict(zip(ident.names, map(float, ident.stderr))), "covariance": ident.kind,
           "converged": bool(r.result.converged), "truth_bff_ktas": float(tb),
           "simulate_s": t1 - t0, "predict_s": t3 - t2 + (t2 - t1), "identify_s": r.result.elapsed}
    if bff:
        p, iv = min(bff, key=lambda q: q[0].speed_fps)
        lo, hi = iv.speed_ktas_interval
        out.update({"bff_ktas": p.speed_ktas, "bff_ktas_interval": [lo, hi], "bff_ktas_stderr": iv.speed_ktas_stderr,
                    "bff_radps": p.frequency_radps, "error_kt": p.speed_ktas - tb, "covered": bool(lo <= tb <= hi)})
    else:
        out.update({"bff_ktas": None, "bff_ktas_interval": None, "error_kt": None, "covered": False})
    return out


def coverage_task(index: int, spec: CampaignSpec, free=DEFAULT_FREE, confidence: float = 0.95,
                  covariance: str = "corrected", study_seed: int = 0, truth_bff=None,
                  method: str | None = None) -> dict:
    """Campaign ``index`` of a coverage study (a Dask task): ``spec`` with the campaign seed
    :func:`log_seed` (``study_seed``, ``index``), i.e. keyed by the task index, never the worker."""
    s = replace(spec, seed=log_seed(study_seed, index))
    out = predict_campaign(s, free, confidence, covariance, truth_bff, method)
    out["index"] = int(index)
    return out
