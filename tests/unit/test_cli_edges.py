"""The command line at its edges: an internal error is never a verdict (exit 4, one
line naming the step and the scenario), output the terminal cannot encode, a
byte-order mark, an empty --out or scenario, a full disk, and a results folder
named like a shipped scenario."""
from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fdsim.cli.main import EXIT_INTERNAL, main

VEH = "scenarios/vehicle.toml"
RUN = ["run", VEH, "--runs", "40", "--steps", "15", "--disturbance", "uniform", "--methods", "hybrid", "--no-power"]


def _main(capsys, argv):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("where, argv, step", [
    # Names looked up at call time in their own module only, so that no other module
    # imported during the test binds the broken function for good.
    ("fdsim.analysis.core.steady_state", ["mdf", VEH], "the analysis of vehicle"),
    ("fdsim.analysis.core.steady_state", RUN, "the analysis of vehicle"),
    ("fdsim.study.pipeline.run_study", RUN, "the simulation of vehicle"),
])
def test_an_internal_error_exits_4_with_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch, where, argv,
                                                                   step):
    import importlib

    mod, name = where.rsplit(".", 1)

    def broken(*a, **k):
        raise ZeroDivisionError("injected")

    monkeypatch.setattr(importlib.import_module(mod), name, broken)
    rc, out, err = _main(capsys, [*argv, "--out", str(tmp_path / "o")])
    assert rc == EXIT_INTERNAL == 4 and rc != 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"internal error in {step}: ZeroDivisionError: injected" in lines[0]
    assert "Traceback" not in err and not (tmp_path / "o").exists()
    with pytest.raises(ZeroDivisionError):           # --debug shows it
        main(["--debug", *argv, "--out", str(tmp_path / "o")])


def test_a_verdict_still_exits_1(tmp_path, capsys):
    # Negative control for the above: a violated verdict is 1, not 4.
    rc, out, err = _main(capsys, [*RUN, "--truth", "Q_v_scale=16", "--out", str(tmp_path)])
    assert rc == 1 and "internal error" not in err


def test_a_path_the_terminal_cannot_encode_is_escaped(tmp_path):
    env = {**os.environ, "PYTHONIOENCODING": "ascii"}
    r = subprocess.run([sys.executable, "-m", "fdsim", "mdf", "vehicle", "--out", str(tmp_path / "résultats")],
                       capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "r\\xe9sultats" in r.stdout and "Traceback" not in r.stderr
    assert (tmp_path / "résultats" / "vehicle" / "mdf.csv").is_file()


def test_a_byte_order_mark_is_accepted(tmp_path, capsys):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + Path(VEH).read_bytes())
    rc, out, err = _main(capsys, ["mdf", str(path), "--out", str(tmp_path / "o")])
    assert rc == 0, err


@pytest.mark.parametrize("argv, message", [
    (["mdf", str(Path(VEH).resolve()), "--out", ""], "--out must be a folder path, got ''"),
    (["run", ""], "scenario must be a file path or a shipped name"),
    (["mdf", "  "], "scenario must be a file path or a shipped name"),
])
def test_empty_names_are_refused(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    rc, out, err = _main(capsys, argv)
    assert rc == 2 and message in err and not any(tmp_path.iterdir())


def test_a_full_disk_names_the_file(tmp_path, capsys, monkeypatch):
    from fdsim.study import io

    real = os.fdopen

    class Full:
        def __init__(self, fd, mode):
            self.fh = real(fd, mode)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(io.os, "fdopen", Full)
    rc, out, err = _main(capsys, ["mdf", VEH, "--out", str(tmp_path / "o")])
    assert rc == 2 and "mdf.csv: No space left on device" in err and "cannot write" in err
    assert not (tmp_path / "o").exists()


def test_a_results_folder_named_like_a_shipped_scenario_is_not_read_as_it(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        rc, out, err = _main(capsys, ["mdf", "vehicle", "--out", "."])
        assert rc == 0, err
    assert (tmp_path / "vehicle" / "mdf.csv").is_file()
