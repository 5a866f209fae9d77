"""Filter-error method (process noise, steady-state Kalman filter in the loop) and stabilized
output error: Riccati gain and its derivatives, the output-corrected recursion, exact
sensitivities against central differences, the HFB-320 record flown in turbulence (FVSysID
TC4-FEM) against output error, recovery of known parameters from simulated turbulent logs,
and the unstable aircraft (TC8/TC9).

The shared records are read from ``$FFAD_SHARED/data`` or ``<repo>/../shared/data``; the
tests that need them skip when they are absent.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from ffad_opt.errors import IdentificationError, InputError
from ffad_opt.identify.core.diagnostics import residual_diagnostics
from ffad_opt.identify.core.engine import estimate
from ffad_opt.identify.methods.filter_error.estimate import estimate_fem, fem_setup, noise_name
from ffad_opt.identify.methods.filter_error.recursion import build_filter_record
from ffad_opt.identify.problem_files.records import read_asc, read_unstable_asc
from ffad_opt.identify.models.reference_cases import HFB320_X0 as BOOK_X0
from ffad_opt.identify.models.reference_cases import UNSTABLE_S, reference_model


def hfb320_model():
    return reference_model("hfb320")


def unstable_aircraft_model():
    return reference_model("unstable-aircraft")


PARAMS, BOOK_START = hfb320_model().params, dict(hfb320_model().defaults)
UNSTABLE_START, UNSTABLE_U0 = dict(unstable_aircraft_model().defaults), unstable_aircraft_model().constants["u0"]
from ffad_opt.identify.methods.filter_error.riccati import gain_derivatives, steady_state_gain
from ffad_opt.identify.core.sensitivity import rk4_step
from ffad_opt.identify.core.simulator import build_simulator
from ffad_opt.identify.methods.stabilized.estimate import estimate_stabilized, gain_matrix, stabilized_simulator


def _shared() -> Path:
    env = os.environ.get("FFAD_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared"


HFB = _shared() / "data" / "hfb320" / "hfb320_1_10.asc"
UAC = _shared() / "data" / "fvsysid" / "unStabAC_sim.asc"
needs_hfb = pytest.mark.skipif(not HFB.is_file(), reason=f"HFB-320 record not found at {HFB}")
needs_uac = pytest.mark.skipif(not UAC.is_file(), reason=f"unstable-aircraft record not found at {UAC}")

#: FVSysID README, TC4-FEM: process-noise start values
NOISE = {"F11": 0.02, "F22": 0.002, "F33": 0.02, "F44": 0.02}


# --------------------------------------------------------------------------------------------
# Riccati gain
# --------------------------------------------------------------------------------------------
def _random_system(seed, nx=4, ny=3, unstable=False):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(nx, nx)) - (0.0 if unstable else 2.5) * np.eye(nx)
    C = rng.normal(size=(ny, nx))
    F = np.abs(rng.normal(size=nx)) * 0.3
    R = np.abs(rng.normal(size=ny)) * 0.1 + 0.01
    return A, C, F, R


@pytest.mark.parametrize("unstable", [False, True])
def test_steady_state_gain_solves_the_riccati_equation(unstable):
    A, C, F, R = _random_system(3, unstable=unstable)
    dt = 0.05
    g = steady_state_gain(A, C, np.diag(F * F), np.diag(R), dt)
    res = A @ g.P + g.P @ A.T - g.P @ C.T @ np.diag(1 / R) @ C @ g.P / dt + np.diag(F * F)
    # rounding-level residual (Newton-refined), the same P as scipy's dual-form solver
    assert np.abs(res).max() < 1e-12 * np.abs(g.P).max()
    P_ref = sla.solve_continuous_are(A.T, C.T, np.diag(F * F), dt * np.diag(R))
    assert np.allclose(g.P, P_ref, rtol=1e-9, atol=1e-13)
    assert np.allclose(g.K, g.P @ C.T @ np.diag(1 / R))
    assert np.linalg.eigvals(g.Acl).real.max() < 0  # the stabilizing solution


def test_gain_derivatives_match_central_differences():
    """dK/dtheta from the differentiated Riccati equation (one Lyapunov solve per parameter)
    against central differences of the solved gain, 1e-6 relative (the differences are
    accurate to about 1e-9 at this step)."""
    A, C, F, R = _random_system(7)
    dt = 0.1
    rng = np.random.default_rng(1)
    m = 5
    dA = rng.normal(size=(m, 4, 4))
    dC = rng.normal(size=(m, 3, 4))
    dF = rng.normal(size=(m, 4))
    dQ = np.array([np.diag(2 * F * dF[j]) for j in range(m)])
    g = steady_state_gain(A, C, np.diag(F * F), np.diag(R), dt)
    D = gain_derivatives(g, C, np.diag(R), dt, dA, dC, dQ)
    h = 1e-6
    for j in range(m):
        Kp = steady_state_gain(A + h * dA[j], C + h * dC[j], np.diag((F + h * dF[j]) ** 2), np.diag(R), dt).K
        Km = steady_state_gain(A - h * dA[j], C - h * dC[j], np.diag((F - h * dF[j]) ** 2), np.diag(R), dt).K
        fd = (Kp - Km) / (2 * h)
        assert np.abs(fd - D[j]).max() < 1e-6 * np.abs(D[j]).max()


def test_riccati_without_stabilizing_solution_is_one_error():
    # an unstable mode that no output sees cannot be stabilized by any gain
    A = np.diag([0.5, -1.0])
    C = np.array([[0.0, 1.0]])
    with pytest.raises(IdentificationError, match="stabiliz"):
        steady_state_gain(A, C, np.diag([0.0, 0.1]), np.diag([0.01]), 0.1)


# --------------------------------------------------------------------------------------------
# output-corrected recursion
# --------------------------------------------------------------------------------------------
def _hfb_inputs(n=120, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    de = -0.01 + 0.005 * np.sign(np.sin(0.7 * t)) + 1e-4 * rng.normal(size=n)
    u = np.column_stack([de, np.full(n, 11600.0)])
    return t, u


def test_recursion_with_zero_gain_is_the_output_error_simulator():
    """K = 0 (and dK = 0) must reproduce the output-error simulator bit for bit: same RK4,
    same input convention, same sensitivities; the extra (noise) columns stay zero."""
    m = hfb320_model()
    t, u = _hfb_inputs()
    p = m.param_vector(BOOK_START)
    x0 = np.array([BOOK_X0[s] for s in m.states])
    rec = build_filter_record(m, 0.1, len(t), wrt=PARAMS, n_extra=2)
    sim = build_simulator(m, 0.1, len(t), wrt=PARAMS)
    Z = np.zeros((len(t), m.ny))
    K = np.zeros((m.nx, m.ny))
    Y, dY = rec.sensitivities(x0, np.zeros((m.nx, 13)), u, Z, p, K, np.zeros((13, m.nx, m.ny)))
    Y2, dY2 = sim.sensitivities(x0, np.zeros((m.nx, 11)), u, p)
    assert np.array_equal(Y, Y2) and np.array_equal(dY[:, :, :11], dY2)
    assert not dY[:, :, 11:].any()
    assert np.array_equal(rec.simulate(x0, u, Z, p, K), sim.simulate(x0, u, p))


def test_recursion_corrects_the_state_with_the_gain():
    """One explicit Python loop of the filter (g, correction, RK4) gives the same outputs."""
    m = hfb320_model()
    t, u = _hfb_inputs(40)
    p = m.param_vector(BOOK_START)
    x0 = np.array([BOOK_X0[s] for s in m.states])
    rng = np.random.default_rng(2)
    Z = np.array([np.asarray(m.g(x0, u[0], p)).ravel()] * len(t)) + 1e-3 * rng.normal(size=(len(t), m.ny))
    # each state pulled towards its own measured output, plus small cross terms
    K = np.hstack([0.3 * np.eye(m.nx), np.zeros((m.nx, m.ny - m.nx))]) + 1e-3 * rng.normal(size=(m.nx, m.ny))
    step = rk4_step(m, 0.1)
    x = x0.copy()
    Yref = []
    for k in range(len(t)):
        y = np.asarray(m.g(x, u[k], p)).ravel()
        Yref.append(y)
        xh = x + K @ (Z[k] - y)
        if k + 1 < len(t):
            x = np.asarray(step(xh, u[k], u[k + 1], p)).ravel()
    rec = build_filter_record(m, 0.1, len(t), wrt=(), n_extra=0)
    Yref = np.array(Yref)
    assert np.all(np.isfinite(Yref))
    assert np.allclose(rec.simulate(x0, u, Z, p, K), Yref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("substeps, gain_sensitivity", [(1, True), (3, True), (3, False)])
def test_compiled_record_loop_equals_the_mapaccum_evaluators(substeps, gain_sensitivity):
    """The compiled C loop over the per-sample functions (filter_native) computes what the
    uncompiled mapaccum evaluators compute: the same per-sample functions, so equal to
    round-off (1e-12 relative; the C compiler may contract multiply-adds), for one substep
    (SX) and several (MX), with and without the gain-derivative input (stabilized)."""
    m = hfb320_model()
    t, u = _hfb_inputs(60)
    p = m.param_vector(BOOK_START)
    x0 = np.array([BOOK_X0[s] for s in m.states])
    rng = np.random.default_rng(3)
    Z = np.array([np.asarray(m.g(x0, u[0], p)).ravel()] * len(t)) + 1e-3 * rng.normal(size=(len(t), m.ny))
    K = np.hstack([0.3 * np.eye(m.nx), np.zeros((m.nx, m.ny - m.nx))]) + 1e-3 * rng.normal(size=(m.nx, m.ny))
    S0 = 1e-2 * rng.normal(size=(m.nx, len(PARAMS) + 2))
    D = 1e-3 * rng.normal(size=(len(PARAMS) + 2, m.nx, m.ny)) if gain_sensitivity else None
    kw = dict(wrt=PARAMS, n_extra=2, substeps=substeps, gain_sensitivity=gain_sensitivity)
    compiled = build_filter_record(m, 0.1, len(t), jit=True, **kw)
    if compiled.native is None:
        pytest.skip(f"no C compiler: {compiled.notes}")
    plain = build_filter_record(m, 0.1, len(t), jit=False, **kw)
    assert plain.native is None and not plain.compiled
    Y, dY = compiled.sensitivities(x0, S0, u, Z, p, K, D)
    Y0, dY0 = plain.sensitivities(x0, S0, u, Z, p, K, D)
    assert np.all(np.isfinite(dY)) and np.abs(dY).max() > 0
    assert np.allclose(Y, Y0, rtol=1e-12, atol=0) and np.allclose(dY, dY0, rtol=1e-12, atol=1e-12 * np.abs(dY0).max())
    assert np.allclose(compiled.simulate(x0, u, Z, p, K), plain.simulate(x0, u, Z, p, K), rtol=1e-12, atol=0)
    with pytest.raises(InputError, match="U has"):
        compiled.simulate(x0, u[:-1], Z, p, K)


# --------------------------------------------------------------------------------------------
# HFB-320, FVSysID TC4-FEM
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def hfb():
    rec = read_asc(HFB)
    m = hfb320_model()
    prob = fem_setup(m, rec.t, rec.u, rec.y, PARAMS, NOISE, x0=BOOK_X0)
    fem = estimate_fem(m, rec.t, rec.u, rec.y, PARAMS, NOISE, BOOK_START, problem=prob, tol=1e-8,
                       max_iter=100)
    oem = estimate(m, rec.t, rec.u, rec.y, PARAMS, BOOK_START, x0=BOOK_X0, tol=1e-6)
    return rec, m, prob, fem, oem


@needs_hfb
def test_fem_sensitivities_match_central_differences(hfb):
    """Exact innovation sensitivities (CasADi forward sensitivities of the recursion w.r.t.
    theta and vec(K), chained with dK/dtheta) against central differences of the filter run
    (gain recomputed at fixed R), all 15 columns plus an estimated initial state, at the
    book's start.  1e-6 relative: the differences at step 1e-4 |theta_j| agree to 2e-8."""
    rec, m, _, _, _ = hfb
    prob = fem_setup(m, rec.t, rec.u, rec.y, PARAMS, NOISE, x0=BOOK_X0, estimate_x0=("alpha",))
    th = prob.start_vector({**BOOK_START, **NOISE})
    prob.reset()
    _, dY = prob.simulate_sens(th)
    for j in range(len(th)):
        h = 1e-4 * abs(th[j])
        tp, tm = th.copy(), th.copy()
        tp[j] += h
        tm[j] -= h
        fd = (prob.simulate(tp) - prob.simulate(tm)) / (2 * h)
        assert np.abs(fd - dY[:, :, j]).max() < 1e-6 * np.abs(dY[:, :, j]).max(), prob.names[j]


