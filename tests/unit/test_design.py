"""Observer gain design (fdsim.analysis.design): the search, its constraints,
the designed scenario file, the command line and a Monte Carlo check of the
designed gain with a negative control."""
from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fdsim.analysis.core import analyse
from fdsim.analysis.design import (BARRIER, DesignOptions, _Objective, design_gain, designed_scenario,
                                   designed_scenario_text, settling_steps, spectral_radius, tradeoff,
                                   zonotope_norm_2d)
from fdsim.analysis.transient import delay_mdf
from fdsim.cli.main import main
from fdsim.errors import ScenarioError
from fdsim.model.linear import make_model
from fdsim.model.scenario import load_scenario, scenario_from_dict
from fdsim.sets.zonotope import Zonotope
from fdsim.stats import check_rate
from fdsim.study.core import options_from_scenario, run_study

TRI3 = Path(__file__).resolve().parents[1] / "data" / "tri3.toml"
QUICK = DesignOptions(starts=2, maxfev=120, restarts=0, seed=1)


@pytest.fixture(scope="module")
def vehicle_design(vehicle):
    return design_gain(vehicle, QUICK)


def test_design_improves_every_mdf_within_the_bound(vehicle, vehicle_design, rebuild_model):
    res = vehicle_design
    assert res.feasible and res.rho <= 0.98
    assert res.value0 == pytest.approx(1.0)
    assert res.value < 0.75                       # even a sized-down search cuts every MDF by a quarter
    ratios = np.array([res.mdf[k] / res.mdf0[k] for k in res.mdf0])
    assert res.value == pytest.approx(ratios.max(), rel=1e-9)       # the objective is the max ratio
    # Independent recomputation through the validating constructor.
    m = rebuild_model(vehicle.model, L=res.L)
    an = analyse(m, vehicle.alpha, vehicle.confidence_set, vehicle.mrpi_rtol)
    for f in an.faults:
        assert f.mdf == pytest.approx(res.mdf[f.label], rel=1e-12)
    assert m.spectral_radius == pytest.approx(res.rho, rel=1e-12)
    fr = res.to_frame()
    assert {"mdf_f1", "mdf_d5_s2", "rho", "objective"} <= set(fr.quantity)
    d5 = delay_mdf(an, 5)
    assert fr.set_index("quantity").loc["mdf_d5_s2", "after"] == pytest.approx(d5.mdf("s2")[4], rel=1e-12)


def test_design_starts_are_seeded_and_reported(vehicle, vehicle_design):
    again = design_gain(vehicle, QUICK)
    np.testing.assert_array_equal(again.L, vehicle_design.L)
    st = vehicle_design.starts_frame()
    assert len(st) == 2 and (st.rho <= 0.98).all()
    assert st.value.min() == pytest.approx(vehicle_design.value, rel=1e-3)   # search vs exact precision


def test_objective_barrier_and_baseline(vehicle):
    obj = _Objective(vehicle, DesignOptions(), 1e-3)
    assert obj(vehicle.model.L.ravel()) == pytest.approx(1.0)
    fast = np.array([[0.7152 - 0.999, 0.0220], [0.2362, 1.3891 + 0.999]])   # A - L C = diag(0.999, -0.999)
    assert obj(fast.ravel()) >= BARRIER
    assert obj.n_eval == 1                                                  # the infeasible one is not analysed


def test_planar_zonotope_norm_matches_the_lp():
    rng = np.random.default_rng(4)
    for m in (1, 2, 5, 40):
        G = rng.standard_normal((2, m))
        if m > 2:
            G[:, 1] = -3 * G[:, 0]                       # a parallel pair, opposite sign
        X = rng.standard_normal((6, 2))
        Z = Zonotope(np.zeros(2), G)
        want = [Z.norm(x) for x in X]
        if m == 1:                                       # a segment: finite only along it
            continue
        np.testing.assert_allclose(zonotope_norm_2d(G, X), want, rtol=1e-9)


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_fast_search_objective_agrees_with_the_analysis(name, request):
    sc = request.getfixturevalue(name)
    fast = _Objective(sc, DesignOptions(), 1e-3, fast=True)
    exact = _Objective(sc, DesignOptions(), 1e-3, fast=False)
    rng = np.random.default_rng(2)
    L0 = sc.model.L
    checked = 0
    for _ in range(6):
        L = L0 * (1 + 0.003 * rng.standard_normal(L0.shape))      # the manipulator gain is sensitive
        if spectral_radius(sc.model, L) > 0.98:
            continue
        a, b = fast.mdfs(L)[0], exact.mdfs(L)[0]
        np.testing.assert_allclose(a, b, rtol=2e-3)       # both outer approximations within rtol 1e-3
        checked += 1
    assert checked >= 2


