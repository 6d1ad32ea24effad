"""The public API: fdsim.System, load_scenario by name, analyse, validate and
its result, python-control systems, the progress bar and provenance."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

import fdsim
from fdsim.errors import ScenarioError, ShapeError, SimulationError, StabilityError

#: A small plant that is easy to reason about: decoupled first-order states.
MATS = dict(A=[[0.5, 0.0], [0.0, 0.6]], C=np.eye(2), L=0.2 * np.eye(2), G=[[1.0], [0.0]], P=np.eye(2),
            E_z=np.eye(2), F_z=np.eye(2), W_z=0.01, V_z=0.01, E_g=np.eye(2), F_g=np.eye(2),
            Q_w=1e-4 * np.eye(2), Q_v=1e-4 * np.eye(2))


def test_the_issue_snippet_runs_as_written(tmp_path):
    sc = fdsim.load_scenario("vehicle")
    system = sc.system
    an = fdsim.analyse(system, alpha=0.05, confidence_set="paper")
    assert isinstance(an.mdf, pd.DataFrame) and list(an.mdf["fault"]) == ["f1", "f2", "s1", "s2"]
    res = fdsim.validate(system, alpha=0.05, runs=600, seed=1, disturbances=("uniform", "worst"), steps=40,
                         progress=False)
    for frame in (res.false_alarm, res.detection, res.per_step):
        assert isinstance(frame, pd.DataFrame) and len(frame)
    assert set(res.false_alarm["disturbance"]) == {"uniform", "worst"}
    assert set(res.verdicts["verdict"]) <= {"holds", "violated", "inconclusive"}
    written = res.to_files(tmp_path / "out")
    # power=False (the default): no power curve, so no power.csv
    assert {p.name for p in written} == {"per_step.csv", "false_alarm.csv", "detection.csv", "confusion.csv",
                                         "summary.json"}
    fig = fdsim.plot.coverage(res, ax=None)
    assert fig.axes


def test_the_mdfs_of_a_scenario_equal_those_of_its_system():
    sc = fdsim.load_scenario("vehicle")
    a = fdsim.analyse(sc)                      # the scenario's alpha and confidence set
    b = fdsim.analyse(sc.system, alpha=sc.alpha, confidence_set=sc.confidence_set)
    assert np.allclose(a.mdf["mdf"], b.mdf["mdf"], rtol=1e-12)
    c = fdsim.analyse(sc.system, alpha=0.01)   # a smaller alpha: a larger R, larger MDFs
    assert np.all(c.mdf["mdf"].to_numpy() > a.mdf["mdf"].to_numpy())


def test_analyse_validates_alpha_and_the_confidence_set():
    s = fdsim.System(**MATS)
    with pytest.raises(ScenarioError, match=r"^alpha must be in \(0, 1\), got 1.5"):
        fdsim.analyse(s, alpha=1.5)
    with pytest.raises(ScenarioError, match=r"^confidence_set must be one of .*paper.*got 'box'"):
        fdsim.analyse(s, confidence_set="box")


def test_system_built_in_code_matches_a_hand_computed_mdf():
    # Actuator fault on state 1 of a diagonal system: lambda = C (I - A_cl)^-1 G = [1/(1-0.3), 0].
    s = fdsim.System(**MATS)
    an = fdsim.analyse(s, alpha=0.05)
    f1 = an.fault("actuator", 1)
    assert np.allclose(f1.direction, [1 / 0.7, 0.0])
    # Along r_1 the set <0, H~> = R + (-R) reaches 2 x (half-width of R along r_1).
    lo, hi = an.R.interval_hull()
    assert math.isclose(f1.mdf * f1.direction[0], hi[0] - lo[0], rel_tol=1e-9)


@pytest.mark.parametrize("W_z, n_gen", [(0.01, 2), ([0.01, 0.02], 2), ([[0.01, 0.0, 0.01], [0.0, 0.01, 0.01]], 3),
                                        (fdsim.Zonotope(np.zeros(2), 0.01 * np.eye(2)), 2)])
def test_bounded_sets_as_radius_radii_generators_or_zonotope(W_z, n_gen):
    s = fdsim.System(**{**MATS, "W_z": W_z})
    assert s.W_z.dim == 2 and s.W_z.n_generators == n_gen


@pytest.mark.parametrize("change, cls, message", [
    ({"C": np.eye(3)}, ShapeError, r"^C must be .x2 \(n_y x n_x\), got 3x3"),
    ({"W_z": -1.0}, ScenarioError, r"^W_z radius must be finite and >= 0, got -1"),
    ({"W_z": [0.1, 0.1, 0.1]}, ShapeError, r"^W_z radii must be a vector of length 2"),
    ({"W_z": "big"}, ScenarioError, r"^W_z must be a radius"),
    ({"L": np.zeros((2, 2)), "A": [[1.1, 0], [0, 0.5]]}, StabilityError, r"observer not stable"),
    ({"Q_w": -np.eye(2)}, ScenarioError, r"^Q_w"),
])
def test_system_errors_name_the_argument(change, cls, message):
    with pytest.raises(cls, match=message):
        fdsim.System(**{**MATS, **change})


def test_system_is_immutable_and_its_repr_is_short():
    s = fdsim.System(**MATS, name="toy")
    with pytest.raises(ValueError):
        s.A[0, 0] = 2.0
    with pytest.raises(AttributeError):
        s.name = "other"
    with pytest.raises(AttributeError):
        s.A = np.eye(2)
    r = repr(s)
    assert r.startswith("System('toy', n_x=2, n_y=2") and "\n" not in r and len(r) < 120
    an = fdsim.analyse(s)
    assert "\n" not in repr(an) and len(repr(an)) < 200 and "f1=" in repr(an)


def test_units_are_checked():
    s = fdsim.System(**MATS, output_units=("m", "m/s"), fault_units={"f1": "N", "s2": "m/s"})
    assert s.output_units == ("m", "m/s") and s.fault_units["f1"] == "N"
    with pytest.raises(ScenarioError, match=r"^output_units must give 2 units"):
        fdsim.System(**MATS, output_units=("m",))
    with pytest.raises(ScenarioError, match=r"^fault_units: unknown fault 'f2'"):
        fdsim.System(**MATS, fault_units={"f2": "N"})


def test_from_statespace_takes_a_discrete_python_control_system():
    control = pytest.importorskip("control")
    ss = control.ss(MATS["A"], [[1.0], [0.5]], np.eye(2), np.zeros((2, 1)), dt=0.1)
    rest = {k: v for k, v in MATS.items() if k not in ("A", "C", "G", "P", "L")}
    s = fdsim.System.from_statespace(ss, L=MATS["L"], **rest)
    assert np.array_equal(s.A, np.asarray(MATS["A"])) and np.array_equal(s.G, [[1.0], [0.5]])
    assert np.array_equal(s.B, s.G) and np.array_equal(s.P, np.eye(2))
    with pytest.raises(ScenarioError, match="discrete-time"):
        fdsim.System.from_statespace(control.ss(MATS["A"], [[1.0], [0.5]], np.eye(2), 0), L=MATS["L"], **rest)
    with pytest.raises(ScenarioError, match=r"^ss.D must be zero"):
        fdsim.System.from_statespace(control.ss(MATS["A"], [[1.0], [0.5]], np.eye(2), [[1.0], [0.0]], dt=1),
                                     L=MATS["L"], **rest)


def test_load_scenario_by_name_or_path():
    a = fdsim.load_scenario("vehicle")
    b = fdsim.load_scenario("vehicle.toml")
    c = fdsim.load_scenario(a.path)
    assert a.name == b.name == c.name == "vehicle" and np.array_equal(a.model.A, c.model.A)
    assert list(fdsim.shipped_scenarios()) == list(fdsim.SHIPPED) == ["manipulator", "vehicle"]
    with pytest.raises(ScenarioError, match=r"^cannot read scenario lorry: neither a file nor a shipped scenario"):
        fdsim.load_scenario("lorry")


def test_scenario_units_table(tmp_path):
    text = fdsim.load_scenario("vehicle").path.read_text()
    text = text.split("\n[units]")[0]                 # the shipped file's own table, replaced below
    assert "[units]" not in text
    p = tmp_path / "v.toml"
    p.write_text(text + '\n[units]\noutputs = ["m", "rad"]\nfaults = { f1 = "N", s2 = "rad" }\n')
    sc = fdsim.load_scenario(p)
    assert sc.system.output_units == ("m", "rad") and sc.system.fault_units == {"f1": "N", "s2": "rad"}
    p.write_text(text + '\n[units]\noutputs = ["m"]\n')
    with pytest.raises(ScenarioError, match=r"^units.outputs must be a list of 2 strings"):
        fdsim.load_scenario(p)
    p.write_text(text + '\n[units]\nfaults = { f9 = "N" }\n')
    with pytest.raises(ScenarioError, match=r"units.faults"):
        fdsim.load_scenario(p)


def test_validate_is_reproducible_and_the_seed_matters():
    s = fdsim.System(**MATS)
    kw = dict(runs=400, steps=30, disturbances=("uniform",), progress=False)
    a, b = fdsim.validate(s, seed=3, **kw), fdsim.validate(s, seed=3, jobs=1, **kw)
    pd.testing.assert_frame_equal(a.per_step, b.per_step)
    c = fdsim.validate(s, seed=4, **kw)
    assert not a.per_step["alarms"].equals(c.per_step["alarms"])


def test_validate_verdicts_match_the_tables_and_a_shrunk_set_is_caught():
    s = fdsim.System(**MATS)
    res = fdsim.validate(s, runs=3000, steps=30, seed=2, disturbances=("uniform",), progress=False)
    v = res.verdicts
    fa = v[v["check"] == "false alarm <= alpha"].iloc[0]
    assert fa["verdict"] == "holds" and fa["ci_high"] <= 0.05
    assert math.isclose(fa["rate"], res.false_alarm["rate"].iloc[0])
    # Negative control: the detector built on a healthy set with a Gaussian part 0.1 x too small.
    bad = fdsim.analyse(s, gaussian_scale=0.1)
    res_bad = fdsim.validate(s, runs=3000, steps=30, seed=2, disturbances=("uniform",), analysis=bad,
                             progress=False)
    row = res_bad.verdicts[res_bad.verdicts["check"] == "false alarm <= alpha"].iloc[0]
    assert row["verdict"] == "violated" and row["ci_low"] > 0.05


def test_validate_rejects_bad_settings():
    s = fdsim.System(**MATS)
    with pytest.raises(ScenarioError, match=r"^disturbances must be one of uniform, vertex, worst, got 'gauss'"):
        fdsim.validate(s, disturbances=("gauss",), progress=False)
    with pytest.raises(ScenarioError, match=r"^runs must be an integer >= 1, got 0"):
        fdsim.validate(s, runs=0, progress=False)
    with pytest.raises(ScenarioError, match=r"^system must be a fdsim.System"):
        fdsim.validate("vehicle", progress=False)


def test_validation_repr_is_short_and_summary_has_provenance(tmp_path):
    res = fdsim.validate(fdsim.load_scenario("vehicle"), runs=200, steps=30, seed=1, disturbances=("uniform",),
                         methods=("hybrid",), progress=False)
    r = repr(res)
    assert r.startswith("Validation('vehicle', alpha=0.05, 200 runs x 30 steps") and "\n" not in r
    res.to_files(tmp_path)
    prov = json.loads((tmp_path / "summary.json").read_text())["provenance"]
    assert prov["fdsim"] == fdsim.__version__ and prov["seed"] == 1
    import hashlib

    assert prov["scenario_sha256"] == hashlib.sha256(res.scenario.path.read_bytes()).hexdigest()
    assert len(prov["system_sha256"]) == 64 and prov["numpy"] == np.__version__
    # The LPs' solver: the installed highspy distribution's version.
    from importlib import metadata

    assert prov["highspy"] == metadata.version("highspy")


def test_system_sha256_changes_with_any_matrix():
    from fdsim.study.provenance import system_sha256

    a = fdsim.System(**MATS)
    b = fdsim.System(**{**MATS, "Q_v": 1.0001e-4 * np.eye(2)})
    assert system_sha256(a) == system_sha256(fdsim.System(**MATS)) != system_sha256(b)


def test_progress_bar_counts_every_run_once_and_can_be_silenced(capsys):
    import io

    from fdsim.study.progress import ProgressBar, study_runs
    from fdsim.study.core import options_from_scenario

    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    opts = options_from_scenario(sc, runs=300, steps=30, power=False, disturbances=("uniform", "worst"),
                                 methods=("hybrid",))
    from fdsim.study.core import run_study

    buf = io.StringIO()
    bar = ProgressBar(study_runs(sc, an, opts), file=buf)
    run_study(sc, an, opts, progress=bar)
    assert bar.done_runs == bar.bar.total == 300 * 2 * (1 + 4)
    assert len(bar.done_configs) == 2 * (1 + 4)
    bar.close()
    assert "run/s" in buf.getvalue() and "/3.00k" in buf.getvalue()     # the rate and the total
    fdsim.validate(sc.system, runs=100, steps=30, disturbances=("uniform",), progress=False)
    assert capsys.readouterr().err == ""


def test_replace_works_on_every_field_of_a_system_and_checks_again():
    import dataclasses

    s = fdsim.System(**MATS, name="toy", output_units=("m", "m/s"), fault_units={"f1": "N"})
    for f in dataclasses.fields(s):
        t = dataclasses.replace(s, **{f.name: getattr(s, f.name)})
        assert type(t) is fdsim.System and t.name == "toy" and t.fault_units == {"f1": "N"}
    t = s.with_(Q_v=4 * np.asarray(s.Q_v), name="toy2")
    assert t.Q_v[0, 0] == pytest.approx(4 * s.Q_v[0, 0]) and t.name == "toy2" and s.name == "toy"
    with pytest.raises(StabilityError, match=r"observer not stable"):
        s.with_(L=np.zeros((2, 2)), A=[[1.1, 0], [0, 0.5]])
    with pytest.raises(ScenarioError, match=r"^name must be a non-empty string"):
        dataclasses.replace(s, name="")
