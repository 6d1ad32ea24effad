"""The mission check honours the study's mode and refuses a start it has no bound for."""
from __future__ import annotations

import numpy as np
import pytest

import fdsim
from fdsim.cli import main
from fdsim.errors import ScenarioError, SimulationError
from fdsim.model.config import config_from_kwargs
from fdsim.model.scenario import as_scenario
from fdsim.study.mission import run_mission

#: Open-loop unstable (A = 1.5) with a stable observer (A - L C = 0.3) and no gain K.
UNSTABLE = dict(A=[[1.5]], C=[[1.0]], L=[[1.2]], G=[[1.0]], P=[[1.0]], E_z=[[1.0]], F_z=[[1.0]], W_z=0.01,
                V_z=0.01, E_g=[[1.0]], F_g=[[1.0]], Q_w=[[1.0]], Q_v=[[1.0]])


def test_plant_mode_gives_the_error_mode_residuals():
    # Plant and observer propagated apart give r = C e + noise: the same windows as error mode
    # (same draws), set by set, for the healthy windows and the faulty ones.
    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    mi = fdsim.mission(an.model, T=30, beta=0.05, persistence="2/3", analysis=an, samples=2000)
    out = {}
    for mode in ("error", "plant"):
        cfg = config_from_kwargs(runs=300, horizon=30, beta=0.05, seed=2, disturbances=("uniform", "worst"),
                                 mode=mode, power_runs=200)
        out[mode] = run_mission(sc, an, cfg, mi=mi, faults=True)
    assert [r["alarms"] for r in out["plant"].rows] == [r["alarms"] for r in out["error"].rows]
    assert sum(r["alarms"] for r in out["plant"].rows) > 0
    np.testing.assert_allclose([r["mean_delay"] for r in out["plant"].detection],
                               [r["mean_delay"] for r in out["error"].detection])


def test_plant_mode_reaches_the_mission_runs():
    # Negative control: in plant mode an open-loop unstable plant without K is refused by the
    # engine, in the mission windows too; error mode runs.
    sc = as_scenario(fdsim.System(**UNSTABLE))
    an = fdsim.analyse(sc)
    mi = fdsim.mission(an.model, T=10, beta=0.05, analysis=an, samples=1000)
    cfg = config_from_kwargs(runs=50, horizon=10, disturbances=("uniform",), power_runs=50)
    assert len(run_mission(sc, an, cfg, mi=mi, faults=False).rows) == 3
    with pytest.raises(SimulationError, match=r"^plant mode: the plant is open-loop unstable"):
        run_mission(sc, an, cfg.with_(mode="plant"), mi=mi, faults=False)


@pytest.mark.parametrize("init", ["zero", "given"])
def test_a_horizon_needs_the_stationary_start(init, tmp_path, capsys):
    with pytest.raises(ScenarioError, match=rf"^init must be stationary with horizon \(the mission's window bound "
                                            rf"is for the stationary error\), got '{init}'$"):
        config_from_kwargs(horizon=20, init=init)
    assert config_from_kwargs(init=init).init == init          # without a horizon: as before
    assert main(["run", "vehicle", "--horizon", "20", "--init", init, "--runs", "10", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == (f"fdsim: error: --init must be stationary with --horizon (the "
                                               f"mission's window bound is for the stationary error), got '{init}'")
    assert not (tmp_path / "vehicle" / "summary.json").exists()
