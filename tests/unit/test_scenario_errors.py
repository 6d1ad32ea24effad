"""Bad scenario files: each error has the right class and a message that names
the field, what was expected and what was found; the command line turns them
into one line on stderr and exit status 2."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from fdsim.cli.main import main
from fdsim.errors import FdsimError, ScenarioError, ShapeError, StabilityError
from fdsim.model.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
VEHICLE = (SCENARIOS / "vehicle.toml").read_text(encoding="utf-8")
MANIPULATOR = (SCENARIOS / "manipulator.toml").read_text(encoding="utf-8")

VEHICLE_C = "C = [[1, 0],\n     [0, 1]]"
MANIP_C = "C = [[1, 0, 0, 0],\n     [0, 0, 1, 0]]"
VEHICLE_QV = "Q_v = [[0.001, 0], [0, 0.001]]"


def edit(text: str, old: str, new: str) -> str:
    """Replace ``old`` (which must occur exactly once) by ``new``."""
    assert text.count(old) == 1, old
    return text.replace(old, new)


def write(tmp_path: Path, text: str, name: str = "bad.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# (id, base text, old, new, exception class, message regex)
CASES = [
    ("malformed", VEHICLE, "alpha = 0.05", "alpha = = 0.05", ScenarioError,
     r"^bad\.toml: malformed TOML: .*\(at line \d+, column \d+\)$"),
    ("malformed-unclosed", VEHICLE, "[observer]", "[observer", ScenarioError,
     r"malformed TOML: .*line \d+, column \d+"),
    ("missing-C", VEHICLE, VEHICLE_C + "\n", "", ScenarioError, r"^missing plant\.C$"),
    ("missing-L", VEHICLE, "L = [[0.2152, 0.0220],\n     [0.2362, 0.8891]]\n", "", ScenarioError,
     r"^missing observer\.L$"),
    ("missing-alpha", VEHICLE, "alpha = 0.05\n", "", ScenarioError, r"^missing analysis\.alpha$"),
    ("shape-C", VEHICLE, VEHICLE_C, "C = [[1, 0, 0],\n     [0, 1, 0]]", ShapeError,
     r"^plant\.C must be 2x2 \(n_y x n_x\), got 2x3$"),
    ("shape-C-manipulator", MANIPULATOR, MANIP_C, "C = [[1, 0, 0],\n     [0, 1, 0]]", ShapeError,
     r"^plant\.C must be 2x4 \(n_y x n_x\), got 2x3$"),
    ("shape-L", VEHICLE, "L = [[0.2152, 0.0220],", "L = [[0.2152, 0.0220, 0.1],", ScenarioError,
     r"observer\.L must be a rectangular array"),
    ("shape-G", VEHICLE, "G = [[0.8147, 0.1270],\n     [0.9058, 0.9134]]", "G = [[0.8147, 0.1270]]",
     ShapeError, r"^plant\.G must be 2x2 \(n_x x n_f\), got 1x2$"),
    ("nan", VEHICLE, VEHICLE_C, "C = [[1, 0],\n     [0, nan]]", ScenarioError,
     r"^plant\.C must be finite, got nan at entry \(2, 2\)$"),
    ("inf", VEHICLE, "E_z = [[0.6324, 0.2785]", "E_z = [[0.6324, -inf]", ScenarioError,
     r"^bounded\.E_z must be finite, got -inf at entry \(1, 2\)$"),
    ("inf-mean", VEHICLE, "w_mean = [0, 0]", "w_mean = [0, inf]", ScenarioError,
     r"^gaussian\.w_mean must be finite, got inf$"),
    ("unknown-key", VEHICLE, "alpha = 0.05", "alpah = 0.05", ScenarioError,
     r"^unknown key analysis\.alpah \(did you mean 'alpha'\?\)"),
    ("unknown-table", VEHICLE, "[observer]", "[observr]", ScenarioError,
     r"^unknown key observr \(did you mean 'observer'\?\)"),
    ("unknown-set-key", VEHICLE, "W_z = { radius = 0.01 }", "W_z = { raduis = 0.01 }", ScenarioError,
     r"^unknown key bounded\.W_z\.raduis \(did you mean 'radius'\?\)"),
    ("not-symmetric", VEHICLE, VEHICLE_QV, "Q_v = [[0.001, 0.0005], [0, 0.001]]", ScenarioError,
     r"^gaussian\.Q_v must be symmetric positive semidefinite, got gaussian\.Q_v\[1,2\]=0\.0005 "
     r"but gaussian\.Q_v\[2,1\]=0$"),
    ("not-psd", VEHICLE, VEHICLE_QV, "Q_v = [[0.001, 0.01], [0.01, 0.001]]", ScenarioError,
     r"^gaussian\.Q_v must be symmetric positive semidefinite, got smallest eigenvalue -0\.009$"),
    ("negative-radius", VEHICLE, "W_z = { radius = 0.01 }", "W_z = { radius = -0.01 }", ScenarioError,
     r"^bounded\.W_z\.radius must be >= 0, got -0\.01$"),
    ("negative-radius-vector", VEHICLE, "V_z = { radius = 0.01 }", "V_z = { radius = [0.01, -0.02] }",
     ScenarioError, r"^bounded\.V_z\.radius must be >= 0, got -0\.02$"),
    ("alpha-0", VEHICLE, "alpha = 0.05", "alpha = 0", ScenarioError,
     r"^analysis\.alpha must be in \(0, 1\), got 0$"),
    ("alpha-1", VEHICLE, "alpha = 0.05", "alpha = 1", ScenarioError,
     r"^analysis\.alpha must be in \(0, 1\), got 1$"),
    ("alpha-1.5", VEHICLE, "alpha = 0.05", "alpha = 1.5", ScenarioError,
     r"^analysis\.alpha must be in \(0, 1\), got 1\.5$"),
    ("alpha-negative", VEHICLE, "alpha = 0.05", "alpha = -0.1", ScenarioError,
     r"^analysis\.alpha must be in \(0, 1\), got -0\.1$"),
    ("alpha-string", VEHICLE, "alpha = 0.05", 'alpha = "0.05"', ScenarioError,
     r"^analysis\.alpha must be a number, got '0\.05'$"),
    ("fault-index-high", VEHICLE + '\n[[faults]]\nkind = "actuator"\nindex = 3\n', None, None, ScenarioError,
     r"^faults\[1\]\.index must be in 1\.\.2 \(columns of plant\.G\), got 3$"),
    ("fault-index-sensor", VEHICLE + '\n[[faults]]\nkind = "sensor"\nindex = 1\n\n[[faults]]\n'
     'kind = "sensor"\nindex = 5\n', None, None, ScenarioError,
     r"^faults\[2\]\.index must be in 1\.\.2 \(columns of plant\.P\), got 5$"),
    ("fault-index-zero", VEHICLE + '\n[[faults]]\nkind = "actuator"\nindex = 0\n', None, None, ScenarioError,
     r"^faults\[1\]\.index must be an integer >= 1, got 0$"),
    ("fault-kind", VEHICLE + '\n[[faults]]\nkind = "actuatr"\nindex = 1\n', None, None, ScenarioError,
     r"^faults\[1\]\.kind must be one of actuator, sensor, got 'actuatr' \(did you mean 'actuator'\?\)$"),
]


@pytest.mark.parametrize("base, old, new, cls, pattern", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_scenario(tmp_path, base, old, new, cls, pattern):
    text = base if old is None else edit(base, old, new)
    with pytest.raises(cls, match=pattern) as info:
        load_scenario(write(tmp_path, text))
    # every deliberate error is an FdsimError and a ValueError
    assert isinstance(info.value, FdsimError) and isinstance(info.value, ValueError)


def test_shape_error_is_a_scenario_error():
    assert issubclass(ShapeError, ScenarioError)


def test_uncorrected_manipulator_gain_is_rejected(tmp_path):
    """The paper's printed L[2,2] = -2.29 (instead of -2.229) makes A - L C unstable."""
    text = edit(MANIPULATOR, "[1.465, -2.229]", "[1.465, -2.29]")
    with pytest.raises(StabilityError, match=r"observer not stable") as info:
        load_scenario(write(tmp_path, text))
    msg = str(info.value)
    assert msg.startswith("observer.L: ")
    m = re.search(r"spectral radius (\d+\.\d+)$", msg)
    assert m and m.group(1).startswith("1.01")
    assert 1.01 < float(m.group(1)) < 1.02