@needs_hfb
def test_fem_estimates_process_noise_and_whitens_the_residuals(hfb):
    rec, m, prob, fem, oem = hfb
    assert fem.method == "fem" and fem.converged
    assert fem.names == PARAMS + ("F11", "F22", "F33", "F44")
    F = np.array([fem[n].value for n in ("F11", "F22", "F33", "F44")])
    sF = np.array([fem[n].stderr for n in ("F11", "F22", "F33", "F44")])
    # every F entry is estimated (positive, off its bound, determined to better than 15 %)
    assert np.all(F > 0) and np.all(sF < 0.15 * F)
    assert not any(fem[n].at_bound for n in ("F11", "F22", "F33", "F44"))
    # at the relaxation fixed point the filter's R is the innovation covariance
    assert np.allclose(prob.R, np.diag(fem.R), rtol=1e-3)
    # innovations are far smaller than the output errors (det R 3.1e-31 against 3.0e-24)
    assert fem.cost < 1e-6 * oem.cost
    do = residual_diagnostics(oem.residuals, oem.outputs)
    df = residual_diagnostics(fem.residuals, fem.outputs)
    # output error: every channel strongly coloured (lag-1 0.48..0.99, Ljung-Box Q(20) 305..10600);
    # filter error: V, theta, q, qdot close to white (|lag 1| < 0.1); Q(20) lower on every
    # channel (2.4x on alpha, the worst; 300x on V) and 15x lower summed over the channels
    assert np.all(do.acf[:, 0] > 0.45)
    assert np.all(df.ljung_box < do.ljung_box / 2)
    assert df.ljung_box.sum() < do.ljung_box.sum() / 10
    assert np.median(np.abs(df.acf[:, 0])) < 0.1
    assert np.max(np.abs(df.acf[:, 0])) < 0.6


