"""What would narrow a flutter interval (ffad_opt.flutter.narrowing): the conditional standard
error if a group of considered parameters were known exactly."""
import math

import numpy as np
import pytest

from ffad_opt.flutter.narrowing import GROUPS, group_of, if_known_additive, if_known_joint
from ffad_opt.vehicle import load_vehicle


def _cov(n, seed):
    a = np.random.default_rng(seed).normal(size=(n, n))
    return a @ a.T + 0.1 * np.eye(n)


def test_joint_against_the_precision_form():
    """var(V | x_K) from the covariance (Schur complement of C_KK) against the independent
    precision-matrix form g_U' (Lambda_UU)^-1 g_U (Lambda = C^-1, U the names still unknown);
    exact up to rounding (1e-10 relative)."""
    names = ["C_Q1_alpha", "zeta1", "zeta2", "M1", "M2", "accel_cb_fwd_deflection1", "accel_cb_fwd_x_aft_ft"]
    considered = names[2:]
    C = _cov(len(names), 3)
    g = np.random.default_rng(4).normal(size=len(names))
    rows = {r["group"]: r for r in if_known_joint(C, g, names, considered)}
    lam = np.linalg.inv(C)
    for grp, members in (("modal damping", ["zeta2"]), ("generalized masses", ["M1", "M2"]),
                         ("all considered parameters", considered)):
        U = [i for i, n in enumerate(names) if n not in members]
        want = math.sqrt(g[U] @ np.linalg.solve(lam[np.ix_(U, U)], g[U]))
        assert rows[grp]["speed_ktas_stderr"] == pytest.approx(want, rel=1e-10)
        assert rows[grp]["names"] == members
    tot = math.sqrt(g @ C @ g)
    assert all(r["speed_ktas_stderr"] <= tot * (1 + 1e-12) for r in rows.values())
    ordered = [r["speed_ktas_stderr"] for r in if_known_joint(C, g, names, considered)][:-1]
    assert ordered == sorted(ordered)   # most narrowing first, "all" last


def test_additive_is_the_schmidt_joint_covariance():
    """The fixed-mode (Schmidt) reduction, the sum of the group's (g_c,j sd_j)^2, equals the
    joint-Gaussian one of the Schmidt joint covariance [[Ce + D P D', D P], [P D', P]] with
    g = (g_theta, direct) (to rounding)."""
    rng = np.random.default_rng(8)
    nf, nc = 3, 5
    free = ["C_Q1_alpha", "zeta1", "omega1"]
    cons = ["zeta2", "omega2", "M2", "accel_wing_fwd_deflection2", "inertia_scale"]
    Ce, D = _cov(nf, 1), rng.normal(size=(nf, nc))
    sd = rng.uniform(0.1, 2.0, nc)
    P = np.diag(sd ** 2)
    gt, direct = rng.normal(size=nf), rng.normal(size=nc)
    J = np.block([[Ce + D @ P @ D.T, D @ P], [P @ D.T, P]])
    g = np.concatenate([gt, direct])
    gc = direct + gt @ D
    contrib = (gc * sd) ** 2
    tot = float(gt @ Ce @ gt + contrib.sum())
    assert tot == pytest.approx(float(g @ J @ g), rel=1e-12)
    a = {r["group"]: r["speed_ktas_stderr"] for r in if_known_additive(tot, contrib, cons)}
    b = {r["group"]: r["speed_ktas_stderr"] for r in if_known_joint(J, g, free + cons, cons)}
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == pytest.approx(b[k], rel=1e-9)
    assert a["all considered parameters"] == pytest.approx(math.sqrt(gt @ Ce @ gt), rel=1e-9)


def test_every_prior_of_the_ffad_file_is_in_a_named_group():
    """The groups cover the 27 parameter names that carry priors in problems/ffad.toml (a name of
    no group would be reported alone: allowed, but the table would have lost a group), and the
    schema's mode and station names of a three-mode vehicle go where they belong."""
    v = load_vehicle("ffad")
    named = {g for g, _ in GROUPS}
    assert len(v.priors) == 27
    assert not [n for n in v.priors if group_of(n) not in named]
    assert [group_of(n) for n in ("zeta3", "omega2", "M1", "inertia_scale", "accel_wing_aft_deflection3",
                                  "accel_cb_fwd_x_aft_ft", "deflection_cg2", "C_Q2_alpha", "servo_tau_s")] == [
        "modal damping", "modal frequencies", "generalized masses", "mass and inertia", "sensor modal deflections",
        "sensor stations", "mode shape at the cg", "aerodynamic coefficients", "timing elements"]
    assert group_of("not_a_parameter") == "not_a_parameter"


def test_a_quantity_without_posterior_variance():
    """A considered parameter held at a bound has a zero row and column in the posterior
    covariance: knowing it removes nothing, and the others' figures are those without it
    (the pseudo-inverse; 1e-9)."""
    names = ["zeta1", "zeta2", "M2", "omega2"]
    C = _cov(4, 11)
    C[:, 1] = C[1, :] = 0.0
    g = np.array([1.0, 50.0, -3.0, 0.2])
    rows = {r["group"]: r["speed_ktas_stderr"] for r in if_known_joint(C, g, names, names[1:])}
    tot = math.sqrt(g @ C @ g)
    assert rows["modal damping"] == pytest.approx(tot, rel=1e-12)
    keep = [0, 2, 3]
    sub = {r["group"]: r["speed_ktas_stderr"] for r in if_known_joint(C[np.ix_(keep, keep)], g[keep],
                                                                        [names[i] for i in keep], ["M2", "omega2"])}
    assert rows["all considered parameters"] == pytest.approx(sub["all considered parameters"], rel=1e-9)