@pytest.mark.parametrize("kw,message", [
    ({"objective": "median"}, "objective must be one of max-ratio, weighted-sum, delay, got 'median'"),
    ({"rho_max": 1.0}, r"rho_max must be in \(0, 1\), got 1.0"),
    ({"objective": "delay"}, "objective 'delay' needs delay >= 1, got None"),
    ({"weights": (1.0, 2.0)}, r"weights must have one entry per fault \(4\), got 2"),
    ({"mdf_d_bound": 1.5}, "mdf_d_bound and mdf_d_delay go together"),
    ({"starts": 0}, "starts and maxfev must be >= 1"),
])
def test_design_options_errors(kw, message):
    with pytest.raises(ScenarioError, match=message):
        DesignOptions(**kw).validate(4)


def test_alternative_objectives_and_the_delay_constraint(vehicle):
    quick = replace(QUICK, starts=1, maxfev=80)
    ws = design_gain(vehicle, replace(quick, objective="weighted-sum", weights=(1, 1, 2, 2)))
    assert ws.value < 0.8 and ws.rho <= 0.98
    w = np.array([1, 1, 2, 2]) / 6
    assert ws.value == pytest.approx(float(w @ [ws.mdf[k] / ws.mdf0[k] for k in ws.mdf0]), rel=1e-9)
    dl = design_gain(vehicle, replace(quick, objective="delay", delay=5, report_delays=(5,)))
    assert dl.value < 1.0
    assert dl.value == pytest.approx(max(dl.mdf_d[k][0] / dl.mdf_d0[k][0] for k in dl.mdf0), rel=1e-9)
    # Steady objective with MDF_5 kept within 1.2 x its original value for every fault.
    cons = design_gain(vehicle, replace(quick, mdf_d_delay=5, mdf_d_bound=1.2, report_delays=(5,)))
    assert max(cons.mdf_d[k][0] / cons.mdf_d0[k][0] for k in cons.mdf0) <= 1.2 + 1e-6
    assert cons.value < 1.0


def test_tradeoff_table_respects_each_bound(vehicle):
    tr = tradeoff(vehicle, (0.7, 0.9), replace(QUICK, starts=1, maxfev=60), delays=(2, 20))
    assert set(tr.rho_max) == {0.7, 0.9}
    assert (tr.rho <= tr.rho_max + 1e-12).all()
    assert {"mdf_ratio", "mdf_d2", "mdf_d2_ratio", "mdf_d20_ratio"} <= set(tr.columns)


def test_design_on_three_outputs():
    sc = load_scenario(TRI3)
    res = design_gain(sc, DesignOptions(starts=1, maxfev=60, restarts=0))
    assert sc.model.n_y == 3
    assert res.rho <= 0.98 and res.value < 1.0


# ---------------------------------------------------------------- settling
def test_settling_steps_scalar_closed_form():
    c = 0.8
    m = make_model(A=[[c + 0.5]], C=[[1.0]], L=[[0.5]], E_z=[[1.0]], F_z=[[1.0]], W_z=Zonotope.box([0.1]),
                   V_z=Zonotope.box([0.1]), E_g=[[1.0]], F_g=[[1.0]], Q_w=[[0.0]], Q_v=[[0.0]], G=[[1.0]],
                   P=np.zeros((1, 0)))
    # lambda_d = (1 - c^{d-1}) / (1 - c): relative error c^{d-1} <= rtol.
    assert settling_steps(m, 1e-3) == math.ceil(math.log(1e-3) / math.log(c)) + 1


# ------------------------------------------------------------ scenario file
def test_designed_scenario_text_replaces_only_the_gain():
    text = ('# top\nname = "x"\n[plant]\nA = [[1, 2],\n     [3, 4]]\n[observer]\n# keep me\n'
            'L = [[0.1, 0.2],\n     [0.3, 0.4]]\n\n[simulation]\nsteps = 50\nonset = 10\n')
    out = designed_scenario_text(text, np.array([[1.5, -2.0], [0.25, 3.0]]), "x_designed", "a note\nline 2",
                                 steps=400)
    doc = tomllib.loads(out)
    assert doc["observer"]["L"] == [[1.5, -2.0], [0.25, 3.0]]
    assert doc["plant"]["A"] == [[1, 2], [3, 4]]
    assert doc["name"] == "x_designed" and doc["simulation"]["steps"] == 400 and doc["simulation"]["onset"] == 10
    assert "# keep me\n# a note\n# line 2\nL = " in out
    with pytest.raises(ScenarioError, match=r"no \[observer\] table"):
        designed_scenario_text("[plant]\nA = 1\n", np.eye(1), "n", "")


def test_designed_scenario_file_reproduces_the_design(vehicle, vehicle_design):
    text = designed_scenario(vehicle, vehicle_design, "vehicle_designed")
    sc = scenario_from_dict(tomllib.loads(text))
    assert sc.name == "vehicle_designed"
    np.testing.assert_array_equal(sc.model.L, vehicle_design.L)
    an = analyse(sc.model, sc.alpha, sc.confidence_set, sc.mrpi_rtol)
    for f in an.faults:
        assert f.mdf == pytest.approx(vehicle_design.mdf[f.label], rel=1e-12)
    assert sc.simulation.steps >= sc.simulation.onset + settling_steps(sc.model)
    assert "CORRECTION" in text                                             # the file's comments are kept


