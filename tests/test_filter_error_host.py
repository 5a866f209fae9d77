"""Issue 15: the filter-error method's host contract is a small explicit interface.

:class:`~ffad_opt.identify.methods.filter_error.relaxation.Relaxation` (the R relaxation and the
``diag(K C) <= 1`` safeguard) is an object held by its filter-error problem, and
:class:`~ffad_opt.identify.methods.filter_error.relaxation.FilterHost` lists what it uses of that
problem.  Checked here: the protocol names exactly the members the relaxation reads
(``self.host.X`` in its source, so the list cannot silently grow), both hosts (one record,
several segments) satisfy it, and the relaxation drives the estimate on both as before (an R
update and a restored gain on a simulated HFB-320 record)."""
from __future__ import annotations

import ast
import inspect

import numpy as np
import pytest

from ffad_opt.identify.methods.filter_error import relaxation as rx
from ffad_opt.identify.methods.filter_error.estimate import fem_setup
from ffad_opt.identify.methods.filter_error.problem import FilterProblem
from ffad_opt.identify.methods.filter_error.segments import SegmentedFilterProblem
from ffad_opt.identify.models.reference_cases import HFB320_X0, reference_model

NOISE = {"F11": 0.02, "F22": 0.002, "F33": 0.02, "F44": 0.02}


def _protocol_members() -> set[str]:
    names = set(getattr(rx.FilterHost, "__annotations__", {}))
    names |= {n for n, v in vars(rx.FilterHost).items()
              if not n.startswith("_") and (callable(v) or isinstance(v, property))}
    return names


def test_protocol_lists_exactly_what_the_relaxation_uses():
    tree = ast.parse(inspect.getsource(rx.Relaxation))
    used = {n.attr for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Attribute)
            and n.value.attr == "host" and isinstance(n.value.value, ast.Name) and n.value.value.id == "self"}
    assert used == _protocol_members() == set(rx.HOST_MEMBERS)
    assert len(rx.HOST_MEMBERS) == 13


@pytest.fixture(scope="module")
def hosts():
    m = reference_model("hfb320")
    rng = np.random.default_rng(0)
    n = 120
    t = np.arange(n) * 0.1
    de = -0.01 + 0.005 * np.sign(np.sin(0.7 * t)) + 1e-4 * rng.normal(size=n)
    u = np.column_stack([de, np.full(n, 11600.0)])
    from ffad_opt.identify.core.simulator import build_simulator

    sim = build_simulator(m, 0.1, n)
    p = np.array([m.defaults[k] for k in m.params])
    x0 = np.array([HFB320_X0[s] for s in m.states])
    y = np.asarray(sim.simulate(x0, u, p)) + 1e-3 * rng.normal(size=(n, len(m.outputs)))
    one = fem_setup(m, t, u, y, m.params, NOISE, x0=HFB320_X0)
    cols = [np.arange(one.n_theta)] * 2
    two = SegmentedFilterProblem([one, fem_setup(m, t, u, y, m.params, NOISE, x0=HFB320_X0)], ("a", "b"),
                                 one.names, one.kinds, cols, one.lower, one.upper)
    return one, two


def test_both_hosts_satisfy_the_protocol(hosts):
    one, two = hosts
    assert isinstance(one, FilterProblem) and isinstance(two, SegmentedFilterProblem)
    for h in (one, two):
        assert isinstance(h, rx.FilterHost)
        assert isinstance(h.relaxation, rx.Relaxation) and h.relaxation.host is h
        assert not isinstance(h, rx.Relaxation)   # composition, not a mixin


def test_relaxation_state_is_its_own_and_reset_clears_it(hosts):
    one, _ = hosts
    one.reset()
    theta = one.relaxation.feasible_start(one.start_vector(None))
    r0 = one.current_R().copy()
    assert r0.shape == (len(one.outputs),) and np.all(r0 > 0)     # set by ensure_R from K = 0
    assert np.array_equal(one.R, r0) and one.R is not one.current_R()
    one.relaxation.relax(theta, 2.0 * r0)          # call 1 of f_update_from = 3: R held
    assert np.array_equal(one.current_R(), r0) and one.relaxation.relax_calls == 1
    one.reset(R=r0 * 3.0)
    assert one.relaxation.relax_calls == 0 and np.allclose(one.current_R(), 3.0 * r0)


def test_segmented_host_gives_its_R_to_every_segment(hosts):
    _, two = hosts
    two.reset()
    theta = two.relaxation.feasible_start(two.start_vector(None))
    r = two.current_R()
    assert all(np.array_equal(p.R, r) for p in two.parts)
    kc = two.gain(theta, derivatives=False).KC
    assert kc.shape == (2 * two.model.nx,) and np.all(kc <= 1.0 + 1e-9)   # diag(K_s C_s) of both segments, <= 1 at the start


def test_compensation_weights_see_a_state_no_output_measures():
    """The F compensation's weights: ``c_ij^2`` where an output measures the state (the book's,
    bitwise), ``(C A^k)_ij^2`` with the first ``k`` that reaches an output where none does (the
    gust behind sensor-filter states), 0 where no ``k`` does.  States: x0 measured by y0, x1 a
    disturbance driving x0 (``a01 = 2``) and the filter x2 (``a21 = 3``), x2 measured by y1,
    x3 decoupled and unmeasured."""
    A = np.array([[-1.0, 2.0, 0.0, 0.0],
                  [0.0, -0.5, 0.0, 0.0],
                  [0.0, 3.0, -4.0, 0.0],
                  [0.0, 0.0, 0.0, -2.0]])
    C = np.array([[0.7, 0.0, 0.0, 0.0],
                  [0.0, 0.0, 1.5, 0.0]])
    W = rx.compensation_weights(A, C)
    assert np.array_equal(W[:, [0, 2, 3]], (C * C)[:, [0, 2, 3]])          # measured: c^2 (bitwise); x3: 0
    assert np.allclose(W[:, 1], [(0.7 * 2.0) ** 2, (1.5 * 3.0) ** 2], rtol=1e-14, atol=0)   # x1: C A, k = 1
    C2 = C.copy()
    C2[0, 1] = 0.1                                                         # x1 measured by y0: c^2 only
    assert np.array_equal(rx.compensation_weights(A, C2), C2 * C2)
