"""A wheel install reproduces: build the wheel, install it in a fresh virtual
environment, and run ``fdsim reproduce`` and the example from a folder that is
not the repository (slow: it installs the dependencies)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


def _sh(args, cwd, timeout=1800):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MPLBACKEND"] = "Agg"
    proc = subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert proc.returncode == 0, f"{' '.join(map(str, args))}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def test_wheel_install_reproduces(tmp_path):
    dist = tmp_path / "dist"
    _sh([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", dist, REPO], cwd=tmp_path)
    wheel = next(dist.glob("fdsim-*.whl"))
    venv = tmp_path / "venv"
    _sh([sys.executable, "-m", "venv", venv], cwd=tmp_path)
    py = venv / "bin" / "python"
    _sh([py, "-m", "pip", "install", "-q", wheel], cwd=tmp_path)
    work = tmp_path / "elsewhere"                     # no scenarios/ folder here: the wheel's own are used
    work.mkdir()
    fdsim = venv / "bin" / "fdsim"
    assert _sh([fdsim, "--version"], cwd=work).stdout.startswith("fdsim ")
    where = _sh([py, "-c", "import fdsim, pathlib; print(pathlib.Path(fdsim.__file__).parent)"], cwd=work).stdout
    assert str(REPO) not in where and (Path(where.strip()) / "py.typed").is_file()
    _sh([fdsim, "mdf", "vehicle", "--out", work / "r"], cwd=work)
    _sh([fdsim, "reproduce", "--runs", "64", "--power-runs", "16", "--out", work / "results"], cwd=work)
    report = (work / "results" / "REPORT.md").read_text(encoding="utf-8")
    assert "## Provenance" in report and "manipulator" in report and "vehicle" in report
    for name in ("manipulator", "vehicle"):
        assert (work / "results" / name / "figures" / "coverage_hybrid.png").is_file()
    ex = work / "own_system.py"
    shutil.copy(REPO / "examples" / "own_system.py", ex)
    _sh([py, ex, "--runs", "200", "--out", work / "example"], cwd=work)
    assert (work / "example" / "coverage.png").is_file()