@needs_hfb
def test_fem_moves_the_aerodynamic_estimates(hfb):
    """With the turbulence modelled, the lift and pitch-damping derivatives move by many
    output-error standard errors (CL_alpha 3.21 -> 4.33, Cm_q -27.1 -> -34.6)."""
    _, _, _, fem, oem = hfb
    shift = {n: (fem[n].value - oem[n].value) / oem[n].stderr for n in PARAMS}
    assert shift["CLalpha"] > 20 and shift["Cmq"] < -8 and shift["CDalpha"] > 8
    assert 4.2 < fem["CLalpha"].value < 4.45 and -36 < fem["Cmq"].value < -33.5


@needs_hfb
def test_fem_multistart_reaches_one_optimum(hfb):
    """Perturbed starts (aerodynamic parameters +-20 %, F x0.3..x3, R from each start's own
    output-error run) end at the same fixed point (R = innovation covariance, theta optimal
    for it, diag(K C) <= 1 active for alpha): the estimates within 0.002 sigma and det R within
    1e-6 relative of the book-start run (observed: 1.6e-4 sigma, 3.5e-8; tol 1e-8)."""
    rec, m, prob, fem, _ = hfb
    rng = np.random.default_rng(11)
    for _ in range(2):
        start = {k: v * rng.uniform(0.8, 1.2) for k, v in BOOK_START.items()}
        start.update({k: v * np.exp(rng.uniform(np.log(0.3), np.log(3.0))) for k, v in NOISE.items()})
        r = estimate_fem(m, rec.t, rec.u, rec.y, PARAMS, NOISE, start, problem=prob, tol=1e-8, max_iter=100)
        assert r.converged
        assert np.abs((r.values - fem.values) / fem.stderr).max() < 2e-3
        assert abs(r.cost / fem.cost - 1) < 1e-6