def test_corrected_manipulator_gain_is_stable(manipulator):
    assert 0.96 < manipulator.model.spectral_radius < 0.975


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match=r"^cannot read scenario .*nothere\.toml"):
        load_scenario(tmp_path / "nothere.toml")


# ------------------------------------------------------------------ CLI
def _reject_constant(name):
    raise AssertionError(f"invalid JSON constant {name}")


def strict_json(text):
    """Parse standard JSON only (no NaN or Infinity)."""
    return json.loads(text, parse_constant=_reject_constant)


BAD_FOR_CLI = [
    ("malformed", edit(VEHICLE, "alpha = 0.05", "alpha = = 0.05"), "malformed TOML"),
    ("shape", edit(VEHICLE, VEHICLE_C, "C = [[1, 0, 0],\n     [0, 1, 0]]"), "plant.C must be 2x2"),
    ("unstable", edit(MANIPULATOR, "[1.465, -2.229]", "[1.465, -2.29]"), "observer not stable"),
    ("alpha", edit(VEHICLE, "alpha = 0.05", "alpha = 1.5"), "analysis.alpha must be in (0, 1)"),
]


@pytest.mark.parametrize("text, fragment", [c[1:] for c in BAD_FOR_CLI], ids=[c[0] for c in BAD_FOR_CLI])
@pytest.mark.parametrize("json_flag", [False, True], ids=["text", "json"])
def test_cli_bad_file(tmp_path, capsys, text, fragment, json_flag):
    path = write(tmp_path, text, "vehicle.toml")
    out = tmp_path / "out"
    out.mkdir()
    argv = ["mdf", str(path), "--out", str(out)] + (["--json"] if json_flag else [])
    assert main(argv) == 2
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    assert len(lines) == 1, cap.err
    assert lines[0].startswith("fdsim: error: ")
    assert fragment in lines[0]
    assert "Traceback" not in cap.err and "Traceback" not in cap.out
    assert cap.out == ""
    assert list(out.iterdir()) == []


