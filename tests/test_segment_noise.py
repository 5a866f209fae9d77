"""Several logs in one filter-error estimate share the *sensors*, not the innovation variances
(``identify/methods/filter_error/segments.py`` ``segment_noise = "sensor"``, the pooled gains
of ``discrete_riccati.pooled_discrete_gains``).

Oracles: scipy's discrete Riccati solver with the common measurement noise (each record's
Kalman gain); central differences of the pooled gains (common and per-record columns, the
per-record ones through the common noise into the other records' gains); and an FFAD
identification on logs drawn from the identification model's *own* stochastic system (its
equations propagated by RK4 between samples, the exact sampled process noise of its gust state
added at every sample, the campaign's sensor noise), so the truth is inside the model family
and any bias is the estimator's.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from ffad_opt.identify.methods.filter_error.discrete_riccati import (discrete_gain, gain_noise_directions,
                                                                     pooled_discrete_gains, pooled_gain_derivatives,
                                                                     van_loan)


def _oscillator(omega, b, zeta=0.03, T=25.0, sigma=1.0):
    """A mode driven by a first-order gust with gain ``b`` (a log flown faster: larger ``b``);
    outputs the acceleration (gust feed-through) and the displacement."""
    A = np.array([[-1.0 / T, 0.0, 0.0], [0.0, 0.0, 1.0], [b * omega**2, -omega**2, -2 * zeta * omega]])
    Q = np.diag([2 * sigma**2 / T, 0.0, 0.0])
    C = np.array([A[2], [0.0, 1.0, 0.0]])
    return A, C, Q


RV = np.array([0.4, 1e-6])      # the sensors' noise variances, common to both records
DT = 0.02


def _systems():
    return [_oscillator(60.0, 0.002), _oscillator(60.0, 0.006)]


def _kalman(w):
    """Each record's Kalman gain with the common sensors and the weighted innovation variances."""
    kal, S = [], []
    for A, C, Q in _systems():
        Phi, Qd, _, _ = van_loan(A, Q, DT)
        P = sla.solve_discrete_are(Phi.T, C.T, Qd, np.diag(RV))
        kal.append(P @ C.T @ np.linalg.inv(C @ P @ C.T + np.diag(RV)))
        S.append(np.diag(C @ P @ C.T) + RV)
    return kal, sum(wi * Si for wi, Si in zip(w, S))


def test_pooled_gains_are_each_records_kalman_gain():
    """With ``r`` the sample-weighted innovation variances of the two records' Kalman filters
    (same sensors), the pooled solve gives back the common noise and each record's own gain.
    Solving each record for the noise that makes *its* innovation variances ``r`` (the former
    form) gives the strongly forced record 0.42 of the true accelerometer noise and a gain
    3.4 % off, the weakly forced one 1.8 times the noise and a gain 4.9 % off."""
    w = np.array([0.5, 0.5])
    kal, r = _kalman(w)
    gains = pooled_discrete_gains([(A, C, Q, DT) for A, C, Q in _systems()], r, w)
    for g, K in zip(gains, kal):
        np.testing.assert_allclose(g.rv, RV, rtol=1e-8)            # the same equation two ways
        np.testing.assert_allclose(g.K, K, rtol=1e-7, atol=1e-10 * np.max(np.abs(K)))
    A, C, Q = _systems()[1]
    alone = discrete_gain(A, C, Q, r, DT)
    assert alone.rv[0] < 0.5 * RV[0], alone.rv / RV
    assert np.max(np.abs(alone.K - kal[1])) > 0.02 * np.max(np.abs(kal[1]))


def test_pooled_gain_derivatives_match_central_differences():
    """Column 0 common (moves both records' A), column 1 record 0's own (its A only): the own
    column moves record 1's gain too, through the common noise (``gain_noise_directions``)."""
    systems = _systems()
    w = np.array([0.3, 0.7])
    r = _kalman(w)[1]
    rng = np.random.default_rng(4)
    dA = [rng.standard_normal((2, 3, 3)) for _ in systems]
    dA[1][1] = 0.0                                    # record 0's own column: not in record 1
    dC = [np.zeros((2, 2, 3)) for _ in systems]
    dQ = [np.zeros((2, 3, 3)) for _ in systems]
    gains = pooled_discrete_gains([(A, C, Q, DT) for A, C, Q in systems], r, w)
    D, owns = pooled_gain_derivatives(gains, [(C, dA[s], dC[s], dQ[s], DT) for s, (A, C, Q) in enumerate(systems)],
                                      w, n_common=1)
    assert owns[0].shape == (1, 2) and owns[1].shape == (1, 2)
    h = 1e-6
    for j in range(2):
        def K(sign):
            pert = [(A + sign * h * dA[s][j], C, Q, DT) for s, (A, C, Q) in enumerate(systems)]
            return [g.K for g in pooled_discrete_gains(pert, r, w)]
        fd = [(kp - km) / (2 * h) for kp, km in zip(K(+1), K(-1))]
        own0 = D[0][j]
        assert np.max(np.abs(own0 - fd[0])) < 1e-6 * np.max(np.abs(fd[0])), j
        if j == 0:
            got1 = D[1][0]
        else:    # record 0's own column in record 1's gain: dK_1/drv times drv of that column
            got1 = np.einsum("iab,i->ab", gain_noise_directions(gains[1], systems[1][1]), owns[0][0])
        assert np.max(np.abs(got1 - fd[1])) < 1e-6 * np.max(np.abs(fd[1])), j


