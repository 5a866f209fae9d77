"""Filter error over several records (``identify/methods/filter_error/segments.py``) and for several FFAD
logs (``identify_ffad_logs(method="fem")``, ``ffad-opt identify A B --method fem``).

Oracles: the exact innovation sensitivities of the segmented problem (common parameters,
``F``, per-log equilibrium initial state and gust state, per-log gain) against central
differences of the filter runs (the equilibrium x0 and the gain recomputed at every perturbed
theta, same R); parameter recovery from short simulated turbulent campaigns with known truth
(within 4 standard errors: short logs, few-sigma noise); the CLI's JSON contract.  Logs are
short (2-5 s at 50 Hz) to keep the run time small.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from ffad_opt.campaign import CampaignSpec, simulate_campaign, truth_vehicle
from ffad_opt.flightlog import read_log
from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs

FREE = ("C_Q1_alpha", "zeta1", "omega1")


def _logs(tmp_path, duration_s, speeds=(36.0, 43.0), seed=3, turbulence=1.0, sidecars=False):
    spec = CampaignSpec(seed=seed, speeds_kt=speeds, duration_s=duration_s, turbulence_sigma_fps=turbulence)
    paths = []
    for kt, res in zip(spec.speeds_kt, simulate_campaign(spec)):
        p = tmp_path / f"c_{kt:g}kt.csv"
        res.write(p)
        if sidecars:
            p.with_suffix(".json").write_text(json.dumps(res.provenance(), default=float))
        paths.append(p)
    return spec, paths


@pytest.mark.parametrize("gust,riccati", [("dryden", "discrete"), ("dryden", "continuous-discrete"),
                                          ("random-walk", "continuous-discrete")])
def test_segmented_fem_sensitivities_are_exact(tmp_path, ffad, gust, riccati):
    """Both gust forms; the Dryden one's time constant L_w(h)/V and noise gain sqrt(2V/L_w) move
    with the airspeed and altitude states, and its x0_theta enters the equilibrium.  Both gain
    equations: the exactly sampled filter's (the FFAD default; its gain derivatives through the
    Van Loan exponential, the sampled Riccati equation and the measurement-noise fixed point)
    and the book's continuous-discrete one."""
    from ffad_opt.identify.methods.filter_error.segments import segmented_filter_problem

    _, paths = _logs(tmp_path, 2.0)
    ident = identify_ffad_logs([read_log(p) for p in paths], ffad.vehicle, free=FREE, method="fem",
                               max_iter=1, jit="off", outputs=("airspeed", "alpha", "q", "az", "accel_wing_fwd"),
                               gust=gust)
    assert ident.gust == gust
    prob = segmented_filter_problem(ident.problem, {"F12_12": 0.2}, riccati=riccati)
    assert all(p.riccati == riccati for p in prob.parts)
    assert prob.names[:4] == FREE + ("F12_12",)
    gs = "w_gn" if gust == "dryden" else "w_g"
    assert [n for n in prob.names if n.startswith("x0_w_g")] == [f"x0_{gs}[c_36kt]", f"x0_{gs}[c_43kt]"]
    assert ("x0_theta[c_36kt]" in prob.names) == (gust == "dryden")
    prob.reset(R=np.array([0.09, 1.2e-5, 2.7e-5, 0.5, 0.4]))
    theta = prob.start_vector({"F12_12": 0.2, f"x0_{gs}": 0.3})
    Y, dY = prob.simulate_sens(theta)
    # each log has its own gain (own trim condition)
    K0, K1 = (g.K for g in prob.gains(theta))
    assert np.max(np.abs(K0 - K1)) > 1e-3 * np.max(np.abs(K0))
    worst = 0.0
    for j in range(len(theta)):
        h = 1e-6 * max(1.0, abs(theta[j]))
        tp, tm = theta.copy(), theta.copy()
        tp[j] += h
        tm[j] -= h
        fd = (prob.simulate(tp) - prob.simulate(tm)) / (2 * h)
        scale = np.max(np.abs(fd)) + 1e-12
        worst = max(worst, float(np.max(np.abs(dY[:, :, j] - fd)) / scale))
    # central differences are good to ~1e-7 relative here (h^2 truncation and rounding)
    assert worst < 1e-5, worst


