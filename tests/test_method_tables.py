"""A bad entry in a problem file's method table ([fem], [stabilized]) is one line naming the
problem file, the table and the key, exit 2, the file unchanged (issue 16: the messages named
the table only)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from ffad_opt.cli import main

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FFAD_SHARED", REPO.parent / "shared"))
HFB = SHARED / "data" / "hfb320" / "hfb320_1_10.asc"
pytestmark = pytest.mark.skipif(not HFB.exists(), reason="shared HFB-320 record absent")


@pytest.mark.parametrize("table,entry,method,words", [
    ("fem", "bogus_key = 1", "fem", "[fem]: unknown key 'bogus_key'"),
    ("fem", "fd_step = -1.0", "fem", "[fem]: bad value(s)"),
    ("fem", 'segment_noise = "bogus"', "fem", "'segment_noise': 'bogus'"),
    ("stabilized", "bogus2 = 3", "stabilized", "[stabilized]: unknown key(s) bogus2"),
])
def test_method_table_error_names_the_file(tmp_path, capsys, monkeypatch, table, entry, method, words):
    monkeypatch.setenv("FFAD_SHARED", str(SHARED))
    text = (REPO / "problems" / "hfb320" / "fem.toml").read_text(encoding="utf-8")
    if f"[{table}]" in text:
        text = text.replace(f"[{table}]\n", f"[{table}]\n{entry}\n", 1)
    else:
        text += f"\n[{table}]\n{entry}\n"
    bad = tmp_path / "bad.toml"
    bad.write_text(text, encoding="utf-8")
    before = bad.read_bytes()
    code = main(["identify", "--problem", str(bad), "--method", method])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"ffad-opt identify: error: {bad}: ") and words in err[0], err[0]
    assert bad.read_bytes() == before