# ------------------------------------------------------------- Monte Carlo
def _verdicts(sc, magnitude, runs, disturbances=None):
    an = analyse(sc.model, sc.alpha, sc.confidence_set, sc.mrpi_rtol)
    opts = options_from_scenario(sc, runs=runs, methods=("hybrid",), power=False, magnitude_scale=magnitude,
                                 disturbances=disturbances)
    res = run_study(sc, an, opts)
    fa = [check_rate(r.alarms, r.runs, sc.alpha, opts.level).verdict.value
          for r in res.false_alarm.itertuples()]
    det = res.detection
    miss = {(r.fault, r.disturbance): check_rate(r.misses, r.runs, sc.alpha, opts.level) for r in det.itertuples()}
    return fa, miss, det


def test_designed_gain_validated_by_monte_carlo(vehicle, vehicle_design):
    sc = scenario_from_dict(tomllib.loads(designed_scenario(vehicle, vehicle_design, "vehicle_designed")))
    fa, miss, det = _verdicts(sc, 1.0, 2000)
    assert fa == ["holds"] * 3
    assert all(m.verdict.value == "holds" for m in miss.values()), miss
    assert (det.transient_at_K <= 1e-3).all()                  # the horizon is long enough for the slow observer
    # Negative control: at 0.8 x the designed MDFs the adversary hides the faults.
    _, miss08, _ = _verdicts(replace(sc, faults=()), 0.8, 2000, ("worst",))
    worst = [m.verdict.value for m in miss08.values()]
    assert worst.count("violated") >= 2, miss08


# --------------------------------------------------------------------- CLI
def test_cli_design_writes_the_scenario_and_tables(tmp_path, capsys):
    rc = main(["design", "scenarios/vehicle.toml", "--starts", "1", "--maxfev", "40", "--restarts", "0",
               "--out", str(tmp_path)])
    assert rc == 0
    d = tmp_path / "vehicle" / "design"
    sc = load_scenario(d / "vehicle_designed.toml")
    assert sc.model.spectral_radius <= 0.98
    fr = pd.read_csv(d / "design.csv")
    assert list(fr.columns) == ["quantity", "before", "after", "ratio"]
    assert (d / "design_starts.csv").is_file()
    assert "objective max-ratio" in capsys.readouterr().out


@pytest.mark.parametrize("args,message", [
    (["--rho-max", "1.5"], r"rho_max must be in \(0, 1\), got 1.5"),
    (["--objective", "median"], "--objective must be one of"),
    (["--mdf-d-bound", "5"], "--mdf-d-bound must be D:RATIO"),
    (["--starts", "zero"], "--starts must be an integer, got 'zero'"),
    (["--tradeoff", "0.9,1.2"], r"--tradeoff bounds must be in \(0, 1\), got 1.2"),
])
def test_cli_design_bad_input(args, message, capsys, tmp_path):
    rc = main(["design", "scenarios/vehicle.toml", "--out", str(tmp_path), *args])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1
    assert __import__("re").search(message, err), err


def test_cli_mdf_delays(tmp_path, capsys):
    rc = main(["mdf", "tests/data/vehicle_given.toml", "--delays", "12", "--out", str(tmp_path)])
    assert rc == 0
    fr = pd.read_csv(tmp_path / "vehicle_given" / "mdf_delay.csv")
    assert len(fr) == 4 * 12 and set(fr.sets) == {"time-varying"}
    assert (tmp_path / "vehicle_given" / "mdf_delay.png").is_file()
    assert "MDF within d steps" in capsys.readouterr().out
    rc = main(["mdf", "scenarios/vehicle.toml", "--delays", "0", "--out", str(tmp_path)])
    assert rc == 2 and "--delays must be >= 1, got 0" in capsys.readouterr().err


@pytest.mark.slow
def test_default_design_of_case_ii_beats_the_target(vehicle):
    # Target: an independent Nelder-Mead search with rho <= 0.98 reached
    # (0.109, 0.065, 0.102, 0.156) from (0.2298, 0.2601, 0.2263, 0.3133): largest ratio 0.498.
    res = design_gain(vehicle)
    assert res.rho <= 0.98
    assert res.value <= 0.498
    assert all(res.mdf[k] <= 0.5 * res.mdf0[k] for k in res.mdf0)
    sc = scenario_from_dict(tomllib.loads(designed_scenario(vehicle, res, "vehicle_designed")))
    fa, miss, _ = _verdicts(sc, 1.0, 20000)
    assert fa == ["holds"] * 3
    assert all(m.verdict.value == "holds" for m in miss.values()), miss