@needs_hfb
def test_frozen_relaxation_warning_survives_the_final_restoration(monkeypatch):
    """When the R relaxation is frozen (divergence guard) and the final diag(K C) <= 1
    restoration moves theta (the result is recomputed there by engine.finish), the warning
    that R was frozen must still be in the result (it was dropped: finish rebuilds the
    warnings from the statistics only).  Frozen and a moving restoration are forced by
    patching, on a 2-iteration HFB-320 run (~0.5 s)."""
    from ffad_opt.identify.methods.filter_error.relaxation import Relaxation

    rec, m = read_asc(HFB), hfb320_model()
    monkeypatch.setattr(Relaxation, "frozen", property(lambda self: 2))
    monkeypatch.setattr(Relaxation, "restore", lambda self, th, M=None, **kw: np.asarray(th, float) * (1 + 1e-9))
    res = estimate_fem(m, rec.t, rec.u, rec.y, PARAMS, NOISE, BOOK_START, x0=BOOK_X0, max_iter=2)
    assert any(w.startswith("the R relaxation diverged") for w in res.warnings), res.warnings
    assert sum(w.startswith("not converged") for w in res.warnings) <= 1


@needs_hfb
def test_fem_with_finite_difference_gradients_agrees(hfb):
    """The same method with the book's finite-difference sensitivities (gain recomputed for
    each perturbed parameter) has the same optimum: started at the exact-derivative estimate
    (with its R), central differences stay within 1e-4 sigma of it (observed: 1e-7 sigma, and
    9e-5 on F33, the slowest mode of the relaxation, at tol 1e-8), forward differences (the
    book's scheme, step 1e-4 relative) within 0.03 sigma (observed 0.003 sigma; from the
    book's start both end 8e-7 and 0.013 sigma away at the book's tolerance,
    bench/identify_fem.py)."""
    rec, m, _, fem, _ = hfb
    for scheme, lim in (("central", 1e-4), ("forward", 3e-2)):
        pfd = fem_setup(m, rec.t, rec.u, rec.y, PARAMS, NOISE, x0=BOOK_X0, derivatives=scheme)
        r = estimate_fem(m, rec.t, rec.u, rec.y, PARAMS, NOISE, fem.best_values, problem=pfd, tol=1e-8,
                         R0=np.diag(fem.R))
        # (at the optimum the forward-difference step is no longer a descent direction: its
        # run ends on "step halving failed", at the point where its gradient error stops it)
        assert r.converged or scheme == "forward"
        assert np.abs((r.values - fem.values) / fem.stderr).max() < lim, scheme


