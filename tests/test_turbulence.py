"""Dryden vertical turbulence (ffad_opt.turbulence) and its hook in the EOM and in simulate.

Oracles: the Dryden forms of MIL-HDBK-1797 / MIL-F-8785C -- one-sided PSD
sigma^2 (L/(pi V)) (1 + 3 (L w/V)^2) / (1 + (L w/V)^2)^2 and autocorrelation
R(tau) = sigma^2 (1 - tau/(2T)) exp(-tau/T), T = L/V -- written out independently here;
statistical tolerances are stated in standard errors computed from that autocorrelation.
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ffad_opt import eom, turbulence
from ffad_opt.cli import main
from ffad_opt.errors import InputError
from ffad_opt.eom import OUTPUT_NAMES, build_gust_functions, build_model
from ffad_opt.simulate import GustModel, Simulator, simulate
from ffad_opt.trim import Trimmer
from ffad_opt.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
SIGMA, L, V, DT = 2.0, 100.0, 60.0, 0.02   # T = L/V = 1.67 s: ~3000 correlation times in the record
N = 2**18


def dryden_psd(w, sigma, length, speed):
    x = length * np.asarray(w) / speed
    return sigma**2 * length / (math.pi * speed) * (1 + 3 * x**2) / (1 + x**2) ** 2


def dryden_autocorrelation(tau, sigma, length, speed):
    T = length / speed
    return sigma**2 * (1 - np.abs(tau) / (2 * T)) * np.exp(-np.abs(tau) / T)


@pytest.fixture(scope="module")
def record():
    return turbulence.gust_samples(N, DT, SIGMA, L, V, 12345)


# ----------------------------------------------------------------------------- scale length
def test_length_scale_models():
    """Low-altitude model L_w = h (10 ft minimum); the handbook's full form interpolates
    linearly from 1000 ft (L = h) to 2000 ft (1750 ft) and stays at 1750 ft above."""
    assert turbulence.length_scale_w_ft(3000.0, "low-altitude") == 3000.0
    assert turbulence.length_scale_w_ft(500.0, "low-altitude") == 500.0
    assert turbulence.length_scale_w_ft(2.0, "low-altitude") == 10.0
    assert turbulence.length_scale_w_ft(3000.0) == 1750.0  # default: the handbook's dependence
    full = "mil-hdbk-1797"
    assert turbulence.length_scale_w_ft(800.0, full) == 800.0
    assert turbulence.length_scale_w_ft(1500.0, full) == pytest.approx(1375.0, rel=1e-15)
    assert turbulence.length_scale_w_ft(3000.0, full) == 1750.0
    with pytest.raises(InputError, match="scale-length model"):
        turbulence.length_scale_w_ft(1000.0, "von-karman")
    with pytest.raises(InputError, match="altitude_ft"):
        turbulence.length_scale_w_ft(-5.0)


# ----------------------------------------------------------------------------- the filter
def test_psd_normalisation_and_filter_realise_the_dryden_form():
    """psd_w is the handbook formula, integrates to sigma^2 (quadrature, 1e-8), and the state
    space of filter_state_space has |H(jw)|^2 = pi PSD(w) (two-sided spectrum of unit-intensity
    noise through H) to rounding, with stationary variance C P C' = sigma^2."""
    from scipy.integrate import quad

    w = np.array([0.0, 0.01, 0.3, 1.0, 7.0, 80.0, 500.0])
    np.testing.assert_allclose(turbulence.psd_w(w, SIGMA, L, V), dryden_psd(w, SIGMA, L, V), rtol=1e-14)
    total = quad(lambda x: turbulence.psd_w(x, SIGMA, L, V), 0, np.inf, limit=400)[0]
    assert total == pytest.approx(SIGMA**2, rel=1e-8)
    A, B, C = turbulence.filter_state_space(SIGMA, L, V)
    H = np.array([(C @ np.linalg.solve(1j * x * np.eye(2) - A, B)).item() for x in w])
    np.testing.assert_allclose(np.abs(H) ** 2, math.pi * dryden_psd(w, SIGMA, L, V), rtol=1e-12)
    P = turbulence.stationary_covariance(A, B)
    assert (C @ P @ C.T).item() == pytest.approx(SIGMA**2, rel=1e-12)