def test_fem_from_several_turbulent_logs_recovers_the_truth(tmp_path, ffad):
    spec, paths = _logs(tmp_path, 4.0, speeds=(36.0, 40.0, 43.0), seed=2)
    truth = truth_vehicle(spec, ffad.vehicle)
    logs = [read_log(p) for p in paths]
    fem = identify_ffad_logs(logs, ffad.vehicle, free=FREE, method="fem").result
    assert fem.converged and fem.method == "fem"
    assert "F12_12" in fem.names and fem["F12_12"].value > 0
    for n in FREE:
        z = (fem[n].value - truth.params[n]) / fem[n].stderr_corrected
        assert abs(z) < 4.0, (n, fem[n].value, truth.params[n], z)
    # the innovations are close to white: the colour correction stays small, unlike output error's
    oem = identify_ffad_logs(logs, ffad.vehicle, free=FREE).result
    f_fem = max(fem[n].stderr_corrected / fem[n].stderr for n in FREE)
    f_oem = max(oem[n].stderr_corrected / oem[n].stderr for n in FREE)
    assert f_fem < 0.5 * f_oem and f_oem > 2.0, (f_fem, f_oem)   # measured 1.6 vs 5.4


def test_cli_fem_on_several_ffad_logs(tmp_path, capfd):
    from ffad_opt.cli import main

    _, paths = _logs(tmp_path, 2.0, sidecars=True)
    rc = main(["identify", *map(str, paths), "--method", "fem", "--free", "C_Q1_alpha,zeta1", "--json",
               "--outputs", "airspeed,alpha,q,az,accel_wing_fwd"])
    out = capfd.readouterr().out
    d = json.loads(out)     # the JSON is the only thing on stdout
    assert rc in (0, 3)
    assert d["method"] == "fem"
    units = {p["name"]: p["unit"] for p in d["parameters"]}
    # the Dryden gust (default): F12_12 is sigma_w
    assert units["F12_12"] == "ft/s" and units["x0_w_gn[c_36kt]"] == "ft/s^0.5"
    assert units["x0_theta[c_36kt]"] == "rad"
    assert d["process_noise"] == {"F12_12": {"state_equation": "w_gn_dot", "unit": "ft/s"}}
    assert d["gust"]["model"] == "dryden" and d["gust"]["sigma_w_fps"] > 0
    seg = d["gust"]["segments"]["c_36kt"]
    assert seg["scale_length_ft"] == 1750.0          # MIL-HDBK-1797 above 2000 ft
    assert seg["time_constant_s"] == pytest.approx(1750.0 / 60.76, rel=0.01)   # 36 kt = 60.76 ft/s
    assert set(d["adequacy"]) == {"adequate", "tests"}
    assert [t["name"] for t in d["adequacy"]["tests"]] == [
        "input_cross_correlation", "whiteness", "innovation_rms", "physical_estimates", "convergence"]


def test_fem_warning_does_not_recommend_fem():
    from ffad_opt.identify.core.diagnostics import correction_warning

    f = np.array([2.0, 1.0])
    assert "consider --method fem" in correction_warning(["a", "b"], f)
    w = correction_warning(["a", "b"], f, method="fem")
    assert "--method fem" not in w and "colour-corrected" in w


def test_fem_rejects_output_biases_on_several_logs(tmp_path, ffad):
    from ffad_opt.errors import IdentificationError

    _, paths = _logs(tmp_path, 2.0)
    with pytest.raises(IdentificationError, match="output biases"):
        identify_ffad_logs([read_log(p) for p in paths], ffad.vehicle, free=FREE, method="fem",
                           output_bias=("az",), jit="off", max_iter=1)


def test_envelope_default_method_follows_the_sidecars(tmp_path):
    from ffad_opt.envelope import identification_method

    calm, gusty, bare = tmp_path / "calm.csv", tmp_path / "gusty.csv", tmp_path / "bare.csv"
    (tmp_path / "calm.json").write_text(json.dumps({"turbulence": {"enabled": False, "sigma_w_fps": 0.0}}))
    (tmp_path / "gusty.json").write_text(json.dumps({"turbulence": {"enabled": True, "sigma_w_fps": 1.0}}))
    assert identification_method([calm]) == "oem"
    assert identification_method([bare]) == "oem"          # no sidecar
    assert identification_method([calm, gusty]) == "fem"


