"""Several segments in one estimate (SegmentedProblem): stacking, names, initial states,
exact sensitivities, no integration across a boundary, errors."""
from __future__ import annotations

import numpy as np
import pytest

from ffad_opt.errors import IdentificationError, InputError
from ffad_opt.identify.core.model import build_model
from ffad_opt.identify.core.oeproblem import setup, start_vector
from ffad_opt.identify.core.segments import Segment, build_segmented
from ffad_opt.identify.core.simulator import build_simulator

# the TC11 short-period structure (README of ../shared/data/fvsysid), with round values
TRUE = {"Z0": -0.002, "Zalpha": -0.8, "Zq": 0.02, "Zde": -0.15,
        "M0": 0.05, "Malpha": -3.0, "Mq": -1.2, "Mde": -4.0}
FREE = tuple(TRUE)
DT = 0.04


def short_period():
    return build_model(
        "short-period", ("alpha", "q"), ("de",), ("alpha", "q"), FREE,
        dynamics=lambda x, u, p: {
            "alpha": p["Z0"] + p["Zalpha"] * x["alpha"] + (1 + p["Zq"]) * x["q"] + p["Zde"] * u["de"],
            "q": p["M0"] + p["Malpha"] * x["alpha"] + p["Mq"] * x["q"] + p["Mde"] * u["de"]},
        observations=lambda x, u, p: [x["alpha"], x["q"]],
        defaults=TRUE)


def multistep(n, amp, t0=0.4):
    t = np.arange(n) * DT
    u = np.zeros(n)
    for a, b, s in ((t0, t0 + 0.6, 1), (t0 + 0.6, t0 + 1.0, -1), (t0 + 1.0, t0 + 1.2, 1), (t0 + 1.2, t0 + 1.4, -1)):
        u[(t >= a) & (t < b)] = s * amp
    return t, u[:, None]


@pytest.fixture(scope="module")
def model():
    return short_period()


@pytest.fixture(scope="module")
def records(model):
    """Two noisy records with different inputs, lengths and initial states."""
    rng = np.random.default_rng(11)
    out = []
    for n, amp, x0 in ((200, 0.02, (0.05, 0.0)), (150, -0.03, (0.08, 0.01))):
        t, u = multistep(n, amp)
        sim = build_simulator(model, DT, n)
        y = sim.simulate(np.array(x0), u, model.param_vector(TRUE))
        out.append((t, u, y + rng.normal(0, [2e-4, 5e-4], size=y.shape), np.array(x0)))
    return out


def test_stacking_equals_the_segments_simulated_alone(model, records):
    (t1, u1, z1, x1), (t2, u2, z2, x2) = records
    segs = [Segment("a", t1, u1, z1, x0="fixed", x0_values=dict(zip(model.states, x1))),
            Segment("b", t2, u2, z2, x0="estimate", output_bias=("q",))]
    prob = build_segmented(model, segs, FREE)
    assert prob.names == FREE + ("x0_alpha[b]", "x0_q[b]", "bias_q[b]")
    assert prob.kinds[-3:] == ("x0", "x0", "bias")
    assert prob.lengths == (200, 150) and prob.Z.shape == (350, 2)
    theta = prob.start_vector({"x0_alpha[b]": 0.08, "x0_q[b]": 0.01, "bias_q[b]": 1e-3})
    # the estimated x0 of segment b starts at its first sample unless given
    assert prob.start_vector(None)[FREE.__len__()] == pytest.approx(z2[0, 0])
    Y = prob.simulate(theta)
    p = model.param_vector(TRUE)
    ya = build_simulator(model, DT, 200).simulate(x1, u1, p)
    yb = build_simulator(model, DT, 150).simulate(x2, u2, p) + [0.0, 1e-3]
    np.testing.assert_allclose(Y[:200], ya, rtol=1e-12, atol=1e-15)
    # segment b starts from its own x0 at its own first sample: no integration across the
    # boundary (the state at the end of a is far from x0 of b)
    np.testing.assert_allclose(Y[200:], yb, rtol=1e-12, atol=1e-15)
    assert Y[200, 0] == pytest.approx(0.08, abs=1e-15)


def test_stacked_sensitivities_match_central_differences(model, records):
    (t1, u1, z1, _), (t2, u2, z2, _) = records
    segs = [Segment("a", t1, u1, z1, x0="estimate", estimate_x0=("q",), output_bias=("alpha",)),
            Segment("b", t2, u2, z2, x0="estimate", output_bias=("q",))]
    prob = build_segmented(model, segs, FREE)
    theta = prob.start_vector(None)
    _, dY = prob.simulate_sens(theta)
    for j in range(prob.n_theta):
        h = 1e-6 * max(1.0, abs(theta[j]))
        tp, tm = theta.copy(), theta.copy()
        tp[j] += h
        tm[j] -= h
        fd = (prob.simulate(tp) - prob.simulate(tm)) / (2 * h)
        # linear model: central differences are exact up to round-off (~1e-10 relative)
        np.testing.assert_allclose(dY[:, :, j], fd, atol=1e-7 * max(1.0, np.abs(fd).max()),
                                   err_msg=prob.names[j])
    # per-segment quantities do not act on the other segment
    ia = prob.names.index("x0_q[a]")
    ib = prob.names.index("bias_q[b]")
    assert np.all(dY[200:, :, ia] == 0) and np.all(dY[:200, :, ib] == 0)


