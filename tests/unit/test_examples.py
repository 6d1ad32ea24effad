"""The scripts in examples/ run (sized down) and write what they say, using
only the public API."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))


def test_there_is_an_example():
    assert SCRIPTS


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.name for p in SCRIPTS])
def test_example_uses_only_the_public_api(script):
    tree = ast.parse(script.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("fdsim"):
            pytest.fail(f"{script.name} imports from {node.module}; use the names exported by fdsim")
        if isinstance(node, ast.Import):
            for a in node.names:
                assert a.name in ("fdsim", "argparse", "numpy", "pathlib") or not a.name.startswith("fdsim"), a.name
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "fdsim":
            import fdsim

            assert node.attr in fdsim.__all__, f"{script.name} uses fdsim.{node.attr}, not a public name"


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.name for p in SCRIPTS])
def test_example_runs(script, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(script), "--runs", "300", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    written = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"false_alarm.csv", "detection.csv", "per_step.csv", "summary.json", "coverage.png"} <= written
    assert "facets" in proc.stdout and "Validation(" in proc.stdout