def test_discretisation_is_exact():
    """Phi = expm(A dt) and Qd satisfies the discrete Lyapunov identity of the stationary
    covariance, P = Phi P Phi' + Qd (exact sampling keeps the process stationary), to 1e-12."""
    from scipy.linalg import expm

    A, B, _ = turbulence.filter_state_space(SIGMA, L, V)
    Phi, Qd = turbulence.discretize(A, B, DT)
    np.testing.assert_allclose(Phi, expm(A * DT), rtol=1e-13, atol=1e-15)
    P = turbulence.stationary_covariance(A, B)
    np.testing.assert_allclose(Phi @ P @ Phi.T + Qd, P, rtol=1e-11, atol=1e-14)


def _factor(S):
    """The documented square-root factor of gust_samples: V diag(sqrt(w)) of S = V diag(w) V'."""
    w, vec = np.linalg.eigh(S)
    return vec * np.sqrt(np.clip(w, 0.0, None))


def test_samples_follow_the_state_recursion():
    """The filtered samples equal the plain recursion x_0 = F_P xi_0, x_k = Phi x_(k-1) + F_Q xi_k,
    w = C x, with the documented draw order and factors, to 1e-12 of sigma (rounding), also for a
    long correlation time (L/V = 50 s, dt = 0.002 s: filter poles within 4e-5 of 1)."""
    A, B, C = turbulence.filter_state_space(SIGMA, 3000.0, V)
    Phi, Qd = turbulence.discretize(A, B, 0.002)
    P = turbulence.stationary_covariance(A, B)
    n = 3000
    rng = np.random.default_rng(7)
    x = _factor(P) @ rng.standard_normal(2)
    xi = rng.standard_normal((n - 1, 2))
    ref = [(C @ x).item()]
    for k in range(n - 1):
        x = Phi @ x + _factor(Qd) @ xi[k]
        ref.append((C @ x).item())
    w = turbulence.gust_samples(n, 0.002, SIGMA, 3000.0, V, 7)
    np.testing.assert_allclose(w, ref, rtol=0, atol=1e-12 * SIGMA)


# ----------------------------------------------------------------------------- statistics
def _standard_error_of_variance(n, dt, sigma, length, speed):
    """Std of mean(w^2) for a zero-mean Gaussian process: sqrt(2/n sum_k R(k dt)^2)."""
    k = np.arange(-40 * int(length / speed / dt) - 1, 40 * int(length / speed / dt) + 2)
    return math.sqrt(2.0 / n * np.sum(dryden_autocorrelation(k * dt, sigma, length, speed) ** 2))


def test_sample_variance_and_autocorrelation(record):
    """Seeded record of 2^18 samples (3100 correlation times): mean(w^2) = sigma^2 within 4
    standard errors (se from the Dryden autocorrelation, 1.4 % of sigma^2 here); mean within 4
    standard errors of the sample mean; lagged products at 0.5 T, T, 2.5 T within 4 se of R."""
    se = _standard_error_of_variance(N, DT, SIGMA, L, V)
    assert 0.005 < se / SIGMA**2 < 0.03
    assert abs(np.mean(record**2) - SIGMA**2) < 4 * se
    T = L / V
    k = np.arange(-40 * int(T / DT), 40 * int(T / DT) + 1)
    se_mean = math.sqrt(np.sum(dryden_autocorrelation(k * DT, SIGMA, L, V)) / N)
    assert abs(np.mean(record)) < 4 * se_mean
    for lag_t in (0.5 * T, T, 2.5 * T):
        m = int(round(lag_t / DT))
        r = np.mean(record[:-m] * record[m:])
        assert abs(r - dryden_autocorrelation(m * DT, SIGMA, L, V)) < 4 * se, lag_t