def _simulate_turbulent(m, u, theta, F, Rv, seed):
    """HFB-320 log with white process noise through F (covariance F^2 dt per sample) and
    white measurement noise of variances Rv."""
    rng = np.random.default_rng(seed)
    step = rk4_step(m, 0.1)
    n = len(u)
    X = np.empty((n, m.nx))
    X[0] = [BOOK_X0[s] for s in m.states]
    for k in range(n - 1):
        X[k + 1] = np.asarray(step(X[k], u[k], u[k + 1], theta)).ravel() + np.sqrt(0.1) * F * rng.normal(size=m.nx)
    Y = np.array([np.asarray(m.g(X[k], u[k], theta)).ravel() for k in range(n)])
    return Y + np.sqrt(Rv) * rng.normal(size=Y.shape)


@needs_hfb
def test_fem_recovers_known_parameters_from_a_turbulent_log(hfb):
    """Simulated turbulence at the HFB-320 optimum (measured inputs): filter error recovers
    every aerodynamic parameter within 4 sigma, output error misses by > 10 sigma.  F is
    recovered within 50 %: the continuous-discrete Riccati approximation of the book
    underestimates F22 by ~30 % when diag(K C) is large (0.63 here), see docs."""
    rec, m, _, fem, _ = hfb
    truth = np.array([fem[n].value for n in PARAMS])
    F = np.array([fem[n].value for n in ("F11", "F22", "F33", "F44")])
    Rv = 0.5 * np.diag(fem.R)
    Z = _simulate_turbulent(m, rec.u, m.param_vector(dict(zip(PARAMS, truth))), F, Rv, seed=4)
    r = estimate_fem(m, rec.t, rec.u, Z, PARAMS, NOISE, BOOK_START, x0=BOOK_X0)
    o = estimate(m, rec.t, rec.u, Z, PARAMS, BOOK_START, x0=BOOK_X0)
    assert r.converged
    z = (r.values[:11] - truth) / r.stderr[:11]
    assert np.abs(z).max() < 4
    assert np.abs((o.values - truth) / o.stderr).max() > 10
    ratio = r.values[11:] / F
    assert np.all((ratio > 0.5) & (ratio < 1.5)), ratio


