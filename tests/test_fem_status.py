"""Issue 16: the status and the convergence history of ``--method fem`` (HFB-320, TC4-FEM).

* The history over the R-relaxation repetitions of ``estimate_filter_problem`` is one table:
  iterations 0 .. the reported count without a restart, and the relative change quoted in the
  status line is the one between the table's last two rows (before: numbering 0..10, 1, 1 and
  a quoted 2.81e-05 that no pair of rows gave).  Tolerance: the quoted change is printed to 3
  significant digits, so it agrees with the rows to 0.5 % (observed 0.3 %: 2.82e-05 from the rows).
* A frozen R relaxation is not plain "converged": status ``converged for a frozen R``, the
  iteration after which R was frozen, in the text, the JSON and the warning.  The divergence
  guard is made to fire at a chosen relaxation call by patching (a natural case, a 30 s log
  with a Dryden gust slower than the record fitted without the gust state, takes ~75 s:
  ``identify turb.csv --method fem --altitude-ft 3000`` reports "converged for a frozen R after
  25 iterations (R relaxation diverged: R frozen after iteration 7 ...)"); call 12 is the start
  of the third repetition (run 1: calls 1..10, 10 steps; run 2: call 11, 1 step), i.e. after
  table iteration 11, which checks the numbering across repetitions.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from ffad_opt.cli import main

ROOT = Path(__file__).resolve().parents[1]
HFB = ROOT.parent / "shared" / "data" / "hfb320" / "hfb320_1_10.asc"
if not HFB.exists():
    HFB = ROOT / ".." / "shared" / "data" / "hfb320" / "hfb320_1_10.asc"
needs_hfb = pytest.mark.skipif(not HFB.exists(), reason="HFB-320 record not available (../shared/data)")
ARGV = ["identify", str(HFB), "--problem", str(ROOT / "problems" / "hfb320" / "fem.toml")]


def _run(capsys, *extra):
    code = main([*ARGV, *extra])
    out, err = capsys.readouterr()
    return code, out, err


def _quoted_change(message: str) -> float:
    return float(re.search(r"relative change of det\(R\) ([0-9.e+-]+) <", message).group(1))


@needs_hfb
def test_fem_history_is_one_table_with_the_quoted_change(capsys):
    code, out, err = _run(capsys, "--json")
    assert code == 0, err
    d = json.loads(out)
    its = [h["iteration"] for h in d["history"]]
    assert its == list(range(d["iterations"] + 1)) and d["iterations"] == 12
    c = [h["cost"] for h in d["history"]]
    assert _quoted_change(d["message"]) == pytest.approx(1.0 - c[-1] / c[-2], rel=5e-3)
    assert d["status"] == "converged" and d["r_frozen_after_iteration"] is None
    code, out, err = _run(capsys)
    rows = out.split("convergence history:")[1].strip().splitlines()[1:]
    assert [int(r.split()[0]) for r in rows[:13]] == list(range(13))
    assert "fem: converged after 12 iterations" in out


@needs_hfb
@pytest.mark.parametrize("freeze_at, after", [(5, 4), (12, 11)])
def test_frozen_r_relaxation_is_not_plain_converged(capsys, monkeypatch, freeze_at, after):
    from ffad_opt.identify.methods.filter_error.relaxation import Relaxation

    orig = Relaxation.relax

    def relax(self, theta, r):   # the divergence guard firing at relax call `freeze_at`
        if self.relax_calls + 1 == freeze_at:
            self._state["frozen"] = freeze_at
        return orig(self, theta, r)

    monkeypatch.setattr(Relaxation, "relax", relax)
    code, out, err = _run(capsys, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["status"] == "converged for a frozen R" and d["r_frozen_after_iteration"] == after
    assert d["message"].startswith(f"R relaxation diverged: R frozen after iteration {after},")
    assert any(f"R frozen after iteration {after}, so the estimate is optimal for that R" in w for w in d["warnings"])
    its = [h["iteration"] for h in d["history"]]
    assert its == list(range(d["iterations"] + 1)) and d["iterations"] >= after
    c = [h["cost"] for h in d["history"]]
    if "relative change" in d["message"]:     # (freeze at 5 ends on the predicted decrease instead)
        assert _quoted_change(d["message"]) == pytest.approx(1.0 - c[-1] / c[-2], rel=5e-3)
    code, out, err = _run(capsys)
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("fem:"))
    assert line.strip().startswith(f"fem: converged for a frozen R after {d['iterations']} iterations (R relaxation "
                                   f"diverged: R frozen after iteration {after}")
