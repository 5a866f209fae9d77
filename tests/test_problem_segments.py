"""Problem files with [[segments]], [estimation] method / optimizer and method tables: parsing,
data of each segment, a joint estimate, errors (one line naming file and key)."""
from __future__ import annotations

import numpy as np
import pytest

from ffad_opt.errors import FlightLogError, IdentificationError, InputError
from ffad_opt.identify.models.reference_cases import reference_model


def attas_short_period_model():
    return reference_model("attas-short-period")
from ffad_opt.identify.problem_files.problem import load_problem, run_problem
from ffad_opt.identify.problem_files.options import apply_overrides, identify_problem
from ffad_opt.identify.core.simulator import build_simulator

TRUE = {"Z0": -0.002, "Zalpha": -0.8, "Zq": 0.02, "Zde": -0.15,
        "M0": 0.05, "Malpha": -3.0, "Mq": -1.2, "Mde": -4.0}
DT = 0.04
SIGMA = (2e-4, 5e-4)

HEAD = """
[problem]
name = "sp-two-segments"
model = "attas-short-period"

[data]
root = "problem"
format = "columns"
dt = 0.04
[data.inputs]
delta_e = 2
[data.outputs]
alpha = 3
q = 4

[parameters]
Z0 = { start = 0.0 }
Zalpha = { start = -0.5 }
Zq = { start = 0.0 }
Zde = { start = -0.1 }
M0 = { start = 0.0 }
Malpha = { start = -2.0 }
Mq = { start = -1.0 }
Mde = { start = -3.0 }

[estimation]
method = "oem"
optimizer = "gauss-newton"
"""


def record(path, n, amp, x0, seed):
    model = attas_short_period_model()
    t = np.arange(n) * DT
    u = np.zeros(n)
    for a, b, s in ((0.4, 1.0, 1), (1.0, 1.4, -1), (1.4, 1.6, 1), (1.6, 1.8, -1)):
        u[(t >= a) & (t < b)] = s * amp
    y = build_simulator(model, DT, n).simulate(np.array(x0), u[:, None], model.param_vector(TRUE))
    y = y + np.random.default_rng(seed).normal(0, SIGMA, size=y.shape)
    np.savetxt(path, np.column_stack([t, u, y]))
    return y


@pytest.fixture()
def files(tmp_path):
    y1 = record(tmp_path / "m1.asc", 300, 0.02, (0.05, 0.0), 1)
    y2 = record(tmp_path / "m2.asc", 250, -0.03, (0.08, 0.01), 2)
    return tmp_path, y1, y2


def write(tmp_path, text, name="p.toml"):
    p = tmp_path / name
    p.write_text(HEAD + text)
    return p


def test_segments_parse_and_the_joint_estimate_recovers_the_truth(files):
    tmp, y1, y2 = files
    p = write(tmp, """
[[segments]]
file = "m1.asc"
x0 = "estimate"
[[segments]]
name = "second"
file = "m2.asc"
rows = [1, 240]
x0 = "estimate"
estimate_x0 = ["q"]
x0_values = { alpha = 0.08 }
bias = ["alpha"]
""")
    spec = load_problem(p)
    assert spec.method == "oem" and spec.optimizer == "gauss-newton"
    assert [s.name for s in spec.segments] == ["m1", "second"] and spec.segments[1].rows == (1, 240)
    res = run_problem(spec)
    assert res.converged and res.lengths == (300, 240) and res.segment_names == ("m1", "second")
    assert res.names[8:] == ("x0_alpha[m1]", "x0_q[m1]", "x0_q[second]", "bias_alpha[second]")
    # the truth within 4 Cramer-Rao standard errors (both segments simulated with it)
    for k, v in TRUE.items():
        assert abs(res[k].value - v) < 4 * res[k].stderr, k
    assert res.x0["alpha[second]"] == 0.08  # fixed from x0_values, the q start from the first sample
    assert res["x0_q[second]"].initial == pytest.approx(y2[0, 1])