def test_fem_setup_errors():
    m = hfb320_model()
    t, u = _hfb_inputs(50)
    y = np.zeros((50, m.ny))
    with pytest.raises(IdentificationError, match="process-noise parameter 'F55'"):
        fem_setup(m, t, u, y, PARAMS, {"F55": 0.1})
    with pytest.raises(InputError, match="F11"):
        fem_setup(m, t, u, y, PARAMS, {"F11": -0.1})
    with pytest.raises(IdentificationError, match="no start value"):
        fem_setup(m, t, u, y, PARAMS, {"F11": 0.1}, noise_free=("F22",))
    with pytest.raises(InputError, match="derivatives"):
        fem_setup(m, t, u, y, PARAMS, NOISE, derivatives="numeric")
    assert [noise_name(i) for i in (0, 3, 9, 10)] == ["F11", "F44", "F10_10", "F11_11"]


# --------------------------------------------------------------------------------------------
# unstable aircraft (TC8 / TC9): stabilized output error and filter error
# --------------------------------------------------------------------------------------------
UAC_FREE = ("Zw", "Zde", "Mw", "Mq", "Mde")


def _plant_eigs(res, u0):
    p = res.model_params
    return np.linalg.eigvals([[p["Zw"], u0 + p["Zq"]], [p["Mw"], p["Mq"]]])


@pytest.fixture(scope="module")
def uac():

    rec = read_unstable_asc(UAC)
    m = unstable_aircraft_model()
    start = {k: UNSTABLE_START[k] for k in UAC_FREE}
    return rec, m, start, {"Zq": UNSTABLE_START["Zq"]}


@needs_uac
def test_stabilized_sensitivities_are_exact(uac):
    """dx_k <- dx_k - S dy_k: the stabilized sensitivities against central differences of
    the stabilized simulation (1e-6 relative)."""

    rec, m, start, fixed = uac
    sim = stabilized_simulator(m, rec.t, rec.y, UNSTABLE_S, wrt=UAC_FREE, n_extra=1)
    p = m.param_vector({**start, **fixed})
    x0 = np.array([0.0, 0.0])
    S0 = np.zeros((2, 6))
    S0[1, 5] = 1.0  # x0_q estimated
    _, dY = sim.sensitivities(x0, S0, rec.u, p)
    for j, name in enumerate(UAC_FREE + ("x0_q",)):
        h = 1e-5 * (abs(p[m.params.index(name)]) if j < 5 else 1.0)
        pp, pm, xp, xm = p.copy(), p.copy(), x0.copy(), x0.copy()
        if j < 5:
            pp[m.params.index(name)] += h
            pm[m.params.index(name)] -= h
        else:
            xp[1] += h
            xm[1] -= h
        fd = (sim.simulate(xp, rec.u, pp) - sim.simulate(xm, rec.u, pm)) / (2 * h)
        assert np.abs(fd - dY[:, :, j]).max() < 1e-6 * np.abs(dY[:, :, j]).max(), name


@needs_uac
def test_stabilized_and_filter_error_find_the_unstable_plant(uac):
    """Plain output error on the closed-loop record converges to a stable, wrong plant; the
    stabilized output error (TC9 gain) and the filter error with the book's fixed process
    noise (F11 = F22 = 5e-6) both identify an unstable short period (real eigenvalue ~ +0.69
    1/s) and agree with each other within 0.2 % (the record is nearly noise-free: their
    Cramer-Rao errors, 0.01-0.02 %, are far below the difference of the two estimators)."""

    rec, m, start, fixed = uac
    x0 = {"w": 0.0, "q": 0.0}
    oem = estimate(m, rec.t, rec.u, rec.y, UAC_FREE, start, x0=x0, fixed=fixed)
    stab = estimate_stabilized(m, rec.t, rec.u, rec.y, UAC_FREE, UNSTABLE_S, start, x0=x0, fixed=fixed)
    fem = estimate_fem(m, rec.t, rec.u, rec.y, UAC_FREE, {"F11": 5e-6, "F22": 5e-6}, start,
                       noise_free=(), x0=x0, fixed=fixed)
    assert stab.method == "stabilized" and stab.converged and fem.converged
    assert _plant_eigs(oem, UNSTABLE_U0).real.max() < 0
    for r in (stab, fem):
        lam = _plant_eigs(r, UNSTABLE_U0).real.max()
        assert 0.6 < lam < 0.8
    assert np.allclose(stab.values, fem.values, rtol=2e-3)
    assert abs(_plant_eigs(stab, UNSTABLE_U0).real.max() - _plant_eigs(fem, UNSTABLE_U0).real.max()) < 0.01


