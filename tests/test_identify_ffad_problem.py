"""The FFAD identification-problem assembly (identify/models/aeroelastic/problem.py) that `ffad-opt identify`
calls: free set, start values, bounds, dropped outputs and estimated initial states."""
from pathlib import Path

import pytest

from ffad_opt.errors import IdentificationError
from ffad_opt.identify.models.aeroelastic.problem import DEFAULT_FREE, assemble_ffad_problem, use_jit
from ffad_opt.identify.problem_files.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
SPEC = load_problem(ROOT / "problems" / "ffad-identify.toml")
ALL = ("airspeed", "alpha", "theta", "q", "az", "altitude")


def test_default_problem_takes_vehicle_start_values_and_file_bounds():
    p = assemble_ffad_problem(ALL, SPEC)
    assert p.free == SPEC.free and p.outputs == ALL and p.notes == ()
    assert p.start == {} and p.fixed == {}          # implicit problem: the vehicle's values
    assert p.bounds["CL_alpha"] == (1.0, 10.0) and p.bounds["Cm_q"] == (-20.0, 0.0)
    assert p.estimate_x0 == ("V", "h") and p.output_bias == ()
    assert p.n_theta == len(SPEC.free) + 2


def test_explicit_problem_gives_start_values():
    p = assemble_ffad_problem(ALL, SPEC, explicit=True)
    assert p.start["CL_alpha"] == 4.074 and p.start["Cm_q"] == -3.83


def test_missing_channels_are_dropped_with_a_note_and_their_x0_not_estimated():
    p = assemble_ffad_problem(("alpha", "theta", "q", "az", "airspeed"), SPEC)
    assert p.outputs == ("airspeed", "alpha", "theta", "q", "az")
    assert p.notes == ("not in the log, not fitted: altitude",)
    assert p.estimate_x0 == ("V",)                  # h is measured by the absent altitude
    assert "altitude" not in p.weights


def test_overrides_and_no_problem_file():
    p = assemble_ffad_problem(ALL, None, free=("Cm_alpha",), outputs=("q", "theta"))
    assert p.free == ("Cm_alpha",) and p.outputs == ("q", "theta") and p.estimate_x0 == ()
    assert assemble_ffad_problem(ALL, None).free == DEFAULT_FREE
    with pytest.raises(IdentificationError, match="unknown parameter name 'Cm_alfa'"):
        assemble_ffad_problem(ALL, SPEC, free=("Cm_alfa",))
    with pytest.raises(IdentificationError, match="unknown output name 'pitch'"):
        assemble_ffad_problem(ALL, SPEC, outputs=("pitch",))


def test_jit_choice():
    assert use_jit("on", 10, 1) and not use_jit("off", 10**6, 10)
    assert use_jit("auto", 3001, 5) and not use_jit("auto", 3000, 5)   # 15000 samples x columns


# ------------------------------------------------------------------------------------------
# several logs at different speeds: aeroelastic parameters (modal frequency, damping, Table 5)
# ------------------------------------------------------------------------------------------
def _flight_log(sim_result):
    import numpy as np

    from ffad_opt.flightlog import FlightLog, parse_column

    ch = {}
    for col, vals in sim_result.log.items():
        if col != "time_s":
            name, _, factor = parse_column(col)
            ch[name] = np.asarray(vals) * factor
    return FlightLog(sim_result.log["time_s"], ch)


def test_several_logs_recover_modal_frequency_damping_and_table5_coefficient(ffad):
    """Oracle: logs simulated with known truth values (C_Q1_alpha +15 %, zeta1 -30 %, omega1
    -5 %, sensor noise, no turbulence) at 36 and 43 KTAS; the joint estimate from the default
    vehicle must land within 4 Cramer-Rao errors of the truth (white noise: the bound is the
    estimator's spread), and joining the logs must shrink every error below the first log's."""
    import numpy as np

    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs, parameter_units
    from ffad_opt.simulate import simulate
    from ffad_opt.units import KT_TO_FPS

    v = ffad.vehicle
    truth = {"C_Q1_alpha": v.params["C_Q1_alpha"] * 1.15, "zeta1": v.params["zeta1"] * 0.7,
             "omega1": v.params["omega1"] * 0.95}
    free = tuple(truth)
    logs, sim = [], None
    for k, kt in enumerate((36.0, 43.0)):
        r = simulate(3000.0, kt * KT_TO_FPS, "multisine", ("delta2", "delta3", "delta4"), 1.0, 6.0, 50.0,
                     vehicle=v, overrides=truth, noise=True, seed=11 + k, simulator=sim, start_s=0.5)
        sim = r.info["simulator"]
        logs.append(_flight_log(r))
    both = identify_ffad_logs(logs, v, free=free, jit="off")
    one = identify_ffad_logs(logs[:1], v, free=free, jit="off")
    res = both.result
    assert res.converged
    assert both.segment_names == ("log1", "log2")
    assert res.names == free + ("x0_V[log1]", "x0_h[log1]", "x0_V[log2]", "x0_h[log2]")
    for i, n in enumerate(free):
        assert abs(res.values[i] - truth[n]) < 4 * res.stderr[i], (n, res.values[i], truth[n], res.stderr[i])
        assert res.stderr[i] < one.result.stderr[i]
    # the covariance pair the JSON reports (Cramer-Rao and colour-corrected) is square over all names
    assert res.covariance.shape == res.covariance_corrected.shape == (len(res.names),) * 2
    # white noise: the colour correction stays near 1 (diagnostics module's own criterion 0.9-1.1 on
    # long records; these 6 s logs are short, so 0.8-1.25)
    f = res.stderr_corrected[:3] / res.stderr[:3]
    assert np.all((f > 0.8) & (f < 1.25)), f
    units = parameter_units(v)
    assert units["omega1"] == "rad/s" and units["zeta1"] == "-" and units["C_Q1_alpha"] == "-"


def test_several_logs_refuse_bad_input(ffad):
    import numpy as np

    from ffad_opt.flightlog import FlightLog
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs

    t = np.arange(200) * 0.02
    ch = {"airspeed": np.full(200, 67.5), "alpha": np.full(200, 0.05), "q": np.zeros(200),
          "altitude": np.full(200, 3000.0), "delta3": np.zeros(200)}
    log = FlightLog(t, ch)
    with pytest.raises(IdentificationError, match="no thrust channel"):
        identify_ffad_logs([log, log], ffad.vehicle, free=("zeta1",), jit="off")
    with pytest.raises(IdentificationError, match="omega9"):
        identify_ffad_logs([log, log], ffad.vehicle, free=("omega9",), jit="off")
    with pytest.raises(IdentificationError, match="only vehicle parameters"):
        identify_ffad_logs([log, log], ffad.vehicle, free=("thrust_offset",), jit="off")
