"""SIGINT and SIGTERM at any moment: exit status 130 or 143, one line on stderr,
no traceback, and the results already on disk unchanged (subprocess tests of the
console entry point), plus the commit step's own handling of a signal."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fdsim import _signals
from fdsim.cli.main import main

from test_bad_inputs import existing_results, snapshot

REPO = Path(__file__).resolve().parents[2]
VEH = str(REPO / "scenarios" / "vehicle.toml")


def _start(args, cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", "fdsim", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_stage(out: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    """Until the command is writing its result set (its staging folder exists)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if any(p.name.startswith(".fdsim-stage-") for p in out.iterdir()):
            return
        if proc.poll() is not None:
            raise AssertionError(f"finished before it was interrupted: {proc.communicate()}")
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("no staging folder appeared")


def _wait_for_handlers(proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until the entry point has installed its handlers (SIGTERM caught), which
    is its first act, before any numerical module loads.  (Before that only the
    interpreter itself is starting.)"""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            status = Path(f"/proc/{proc.pid}/status").read_text()
        except OSError:
            break
        caught = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), 16)
        if caught >> (signal.SIGTERM - 1) & 1:
            return
        time.sleep(0.005)
    raise AssertionError("the handlers were not installed")


def _finish(proc: subprocess.Popen, code: int, log_lines: bool = False) -> str:
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == code, (proc.returncode, err)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    lines = err.strip().splitlines()
    if log_lines:                   # progress lines first (reproduce), the verdict last
        lines = lines[-1:]
    assert len(lines) == 1 and lines[0].startswith("fdsim: interrupted"), err
    return lines[0]


@pytest.mark.parametrize("signum, code, delay", [(signal.SIGINT, 130, 0.0), (signal.SIGTERM, 143, 0.0),
                                                  (signal.SIGINT, 130, 0.3), (signal.SIGTERM, 143, 0.6)],
                         ids=["sigint-at-once", "sigterm-at-once", "sigint-0.3s", "sigterm-0.6s"])
def test_signal_while_modules_load(tmp_path, signum, code, delay):
    """The numerical modules take a second or more to import (a study's: the
    engine, pandas, the kernels); a signal then is handled too."""
    out = existing_results(tmp_path)
    before = snapshot(out)
    proc = _start(["run", VEH, "--runs", "2000", "--out", str(out)], tmp_path)
    _wait_for_handlers(proc)
    time.sleep(delay)
    assert proc.poll() is None, "finished before the signal"
    proc.send_signal(signum)
    _finish(proc, code)
    assert snapshot(out) == before


@pytest.mark.parametrize("signum, code", [pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow),
                                          (signal.SIGTERM, 143)], ids=["sigint", "sigterm"])
def test_signal_while_simulating_keeps_the_old_results(tmp_path, signum, code):
    out = existing_results(tmp_path)
    before = snapshot(out)
    proc = _start(["run", VEH, "--runs", "400000", "--steps", "30", "--methods", "hybrid", "--out", str(out)],
                  tmp_path)
    _wait_for_stage(out, proc)
    time.sleep(0.5)
    proc.send_signal(signum)
    line = _finish(proc, code)
    assert signal.Signals(signum).name in line
    assert snapshot(out) == before                     # no staging folder, no lock file, old files intact


@pytest.mark.slow
def test_concurrent_run_is_refused_while_the_first_runs(tmp_path, capsys):
    out = existing_results(tmp_path)
    before = snapshot(out)
    proc = _start(["run", VEH, "--runs", "400000", "--steps", "30", "--methods", "hybrid", "--out", str(out)],
                  tmp_path)
    try:
        _wait_for_stage(out, proc)
        rc = main(["mdf", VEH, "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "being written by another fdsim command" in err
    finally:
        proc.send_signal(signal.SIGTERM)
        _finish(proc, 143)
    assert snapshot(out) == before


@pytest.mark.slow
def test_reproduce_interrupted_changes_nothing(tmp_path):
    out = existing_results(tmp_path)
    before = snapshot(out)
    proc = _start(["reproduce", "--scenarios", VEH, "--runs", "3000", "--power-runs", "50", "--out", str(out)],
                  tmp_path)
    _wait_for_stage(out, proc)
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    _finish(proc, 130, log_lines=True)
    assert snapshot(out) == before


# -- in-process: the commit step ---------------------------------------------
def test_signal_during_the_swap_rolls_it_back(tmp_path, capsys, monkeypatch):
    """A signal that arrives while the set is being swapped in (signals held
    back) undoes the swap: the old set stays, exit 130."""
    from fdsim.study import io

    out = existing_results(tmp_path)
    before = snapshot(out)
    real = io.exchange
    calls = []

    def exchange_then_signal(a, b):
        real(a, b)
        calls.append((a, b))
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)       # held back until the commit ends

    monkeypatch.setattr(io, "exchange", exchange_then_signal)
    rc = main(["mdf", VEH, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 130 and err.count("\n") == 1 and "interrupted" in err
    assert len(calls) == 2                            # swapped in, then swapped back
    assert snapshot(out) == before


def test_swallowed_interruption_still_stops_the_commit(tmp_path, capsys, monkeypatch):
    """An interruption caught somewhere ("Exception ignored") is still recorded;
    the result set is not swapped in and the exit status says so."""
    import fdsim.analysis.core as core

    out = existing_results(tmp_path)
    before = snapshot(out)
    real = core.analyse_scenario

    def swallowed(sc, **kw):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.2)
        except KeyboardInterrupt:
            pass                                      # swallowed, as a finaliser would
        return real(sc, **kw)

    monkeypatch.setattr(core, "analyse_scenario", swallowed)
    rc = main(["mdf", VEH, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 143 and err.count("\n") == 1 and "SIGTERM" in err
    assert snapshot(out) == before
    monkeypatch.setattr(core, "analyse_scenario", real)
    assert main(["mdf", VEH, "--out", str(out)]) == 0      # negative control
    capsys.readouterr()
    assert snapshot(out) != before


def test_handlers_are_restored_after_main(tmp_path, capsys):
    prev = signal.getsignal(signal.SIGINT)
    main(["mdf", VEH, "--out", str(tmp_path)])
    capsys.readouterr()
    assert signal.getsignal(signal.SIGINT) is prev
    assert _signals.exit_code(_signals.Interruption(signal.SIGTERM)) == 143


def test_importing_fdsim_loads_no_numerical_module():
    code = ("import sys, fdsim, fdsim.cli; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'numpy', 'scipy', 'pandas', 'matplotlib'}))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert res.returncode == 0 and res.stdout.strip() == "[]", res
    res = subprocess.run([sys.executable, "-c", "import fdsim; print(fdsim.Zonotope.__name__)"],
                         capture_output=True, text=True, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert res.stdout.strip() == "Zonotope"           # the public names still resolve


def test_a_signal_inside_a_finaliser_is_delivered_after_it(capfd):
    """Raised inside a finaliser, the interruption would be printed as
    "Exception ignored" and lost; it is delivered again once the finaliser ends."""
    from fdsim import _signals

    class Finalised:
        def __del__(self):
            signal.raise_signal(signal.SIGINT)    # the handler runs here, inside __del__
            for _ in range(1000):
                pass

    previous = _signals.install()
    try:
        with pytest.raises(_signals.Interruption):
            obj = Finalised()
            del obj
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:
                time.sleep(0.001)
        assert _signals.received() == signal.SIGINT
        assert len(_signals._received) == 1               # the redelivery is not a second signal
    finally:
        _signals.restore(previous)
    assert "Exception ignored" not in capfd.readouterr().err
