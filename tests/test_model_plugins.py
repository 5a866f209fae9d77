"""Issue 15: Python models as plug-ins (entry-point group ``ffad_opt.models``).  ffad-opt's own
pyproject registers the aeroelastic vehicle family; a tiny plug-in package, built here as a
wheel and pip-installed offline (``--no-deps --no-index --target``), adds a roll-rate model that
``ffad-opt identify --problem`` then identifies from a simulated record."""
from __future__ import annotations

import base64
import hashlib
import json
import os
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from ffad_opt.identify.problem_files.model_registry import GROUP, entry_points, load_plugin

PLUGIN_SRC = '''"""A roll-rate model as a plug-in: p_dot = Lp p + Lda delta_a."""
from ffad_opt.identify.core.model import build_model


def build():
    return build_model("tiny-roll", ("p",), ("delta_a",), ("p",), ("Lp", "Lda"),
                       lambda x, u, p: [p["Lp"] * x["p"] + p["Lda"] * u["delta_a"]],
                       lambda x, u, p: [x["p"]], defaults={"Lp": -1.0, "Lda": -5.0})
'''


def test_own_registration_is_the_vehicle_family():
    eps = {ep.name: ep.value for ep in metadata.entry_points(group=GROUP)}
    assert eps.get("ffad") == "ffad_opt.identify.models.aeroelastic.plugin:VEHICLE_FAMILY"   # pyproject.toml
    plugin = load_plugin("ffad")
    assert plugin.pipeline == "vehicle" and plugin.name == "ffad"
    assert "ffad" in entry_points()


def _wheel(tmp_path: Path) -> Path:
    name, ver = "tiny_roll_model", "0.1"
    dist = f"{name}-{ver}.dist-info"
    files = {
        f"{name}.py": PLUGIN_SRC,
        f"{dist}/METADATA": f"Metadata-Version: 2.1\nName: tiny-roll-model\nVersion: {ver}\n",
        f"{dist}/WHEEL": "Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
        f"{dist}/entry_points.txt": f"[{GROUP}]\ntiny-roll = {name}:build\n",
    }
    record = []
    for path, text in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=").decode()
        record.append(f"{path},sha256={digest},{len(text.encode())}")
    record.append(f"{dist}/RECORD,,")
    files[f"{dist}/RECORD"] = "\n".join(record) + "\n"
    whl = tmp_path / f"{name}-{ver}-py3-none-any.whl"
    with zipfile.ZipFile(whl, "w") as z:
        for path, text in files.items():
            z.writestr(path, text)
    return whl


def test_installed_plugin_package_identifies(tmp_path):
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
                        "--target", str(target), str(_wheel(tmp_path))], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    # a record simulated from the true model (exact discretisation of the linear system with the
    # mean input over each interval, as the estimator's RK4 sees it to ~1e-6), noise 0.002 rad/s
    dt, n, Lp, Lda = 0.02, 501, -2.0, -8.0
    t = np.arange(n) * dt
    da = np.where((t > 1) & (t < 2), 0.05, 0.0) - np.where((t > 2) & (t < 3), 0.05, 0.0)
    p = np.zeros(n)
    for k in range(n - 1):
        um = 0.5 * (da[k] + da[k + 1])
        e = np.exp(Lp * dt)
        p[k + 1] = e * p[k] + (e - 1.0) / Lp * Lda * um
    z = p + np.random.default_rng(5).normal(0.0, 0.002, n)
    (tmp_path / "roll.csv").write_text("t,delta_a,p\n" + "\n".join(f"{a:.6f},{b:.8g},{c:.10g}" for a, b, c in zip(t, da, z)))
    (tmp_path / "roll.toml").write_text('''[problem]
name = "roll"
model = "tiny-roll"

[data]
file = "roll.csv"
root = "problem"
format = "csv"
time_column = "t"
inputs = { delta_a = "delta_a" }
outputs = { p = "p" }

[initial_state]
values = { p = 0.0 }

[parameters]
Lp = { start = -1.0 }
Lda = { start = -5.0 }
''')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(target), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-m", "ffad_opt.cli", "identify", "--problem", str(tmp_path / "roll.toml"),
                        "--json"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    out = {v["name"]: v for v in json.loads(r.stdout)["parameters"]}
    for k, truth in (("Lp", Lp), ("Lda", Lda)):
        assert abs(out[k]["estimate"] - truth) < 4 * out[k]["stderr"] + 1e-4 * abs(truth), (k, out[k])
    # without the plug-in on the path the name is unknown: one line, exit 2
    r = subprocess.run([sys.executable, "-m", "ffad_opt.cli", "identify", "--problem", str(tmp_path / "roll.toml")],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "unknown model 'tiny-roll'" in r.stderr and len(r.stderr.strip().splitlines()) == 1