def test_x0_from_the_first_sample_of_another_segment(files):
    tmp, y1, _ = files
    p = write(tmp, """
[[segments]]
name = "elv1"
file = "m1.asc"
[[segments]]
name = "elv2"
file = "m2.asc"
x0_from = "elv1"
""")
    res = run_problem(load_problem(p))
    # the book's TC11 set-up: both segments start from the first sample of segment 1
    assert res.x0["alpha[elv2]"] == pytest.approx(y1[0, 0], rel=1e-12)
    assert res.x0["q[elv2]"] == pytest.approx(y1[0, 1], rel=1e-12)
    assert res.names == tuple(TRUE)


def test_several_data_files_on_the_command_line_become_segments(files):
    tmp, _, _ = files
    p = tmp / "single.toml"
    p.write_text(HEAD.replace('root = "problem"', 'root = "problem"\nfile = "m1.asc"'))
    spec = load_problem(p)
    model = attas_short_period_model()
    spec2 = apply_overrides(spec, model, logs=[str(tmp / "m1.asc"), str(tmp / "m2.asc")], method="levenberg-marquardt")
    assert [s.name for s in spec2.segments] == ["m1", "m2"]
    assert spec2.method == "oem" and spec2.optimizer == "levenberg-marquardt"
    res, ms, t = identify_problem(spec2, model)
    assert res.converged and res.optimizer == "levenberg-marquardt" and len(t) == 550
    res2, ms2, _ = identify_problem(spec2, model, multistart=3, seed=1)
    assert ms2 is not None and ms2.best.cost == pytest.approx(res.cost, rel=1e-6)
    with pytest.raises(InputError, match=r"--method: unknown method 'fast'"):
        apply_overrides(spec, model, method="fast")
    # the filter-error runner (identify/methods/filter_error/estimate.py) without a [fem] table: a free
    # process-noise entry for every measured state (alpha, q), started at default_noise
    res3, _, _ = identify_problem(apply_overrides(spec, model, method="fem"), model)
    assert res3.method == "fem" and {"F11", "F22"} <= set(res3.names)


@pytest.mark.parametrize("text, match", [
    ('[[segments]]\nfile = "m1.asc"\nx0 = "first"\n', r"segments\[1\]\.x0: must be one of first-sample, fixed, estimate"),
    ('[[segments]]\nfile = "m1.asc"\nrow = [1, 2]\n', r"unknown key segments\[1\]\.'row'"),
    ('[[segments]]\nfile = "m1.asc"\nrows = [5, 2]\n', r"segments\[1\]\.rows: must be \[first, last\]"),
    ('[[segments]]\nfile = "m1.asc"\nx0 = "fixed"\n', r"segments\[1\]\.x0_values: x0 = 'fixed' needs x0_values"),
    ('[[segments]]\nfile = "m1.asc"\n[[segments]]\nfile = "m1.asc"\n', r"duplicate segment names m1"),
    ('[[segments]]\nfile = "m1.asc"\nx0_from = "nope"\n', r"segments\[1\]\.x0_from: no segment 'nope'"),
    ('[[segments]]\nname = "a"\n', r"segments\[1\]\.file: missing"),
])
def test_bad_segment_tables_are_one_line_errors(files, text, match):
    tmp, _, _ = files
    p = tmp / "bad.toml"
    p.write_text(HEAD + text)
    with pytest.raises(InputError, match=match) as exc:
        load_problem(p)
    assert "\n" not in str(exc.value)


def test_segment_data_errors_name_the_segment(files):
    tmp, _, _ = files
    p = write(tmp, '[[segments]]\nfile = "m1.asc"\n[[segments]]\nname = "s2"\nfile = "m2.asc"\nrows = [1, 999]\n')
    with pytest.raises(InputError, match=r"segment 's2': rows \[1, 999\] beyond the 250 rows"):
        run_problem(load_problem(p))
    p = write(tmp, '[[segments]]\nfile = "m1.asc"\n[[segments]]\nname = "s2"\nfile = "m2.asc"\nrows = [1, 2]\n')
    with pytest.raises(IdentificationError, match=r"segment 's2' has 2 samples, not more than the 2 states"):
        run_problem(load_problem(p))
    p = write(tmp, '[[segments]]\nfile = "missing.asc"\n')
    with pytest.raises(FlightLogError, match="missing.asc"):
        run_problem(load_problem(p))
