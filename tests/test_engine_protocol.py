"""The engine on any EstimationProblem: the relax / step_constraint hooks, the method
dispatch, several segments, and the diagnostics / corrected errors every result carries."""
from __future__ import annotations

import numpy as np
import pytest

from ffad_opt.errors import IdentificationError, InputError
from ffad_opt.identify.core.engine import estimate, estimate_problem, multistart_problem
from ffad_opt.identify.methods import METHODS, parse_method, run_method
from ffad_opt.identify.core.oeproblem import setup
from ffad_opt.identify.core.protocol import EstimationProblem
from ffad_opt.identify.core.segments import Segment, build_segmented
from ffad_opt.identify.core.simulator import build_simulator

from test_segments import FREE, TRUE, multistep, short_period

SIGMA = np.array([2e-4, 5e-4])


@pytest.fixture(scope="module")
def model():
    return short_period()


def noisy_record(model, n, amp, x0, seed):
    t, u = multistep(n, amp)
    y = build_simulator(model, 0.04, n).simulate(np.array(x0), u, model.param_vector(TRUE))
    return t, u, y + np.random.default_rng(seed).normal(0, SIGMA, size=y.shape)


@pytest.fixture(scope="module")
def two_segments(model):
    return [noisy_record(model, 300, 0.02, (0.05, 0.0), 1), noisy_record(model, 250, -0.03, (0.08, 0.01), 2)]


def test_problems_satisfy_the_protocol(model, two_segments):
    t, u, z = two_segments[0]
    assert isinstance(setup(model, t, u, z, FREE), EstimationProblem)
    assert isinstance(build_segmented(model, [Segment("a", t, u, z)], FREE), EstimationProblem)


def test_two_segments_recover_the_parameters_and_report_per_segment(model, two_segments):
    (t1, u1, z1), (t2, u2, z2) = two_segments
    prob = build_segmented(model, [Segment("m1", t1, u1, z1, x0="estimate"),
                                   Segment("m2", t2, u2, z2, x0="estimate")], FREE)
    start = {k: v * 1.2 for k, v in TRUE.items()}
    res = estimate_problem(prob, start)
    assert res.converged and res.method == "oem" and res.lengths == (300, 250)
    # every parameter within 4 Cramer-Rao standard errors of the truth (false alarm ~1e-4 each)
    for k, v in TRUE.items():
        assert abs(res[k].value - v) < 4 * res[k].stderr, (k, res[k].value, v, res[k].stderr)
    assert res["x0_alpha[m2]"].value == pytest.approx(0.08, abs=4 * res["x0_alpha[m2]"].stderr)
    assert set(res.x0) == {"alpha[m1]", "q[m1]", "alpha[m2]", "q[m2]"}
    # white residuals: diagnostics near white and the colour correction near 1 (N = 550)
    assert res.diagnostics.lengths == (300, 250)
    assert np.all(np.abs(res.diagnostics.acf[:, 0]) < 0.15)
    f = res.stderr_corrected / res.stderr
    assert np.all((f > 0.85) & (f < 1.15)), f
    assert not any("coloured residuals" in w for w in res.warnings)
    # perturbed-start multistart: all starts end at the same optimum
    ms = multistart_problem(prob, {k: (0.7 * v, 1.3 * v) if v else (-0.01, 0.01) for k, v in TRUE.items()},
                            n=4, seed=3)
    assert ms.fraction == 1.0 and ms.best.cost == pytest.approx(res.cost, rel=1e-6)


class Hooked:
    """An OEProblem with counting hooks: relax scales nothing but returns theta (forces a
    re-simulation); step_constraint halves every step."""

    def __init__(self, base):
        self.base = base
        self.relaxed = []
        self.constrained = 0

    def __getattr__(self, name):
        return getattr(self.base, name)

    def relax(self, theta, r):
        self.relaxed.append(np.array(r))
        return np.array(theta)

    def step_constraint(self, theta, d):
        self.constrained += 1
        return 0.5 * d