# --------------------------------------------------------------------------------------------
# the FFAD on logs from the identification model's own stochastic system
# --------------------------------------------------------------------------------------------
def _model_logs(fp, truth, res, seed, substeps=10):
    """Logs with the model's outputs replaced by a run of its own sampled stochastic system at
    the truth (gust rms ``sigma_w`` = the campaign's), the campaign's sensor noise added."""
    import casadi as ca

    from ffad_opt.campaign import flight_log
    from ffad_opt.flightlog import FlightLog
    from ffad_opt.units import G0_FPS2

    model = fp.model
    p = np.array([truth.params[n] if n in truth.params else model.defaults.get(n, 0.0) for n in model.params])
    x, uk, uk1, pp = (ca.SX.sym(n, k) for n, k in (("x", model.nx), ("uk", model.nu), ("uk1", model.nu),
                                                  ("p", model.np)))
    xi = x
    for j in range(substeps):
        a, b = uk + (uk1 - uk) * (j / substeps), uk + (uk1 - uk) * ((j + 1) / substeps)
        k1 = model.f(xi, a, pp)
        k2 = model.f(xi + 0.5 * (fp.dt / substeps) * k1, 0.5 * (a + b), pp)
        k3 = model.f(xi + 0.5 * (fp.dt / substeps) * k2, 0.5 * (a + b), pp)
        k4 = model.f(xi + (fp.dt / substeps) * k3, b, pp)
        xi = xi + (fp.dt / substeps) / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("step", [x, uk, uk1, pp], [xi]).expand()
    ns = res[0].noise_std
    sd = {"airspeed": ns["airspeed_fps"], "alpha": math.radians(ns["alpha_deg"]),
          "theta": math.radians(ns["theta_deg"]), "q": math.radians(ns["q_degps"]), "az": ns["nz_g"] * G0_FPS2,
          "altitude": ns["altitude_ft"]}
    sd.update({c[:-5]: v for c, v in ns.items() if c.startswith("accel_")})
    rng = np.random.default_rng(seed)
    sigma = res[0].info["turbulence"]["sigma_w_fps"]
    logs = []
    for k, part in enumerate(fp.parts):
        x0 = np.append(res[k].op.x, 0.0)                      # trim, calm air at the first sample
        A = np.asarray(part.lin(x0, part.U[0], p)[0])
        Q = np.zeros_like(A)
        Q[-1, -1] = sigma**2
        _, Qd, _, _ = van_loan(A, Q, fp.dt)
        ev, V = np.linalg.eigh(Qd)
        Lq = V * np.sqrt(np.clip(ev, 0.0, None))
        X = np.empty((len(part.U), len(x0)))
        X[0] = x0
        for i in range(len(part.U) - 1):
            X[i + 1] = np.asarray(step(X[i], part.U[i], part.U[i + 1], p)).ravel() + Lq @ rng.standard_normal(len(x0))
        Y = np.asarray(model.g.map(len(X))(X.T, part.U.T, p)).T
        base_log = flight_log(res[k])
        ch = dict(base_log.channels)
        for j, o in enumerate(model.outputs):
            if o in ch:
                ch[o] = Y[:, j] + sd[o] * rng.standard_normal(len(Y))
        logs.append(FlightLog(base_log.time_s, ch, metadata=dict(base_log.metadata)))
    return logs


