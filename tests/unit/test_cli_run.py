"""`fdsim run`: output, reproducibility of the result files, bad input, interruption."""
from __future__ import annotations

import json

import pytest

from fdsim import cli

VEH = "scenarios/vehicle.toml"
SMALL = ["--runs", "600", "--steps", "30", "--methods", "hybrid", "--no-power"]


def _run(capsys, *args):
    rc = cli.main(list(args))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_json_summary(tmp_path, capsys):
    rc, out, err = _run(capsys, "run", VEH, *SMALL, "--out", str(tmp_path), "--json")
    assert rc == 0, err
    doc = json.loads(out)
    fa = doc["false_alarm"]
    assert {e["disturbance"] for e in fa} == {"uniform", "vertex", "worst"}
    for e in fa:
        assert set(e) >= {"disturbance", "rate", "ci_low", "ci_high", "level", "alpha", "verdict"}
        assert e["ci_low"] <= e["rate"] <= e["ci_high"] and e["alpha"] == 0.05 and e["level"] == 0.99
    assert {(f["kind"], f["index"]) for f in doc["faults"]} == {("actuator", 1), ("actuator", 2),
                                                                ("sensor", 1), ("sensor", 2)}
    for f in doc["faults"]:
        assert set(f) >= {"kind", "index", "magnitude", "steady_detection_rate", "median_delay"}
    for name in ("per_step.csv", "false_alarm.csv", "detection.csv", "confusion.csv", "summary.json"):
        assert (tmp_path / "vehicle" / name).stat().st_size > 0


def test_table_output_and_no_progress_bar_off_terminal(tmp_path, capsys):
    rc, out, err = _run(capsys, "run", VEH, *SMALL, "--out", str(tmp_path))
    assert rc == 0
    lines = out.splitlines()
    assert lines[1].startswith("Verdicts") and lines[2].split()[0] == "holds" and "false alarm" in lines[2]
    assert "False alarms at the evaluation step" not in out      # the full tables need --verbose
    assert "run/s" not in err and "%|" not in err                # no progress bar when not on a terminal
    rc, out, err = _run(capsys, "run", VEH, *SMALL, "--verbose", "--out", str(tmp_path))
    assert rc == 0 and "False alarms at the evaluation step k = 30" in out


def test_result_files_are_byte_identical_whatever_the_jobs(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert _run(capsys, "run", VEH, *SMALL, "--runs", "9000", "--jobs", "1", "--out", str(a))[0] == 0
    assert _run(capsys, "run", VEH, *SMALL, "--runs", "9000", "--jobs", "2", "--out", str(b))[0] == 0
    for name in ("per_step.csv", "false_alarm.csv", "detection.csv", "confusion.csv"):
        assert (a / "vehicle" / name).read_bytes() == (b / "vehicle" / name).read_bytes(), name
    c = tmp_path / "c"
    assert _run(capsys, "run", VEH, *SMALL, "--runs", "9000", "--seed", "5", "--out", str(c))[0] == 0
    assert (a / "vehicle" / "per_step.csv").read_bytes() != (c / "vehicle" / "per_step.csv").read_bytes()


@pytest.mark.parametrize("args, message", [
    (["--runs", "0"], "--runs must be an integer >= 1, got 0"),
    (["--runs", "ten"], '--runs must be an integer or "auto", got \'ten\''),
    (["--steps", "10"], r"steps must be after the fault onset (10), got 10"),
    (["--disturbance", "gaussian"], "--disturbance must be one of uniform, vertex, worst, got 'gaussian'"),
    (["--mode", "plnt"], "--mode must be one of error, plant, got 'plnt' (did you mean 'plant'?)"),
    (["--init", "warm"], "--init must be one of stationary, zero, given, got 'warm'"),
    (["--jobs", "0"], "--jobs must be an integer >= 1, got 0"),
    (["--magnitude", "-1"], "--magnitude must be in [0, inf], got -1"),
    (["--magnitude", "nan"], "--magnitude must be finite, got nan"),
])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, args, message):
    rc, out, err = _run(capsys, "run", VEH, "--out", str(tmp_path), *args)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fdsim: error: ")
    assert message in lines[0]
    assert "Traceback" not in err
    assert not any(tmp_path.iterdir())


def test_unknown_option_is_one_line(capsys):
    assert cli.main(["run", VEH, "--bogus"]) == 2          # the status the console exits with
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fdsim: error: unrecognized arguments: --bogus")


