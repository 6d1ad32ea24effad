"""Model mismatch ([truth], --truth): the simulator draws from the true model,
the detector keeps the nominal one.  A large mismatch is caught (violated, exit
status 1); one inside the model's margin is not; bad input is refused at the
boundary with the key named."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from fdsim import cli
from fdsim.analysis.core import analyse_scenario
from fdsim.errors import ScenarioError
from fdsim.model.scenario import load_scenario
from fdsim.analysis.core import simulation_analysis
from fdsim.model.truth import merge_truth, parse_truth_option, truth_from_table

VEH = "scenarios/vehicle.toml"
#: Both disturbance models the guarantee covers at their extremes, a modest size.
STUDY = ["--runs", "4000", "--methods", "hybrid", "--no-power", "--disturbance", "uniform,worst"]


def _run(capsys, *args):
    rc = cli.main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# ------------------------------------------------------------------ the model
def test_scale_and_replace(vehicle):
    m = vehicle.model
    t = truth_from_table({"Q_v_scale": 4, "W_z_scale": 1.1, "v_mean": [0.001, 0.0],
                          "V_z": {"radius": [0.02, 0.03]}}, m)
    tm = t.model
    np.testing.assert_array_equal(tm.Q_v, 4 * m.Q_v)
    np.testing.assert_allclose(tm.W_z.generators, 1.1 * m.W_z.generators)
    np.testing.assert_array_equal(tm.W_z.center, m.W_z.center)
    np.testing.assert_array_equal(tm.v_mean, [0.001, 0.0])
    np.testing.assert_array_equal(tm.V_z.generators, np.diag([0.02, 0.03]))
    # Everything else is the nominal model.
    for f in ("A", "C", "L", "E_z", "F_z", "E_g", "F_g", "Q_w", "w_mean"):
        assert getattr(tm, f) is getattr(m, f)
    assert t.describe() == "Q_v x4, W_z x1.1, v_mean = [0.001, 0], V_z = {radius = [0.02, 0.03]}"
    assert truth_from_table({}, m) is None and truth_from_table(None, m) is None


def test_analysis_stays_nominal_and_the_simulation_uses_the_truth(vehicle):
    an = analyse_scenario(vehicle)
    t = truth_from_table({"W_z_scale": 2.0, "V_z_scale": 2.0, "Q_v_scale": 3.0}, vehicle.model)
    sim = simulation_analysis(an, t)
    assert sim.R is an.R and sim.faults is an.faults          # the detector's sets
    # Both bounded sets doubled: the bounded residual set doubles (the mRPI set is
    # linear in W), seen through its support function in a few directions.
    d = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, -0.8]]).T
    h = lambda Z: np.abs(Z.generators.T @ d).sum(axis=0)    # noqa: E731  (both centred at 0)
    np.testing.assert_allclose(h(sim.R_z), 2 * h(an.R_z), rtol=1e-6)
    assert np.all(np.linalg.eigvalsh(sim.gaussian.Q - an.gaussian.Q) > 0)
    assert simulation_analysis(an, None) is an


@pytest.mark.parametrize("table, message", [
    ({"Q_v": [[1.0, 0.0]]}, "truth.Q_v must be 2x2"),
    ({"Q_v": [[1.0, 2.0], [2.0, 1.0]]}, "truth.Q_v must be symmetric positive semidefinite, got smallest eigenvalue -1"),
    ({"Q_v": [[1.0, 0.5], [0.0, 1.0]]}, "truth.Q_v must be symmetric positive semidefinite"),
    ({"Q_v": [[1, 0], [0, 1]], "Q_v_scale": 2}, "truth must give either Q_v or Q_v_scale, got both"),
    ({"Q_w_scale": -1}, "truth.Q_w_scale must be a factor >= 0, got -1"),
    ({"Q_w_scale": float("inf")}, "truth.Q_w_scale must be finite, got inf"),
    ({"W_z_scale": "big"}, "truth.W_z_scale must be a number"),
    ({"v_mean": [1, 2, 3]}, "truth.v_mean must"),
    ({"w_mean_scale": 2}, "truth.w_mean_scale changes nothing: the nominal gaussian.w_mean is zero"),
    ({"V_z": {"radius": -0.1}}, "truth.V_z.radius must be >= 0, got -0.1"),
    ({"V_z": {"generators": [[1.0, 0.0]]}}, "truth.V_z.generators must be 2x"),
    ({"V_z": 0.1}, "truth.V_z must be a table"),
    ({"Q_vv": 1}, "truth"),
])
def test_bad_truth_is_refused(vehicle, table, message):
    with pytest.raises(ScenarioError) as exc:
        truth_from_table(table, vehicle.model)
    assert message in str(exc.value), str(exc.value)


@pytest.mark.parametrize("text, message", [
    ("Q_v_scale", "--truth must be KEY=VALUE (e.g. Q_v_scale=4), got 'Q_v_scale'"),
    ("Q_v_scale=", "--truth must be KEY=VALUE"),
    ("Qv=4", "--truth key must be one of"),
    ("V_z={radius = }", "--truth V_z: VALUE must be a number, an array or an inline table in TOML syntax"),
])
def test_bad_truth_option(text, message):
    with pytest.raises(ScenarioError) as exc:
        parse_truth_option(text)
    assert message in str(exc.value)


def test_cli_options_replace_the_scenario_truth(vehicle):
    base = truth_from_table({"Q_v_scale": 2.0, "W_z_scale": 1.5}, vehicle.model)
    t = merge_truth(base, ["Q_v=[[0.004, 0], [0, 0.004]]"], vehicle.model)
    assert dict(t.entries) == {"W_z_scale": 1.5, "Q_v": [[0.004, 0.0], [0.0, 0.004]]}
    np.testing.assert_array_equal(t.model.Q_v, [[0.004, 0], [0, 0.004]])
    assert merge_truth(base, None, vehicle.model) is base


def test_truth_table_in_a_scenario(tmp_path):
    text = open(VEH, encoding="utf-8").read() + "\n[truth]\nQ_v_scale = 4.0\n"
    p = tmp_path / "vehicle_truth.toml"
    p.write_text(text, encoding="utf-8")
    sc = load_scenario(p)
    assert sc.truth.describe() == "Q_v x4"
    bad = tmp_path / "bad.toml"
    bad.write_text(open(VEH, encoding="utf-8").read() + "\n[truth]\nQ_v_scale = -4.0\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"truth.Q_v_scale must be a factor >= 0, got -4.0"):
        load_scenario(bad)


# ------------------------------------------------------------------ the study
def test_identity_truth_changes_nothing(tmp_path, capsys):
    """Control of the plumbing: a truth equal to the nominal model gives the same files."""
    a, b = tmp_path / "a", tmp_path / "b"
    small = ["--runs", "1500", "--methods", "hybrid", "--no-power", "--disturbance", "worst"]
    assert _run(capsys, "run", VEH, *small, "--out", a)[0] == 0
    assert _run(capsys, "run", VEH, *small, "--truth", "Q_v_scale=1", "--truth", "W_z_scale=1",
                "--out", b)[0] == 0
    for name in ("per_step.csv", "false_alarm.csv", "detection.csv"):
        assert (a / "vehicle" / name).read_bytes() == (b / "vehicle" / name).read_bytes(), name


def test_large_mismatch_is_violated(tmp_path, capsys):
    """Sensor noise at 4 x the variance the design assumed: the hybrid false-alarm
    rate is above alpha (the whole interval), under random and worst-case bounded
    disturbances, and `fdsim run` exits with status 1."""
    rc, out, err = _run(capsys, "run", VEH, *STUDY, "--truth", "Q_v_scale=4", "--out", tmp_path, "--json")
    assert rc == 1, err
    fa = pd.read_csv(tmp_path / "vehicle" / "false_alarm.csv").set_index("disturbance")
    for d in ("uniform", "worst"):
        assert fa.loc[d, "verdict"] == "violated" and fa.loc[d, "ci_low"] > 0.05, fa.loc[d].to_dict()
    doc = json.loads(out)
    assert doc["truth"]["description"] == "Q_v x4" and doc["truth"]["Q_v_scale"] == 4.0
    assert doc["verdict_counts"]["violated"] >= 2


def test_same_study_without_mismatch_holds(tmp_path, capsys):
    """The negative control of the test above: the nominal model, same runs and seed."""
    rc, out, err = _run(capsys, "run", VEH, *STUDY, "--strict", "--out", tmp_path)
    assert rc == 0, out
    fa = pd.read_csv(tmp_path / "vehicle" / "false_alarm.csv")
    assert (fa["verdict"] == "holds").all()


def test_mismatch_inside_the_margin_is_not_violated(tmp_path, capsys):
    """Bounded disturbances 10% larger than designed (W_z and V_z radius x1.1) stay
    inside the margin of the vehicle's sets (its worst-case false-alarm rate is
    about 0.01 against alpha = 0.05): every verdict holds, exit status 0 even
    with --strict."""
    rc, out, err = _run(capsys, "run", VEH, *STUDY, "--truth", "W_z_scale=1.1", "--truth", "V_z_scale=1.1",
                        "--strict", "--out", tmp_path)
    assert rc == 0, out
    fa = pd.read_csv(tmp_path / "vehicle" / "false_alarm.csv")
    det = pd.read_csv(tmp_path / "vehicle" / "detection.csv")
    assert (fa["verdict"] == "holds").all() and (det["verdict"] == "holds").all()
    assert "truth (what the simulator draws): W_z x1.1, V_z x1.1" in out