def test_gain_matrix_forms():

    m = unstable_aircraft_model()
    S = gain_matrix(m, {"w": {"w": 0.05}}, ("az", "w", "q"))
    assert np.array_equal(S, np.array(UNSTABLE_S))
    with pytest.raises(InputError, match="2 x 3"):
        gain_matrix(m, [[0.0, 0.05]], ("az", "w", "q"))
    with pytest.raises(InputError, match="not fitted"):
        gain_matrix(m, {"w": {"theta": 1.0}}, ("az", "w", "q"))


# --------------------------------------------------------------------------------------------
# problem files (method dispatch: [estimation] method, [fem] / [stabilized] tables)
# --------------------------------------------------------------------------------------------
@needs_hfb
def test_hfb320_fem_problem_file_is_the_direct_setup(hfb):
    """problems/hfb320/fem.toml (TC4-FEM: README start values, all 15 free) runs the same
    estimate as the direct call with the book's tolerance (1e-9 relative)."""
    from ffad_opt.identify.problem_files.problem import load_problem, run_problem

    rec, m, prob, _, _ = hfb
    spec = load_problem("hfb320/fem")
    assert spec.method == "fem" and set(spec.method_options["fem"]) >= set(NOISE)
    res = run_problem(spec, shared=HFB.parents[2])
    direct = estimate_fem(m, rec.t, rec.u, rec.y, PARAMS, NOISE, BOOK_START, problem=prob)
    assert res.method == "fem" and res.names == direct.names
    assert np.allclose(res.values, direct.values, rtol=1e-9, atol=0)


@needs_uac
def test_unstable_aircraft_problem_file_runs_stabilized_and_fem(uac):
    """problems/fvsysid/unstable-aircraft.toml with method stabilized ([stabilized] gain =
    TC9's S) and fem ([fem] F11 = F22 = 5e-6 fixed) gives the direct estimates."""
    import dataclasses

    from ffad_opt.identify.problem_files.problem import load_problem, run_problem

    rec, m, start, fixed = uac
    spec = load_problem("fvsysid/unstable-aircraft")
    x0 = {"w": 0.0, "q": 0.0}
    stab = run_problem(dataclasses.replace(spec, method="stabilized"), shared=UAC.parents[2])
    ref = estimate_stabilized(m, rec.t, rec.u, rec.y, UAC_FREE, UNSTABLE_S, start, x0=x0, fixed=fixed)
    assert stab.method == "stabilized" and np.allclose(stab.values, ref.values, rtol=1e-9)
    fem = run_problem(dataclasses.replace(spec, method="fem"), shared=UAC.parents[2])
    ref = estimate_fem(m, rec.t, rec.u, rec.y, UAC_FREE, {"F11": 5e-6, "F22": 5e-6}, start, noise_free=(),
                       x0=x0, fixed=fixed)
    assert fem.method == "fem" and fem.names == UAC_FREE and np.allclose(fem.values, ref.values, rtol=1e-9)


def test_method_tables_are_checked():
    from ffad_opt.identify.methods.filter_error.estimate import run_fem
    from ffad_opt.identify.core.oeproblem import setup
    from ffad_opt.identify.methods.stabilized.estimate import run_stabilized

    m = hfb320_model()
    t, u = _hfb_inputs(50)
    base = setup(m, t, u, np.ones((50, m.ny)), PARAMS, x0=BOOK_X0)
    with pytest.raises(InputError, match=r"\[fem\]: unknown key 'F55'"):
        run_fem(base, BOOK_START, {"F55": 0.1})
    with pytest.raises(InputError, match=r"\[fem\] F11: must be a number or"):
        run_fem(base, BOOK_START, {"F11": {"value": 0.1}})
    with pytest.raises(InputError, match=r"\[fem\]: bad value"):
        run_fem(base, BOOK_START, {"F11": 0.1, "derivatives": "numeric"})
    with pytest.raises(InputError, match=r"\[fem\]: bad value.*'jit'"):
        run_fem(base, BOOK_START, {"F11": 0.1, "jit": "yes"})
    with pytest.raises(InputError, match=r"needs the gain S"):
        run_stabilized(base, BOOK_START, {})
    with pytest.raises(InputError, match=r"\[stabilized\]: unknown key"):
        run_stabilized(base, BOOK_START, {"S": [[0.0]]})
    weighted = setup(m, t, u, np.ones((50, m.ny)), PARAMS, x0=BOOK_X0, weights={"V": 0.5})
    with pytest.raises(IdentificationError, match="unit weights"):
        run_fem(weighted, BOOK_START, {"F11": 0.1})