def test_hooks_are_called_and_the_optimum_is_unchanged(model, two_segments):
    t, u, z = two_segments[0]
    base = setup(model, t, u, z, FREE)
    plain = estimate_problem(base, {k: v * 1.1 for k, v in TRUE.items()})
    hooked = Hooked(base)
    res = estimate_problem(hooked, {k: v * 1.1 for k, v in TRUE.items()}, max_iter=100)
    assert hooked.constrained >= res.iterations >= 1
    # relax at the start and after every accepted step that did not end the run
    assert len(hooked.relaxed) == res.iterations
    np.testing.assert_allclose(hooked.relaxed[0], np.mean((z - base.simulate(base.start_vector(
        {k: v * 1.1 for k, v in TRUE.items()}))) ** 2, axis=0), rtol=1e-12)
    # halved steps converge more slowly to the same optimum
    assert res.converged and res.cost == pytest.approx(plain.cost, rel=1e-4)
    assert res.iterations > plain.iterations


def test_method_dispatch(model, two_segments):
    t, u, z = two_segments[0]
    base = setup(model, t, u, z, FREE)
    assert METHODS == ("oem", "fem", "stabilized", "multiple-shooting")
    assert parse_method("levenberg-marquardt") == ("oem", "levenberg-marquardt")
    res = run_method("levenberg-marquardt", base, TRUE)
    assert res.method == "oem" and res.optimizer == "levenberg-marquardt" and res.converged
    ref = estimate(model, t, u, z, FREE, start=TRUE)
    assert res.cost == pytest.approx(ref.cost, rel=1e-6)
    with pytest.raises(InputError, match=r"unknown method 'newton'; valid: oem, fem, stabilized, multiple-shooting"):
        run_method("newton", base)
    with pytest.raises(InputError, match="method oem takes no options"):
        run_method("oem", base, options={"S": 1})


def test_a_method_without_its_runner_is_a_one_line_error(model, two_segments, monkeypatch):
    from ffad_opt.identify import methods

    t, u, z = two_segments[0]
    base = setup(model, t, u, z, FREE)
    monkeypatch.setitem(methods.RUNNERS, "stabilized", ("ffad_opt.identify.no_such_module", "run_stabilized"))
    with pytest.raises(IdentificationError, match=r"method 'stabilized' is not available yet "
                                                  r"\(ffad_opt\.identify\.no_such_module\.run_stabilized"):
        run_method("stabilized", base)
    monkeypatch.setitem(methods.RUNNERS, "stabilized", ("ffad_opt.identify.core.engine", "no_such_runner"))
    with pytest.raises(IdentificationError, match="not available yet"):
        run_method("stabilized", base)


def test_every_result_has_diagnostics_and_corrected_errors(model, two_segments):
    t, u, z = two_segments[1]
    res = estimate(model, t, u, z, FREE, start=TRUE)
    assert res.diagnostics is not None and res.diagnostics.outputs == ("alpha", "q")
    assert res.stderr_corrected.shape == res.stderr.shape
    assert all(np.isfinite(p.stderr_corrected) for p in res.params.values())
    assert "Bartlett" in res.correction_window
    text = res.fit_report()
    assert "[[Residual diagnostics]]" in text and "corrected" in text


def test_coloured_residuals_warn_in_one_line(model):
    # AR(1) phi = 0.95 sensor noise: the corrected errors exceed the Cramer-Rao ones > 1.5x
    n = 600
    t, u = multistep(n, 0.02)
    y = build_simulator(model, 0.04, n).simulate(np.array([0.05, 0.0]), u, model.param_vector(TRUE))
    rng = np.random.default_rng(9)
    e = np.zeros((n, 2))
    for k in range(1, n):
        e[k] = 0.95 * e[k - 1] + np.sqrt(1 - 0.95 ** 2) * rng.standard_normal(2)
    res = estimate(model, t, u, y + e * SIGMA, FREE, start=TRUE)
    msg = [w for w in res.warnings if w.startswith("coloured residuals")]
    assert len(msg) == 1 and "\n" not in msg[0]
    assert np.nanmax(res.stderr_corrected / res.stderr) > 1.5
    assert np.all(res.diagnostics.ljung_box > res.diagnostics.critical)