def test_ffad_gust_noise_unbiased_on_the_models_own_system(ffad):
    """Two 20 s logs (36 and 43 kt, seed 1) from the identification model's own system with
    sigma_w = 1 ft/s: the gust rms ``F12_12`` comes back within 3 standard errors (measured
    0.987 +- 0.014; its standard error at this length ~1.4 %).  With one innovation variance for
    both logs (``segment_noise = "innovation"``, the former form) the 43 kt log's larger gust
    response gave it too small a measurement noise and too large a gain: 0.919 +- 0.012 on the
    same logs, 6.8 standard errors low (the bias that pulled zeta2 down with it on the
    campaigns: docs/identification.md)."""
    from ffad_opt.campaign import CampaignSpec, flight_log, simulate_campaign, truth_vehicle
    from ffad_opt.identify.methods.filter_error.segments import segmented_filter_problem
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs

    free = ("zeta1", "omega1", "omega2", "zeta2")
    spec = CampaignSpec(seed=1, speeds_kt=(36.0, 43.0))
    truth = truth_vehicle(spec, ffad.vehicle)
    res = simulate_campaign(spec, truth)
    fixed = {"C_Q1_alpha": truth.params["C_Q1_alpha"]}
    sims: dict = {}
    ident = identify_ffad_logs([flight_log(r) for r in res], ffad.vehicle, free=free, method="fem", max_iter=1,
                               simulators=sims, fixed=fixed)
    fp = segmented_filter_problem(ident.problem, {"F12_12": 1.0}, riccati="discrete")
    assert fp.pool is not None
    logs = _model_logs(fp, truth, res, seed=11)
    F = {}
    for form in ("sensor", "innovation"):
        fit = identify_ffad_logs(logs, ffad.vehicle, free=free, method="fem", simulators=sims, fixed=fixed,
                                 method_options={"F12_12": 0.5, "segment_noise": form}).result
        assert fit.converged, form
        F[form] = fit["F12_12"]
    assert abs(F["sensor"].value - 1.0) < 3 * F["sensor"].stderr_corrected, F["sensor"]
    assert F["innovation"].value < 1.0 - 4 * F["innovation"].stderr_corrected, F["innovation"]


def test_pooled_segments_kc_gradient_and_finite_difference_mode(tmp_path, ffad):
    """Two 2 s logs (36, 43 kt): the stacked ``d diag(K_s C_s)/dtheta`` (the ``diag(K C) <= 1``
    safeguard's rows) includes a log's initial state moving the other log's gain through the
    common noise, and agrees with central differences of the gains; the book's finite-difference
    sensitivities (``derivatives = "central"``) agree with the exact ones (cross terms by
    differences of the other logs' runs) to 1e-5 (measured 4e-7)."""
    from ffad_opt.campaign import CampaignSpec, simulate_campaign
    from ffad_opt.flightlog import read_log
    from ffad_opt.identify.methods.filter_error.segments import segmented_filter_problem
    from ffad_opt.identify.models.aeroelastic.problem import identify_ffad_logs

    spec = CampaignSpec(seed=3, speeds_kt=(36.0, 43.0), duration_s=2.0)
    paths = []
    for kt, res in zip(spec.speeds_kt, simulate_campaign(spec)):
        paths.append(tmp_path / f"c_{kt:g}kt.csv")
        res.write(paths[-1])
    ident = identify_ffad_logs([read_log(p) for p in paths], ffad.vehicle, free=("C_Q1_alpha", "zeta1", "omega1"),
                               method="fem", max_iter=1, jit="off",
                               outputs=("airspeed", "alpha", "q", "az", "accel_wing_fwd"))
    R = np.array([0.09, 1.2e-5, 2.7e-5, 0.5, 0.4])
    dY = {}
    for d in ("exact", "central"):
        prob = segmented_filter_problem(ident.problem, {"F12_12": 0.2}, riccati="discrete", derivatives=d)
        prob.reset(R=R)
        theta = prob.start_vector({"F12_12": 0.2, "x0_w_gn": 0.3})
        dY[d] = prob.simulate_sens(theta)[1]
        if d == "exact":
            grad = prob.gain_at(theta).gradKC
            j = prob.names.index("x0_w_gn[c_36kt]")
            # h = 1e-4: the equilibrium initial state's solve rounds at ~1e-10, so smaller steps
            # are rounding-bound (measured own/cross error 2e-7 / 6e-5 here, 3e-5 / 6e-3 at 1e-6)
            h = 1e-4 * max(1.0, abs(theta[j]))
            tp, tm = theta.copy(), theta.copy()
            tp[j] += h
            tm[j] -= h
            fd = (prob.gain(tp, R, False).KC - prob.gain(tm, R, False).KC) / (2 * h)
            nx = prob.model.nx
            cross = np.max(np.abs(fd[nx:]))
            assert cross > 0          # the 43 kt log's gain moves with the 36 kt log's x0
            assert np.max(np.abs(grad[:nx, j] - fd[:nx])) < 1e-5 * np.max(np.abs(fd[:nx]))
            assert np.max(np.abs(grad[nx:, j] - fd[nx:])) < 1e-3 * cross
    scale = np.max(np.abs(dY["exact"]), axis=(0, 1)) + 1e-12
    assert np.max(np.max(np.abs(dY["exact"] - dY["central"]), axis=(0, 1)) / scale) < 1e-5