def test_tc11_book_setup_both_segments_from_the_first_sample_of_segment_one(model, records):
    (t1, u1, z1, _), (t2, u2, z2, _) = records
    first = dict(zip(model.states, z1[0]))
    book = build_segmented(model, [Segment("elv1", t1, u1, z1),
                                   Segment("elv2", t2, u2, z2, x0="fixed", x0_values=first)], FREE)
    own = build_segmented(model, [Segment("elv1", t1, u1, z1), Segment("elv2", t2, u2, z2)], FREE)
    x_book = book.initial_state(book.start_vector(None))
    x_own = own.initial_state(own.start_vector(None))
    assert x_book["alpha[elv2]"] == z1[0, 0] and x_book["q[elv2]"] == z1[0, 1]
    assert x_own["alpha[elv2]"] == z2[0, 0] and x_own["q[elv1]"] == z1[0, 1]
    assert book.names == FREE  # nothing per segment is estimated


def test_equal_segments_share_one_simulator(model, records):
    t1, u1, z1, _ = records[0]
    calls = []

    def factory(dt, n, n_extra):
        calls.append((dt, n, n_extra))
        return build_simulator(model, dt, n, wrt=FREE, n_extra=n_extra)

    prob = build_segmented(model, [Segment("a", t1, u1, z1), Segment("b", t1, u1[::-1], z1)], FREE,
                           simulator_factory=factory)
    assert len(calls) == 1 and prob.segments[0].simulator is prob.segments[1].simulator


def test_single_segment_agrees_with_the_plain_problem(model, records):
    t1, u1, z1, _ = records[0]
    plain = setup(model, t1, u1, z1, FREE, estimate_x0=("alpha", "q"))
    seg = build_segmented(model, [Segment("only", t1, u1, z1, x0="estimate")], FREE)
    th = start_vector(plain, None)
    np.testing.assert_array_equal(seg.start_vector(None), th)
    Yp, dYp = plain.simulate_sens(th)
    Ys, dYs = seg.simulate_sens(th)
    np.testing.assert_allclose(Ys, Yp, rtol=0, atol=0)
    np.testing.assert_allclose(dYs, dYp, rtol=0, atol=0)
    assert seg.model_params(th) == pytest.approx(TRUE)


def test_bounds_and_start_by_unsuffixed_name_apply_to_every_segment(model, records):
    (t1, u1, z1, _), (t2, u2, z2, _) = records
    segs = [Segment("a", t1, u1, z1, x0="estimate"), Segment("b", t2, u2, z2, x0="estimate")]
    prob = build_segmented(model, segs, FREE, bounds={"x0_q": (-0.5, 0.5), "x0_alpha[b]": (0, 1),
                                                      "Mq": (-5, 0)})
    i = prob.names.index
    assert prob.lower[i("x0_q[a]")] == -0.5 and prob.upper[i("x0_q[b]")] == 0.5
    assert prob.lower[i("x0_alpha[b]")] == 0 and np.isinf(prob.lower[i("x0_alpha[a]")])
    assert prob.upper[i("Mq")] == 0
    th = prob.start_vector({"x0_q": 0.02, "x0_q[b]": 0.03, "Mq": -1.0})
    assert th[i("x0_q[a]")] == 0.02 and th[i("x0_q[b]")] == 0.03 and th[i("Mq")] == -1.0


def test_segment_errors_are_one_line_and_name_the_segment(model, records):
    (t1, u1, z1, _), (t2, u2, z2, _) = records
    with pytest.raises(IdentificationError, match=r"segment 'short' has 2 samples, not more than the 2 states"):
        build_segmented(model, [Segment("a", t1, u1, z1), Segment("short", t2[:2], u2[:2], z2[:2])], FREE)
    with pytest.raises(InputError, match="duplicate segment names: a, a"):
        build_segmented(model, [Segment("a", t1, u1, z1), Segment("a", t2, u2, z2)], FREE)
    with pytest.raises(InputError, match=r"segment 'b': unknown x0 choice 'first'"):
        build_segmented(model, [Segment("b", t1, u1, z1, x0="first")], FREE)
    with pytest.raises(IdentificationError, match=r"segment 'b': x0 = 'fixed' needs x0 values"):
        build_segmented(model, [Segment("b", t1, u1, z1, x0="fixed")], FREE)
    with pytest.raises(InputError, match=r"segment 'b': inputs must have shape"):
        build_segmented(model, [Segment("b", t1, u1[:-1], z1)], FREE)
    with pytest.raises(IdentificationError, match="unknown name in start 'x0_V'"):
        build_segmented(model, [Segment("a", t1, u1, z1)], FREE).start_vector({"x0_V": 1.0})
    with pytest.raises(IdentificationError, match="unknown name in bounds 'bias_q'"):
        build_segmented(model, [Segment("a", t1, u1, z1)], FREE, bounds={"bias_q": (0, 1)})