def test_cli_debug_raises(tmp_path, capsys):
    path = write(tmp_path, edit(VEHICLE, "alpha = 0.05", "alpha = 1.5"))
    out = tmp_path / "out"
    with pytest.raises(ScenarioError, match=r"analysis\.alpha must be in \(0, 1\)"):
        main(["--debug", "mdf", str(path), "--out", str(out)])
    assert not out.exists()


def test_cli_missing_file(tmp_path, capsys):
    assert main(["mdf", str(tmp_path / "nothere.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fdsim: error: cannot read scenario") and err.count("\n") == 1


def test_cli_json_vehicle(tmp_path, capsys):
    assert main(["mdf", str(SCENARIOS / "vehicle.toml"), "--json", "--out", str(tmp_path)]) == 0
    cap = capsys.readouterr()
    doc = strict_json(cap.out)
    assert cap.err == ""
    assert doc["scenario"] == "vehicle"
    assert doc["alpha"] == 0.05
    assert [(f["kind"], f["index"]) for f in doc["faults"]] == [
        ("actuator", 1), ("actuator", 2), ("sensor", 1), ("sensor", 2)]
    for f in doc["faults"]:
        assert isinstance(f["mdf"], float) and f["mdf"] > 0
    csv = tmp_path / "vehicle" / "mdf.csv"
    assert csv.is_file()
    rows = csv.read_text().splitlines()
    assert rows[0].split(",")[:4] == ["fault", "kind", "index", "mdf"]
    assert len(rows) == 5
    # the CSV holds the same numbers as the JSON (10 significant digits)
    for line, f in zip(rows[1:], doc["faults"]):
        assert float(line.split(",")[3]) == pytest.approx(f["mdf"], rel=1e-9)


def test_cli_json_undetectable_fault_is_null(tmp_path, capsys):
    text = edit(VEHICLE, "G = [[0.8147, 0.1270],\n     [0.9058, 0.9134]]", "G = [[0.8147, 0],\n     [0.9058, 0]]")
    path = write(tmp_path, text, "vehicle.toml")
    assert main(["mdf", str(path), "--json", "--out", str(tmp_path / "o")]) == 0
    doc = strict_json(capsys.readouterr().out)
    f2 = doc["faults"][1]
    assert (f2["kind"], f2["index"]) == ("actuator", 2)
    assert f2["mdf"] is None and f2["detectable"] is False and f2["method"] == "none"
    assert doc["faults"][0]["detectable"] is True


def test_cli_text_output(tmp_path, capsys):
    assert main(["mdf", str(SCENARIOS / "vehicle.toml"), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "scenario vehicle: alpha = 0.05" in out
    assert f"wrote {tmp_path / 'vehicle' / 'mdf.csv'}" in out