# --------------------------------------------------------------------------------------------
# the FFAD (identify/models/aeroelastic/family.py model, turbulence as process noise)
# --------------------------------------------------------------------------------------------
def test_fem_serves_the_ffad_with_process_noise():
    """A 6 s FFAD record (the committed 3-2-1-1 log's inputs and trim, 5 RK4 substeps per
    sample) simulated with white process noise on alpha_dot (F22 = 0.01) and q_dot (F44 =
    0.05) plus the logs' sensor noise: filter error recovers CL_alpha, Cm_alpha, Cm_q within 3
    sigma and F22, F44 within 25 %; F33 (theta_dot = q is kinematic) ends at its bound 0."""
    from ffad_opt.flightlog import read_log
    from ffad_opt.identify.models.aeroelastic.family import identify_log
    from ffad_opt.identify.methods.filter_error.estimate import run_fem
    from ffad_opt.identify.core.oeproblem import setup as oe_setup

    root = Path(__file__).resolve().parents[1]
    free = ("CL_alpha", "Cm_alpha", "Cm_q")
    ident = identify_log(read_log(root / "data" / "flighttest" / "ffad_3000ft_60fps_3211_delta3.csv"),
                         free=free, x0_mode="trim", estimate_x0=(), max_iter=1)
    b0 = ident.problem
    m, dt, ns = b0.model, b0.dt, b0.simulator.substeps
    n = int(round(6.0 / dt)) + 1
    U, p, x0 = b0.U[:n], b0.p_base.copy(), b0.x0_base.copy()
    truth = np.array([p[m.params.index(k)] for k in free])
    F = np.zeros(m.nx)
    F[m.states.index("alpha")], F[m.states.index("q")] = 0.01, 0.05
    rng = np.random.default_rng(3)
    step = rk4_step(m, dt / ns)
    X = np.empty((n, m.nx))
    X[0] = x0
    for k in range(n - 1):
        x = X[k]
        for i in range(ns):
            x = np.asarray(step(x, U[k] + (U[k + 1] - U[k]) * (i / ns),
                                U[k] + (U[k + 1] - U[k]) * ((i + 1) / ns), p)).ravel()
        X[k + 1] = x + np.sqrt(dt) * F * rng.normal(size=m.nx)
    oi = [m.outputs.index(o) for o in b0.outputs]
    sd = {"airspeed": 0.3, "alpha": np.radians(0.2), "theta": np.radians(0.1), "q": np.radians(0.3),
          "az": 0.02 * 32.174, "altitude": 1.0}
    Z = np.array([np.asarray(m.g(X[k], U[k], p)).ravel()[oi] for k in range(n)])
    Z = Z + rng.normal(size=Z.shape) * np.array([sd[o] for o in b0.outputs])
    fixed = {k: float(v) for k, v in zip(m.params, p) if k not in free}
    sim = build_simulator(m, dt, n, free, 0, substeps=ns)
    base = oe_setup(m, np.arange(n) * dt, U, Z, free, x0=x0, simulator=sim, outputs=b0.outputs, fixed=fixed)
    res = run_fem(base, {k: 1.2 * v for k, v in zip(free, truth)})
    assert res.converged and res.names[3:] == ("F22", "F33", "F44")
    assert np.abs((res.values[:3] - truth) / res.stderr[:3]).max() < 3
    assert abs(res["F22"].value / 0.01 - 1) < 0.25 and abs(res["F44"].value / 0.05 - 1) < 0.25
    assert res["F33"].at_bound and res["F33"].value == 0.0
