"""The reference test cases' numbers that are not part of a model (the models themselves are
the files ``problems/models/*.toml``): the initial states and the stabilisation gain the book
gives (Jategaonkar, *Flight Vehicle System Identification*, 2nd ed., AIAA 2015; FVSysID
README), and the simulated closed-loop records of an unstable plant that the tests and
``bench/coverage_unstable.py`` identify from (:func:`closed_loop_record`).  SI units (rad, m/s).
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

__all__ = ["DEG", "HFB320_X0", "TC11_X0_BOOK", "TC11_X0_SEG2", "UNSTABLE_S", "UNSTABLE_TRUTH",
           "UNSTABLE_FEEDBACK", "UNSTABLE_NOISE", "reference_model", "closed_loop_record"]

#: degrees -> radians
DEG = math.pi / 180.0
#: HFB-320 test case 4: the book's fixed initial state (V m/s, alpha rad, theta rad, q rad/s)
HFB320_X0 = {"V": 106.023, "alpha": 0.111685, "theta": 0.104887, "q": -0.00332659}
#: README, TC11 initial conditions: first sample of segment 1 (the book uses it for both)
TC11_X0_BOOK = {"alpha": 0.038877854859997, "q": -0.0027082274003196}
#: first sample of segment 2 (the "natural" set-up)
TC11_X0_SEG2 = {"alpha": 0.039460341044558, "q": -0.019046079995313}
#: TC9 stabilisation gain (rows = states w, q; columns = outputs az, w, q)
UNSTABLE_S = ((0.0, 0.05, 0.0), (0.0, 0.0, 0.0))


def reference_model(name: str, constants: Mapping[str, float] | None = None):
    """The :class:`~ffad_opt.identify.core.model.OutputErrorModel` of the built-in model file ``name`` (``hfb320``,
    ``attas-short-period``, ``unstable-aircraft``, ``attas-lateral``, ``attas-lateral-pr``)."""
    from ..problem_files.model_file import load_model_file

    return load_model_file(name).build(constants)


#: an unstable plant near the one the shared TC8 record was simulated with (root +0.69 1/s)
UNSTABLE_TRUTH = {"Zw": -1.43, "Zq": -1.4768, "Zde": -6.16, "Mw": 0.217, "Mq": -3.72, "Mde": -12.8}
#: state feedback placing the closed-loop poles of UNSTABLE_TRUTH near -2 and -3 1/s
UNSTABLE_FEEDBACK = (-0.01816, 0.02046)
#: sensor noise standard deviations of the simulated records (az m/s^2, w m/s, q rad/s)
UNSTABLE_NOISE = (0.05, 0.02, 0.002)


def closed_loop_record(values: Mapping[str, float] | None = None, *, n: int = 301, dt: float = 0.05,
                       feedback=UNSTABLE_FEEDBACK, noise=UNSTABLE_NOISE, seed: int = 0):
    """``(t, delta_e (n, 1), z (n, 3), y (n, 3))``: the unstable-aircraft model (``values``,
    default :data:`UNSTABLE_TRUTH`) flown closed loop, ``delta_e_k = pilot_k - K x_{k-1}``
    (one-sample delay, so the record is exactly the book's discretisation of the open-loop
    model driven by the recorded ``delta_e``), pilot 3-2-1-1 from 1 s and a doublet at 6 s
    (0.05 rad), Gaussian sensor noise ``noise`` (seeded) on ``z``; ``y`` noise-free."""
    from ..core.sensitivity import rk4_step

    model = reference_model("unstable-aircraft")
    p = model.param_vector(dict(UNSTABLE_TRUTH, **dict(values or {})))
    K = np.asarray(feedback, float)
    t = np.arange(n) * dt
    pilot = np.zeros(n)
    for a, b, sgn in ((1.0, 1.6, 1), (1.6, 2.0, -1), (2.0, 2.2, 1), (2.2, 2.4, -1), (6.0, 6.5, 1), (6.5, 7.0, -1)):
        pilot[(t >= a) & (t < b)] = 0.05 * sgn
    step = rk4_step(model, dt)
    X = np.zeros((n, 2))
    de = pilot.copy()
    for k in range(n - 1):
        de[k + 1] = pilot[k + 1] - K @ X[k]
        X[k + 1] = np.array(step(X[k], de[k], de[k + 1], p)).ravel()
    y = np.array(model.g.map(n)(X.T, de[None, :], p)).T
    z = y + np.random.default_rng(seed).normal(0.0, noise, y.shape)
    return t, de[:, None], z, y
