"""One study, one pipeline: ``fdsim.validate(...).to_files``, ``fdsim run`` and the
per-scenario folder of ``fdsim reproduce`` write the same bytes for the same
scenario and settings (the provenance aside, which names the command)."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

import fdsim
from fdsim import cli
from fdsim.report.reproduce import reproduce_config

from conftest import run_set

VEHICLE = Path("scenarios/vehicle.toml").read_text(encoding="utf-8")

#: setting -> (changes to the vehicle file, what reproduce does with it: "config": the same
#: study configuration as ``fdsim run`` (reproduce then runs that configuration through the
#: same ``run`` and ``write_into``; that its folder then holds the same bytes as ``fdsim run``'s
#: is shown on the reproduction that ``tests/unit/test_reproduce.py`` shares, since each
#: reproduction renders every figure), "refused", or None: not run.
SETTINGS = {
    "hybrid": ({"methods": '["hybrid"]'}, "config"),
    "three-methods": ({}, None),
    "truth": ({"methods": '["hybrid"]', "truth": "Q_v_scale = 4"}, "config"),
    "runs-auto": ({"methods": '["hybrid"]', "runs": '"auto"\nmax_runs = 2000'}, "config"),
    "estimator-is": ({"methods": '["hybrid"]', "estimator": True, "disturbance": '["uniform"]', "runs": "3000"},
                     "refused"),
}


def scenario_file(tmp_path: Path, name: str, changes: dict) -> Path:
    text = VEHICLE.replace('name = "vehicle"', f'name = "{name}"')
    text = re.sub(r"^runs = 20000$", f"runs = {changes.get('runs', 300)}", text, flags=re.M)
    text = re.sub(r"^steps = 60$", "steps = 25", text, flags=re.M)
    if "disturbance" in changes:
        text = re.sub(r"^disturbance = .*$", f"disturbance = {changes['disturbance']}", text, flags=re.M)
    if changes.get("estimator"):
        text = text.replace("mode = \"error\"\n", "mode = \"error\"\nestimator = \"is\"\n")
    if "methods" in changes:
        text = re.sub(r"^methods = .*$", f"methods = {changes['methods']}", text, flags=re.M)
    if "truth" in changes:
        text += f"\n[truth]\n{changes['truth']}\n"
    path = tmp_path / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    assert fdsim.load_scenario(path).name == name
    return path


@pytest.mark.parametrize("setting", list(SETTINGS))
def test_validate_run_and_reproduce_write_the_same_files(tmp_path, capsys, setting):
    changes, with_reproduce = SETTINGS[setting]
    name = f"veh-{setting}"
    path = scenario_file(tmp_path, name, changes)
    res = fdsim.validate(fdsim.load_scenario(path), progress=False)
    res.to_files(tmp_path / "api")
    api = run_set(tmp_path / "api")
    assert cli.main(["run", str(path), "--out", str(tmp_path / "cli")]) in (0, 1)
    got = run_set(tmp_path / "cli" / name)
    assert set(got) == set(api) and got == api
    if setting == "estimator-is":
        assert set(api) == {"false_alarm_is.csv", "miss_is.csv", "summary.json"}
    if setting == "three-methods":
        assert {"comparison.csv", "comparison_per_step.csv", "power.csv"} <= set(api)
    if setting == "truth":
        assert "Q_v x4" in json.loads(api["summary.json"])["truth"]["description"]
    if setting == "runs-auto":
        assert json.loads(api["summary.json"])["sampling"]["mode"] == "auto"
    if with_reproduce == "config":
        sc = fdsim.load_scenario(path)
        cfg, notes = reproduce_config(sc)
        assert cfg.check() == sc.config.check() and notes == []
    elif with_reproduce == "refused":
        capsys.readouterr()
        assert cli.main(["reproduce", "--scenarios", str(path), "--out", str(tmp_path / "rep")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "simulation.estimator = 'is'" in err[0]
        assert not (tmp_path / "rep").exists() or not any((tmp_path / "rep").iterdir())


def test_reproduce_config_tells_a_different_study_apart(tmp_path):
    # Negative control of the "config" check: a scenario larger than reproduce's default size,
    # or one without every disturbance model, gets another configuration (and a note for the first).
    big = fdsim.load_scenario(scenario_file(tmp_path, "veh-big", {"methods": '["hybrid"]', "runs": "30000"}))
    cfg, notes = reproduce_config(big)
    assert cfg.check() != big.config.check() and cfg.runs < 30000 and len(notes) == 1
    one = fdsim.load_scenario(scenario_file(tmp_path, "veh-one", {"methods": '["hybrid"]',
                                                                  "disturbance": '["uniform"]'}))
    assert reproduce_config(one)[0].check() != one.config.check()


def test_a_changed_setting_changes_the_files(tmp_path):
    # Negative control: the comparison above can tell two different studies apart.
    path = scenario_file(tmp_path, "veh-ctl", {"methods": '["hybrid"]', "disturbance": '["uniform"]'})
    sc = fdsim.load_scenario(path)
    fdsim.validate(sc, progress=False).to_files(tmp_path / "a")
    fdsim.validate(sc, seed=1, progress=False).to_files(tmp_path / "b")
    a, b = run_set(tmp_path / "a"), run_set(tmp_path / "b")
    assert set(a) == set(b) and a["false_alarm.csv"] != b["false_alarm.csv"]


# ------------------------------------------------------------ the public API on a System built in code
README_TOML = """name = "readme"
[plant]
A = [[0.92, 0.0], [0.06, 0.95]]
C = [[1.0, 0.0], [0.0, 1.0]]
G = [[0.1], [0.0]]
P = [[1.0, 0.0], [0.0, 1.0]]
[observer]
L = [[0.5, 0.0], [0.03, 0.55]]
[bounded]
E_z = [[1.0, 0.0], [0.0, 1.0]]
F_z = [[1.0, 0.0], [0.0, 1.0]]
W_z = { radius = 0.002 }
V_z = { radius = 0.003 }
[gaussian]
E_g = [[1.0, 0.0], [0.0, 1.0]]
F_g = [[1.0, 0.0], [0.0, 1.0]]
Q_w = [[1e-6, 0.0], [0.0, 1e-6]]
Q_v = [[4e-6, 0.0], [0.0, 4e-6]]
[analysis]
alpha = 0.05
[simulation]
runs = 2000
steps = 100
seed = 1
disturbance = ["uniform"]
power = false
[comparison]
methods = ["hybrid", "bounded", "chi2"]
"""


@pytest.mark.parametrize("method", ["hybrid", "bounded", "chi2", "chi2-gauss-only"])
@pytest.mark.parametrize("source", ["shipped", "code"])
def test_every_method_runs_on_a_scenario_and_on_a_system(method, source, readme):
    system = fdsim.load_scenario("vehicle") if source == "shipped" else readme
    methods = ("hybrid",) if method == "hybrid" else ("hybrid", method)
    res = fdsim.validate(system, runs=200, steps=30, seed=3, disturbances=("uniform",), methods=methods,
                         power=False, progress=False)
    fa = res.verdicts[res.verdicts["check"].str.startswith("false alarm")]
    assert list(fa["method"]) == list(methods)
    assert ((fa["ci_low"] <= fa["rate"]) & (fa["rate"] <= fa["ci_high"])).all()
    assert (res.comparison is not None) == (method != "hybrid")


def test_noise_four_times_the_design_violates_the_guarantee_from_python_and_from_the_cli(tmp_path, capsys, readme):
    truth = {"Q_v_scale": 16, "Q_w_scale": 16}             # standard deviations 4x the designed ones
    res = fdsim.validate(readme, runs=2000, seed=1, disturbances=("uniform",),
                         methods=("hybrid", "bounded", "chi2"), truth=truth, progress=False)
    fa = res.verdicts[res.verdicts["check"].str.startswith("false alarm")].set_index("method")
    assert list(fa.index) == ["hybrid", "bounded", "chi2"]
    assert fa.loc["hybrid", "verdict"] == "violated" and 0.17 < fa.loc["hybrid", "rate"] < 0.27
    assert res.comparison is None and any("nominal model" in n for n in res.notes)
    nominal = fdsim.validate(readme, runs=2000, seed=1, disturbances=("uniform",), progress=False)
    assert nominal.verdicts.loc[0, "verdict"] == "holds"      # negative control: the mismatch is the cause
    path = tmp_path / "readme.toml"
    path.write_text(README_TOML, encoding="utf-8")
    rc = cli.main(["run", str(path), "--truth", "Q_v_scale=16", "--truth", "Q_w_scale=16", "--out", str(tmp_path)])
    assert rc == 1
    cli_fa = json.loads((tmp_path / "readme" / "summary.json").read_text())["false_alarm"]
    rate = {e["method"]: e["rate"] for e in cli_fa}
    assert rate["hybrid"] == pytest.approx(fa.loc["hybrid", "rate"], abs=0.03)


def test_truth_as_a_truth_object_and_as_keys_are_the_same(readme):
    system = readme
    from fdsim.model.truth import truth_from_table

    t = truth_from_table({"Q_v_scale": 4}, system)
    a = fdsim.validate(system, runs=300, steps=30, seed=2, disturbances=("uniform",), truth=t, progress=False)
    b = fdsim.validate(system, runs=300, steps=30, seed=2, disturbances=("uniform",), truth={"Q_v_scale": 4},
                       progress=False)
    assert a.false_alarm.equals(b.false_alarm)
    with pytest.raises(fdsim.ScenarioError, match=r"^unknown key truth.Q_x_scale"):
        fdsim.validate(system, runs=10, truth={"Q_x_scale": 4}, progress=False)


def test_runs_auto_estimator_is_and_design_on_a_system(readme):
    system = readme
    res = fdsim.validate(system, runs="auto", max_runs=2000, steps=30, disturbances=("uniform",), progress=False)
    assert res.config.sequential and res.summary()["sampling"]["max_runs"] == 2000
    rare = fdsim.validate(system, runs=2000, estimator="is", disturbances=("uniform",), progress=False)
    assert rare.rare is not None and rare.study is None
    assert set(rare.files()) == {"false_alarm_is.csv", "miss_is.csv", "summary.json"}
    d = fdsim.design(system, starts=1, maxfev=80, restarts=0)
    assert d.value <= d.value0 and d.rho < 0.98
    t = fdsim.mdf_within(system, 3)
    assert t.delays == 3 and set(t.records) == set(system.fault_labels())


@pytest.mark.parametrize("kwargs, message", [
    ({"runs": 1.5}, r'^runs must be an integer or "auto", got 1.5$'),
    ({"runs": True}, r'^runs must be an integer or "auto", got True$'),
    ({"runs": "10"}, r"^runs must be an integer or \"auto\", got '10'$"),
    ({"seed": 1.5}, r"^seed must be an integer, got 1.5$"),
    ({"seed": -1}, r"^seed must be an integer >= 0, got -1$"),
    ({"onset": -1}, r"^onset must be an integer >= 0, got -1$"),
    ({"level": 1.5}, r"^level must be in \(0, 1\), got 1.5$"),
    ({"jobs": "2"}, r"^jobs must be an integer, got '2'$"),
    ({"disturbances": ("gaussian",)}, r"^disturbances must be one of uniform, vertex, worst, got 'gaussian'$"),
    ({"methods": ("hybrid", "chi3")}, r"^methods must be one of hybrid, bounded, chi2, chi2-gauss-only, got 'chi3'"),
    ({"estimator": "mcmc"}, r"^estimator must be one of mc, is, got 'mcmc'"),
    ({"max_runs": 100}, r'^max_runs needs runs = "auto"'),
])
def test_the_python_boundary_checks_what_the_scenario_file_checks(kwargs, message, readme):
    with pytest.raises(fdsim.ScenarioError, match=message):
        fdsim.validate(readme, progress=False, **kwargs)