def test_psd_matches_dryden(record):
    """Welch PSD (4096-sample Hann segments, 50 % overlap: ~127 segments) against the Dryden
    form, aliased at the 50 Hz sample rate (the sampled process's spectrum: sum over k of
    PSD(w + k 2 pi/dt)), averaged over bands of B bins: each band ratio within 1 +- 4/sqrt(B K/2)
    (Welch bins are chi-square with ~2K/1.9 degrees of freedom; neighbouring Hann bins are
    correlated, hence the halved count)."""
    from scipy.signal import welch

    f, P = welch(record, fs=1 / DT, nperseg=4096, detrend="constant")
    w, Pw = 2 * np.pi * f, P / (2 * np.pi)       # per Hz -> per rad/s, one-sided
    ws = 2 * np.pi / DT
    theory = sum(dryden_psd(np.abs(w + j * ws), SIGMA, L, V) for j in range(-300, 301))
    segments = 2 * N // 4096 - 1
    for lo, hi in ((0.3, 1.0), (1.0, 3.0), (3.0, 10.0), (10.0, 30.0), (30.0, 100.0), (100.0, 150.0)):
        sel = (w >= lo) & (w < hi)
        ratio = np.mean(Pw[sel]) / np.mean(theory[sel])
        tol = 4.0 / math.sqrt(sel.sum() * segments / 2)
        assert abs(ratio - 1) < max(tol, 0.01), (lo, hi, ratio, tol)
    # and the aliasing matters: at 100-150 rad/s the plain form is > 40 % below the samples
    sel = w >= 100
    assert np.mean(Pw[sel]) / np.mean(dryden_psd(w[sel], SIGMA, L, V)) > 1.4


