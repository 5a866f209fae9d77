"""Output-error engine on a small synthetic model (no flight data needed)."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ffad_opt.errors import IdentificationError, InputError
from ffad_opt.identify.core.engine import estimate, evaluate_cost, multistart
from ffad_opt.identify.core.model import OutputErrorModel, build_model
from ffad_opt.identify.core.oeproblem import setup
from ffad_opt.identify.core.sensitivity import output_sensitivity, rk4_step, sensitivity_step
from ffad_opt.identify.core.simulator import build_simulator

TRUE = {"k": 4.0, "c": 0.6, "b": 2.0}
SIGMA = np.array([0.01, 0.02, 0.05])  # noise std of (x, v, a)
X0 = {"x": 0.05, "v": 0.0}
DT = 0.05
N = 401


def pendulum(extra_params=()) -> OutputErrorModel:
    """xdot = v, vdot = -k sin(x) - c v + b u; outputs x, v, a = vdot."""

    def acc(x, u, p):
        a = -p["k"] * ca.sin(x["x"]) - p["c"] * x["v"] + p["b"] * u["u"]
        for name in extra_params:
            a = a + 0.0 * p[name] if name == "unused" else a
        return a

    params = ("k", "c", "b") + tuple(extra_params)
    return build_model(
        "pendulum", ("x", "v"), ("u",), ("x", "v", "a"), params,
        dynamics=lambda x, u, p: {"x": x["v"], "v": acc(x, u, p)},
        observations=lambda x, u, p: [x["x"], x["v"], acc(x, u, p)],
        constants={"g": 9.81}, defaults={**TRUE, **{n: 1.0 for n in extra_params}},
    )


def doublet_input(n=N, dt=DT):
    t = np.arange(n) * dt
    u = np.zeros(n)
    # 3-2-1-1 multistep, then a pulse
    for t0, t1, a in ((1.0, 2.5, 0.4), (2.5, 3.5, -0.4), (3.5, 4.0, 0.4), (4.0, 4.5, -0.4),
                      (12.0, 12.5, 0.6)):
        u[(t >= t0) & (t < t1)] = a
    return t, u[:, None]


@pytest.fixture(scope="module")
def model():
    return pendulum()


@pytest.fixture(scope="module")
def data(model):
    t, u = doublet_input()
    sim = build_simulator(model, DT, N)
    y_true = sim.simulate([X0["x"], X0["v"]], u, [TRUE["k"], TRUE["c"], TRUE["b"]])
    rng = np.random.default_rng(12345)
    y = y_true + rng.normal(size=y_true.shape) * SIGMA
    return t, u, y, y_true


# ----------------------------------------------------------------------------------------
# model and discretisation
# ----------------------------------------------------------------------------------------
def test_model_functions_are_named(model):
    assert model.f.name_in() == ["x", "u", "p"] and model.f.name_out() == ["xdot"]
    assert model.g.name_out() == ["y"]
    assert (model.nx, model.nu, model.ny, model.np) == (2, 1, 3, 3)
    with pytest.raises(TypeError):
        model.constants["g"] = 1.0  # read-only


def test_model_rejects_inconsistent_sizes(model):
    with pytest.raises(InputError, match="names give"):
        OutputErrorModel("bad", ("x",), ("u",), ("x", "v", "a"), ("k", "c", "b"), model.f, model.g)
    with pytest.raises(InputError, match="duplicate"):
        build_model("bad", ("x", "x"), ("u",), ("y",), ("k",), lambda x, u, p: [0, 0],
                    lambda x, u, p: [0])


def test_rk4_step_input_convention():
    # xdot = u: one RK4 step integrates the input exactly for the book's convention
    m = build_model("int", ("x",), ("u",), ("x",), ("a",), lambda x, u, p: [u["u"]],
                    lambda x, u, p: [x["x"]])
    F = rk4_step(m, 0.1)
    x1 = float(F(0.0, 1.0, 3.0, 0.0))
    # k1 = u_k, k2 = k3 = (u_k + u_k1)/2, k4 = u_k1 -> dt*(1 + 2*2 + 2*2 + 3)/6
    assert x1 == pytest.approx(0.1 * (1 + 4 + 4 + 3) / 6)


def test_step_sensitivity_matches_central_differences(model):
    step = rk4_step(model, DT)
    sstep = sensitivity_step(model, DT, ("k", "b"), n_extra=1)
    x = np.array([0.3, -0.2])
    p = np.array([4.0, 0.6, 2.0])
    S = np.array([[0.1, 0.0, 1.0], [0.0, 0.2, 0.0]])
    xn, Sn = (np.asarray(v) for v in sstep(x, S, 0.3, -0.1, p))
    assert np.allclose(xn.ravel(), np.asarray(step(x, 0.3, -0.1, p)).ravel())
    h = 1e-6
    # d x_next / d p_j (with x depending on p through S): chain rule by central differences
    for col, (pi, dx) in enumerate(((0, S[:, 0]), (2, S[:, 1]), (None, S[:, 2]))):
        dp = np.zeros(3)
        if pi is not None:
            dp[pi] = h
        fp = np.asarray(step(x + h * dx, 0.3, -0.1, p + dp)).ravel()
        fm = np.asarray(step(x - h * dx, 0.3, -0.1, p - dp)).ravel()
        assert np.allclose(Sn[:, col], (fp - fm) / (2 * h), rtol=1e-6, atol=1e-9)
    out = output_sensitivity(model, ("k", "b"), n_extra=1)
    y, dy = (np.asarray(v) for v in out(x, S, 0.3, p))
    assert y.shape == (3, 1) and dy.shape == (3, 3)


@pytest.mark.parametrize("mode", ["mapaccum", "loop"])
def test_record_sensitivities_match_central_differences(model, data, mode):
    t, u, _, _ = data
    sim = build_simulator(model, DT, 120, wrt=("k", "c", "b"), n_extra=2, mode=mode)
    x0 = np.array([0.05, 0.1])
    p = np.array([4.0, 0.6, 2.0])
    S0 = np.zeros((2, 5))
    S0[0, 3] = S0[1, 4] = 1.0  # last two columns: initial states
    U = u[:120]
    Y, dY = sim.sensitivities(x0, S0, U, p)
    assert dY.shape == (120, 3, 5)
    assert np.allclose(Y, sim.simulate(x0, U, p))
    fd = np.empty_like(dY)
    for j in range(5):
        h = 1e-6 * max(1.0, abs(p[j]) if j < 3 else 1.0)
        pp, pm, xp, xm = p.copy(), p.copy(), x0.copy(), x0.copy()
        if j < 3:
            pp[j] += h
            pm[j] -= h
        else:
            xp[j - 3] += h
            xm[j - 3] -= h
        fd[:, :, j] = (sim.simulate(xp, U, pp) - sim.simulate(xm, U, pm)) / (2 * h)
    scale = np.max(np.abs(fd), axis=(0, 1))
    assert np.all(np.max(np.abs(dY - fd), axis=(0, 1)) <= 1e-6 * scale + 1e-9)


def test_mapaccum_and_loop_agree(model, data):
    t, u, _, _ = data
    a = build_simulator(model, DT, N, mode="mapaccum")
    b = build_simulator(model, DT, N, mode="loop")
    args = ([0.05, 0.0], u, [4.0, 0.6, 2.0])
    assert np.allclose(a.simulate(*args), b.simulate(*args), rtol=0, atol=1e-13)


# ----------------------------------------------------------------------------------------
# estimation
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("start", [{"k": 2.0, "c": 0.2, "b": 1.0}, {"k": 7.0, "c": 1.5, "b": 3.5}])
@pytest.mark.parametrize("method", ["gauss-newton", "levenberg-marquardt"])
def test_recovers_true_parameters_within_3_sigma(model, data, start, method):
    t, u, y, _ = data
    res = estimate(model, t, u, y, ("k", "c", "b"), start=start, x0=X0, tol=1e-8, method=method)
    assert res.converged, res.message
    for name, true in TRUE.items():
        p = res[name]
        assert p.initial == start[name]
        assert abs(p.value - true) < 3 * p.stderr, (name, p.value, p.stderr)
        assert p.stderr_percent == pytest.approx(100 * p.stderr / abs(p.value))
    # R estimates the noise variances
    assert np.allclose(np.sqrt(np.diag(res.R)), SIGMA, rtol=0.15)
    assert res.cost == pytest.approx(np.prod(np.diag(res.R)))
    assert set(res.rms) == {"x", "v", "a"}
    assert res.history[0].iteration == 0 and res.history[-1].cost == pytest.approx(res.cost)
    assert all(h2.cost <= h1.cost for h1, h2 in zip(res.history, res.history[1:]))
    assert res.correlation.shape == (3, 3) and np.allclose(np.diag(res.correlation), 1.0)
    assert "k" in res.fit_report()


def test_two_starts_reach_the_same_optimum(model, data):
    t, u, y, _ = data
    a = estimate(model, t, u, y, ("k", "c", "b"), start={"k": 2.0, "c": 0.2, "b": 1.0}, x0=X0, tol=1e-10)
    b = estimate(model, t, u, y, ("k", "c", "b"), start={"k": 7.0, "c": 1.5, "b": 3.5}, x0=X0, tol=1e-10)
    assert np.allclose(a.values, b.values, rtol=1e-6)
    assert a.cost == pytest.approx(b.cost, rel=1e-9)


def test_stderr_is_cramer_rao(model, data):
    t, u, y, _ = data
    res = estimate(model, t, u, y, ("k", "c", "b"), x0=X0, tol=1e-10)
    assert np.allclose(res.covariance, np.linalg.inv(res.information), rtol=1e-8)
    assert np.allclose(res.stderr, np.sqrt(np.diag(res.covariance)))


def test_initial_state_and_bias_estimation(model, data):
    t, u, y, _ = data
    yb = y.copy()
    yb[:, 2] += 0.3  # accelerometer bias
    res = estimate(model, t, u, yb, ("k", "c", "b"), x0={"x": 0.0, "v": 0.0}, estimate_x0=("x",),
                   output_bias=("a",), tol=1e-10)
    assert res.names == ("k", "c", "b", "x0_x", "bias_a")
    assert res["bias_a"].kind == "bias" and res["x0_x"].kind == "x0"
    assert abs(res["bias_a"].value - 0.3) < 3 * res["bias_a"].stderr
    assert abs(res["x0_x"].value - X0["x"]) < 3 * res["x0_x"].stderr
    for name, true in TRUE.items():
        assert abs(res[name].value - true) < 3 * res[name].stderr
    assert res.x0["x"] == res["x0_x"].value


def test_bounds_are_enforced_by_projection(model, data):
    t, u, y, _ = data
    res = estimate(model, t, u, y, ("k", "c", "b"), start={"k": 2.0, "c": 0.2, "b": 1.0}, x0=X0,
                   bounds={"k": (None, 3.5), "c": (0.0, None)}, tol=1e-10)
    assert res["k"].value == 3.5 and res["k"].at_bound
    assert any("at its bound" in w for w in res.warnings)
    assert res.cost > estimate(model, t, u, y, ("k", "c", "b"), x0=X0, tol=1e-10).cost


def test_subset_free_and_fixed(model, data):
    t, u, y, _ = data
    res = estimate(model, t, u, y, ("c",), start={"c": 0.1}, x0=X0, fixed={"k": 4.0, "b": 2.0})
    assert res.names == ("c",)
    assert abs(res["c"].value - TRUE["c"]) < 3 * res["c"].stderr
    assert res.model_params["k"] == 4.0


def test_outputs_subset_and_weights(model, data):
    t, u, y, _ = data
    res = estimate(model, t, u, y[:, :2], ("k", "c", "b"), x0=X0, outputs=("x", "v"), tol=1e-8)
    assert res.outputs == ("x", "v") and res.R.shape == (2, 2)
    res_w = estimate(model, t, u, y, ("k", "c", "b"), x0=X0, weights={"a": 0.0}, tol=1e-8)
    assert res_w.outputs == ("x", "v")
    assert np.allclose(res_w.values, res.values, rtol=1e-6)


def test_weighted_cost_is_consistent(model, data):
    # cost = prod_i r_i^w_i (sum_i w_i ln r_i): the step, the acceptance and the stopping
    # test use it; the Cramer-Rao bound is that of the unweighted ML problem at the estimate
    t, u, y, _ = data
    start = {"k": 7.0, "c": 1.5, "b": 3.5}
    w = {"a": 10.0, "x": 0.5}
    res = estimate(model, t, u, y, ("k", "c", "b"), start=start, x0=X0, weights=w, tol=1e-10)
    assert res.converged, res.message
    assert all(h2.cost <= h1.cost for h1, h2 in zip(res.history, res.history[1:]))
    r = np.diag(res.R)
    assert res.cost == pytest.approx(r[0] ** 0.5 * r[1] * r[2] ** 10.0, rel=1e-10)
    prob = setup(model, t, u, y, ("k", "c", "b"), x0=X0, weights=w)
    assert evaluate_cost(model, t, u, y, res.best_values, problem=prob) == pytest.approx(res.cost,
                                                                                          rel=1e-10)
    Y, dY = prob.simulate_sens(res.values)
    M = np.einsum("kim,ki,kin->mn", dY, np.broadcast_to(1.0 / r, Y.shape), dY)
    assert np.allclose(res.information, M, rtol=1e-8)
    assert np.allclose(res.covariance, np.linalg.inv(M), rtol=1e-8)
    # stationary point of sum_i w_i ln r_i: G = sum S^T (w/r) e = 0
    wv = np.array([0.5, 1.0, 10.0])
    G = np.einsum("kim,ki->m", dY, (y - Y) * (wv / r))
    assert np.all(np.abs(G) * np.sqrt(np.diag(np.linalg.inv(M))) < 1e-6 * len(y))
    for name, true in TRUE.items():  # still a consistent estimator
        assert abs(res[name].value - true) < 4 * res[name].stderr
    # unit weights given explicitly: identical to no weights
    a = estimate(model, t, u, y, ("k", "c", "b"), start=start, x0=X0, tol=1e-10)
    b = estimate(model, t, u, y, ("k", "c", "b"), start=start, x0=X0, tol=1e-10,
                 weights={"x": 1.0, "v": 1.0, "a": 1.0})
    assert np.array_equal(a.values, b.values) and a.cost == b.cost and a.message == b.message
    assert "det(R)" in a.message and "weighted cost" in res.message


def test_predicted_decrease_stop(model, data):
    # Gauss-Newton from the true values converges in one step: the next step's predicted
    # relative decrease (2 G.d / N) is below tol/100, so no confirming simulation is spent
    t, u, y, _ = data
    tight = estimate(model, t, u, y, ("k", "c", "b"), x0=X0, tol=1e-12, max_iter=50)
    res = estimate(model, t, u, y, ("k", "c", "b"), x0=X0, tol=1e-4)
    assert res.converged and "predicted relative decrease" in res.message, res.message
    assert res.n_evaluations == res.iterations + 1
    assert res.cost <= tight.cost * (1 + 1e-6)
    assert np.all(np.abs(res.values - tight.values) < 0.01 * tight.stderr)


def test_default_x0_from_measured_states(model, data):
    t, u, y, _ = data
    prob = setup(model, t, u, y, ("k",))
    assert np.allclose(prob.x0_base, y[0, :2])


def test_unknown_parameter_name(model, data):
    t, u, y, _ = data
    with pytest.raises(IdentificationError, match=r"'kk'.*valid: k, c, b"):
        estimate(model, t, u, y, ("k", "kk"))
    with pytest.raises(IdentificationError, match="'zz'"):
        estimate(model, t, u, y, ("k",), start={"zz": 1.0})
    with pytest.raises(IdentificationError, match="'q'"):
        estimate(model, t, u, y, ("k",), estimate_x0=("q",))
    with pytest.raises(IdentificationError, match="both free and fixed"):
        estimate(model, t, u, y, ("k",), fixed={"k": 1.0})
    prob = setup(model, t, u, y, ("k", "c"))
    with pytest.raises(IdentificationError, match="differs from the free parameters"):
        estimate(model, t, u, y, ("k",), problem=prob)


def test_bad_inputs(model, data):
    t, u, y, _ = data
    with pytest.raises(InputError, match="shape"):
        estimate(model, t, u, y[:, :2], ("k",))
    with pytest.raises(InputError, match="uniformly"):
        estimate(model, t ** 2, u, y, ("k",))
    with pytest.raises(InputError, match="method"):
        estimate(model, t, u, y, ("k",), method="newton")


def test_too_few_samples(model, data):
    t, u, y, _ = data
    # 3 samples x 2 outputs = 6 numbers for 3 parameters + 2 variances: 6 > 5 is accepted
    setup(model, t[:3], u[:3], y[:3, :2], ("k", "c", "b"), x0=X0, outputs=("x", "v"))
    with pytest.raises(IdentificationError,
                       match=r"^too few data: 2 samples x 3 outputs = 6 numbers for 3 estimated "
                             r"quantities \+ 3 noise variances \(need more than 6\)$"):
        estimate(model, t[:2], u[:2], y[:2], ("k", "c", "b"), x0=X0)
    with pytest.raises(IdentificationError, match="too few data: 3 samples x 2 outputs"):
        setup(model, t[:3], u[:3], y[:3], ("k", "c", "b"), x0=X0, estimate_x0=("x",),
              weights={"a": 0.0})


def test_zero_sensitivity_parameter_is_an_error(data):
    t, u, y, _ = data
    m = pendulum(extra_params=("unused",))
    with pytest.raises(IdentificationError, match="unused"):
        estimate(m, t, u, y, ("k", "unused"), x0=X0)


def test_non_identifiable_pair_warns(data):
    # b enters only as the product b*b2: the information matrix is singular
    t, u, y, _ = data

    def acc(x, u, p):
        return -p["k"] * ca.sin(x["x"]) - p["c"] * x["v"] + p["b"] * p["b2"] * u["u"]

    m = build_model("prod", ("x", "v"), ("u",), ("x", "v", "a"), ("k", "c", "b", "b2"),
                    lambda x, u, p: [x["v"], acc(x, u, p)],
                    lambda x, u, p: [x["x"], x["v"], acc(x, u, p)], defaults={**TRUE, "b2": 1.0})
    res = estimate(m, t, u, y, ("k", "c", "b", "b2"), x0=X0, max_iter=20)
    text = " ".join(res.warnings)
    assert "ill-conditioned" in text and "b" in text and "b2" in text
    assert "high correlation" in text


def test_diverging_start_is_reported(model, data):
    t, u, y, _ = data
    with pytest.raises(IdentificationError, match="not finite"):
        estimate(model, t, u, y, ("k",), start={"k": -1e6}, x0=X0)


def test_evaluate_cost(model, data):
    t, u, y, y_true = data
    c = evaluate_cost(model, t, u, y, TRUE, x0=X0)
    assert c == pytest.approx(np.prod(np.mean((y - y_true) ** 2, axis=0)))


def test_multistart_keeps_the_best(model, data):
    t, u, y, _ = data
    ms = multistart(model, t, u, y, ("k", "c", "b"), boxes={"k": (0.5, 8.0), "c": (0.05, 2.0), "b": (0.2, 4.0)},
                    n=6, seed=3, x0=X0, tol=1e-8)
    assert ms.starts.shape == (6, 3)
    assert ms.best.cost == pytest.approx(np.min(ms.costs))
    assert ms.fraction > 0.5
    for name, true in TRUE.items():
        assert abs(ms.best[name].value - true) < 3 * ms.best[name].stderr
    with pytest.raises(IdentificationError, match="'zz'"):
        multistart(model, t, u, y, ("k",), boxes={"zz": (0, 1)}, n=2, x0=X0)


# ----------------------------------------------------------------------------------------
# sensitivity formulations, substeps, record layout, compilation
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["staged", "jacobian", "jacobian-reverse"])
def test_sensitivity_methods_agree(model, method):
    """The stage-wise chain rule and the step-map Jacobian give the same S_next (exact)."""
    ref = sensitivity_step(model, DT, ("k", "b"), n_extra=1, method="jacobian")
    got = sensitivity_step(model, DT, ("k", "b"), n_extra=1, method=method)
    x, p = np.array([0.3, -0.2]), np.array([4.0, 0.6, 2.0])
    S = np.array([[0.1, 0.0, 1.0], [0.0, 0.2, 0.0]])
    for a, b in zip(ref(x, S, 0.3, -0.1, p), got(x, S, 0.3, -0.1, p)):
        assert np.allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=1e-15)
    with pytest.raises(InputError, match="sensitivity method"):
        sensitivity_step(model, DT, ("k",), method="adjoint")


def test_choose_method_takes_fewest_operations(model):
    from ffad_opt.identify.core.sensitivity import choose_sensitivity_method, operation_cost, sensitivity_step as ss

    for compiled in (False, True):
        best = choose_sensitivity_method(model, DT, ("k", "c", "b"), compiled=compiled)
        costs = {m: operation_cost(ss(model, DT, ("k", "c", "b"), method=m), compiled)
                 for m in ("staged", "jacobian", "jacobian-reverse")}
        assert costs[best] == min(costs.values())
    f = ss(model, DT, ("k",), method="staged")
    assert operation_cost(f) == f.n_instructions() and operation_cost(f, compiled=True) > 0


@pytest.mark.parametrize("mode", ["mapaccum", "loop"])
def test_substeps_sensitivities_and_layout(model, data, mode):
    """3 RK4 substeps per sample: exact sensitivities, C-contiguous (N, ny, m) layout,
    and agreement with one step of dt/3 on a 3x finer record with the inputs interpolated."""
    t, u, _, _ = data
    n = 80
    U = u[:n]
    sim = build_simulator(model, DT, n, wrt=("k", "c"), n_extra=1, mode=mode, substeps=3)
    x0, p = np.array([0.05, 0.1]), np.array([4.0, 0.6, 2.0])
    S0 = np.zeros((2, 3))
    S0[1, 2] = 1.0
    Y, dY = sim.sensitivities(x0, S0, U, p)
    assert dY.shape == (n, 3, 3) and dY.flags.c_contiguous and Y.flags.c_contiguous
    assert np.allclose(Y, sim.simulate(x0, U, p), rtol=0, atol=1e-14)
    for j in range(3):
        h = 1e-6
        pp, pm, xp, xm = p.copy(), p.copy(), x0.copy(), x0.copy()
        if j < 2:
            pp[j] += h
            pm[j] -= h
        else:
            xp[1] += h
            xm[1] -= h
        fd = (sim.simulate(xp, U, pp) - sim.simulate(xm, U, pm)) / (2 * h)
        assert np.max(np.abs(dY[:, :, j] - fd)) <= 1e-6 * np.max(np.abs(fd)) + 1e-10
    fine_u = np.interp(np.arange(3 * (n - 1) + 1) / 3.0, np.arange(n), U[:, 0])[:, None]
    fine = build_simulator(model, DT / 3, len(fine_u)).simulate(x0, fine_u, p)
    assert np.allclose(Y, fine[::3], rtol=0, atol=1e-13)


def test_compiled_simulator_matches_and_falls_back(model, data, tmp_path, monkeypatch):
    import shutil

    t, u, _, _ = data
    monkeypatch.setenv("FFAD_CACHE_DIR", str(tmp_path / "c1"))
    args = (np.array([0.05, 0.1]), np.zeros((2, 3)), u[:150], np.array([4.0, 0.6, 2.0]))
    vm = build_simulator(model, DT, 150, jit=False)
    notes: list[str] = []
    jit = build_simulator(model, DT, 150, jit=True, notes=notes)
    if shutil.which("cc") or shutil.which("gcc") or shutil.which("clang"):
        assert jit.compiled and list((tmp_path / "c1").glob("ffad_oe_*.so")), notes
    for a, b in zip(vm.sensitivities(*args), jit.sensitivities(*args)):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-14)
    monkeypatch.setenv("FFAD_CACHE_DIR", str(tmp_path / "c2"))
    monkeypatch.setattr(shutil, "which", lambda *a, **k: None)
    notes = []
    none = build_simulator(model, DT, 150, jit=True, notes=notes)
    assert not none.compiled and any("no C compiler" in n for n in notes) and none.notes == tuple(notes)
    for a, b in zip(vm.sensitivities(*args), none.sensitivities(*args)):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("substeps, n_extra", [(1, 2), (3, 1), (2, 0)])
def test_compiled_row_major_staged_driver_matches(model, data, tmp_path, monkeypatch, substeps, n_extra):
    """The row-major staged sensitivity driver (used from ROW_KERNEL_MIN_COLUMNS columns on;
    forced here for 3-5 columns, odd counts padded) gives the virtual machine's result."""
    import shutil

    import ffad_opt.identify.core.simulator as mm

    if not (shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")):
        pytest.skip("no C compiler")
    t, u, _, _ = data
    monkeypatch.setenv("FFAD_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(mm, "ROW_KERNEL_MIN_COLUMNS", 1)
    m = 3 + n_extra
    S0 = np.zeros((2, m))
    S0[:, 3:] = np.eye(2)[:, :n_extra] + 0.25
    args = (np.array([0.05, 0.1]), S0, u[:150], np.array([4.0, 0.6, 2.0]))
    vm = build_simulator(model, DT, 150, n_extra=n_extra, substeps=substeps, method="staged")
    jit = build_simulator(model, DT, 150, n_extra=n_extra, substeps=substeps, method="staged", jit=True)
    assert jit.compiled and jit.native.rows
    Yv, dYv = vm.sensitivities(*args)
    Yj, dYj = jit.sensitivities(*args)
    assert dYj.shape == (150, 3, m)
    assert np.allclose(Yv, Yj, rtol=1e-12, atol=1e-14)
    assert np.allclose(dYv, dYj, rtol=1e-12, atol=1e-13)
    assert np.allclose(jit.simulate(*args[:1], *args[2:]), Yv, rtol=1e-12, atol=1e-14)


def test_constant_measured_output_is_named_as_stuck(model, data):
    """A measured output that never changes (a stuck sensor logged at a constant value) carries
    no information on the motion; the fit still runs on the other outputs, and the result names
    the constant channel (the residual-vs-signal 'poor fit' test cannot: its signal std is 0)."""
    t, u, y, _ = data
    y_stuck = y.copy()
    y_stuck[:, 2] = 1.65          # 'a' stuck at a constant
    res = estimate(model, t, u, y_stuck, ["k", "c", "b"], x0=X0)
    assert any(w.startswith("measured a constant") for w in res.warnings), res.warnings
    clean = estimate(model, t, u, y, ["k", "c", "b"], x0=X0)
    assert not any("constant over the record" in w for w in clean.warnings)
