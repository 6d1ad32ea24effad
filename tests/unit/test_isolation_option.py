"""The isolation rule is one study setting: the scenario file's ``simulation.isolation``,
``--isolation`` and the keyword ``isolation`` share one checker, and the rule reaches
``fdsim run``, ``fdsim.validate``, ``fdsim reproduce``, ``fdsim detect``,
``fdsim.detect`` and ``fdsim.Monitor``."""
from __future__ import annotations

from pathlib import Path

import pytest

import fdsim
from fdsim.cli.main import main
from fdsim.errors import ScenarioError
from fdsim.model.config import config_from_kwargs
from fdsim.model.scenario import load_scenario
from fdsim.report.reproduce import reproduce_config

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
VEHICLE = (SCENARIOS / "vehicle.toml").read_text(encoding="utf-8")


def test_one_checker_three_sources(tmp_path, capsys):
    with pytest.raises(ScenarioError, match=r"^isolation must be one of swept, at-mdf, got 'sweep' \(did you mean "
                                            r"'swept'\?\)$"):
        config_from_kwargs(isolation="sweep")
    p = tmp_path / "v.toml"
    p.write_text(VEHICLE.replace('mode = "error"', 'mode = "error"\nisolation = "exact"'), encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"^simulation.isolation must be one of swept, at-mdf, got 'exact'$"):
        load_scenario(p)
    assert main(["run", "vehicle", "--isolation", "bogus", "--runs", "10", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["fdsim: error: --isolation must be one of swept, at-mdf, got 'bogus'"]
    for cmd in (["reproduce", "--scenarios", "vehicle"], ["detect", "vehicle", str(tmp_path / "none.csv")]):
        assert main([*cmd, "--isolation", "bogus", "--out", str(tmp_path)]) == 2
        assert capsys.readouterr().err.strip().splitlines()[-1] == err[0]
    assert config_from_kwargs().isolation == "swept"
    p.write_text(VEHICLE.replace('mode = "error"', 'mode = "error"\nisolation = "at-mdf"'), encoding="utf-8")
    sc = load_scenario(p)
    assert sc.config.isolation == "at-mdf"
    assert reproduce_config(sc)[0].isolation == "at-mdf"
    assert reproduce_config(sc, isolation="swept")[0].isolation == "swept"


def test_validate_uses_the_rule(vehicle):
    """At 2 x MDF the at-MDF rule finds the vehicle's f1 in no faulty set; the swept rule names it."""
    kw = dict(runs=300, steps=40, disturbances=("uniform",), methods=("hybrid",), magnitude=2.0, power=False,
              progress=False)
    got = {}
    for rule in ("swept", "at-mdf"):
        res = fdsim.validate(vehicle, isolation=rule, **kw)
        conf = res.study.confusion
        row = conf[(conf["true"] == "f1") & (conf["method"] == "hybrid")].iloc[0]
        got[rule] = (int(row["decided_f1"]), int(row["decided_unknown"]))
        assert res.study.summary()["isolation"] == rule
    assert got == {"swept": (300, 0), "at-mdf": (0, 300)}


def test_detect_and_monitor_use_the_rule(vehicle):
    log = fdsim.simulate_log(vehicle, steps=120, fault="f1", magnitude=2, fault_onset=60, seed=3)
    swept = fdsim.detect(vehicle, log)
    at = fdsim.detect(vehicle, log, isolation="at-mdf")
    assert (swept.summary["isolated"], swept.summary["isolation"]) == ("f1", "swept")
    assert (at.summary["isolated"], at.summary["isolation"]) == ("unknown", "at-mdf")
    with pytest.raises(ScenarioError, match="^isolation must be one of swept, at-mdf, got 'x'$"):
        fdsim.detect(vehicle, log, isolation="x")
    for rule, want in (("swept", "f1"), ("at-mdf", "unknown")):
        mon = fdsim.Monitor(vehicle, isolation=rule)
        recs = [mon.update([row.y1, row.y2], u=[row.u1]) for row in log.itertuples()]
        assert {r["candidates"] for r in recs[70:]} == {want}, rule