def test_seeds_and_zero_sigma():
    a = turbulence.gust_samples(500, DT, 1.0, 300.0, 60.0, 3)
    b = turbulence.gust_samples(500, DT, 1.0, 300.0, 60.0, np.random.default_rng(3))
    c = turbulence.gust_samples(500, DT, 1.0, 300.0, 60.0, 4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.array_equal(turbulence.gust_samples(50, DT, 0.0, 300.0, 60.0, 3), np.zeros(50))
    with pytest.raises(InputError):
        turbulence.gust_samples(0, DT, 1.0, 300.0, 60.0, 3)
    with pytest.raises(InputError):
        turbulence.filter_state_space(-1.0, 300.0, 60.0)


# ----------------------------------------------------------------------------- EOM hook
def _reference_xdot(x, u, pv, alpha_g, thrust_model):
    """The EOM rewritten with alpha shifted by alpha_g in the aerodynamic coefficients only
    (eom.aero_coefficients at the shifted state), the kinematics at the true alpha."""
    p = eom.P(pv)
    V_, alpha, theta, q, h = x[0], x[1], x[2], x[3], x[10]
    xa = ca.vertcat(x[0], alpha + alpha_g, x[2:])
    m, iyy = eom.mass_properties(p)
    g = eom.G0_FPS2
    qbar = 0.5 * eom.atmosphere.density_slugft3(h) * V_**2
    S, c = p.S_ft2, p.cbar_ft
    eps = p.thrust_incidence_deg * ca.pi / 180
    T = eom.thrust_lbf(u, qbar, p, thrust_model)
    gamma = theta - alpha
    cl0 = eom.aero_coefficients(xa, u, p, 0)[0]
    adot = (-T * ca.sin(alpha + eps) - qbar * S * cl0 + m * g * ca.cos(gamma) + m * V_ * q) / (
        m * V_ + qbar * S * p.CL_alphadot * c / (2 * V_))
    cl, cd, cm, cq = eom.aero_coefficients(xa, u, p, adot)
    Vdot = (T * ca.cos(alpha + eps) - qbar * S * cd - m * g * ca.sin(gamma)) / m
    qdot = (qbar * S * c * cm + p.thrust_offset_z_ft * T * ca.cos(eps)) / iyy
    edd = [-2 * p[f"zeta{i}"] * p[f"omega{i}"] * x[6 + i] - p[f"omega{i}"] ** 2 * x[3 + i]
           + p.modal_force_scale * qbar * S * c * cq[i - 1] / p[f"M{i}"] for i in (1, 2, 3)]
    return ca.vertcat(Vdot, adot, q, qdot, x[7], x[8], x[9], *edd, V_ * ca.sin(gamma))


def test_gust_equals_alpha_shift_in_the_aero_terms_only():
    """dynamics(x, u, p, alpha_g) equals the EOM written out with alpha + alpha_g in every
    aerodynamic coefficient and the true alpha in the kinematics (1e-12 relative), at a
    non-trim state; and it differs from shifting alpha everywhere (the kinematic terms)."""
    veh = load_vehicle("ffad")
    pv = np.array(veh.vector())
    x = np.array([62.0, 0.07, 0.05, 0.1, 0.004, -0.002, 0.001, 0.05, -0.3, 0.2, 3000.0])
    u = np.array([0.0, 0.01, -0.06, 0.02, 0.011])
    ag = 0.03
    got = np.array(ca.evalf(eom.dynamics(ca.DM(x), ca.DM(u), ca.DM(pv), veh.thrust_model, ag)[0])).ravel()
    ref = np.array(ca.evalf(_reference_xdot(ca.DM(x), ca.DM(u), ca.DM(pv), ag, veh.thrust_model))).ravel()
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    xs = x.copy()
    xs[1] += ag
    everywhere = np.array(ca.evalf(eom.dynamics(ca.DM(xs), ca.DM(u), ca.DM(pv), veh.thrust_model)[0])).ravel()
    assert abs(everywhere[0] - got[0]) > 1e-3 and abs(everywhere[1] - got[1]) > 1e-3  # Vdot, alphadot kinematics


def test_zero_gust_is_the_gust_free_model_exactly():
    """alpha_g = 0 (default) builds the same expressions; the gust functions at w_g = 0 give
    bit-identical f and g (the sigma = 0 path is the old model)."""
    veh = load_vehicle("ffad")
    x, u, p = ca.SX.sym("x", eom.NX), ca.SX.sym("u", eom.NU), ca.SX.sym("p", len(veh.vector()))
    assert ca.is_equal(eom.dynamics(x, u, p)[0], eom.dynamics(x, u, p, alpha_g=0)[0], 50)
    model = build_model(veh)
    fw, gw = build_gust_functions(veh)
    op = Trimmer(model, veh.elevator).trim(3000.0, 60.0)
    xs = op.x + np.linspace(-0.01, 0.01, eom.NX)
    assert np.array_equal(np.array(fw(xs, op.u, op.p, 0.0)), np.array(model.f(xs, op.u, op.p)))
    assert np.array_equal(np.array(gw(xs, op.u, op.p, 0.0)), np.array(model.g(xs, op.u, op.p)))
    # w_g enters as alpha_g = w_g / V
    d = np.array(fw(op.x, op.u, op.p, 1.2)).ravel()
    ref = np.array(ca.evalf(eom.dynamics(ca.DM(op.x), ca.DM(op.u), ca.DM(op.p), veh.thrust_model,
                                         1.2 / op.x[0])[0])).ravel()
    np.testing.assert_allclose(d, ref, rtol=1e-13, atol=1e-13)


# ----------------------------------------------------------------------------- simulate
@pytest.mark.parametrize("side", ["ffad_1000ft_60fps_doublet_delta3.json", "ffad_3000ft_60fps_3211_delta3.json"])
def test_sigma_zero_reproduces_committed_log_bit_for_bit(tmp_path, side, capsys):
    """The committed logs' commands with --turbulence 0 write byte-identical files (sha256 of
    the sidecar)."""
    rec = json.loads((ROOT / "data" / "flighttest" / side).read_text())
    cmd = list(rec["command"])
    cmd[cmd.index("--out") + 1] = str(tmp_path / "again.csv")
    assert main(cmd[1:] + ["--turbulence", "0"]) == 0
    capsys.readouterr()
    assert hashlib.sha256((tmp_path / "again.csv").read_bytes()).hexdigest() == rec["log_sha256"]


def test_simulate_with_turbulence_records_and_reproduces():
    """A seeded turbulent run: the gust realises sigma_w roughly (record of 20 s << L/V = 50 s,
    so only a loose check: rms within a factor 2), responses differ from the calm run, the same
    seed reproduces it exactly, and metadata / provenance record sigma_w, L_w (MIL-HDBK-1797: 1750 ft at 3000 ft), seed."""
    veh = load_vehicle("ffad")
    sim = Simulator(GustModel.of(build_model(veh)), 50.0)
    kw = dict(vehicle=veh, simulator=sim, seed=21, structural_sensors=True)
    a = simulate(3000, 60, "doublet", "delta3", 0.5, 20.0, 50.0, turbulence_sigma_fps=0.5, **kw)
    b = simulate(3000, 60, "doublet", "delta3", 0.5, 20.0, 50.0, turbulence_sigma_fps=0.5, **kw)
    calm = simulate(3000, 60, "doublet", "delta3", 0.5, 20.0, 50.0, vehicle=veh, seed=21, structural_sensors=True)
    for col in a.log:
        np.testing.assert_array_equal(a.log[col], b.log[col])
    assert 0.25 < np.sqrt(np.mean(a.gust_fps**2)) < 1.0
    assert np.std(a.log["accel_wing_fwd_fps2"] - calm.log["accel_wing_fwd_fps2"]) > 0.1
    tb = a.provenance()["turbulence"]
    assert tb["enabled"] and tb["sigma_w_fps"] == 0.5 and tb["L_w_ft"] == 1750.0 and tb["seed"] == 21
    assert tb["burn_in_s"] == 5.0
    assert "sigma_w 0.5 ft/s, L_w 1750 ft" in a.metadata["turbulence"]
    assert calm.provenance()["turbulence"] == {"enabled": False, "sigma_w_fps": 0.0}
    assert "turbulence" not in calm.metadata
    # the gust in the simulation is the documented generator's output for that seed, sampled at
    # every RK4 step (10 per log sample at 50 Hz), the log's gust_fps every 10th of them
    nb, m = int(5.0 * 50), sim.substeps
    assert m == 10 and sim.step_s == pytest.approx(0.002, rel=1e-12)
    w = turbulence.gust_samples((nb + a.n_samples - 1) * m + 1, sim.step_s, 0.5, 1750.0, 60.0,
                                np.random.default_rng(np.random.SeedSequence(21, spawn_key=(1,))))
    np.testing.assert_array_equal(a.gust_fps, w[nb * m::m])
    # outputs are the gust model's at the gust samples
    y = np.array(sim.model.g(a.x[100], np.append(a.u[100], a.gust_fps[100]), a.op.p)).ravel()
    assert y[OUTPUT_NAMES.index("nz")] == pytest.approx(a.log["nz_g"][100], rel=1e-14)


def test_turbulence_cli_errors(tmp_path, capsys):
    base = ["simulate", "--altitude-ft", "3000", "--airspeed-fps", "60", "--maneuver", "doublet",
            "--amplitude-deg", "1", "--out", str(tmp_path / "x.csv")]
    assert main(base + ["--turbulence", "-1"]) == 2
    err = capsys.readouterr().err
    assert "--turbulence" in err and err.count("\n") == 1
    assert main(base + ["--turbulence", "nan"]) == 2
    assert not (tmp_path / "x.csv").exists()


def test_simulate_diverging_in_turbulence_names_the_turbulence(tmp_path):
    """A gust far beyond the model's range (sigma_w 1e6 ft/s) is refused in one line that
    names --turbulence as the way round, not only the manoeuvre amplitude."""
    import subprocess
    import sys

    out = tmp_path / "x.csv"
    p = subprocess.run([sys.executable, "-m", "ffad_opt.cli", "simulate", "--altitude-ft", "3000",
                        "--airspeed-fps", "60", "--maneuver", "doublet", "--surface", "delta3",
                        "--amplitude-deg", "1", "--duration-s", "2", "--turbulence", "1e6",
                        "--out", str(out)], capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "reduce --turbulence" in p.stderr
    assert not out.exists()


def test_the_gust_input_is_integrated_on_the_step_grid():
    """The record integrator takes the gust at every RK4 step node and holds it linear between
    the nodes: on x' = w_g, RK4 integrates a piecewise-linear input exactly, so the state is the
    trapezoidal integral of the step-grid series (to rounding, 1e-12); without ``fine`` the
    gust is linear between the log samples (the trapezoid of the sample series), as the
    surface inputs are.  A step-grid series that disagrees with the logged samples is refused."""
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u", 2), ca.SX.sym("p")
    f = ca.Function("f", [x, u, p], [u[1] + 0.0 * u[0]])
    g = ca.Function("g", [x, u, p], [x])
    sim = Simulator(GustModel(None, f, g), 50.0)
    m, h = sim.substeps, sim.step_s
    assert m == 10 and sim.fine_columns == 1
    rng = np.random.default_rng(0)
    n = 201
    w = rng.standard_normal((n - 1) * m + 1)
    U = np.column_stack([np.zeros(n), w[::m]])
    X, _ = sim.run([0.0], U, [0.0], fine=w)
    trap = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * h)])[::m]
    np.testing.assert_allclose(X[:, 0], trap, rtol=0, atol=1e-12)
    X1, _ = sim.run([0.0], U, [0.0])
    coarse = np.concatenate([[0.0], np.cumsum(0.5 * (w[::m][1:] + w[::m][:-1]) * (h * m))])
    np.testing.assert_allclose(X1[:, 0], coarse, rtol=0, atol=1e-12)
    assert np.max(np.abs(X1[:, 0] - X[:, 0])) > 1e-3    # the step-grid gust is flown, not interpolated
    bad = w.copy()
    bad[m] += 1.0
    with pytest.raises(ValueError, match="differ from the sampled ones"):
        sim.run([0.0], U, [0.0], fine=bad)