def test_plant_mode_on_unstable_plant_without_feedback(tmp_path, capsys):
    text = open(VEH).read().replace('K = "lqr"\n', "")
    path = tmp_path / "nofb.toml"
    path.write_text(text)
    out = tmp_path / "out"
    rc, _, err = _run(capsys, "run", str(path), *SMALL, "--mode", "plant", "--out", str(out))
    assert rc == 2 and "open-loop unstable" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_interrupted_run_writes_nothing(tmp_path, capsys, monkeypatch, jobs):
    """Ctrl-C during the second simulation: exit 130, no result file, and the
    message says what was completed.  The first simulation is the group of the
    uniform model's configurations (the healthy runs and each fault as a shift of
    them; two groups with two jobs).  With one job the simulations run one after
    another, so that group was completed; with two they run at once and the
    interruption stops the first at its next block (named only if it finished)."""
    import fdsim.study.core as study

    calls = {"n": 0}

    def interrupting(real):
        def f(*a, **k):
            calls["n"] += 1
            if calls["n"] == 2:
                raise KeyboardInterrupt
            return real(*a, **k)
        return f

    for name in ("run", "run_group"):
        monkeypatch.setattr(study, name, interrupting(getattr(study, name)))
    rc, out, err = _run(capsys, "run", VEH, *SMALL, "--jobs", jobs, "--out", str(tmp_path))
    assert rc == 130 and len(err.strip().splitlines()) == 1
    assert "interrupted" in err and "no result file was written" in err
    done = err.split("completed configurations: ")[1].split(";")[0]
    group = ["healthy/uniform"] + [f"{f}/uniform" for f in ("f1", "f2", "s1", "s2")]
    if jobs == "1":
        assert done.split(", ") == group
    else:
        assert done == "none" or done.split(", ") in (group[:3], group[3:])       # either group may finish
    assert not any(tmp_path.rglob("*"))


def test_debug_shows_the_traceback(tmp_path):
    with pytest.raises(Exception, match="--runs must be an integer >= 1"):
        cli.main(["--debug", "run", VEH, "--runs", "0", "--out", str(tmp_path)])


@pytest.mark.parametrize("command", [["mdf", VEH], ["run", VEH, *SMALL], ["plot", VEH],
                                     ["reproduce", "--scenarios", VEH, "--runs", "64"]])
def test_unwritable_out_is_one_line_before_any_work(tmp_path, capsys, command):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    rc, out, err = _run(capsys, *command, "--out", str(blocker / "sub"))
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fdsim: error: cannot write") and "Traceback" not in err
    assert blocker.read_text() == "not a folder"


def test_reproduce_checks_every_scenario_before_running(tmp_path, capsys):
    rc, out, err = _run(capsys, "reproduce", "--scenarios", f"{VEH},nosuch.toml", "--runs", "64",
                        "--out", str(tmp_path))
    assert rc == 2 and "cannot read scenario nosuch.toml" in err
    assert not any(tmp_path.rglob("*.csv")) and not (tmp_path / "REPORT.md").exists()


def test_strict_exits_3_when_a_verdict_is_inconclusive(tmp_path, capsys):
    tiny = ["--runs", "64", "--steps", "30", "--methods", "hybrid", "--no-power"]
    # 64 runs decide no verdict: the files are written, and only --strict says so in the status.
    rc, out, err = _run(capsys, "run", "vehicle", *tiny, "--out", str(tmp_path / "a"), "--strict")
    assert rc == 3, err
    assert "inconclusive" in out and "VIOLATED" not in out and (tmp_path / "a" / "vehicle" / "summary.json").is_file()
    assert _run(capsys, "run", "vehicle", *tiny, "--out", str(tmp_path / "b"))[0] == 0


@pytest.mark.parametrize("counts, strict, status", [
    ({"holds": 5, "violated": 0, "inconclusive": 1}, True, 3),
    ({"holds": 5, "violated": 0, "inconclusive": 1}, False, 0),
    ({"holds": 5, "violated": 1, "inconclusive": 1}, True, 1),
    ({"holds": 6, "violated": 0, "inconclusive": 0}, True, 0),
])
def test_reproduce_exit_status_counts_the_verdicts_of_every_scenario(monkeypatch, capsys, tmp_path,
                                                                       counts, strict, status):
    # The status of reproduce from the verdicts of its scenarios, here two with half the counts
    # each (a whole reproduction is in tests/unit/test_reproduce.py, with --strict and status 0).
    import fdsim.report.reproduce as rep
    from types import SimpleNamespace

    halves = [{k: v // 2 for k, v in counts.items()}, {k: v - v // 2 for k, v in counts.items()}]
    results = [SimpleNamespace(study=SimpleNamespace(verdict_counts=lambda h=h: h)) for h in halves]
    monkeypatch.setattr(rep, "reproduce", lambda *a, **k: (tmp_path / "REPORT.md", results))
    monkeypatch.setattr(rep, "summary_rows", lambda res: [])
    argv = ["reproduce", "--out", str(tmp_path)] + (["--strict"] if strict else [])
    assert _run(capsys, *argv)[0] == status