def test_cli_fem_on_one_ffad_log_uses_the_gust_state(tmp_path, capsys):
    from ffad_opt.cli import main

    _, paths = _logs(tmp_path, 2.0, speeds=(40.0,))
    rc = main(["identify", str(paths[0]), "--method", "fem", "--free", "C_Q1_alpha", "--outputs",
               "airspeed,alpha,q,az"])
    out = capsys.readouterr().out
    assert rc in (0, 3)
    assert out.startswith(f"Filter-error identification: FFAD (ffad) from {paths[0]}")
    assert "F12_12" in out and "x0_w_g" in out and " nan" not in out


def test_sampled_gain_whitens_the_elastic_channels_of_a_campaign(tmp_path, ffad):
    """Issue 14's whiteness on one seeded campaign (seed 6, three 20 s logs, 3003 samples):
    with the exactly sampled filter (the default) every output's innovations pass Ljung-Box
    Q(20) at 5 % (31.4; measured max 26) and every lag-1 autocorrelation is inside the 95 %
    bound 1.96/sqrt(N) = 0.036 (measured max 0.026).  The book's first-order gain on the same
    logs over-corrects the structural states: az and the forward centre-body accelerometer fail
    (measured Q 41 and 58, r1 -0.066 and -0.088)."""
    _, paths = _logs(tmp_path, 20.0, speeds=(36.0, 40.0, 43.0), seed=6)
    logs = [read_log(p) for p in paths]
    sims: dict = {}
    d = identify_ffad_logs(logs, ffad.vehicle, free=FREE, method="fem", simulators=sims).result.diagnostics
    assert d.n == 3003
    assert np.all(d.ljung_box <= d.critical), dict(zip(d.outputs, d.ljung_box))
    assert np.all(np.abs(d.acf[:, 0]) < d.bound), dict(zip(d.outputs, d.acf[:, 0]))
    book = identify_ffad_logs(logs, ffad.vehicle, free=FREE, method="fem", simulators=sims,
                              method_options={"riccati": "continuous-discrete"}).result.diagnostics
    for o in ("az", "accel_cb_fwd"):
        i = book.outputs.index(o)
        assert book.ljung_box[i] > book.critical and book.acf[i, 0] < -0.05, (o, book.ljung_box[i], book.acf[i, 0])


@pytest.mark.parametrize("n_logs", [1, 2])
def test_fem_keeps_the_bounds_of_the_common_parameters(tmp_path, n_logs):
    """The filter-error problem of several logs (and of one) has the output-error problem's
    bounds on the common parameters: a freed timing element's (a factor 2 either side of its
    start: ``sensor_filter_hz`` 6.25-25 Hz at 50 Hz; its RK4 substeps are chosen for them) and
    the caller's.  They were lost (the segments' own problems carry none): on the seed-1
    campaign with a 20 Hz filter on every channel, filter error with ``sensor_filter_body_hz``
    alone freed ended at 54 Hz, ``sensor_filter_structural_hz`` alone at 31.9 Hz."""
    from ffad_opt.identify.methods.filter_error.estimate import fem_problem
    from ffad_opt.identify.models.aeroelastic.noise import GUST_NOISE, gust_noise_start
    from ffad_opt.vehicle import load_vehicle

    _, paths = _logs(tmp_path, 2.0, speeds=(36.0, 43.0)[:n_logs])
    free = FREE + ("sensor_filter_hz",)
    ident = identify_ffad_logs([read_log(p) for p in paths], load_vehicle("ffad"), free=free, method="oem",
                               max_iter=0, gust_state=True, bounds={"zeta1": (0.001, 0.1)})
    base = ident.problem
    prob = fem_problem(base, {GUST_NOISE: gust_noise_start("dryden")})
    for name, want in (("sensor_filter_hz", (6.25, 25.0)), ("zeta1", (0.001, 0.1)), ("omega1", (-np.inf, np.inf))):
        j, k = list(prob.names).index(name), list(base.names).index(name)
        assert (base.lower[k], base.upper[k]) == want
        assert (prob.lower[j], prob.upper[j]) == want, name
    sl = prob.noise_slice
    assert np.all(np.asarray(prob.lower)[sl] == 0.0)    # process-noise variances