def test_the_flown_gust_has_the_dryden_power_near_the_log_nyquist_frequency():
    """The gust as the aircraft flies it (the generator's exact samples at the 2 ms RK4 steps,
    linear between them, as ``simulate`` at 50 Hz) against the Dryden PSD over 100-157 rad/s
    (the third elastic mode, 146 rad/s, to the 50 Hz Nyquist frequency): within 10 % (Welch, 2 s
    segments over 400 s, about 1800 band-segment estimates: ~2.5 % standard error).  The former
    simulator's gust, the log-rate (20 ms) samples linear between them, keeps about half of it
    (measured 0.57 over the band, 0.48 at 140-152 rad/s): what the filter's continuous process
    noise would assume there is not what was flown."""
    from scipy.signal import welch

    T, he, Lw, Va = 400.0, 0.0005, 1750.0, 67.5      # 40 kt at 3000 ft: the campaign's middle log
    ratios = {}
    for h in (0.002, 0.02):
        n = int(round(T / h)) + 1
        w = turbulence.gust_samples(n, h, 1.0, Lw, Va, np.random.default_rng(5))
        te = np.arange(0.0, T, he)
        f, P = welch(np.interp(te, np.arange(n) * h, w), fs=1.0 / he, nperseg=int(2.0 / he))
        om = 2 * np.pi * f
        band = (om > 100.0) & (om < 157.0)
        ratios[h] = float(np.mean(P[band] / (2 * np.pi) / dryden_psd(om[band], 1.0, Lw, Va)))
    assert abs(ratios[0.002] - 1.0) < 0.10, ratios
    assert ratios[0.02] < 0.7, ratios
