"""Seeded checks of the mission-level guarantee: P(any false alarm within T) <= beta.

Each check has its negative control: today's per-step set judged as a horizon set
is violated, and a horizon set for T used over 4 T is violated on the Gaussian
part (the part the bound is about: with R_z in the set the full residual keeps
slack).  The tightness check uses a Gaussian sample independent of the one that
calibrated the radius.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import fdsim
from fdsim.model.config import config_from_kwargs
from fdsim.simulation.mission import window_exit_rate
from fdsim.stats import Verdict, check_rate
from fdsim.study.mission import run_mission

T, BETA = 100, 0.05


@pytest.fixture(scope="module")
def missions():
    out = {}
    for name in ("manipulator", "vehicle"):
        sc = fdsim.load_scenario(name)
        an = fdsim.analyse(sc)
        out[name] = (sc, an, fdsim.mission(an.model, T=T, beta=BETA, persistence=(2, 3), seed=0, analysis=an))
    return out


def only(mi, *names):
    return dataclasses.replace(mi, sets={k: mi.sets[k] for k in names})


def healthy(sc, an, mi, runs, disturbances, seed=7):
    cfg = config_from_kwargs(runs=runs, horizon=T, beta=BETA, seed=seed, disturbances=disturbances)
    return {(r["set"], r["disturbance"]): r for r in run_mission(sc, an, cfg, mi=mi, faults=False).rows}


def test_manipulator_horizon_set_is_smaller_than_bonferroni(missions):
    _, _, mi = missions["manipulator"]
    h = mi.radii["horizon"]
    # Correlated residual (slow observer poles): the window maximum is far below the union bound.
    assert h.radius_ci_high < 0.93 * mi.bonferroni_radius
    assert mi.radius("horizon") == h.radius_ci_high
    rows = mi.to_frame()
    assert (rows["mdf"] < rows["mdf_bonferroni"]).all()
    assert (rows["mdf_per_step"] < rows["mdf"]).all()
    for m in (2, 3):
        assert (rows[f"mdf_persistence_{m}"] < rows["mdf"]).all()


def test_vehicle_horizon_set_is_at_most_bonferroni(missions):
    _, _, mi = missions["vehicle"]
    h = mi.radii["horizon"]
    # Nearly white residual: the estimated quantile is below Bonferroni's, within 0.5 %;
    # its upper bound reaches it, and the set then takes Bonferroni's (both are sound).
    assert h.radius < mi.bonferroni_radius
    assert abs(h.radius_ci_high / mi.bonferroni_radius - 1) < 0.005
    assert mi.radius("horizon") <= mi.bonferroni_radius
    rows = mi.to_frame()
    assert (rows["mdf"] <= rows["mdf_bonferroni"]).all()
    # Persistence is where the gain is on a white residual.
    assert (rows["mdf_persistence_2"] < 0.85 * rows["mdf_bonferroni"]).all()


@pytest.mark.parametrize("name", ["manipulator", "vehicle"])
def test_horizon_set_holds_under_the_window_adversary(missions, name):
    sc, an, mi = missions[name]
    rows = healthy(sc, an, only(mi, "horizon", "persistence_2"), 500, ("worst",))
    for s in ("horizon", "persistence_2"):
        r = rows[(s, "worst")]
        assert r["verdict"] == "holds", r
        assert r["runs"] == 1500 and r["headline"] == "worst adversary period"


def test_per_step_set_as_a_horizon_set_is_violated(missions):
    # Negative control: Theorem 5.2 is per step; over 100 steps today's set alarms far more than beta.
    sc, an, mi = missions["vehicle"]
    rows = healthy(sc, an, only(mi, "per_step", "horizon"), 600, ("uniform", "worst"))
    for dist in ("uniform", "worst"):
        assert rows[("per_step", dist)]["verdict"] == "violated"
        assert rows[("per_step", dist)]["guaranteed"] is False
        # ARL0 is in the hundreds of steps, well inside the horizon set's
        assert rows[("per_step", dist)]["arl0_ci_high"] < rows[("horizon", dist)]["arl0_ci_low"]


@pytest.mark.parametrize("name", ["manipulator", "vehicle"])
def test_horizon_set_for_T_over_4T_is_violated_on_the_gaussian_part(missions, name):
    _, an, mi = missions[name]
    rho = mi.radii["horizon"].radius_ci_high
    k, n = window_exit_rate(an.model, an.gaussian, 4 * T, rho, samples=4000, seed=[99, 4])
    assert check_rate(k, n, BETA).verdict is Verdict.VIOLATED
    k, n = window_exit_rate(an.model, an.gaussian, T, rho, samples=4000, seed=[99, 1])
    assert check_rate(k, n, BETA).verdict is not Verdict.VIOLATED


def test_horizon_radius_is_tight_on_the_gaussian_part(missions):
    # A fresh sample (seed independent of the calibration's): the exit rate is in [0.8 beta, beta].
    _, an, mi = missions["manipulator"]
    rho = mi.radii["horizon"].radius_ci_high
    k, n = window_exit_rate(an.model, an.gaussian, T, rho, samples=60000, seed=[2024, 12, 17])
    assert 0.8 * BETA <= k / n <= BETA, k / n


def test_persistence_detects_within_m_steps_and_costs_delay():
    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    mi = fdsim.mission(an.model, T=30, beta=BETA, persistence=2, analysis=an, samples=8000)
    cfg = config_from_kwargs(runs=1, horizon=30, beta=BETA, seed=3, disturbances=("uniform",), power_runs=800)
    det = run_mission(sc, an, cfg, mi=only(mi, "horizon", "persistence_2"), faults=True).detection
    by = {(r["set"], r["fault"]): r for r in det}
    for f in ("f1", "f2", "s1", "s2"):
        p, h = by[("persistence_2", f)], by[("horizon", f)]
        # At 1 x its MDF, alarmed within m = 2 steps of the steady state with probability >= 1 - 2 alpha_rho.
        assert p["verdict"] == "holds" and np.isclose(p["bound"], 2 * mi.sets["persistence_2"].alpha)
        assert p["detected_in_window"] == 1.0
        # The delay cost of waiting for a second exit.
        assert p["mean_delay"] > h["mean_delay"] + 0.5


def test_detection_bound_fails_below_the_mdf():
    # Negative control: at half the MDF the fault is not alarmed reliably.
    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    mi = fdsim.mission(an.model, T=30, beta=BETA, persistence=2, analysis=an, samples=8000)
    p2 = mi.sets["persistence_2"]
    half = dataclasses.replace(p2, faults=tuple(dataclasses.replace(f, mdf=0.5 * f.mdf) for f in p2.faults))
    mi_half = dataclasses.replace(mi, sets={"persistence_2": half})
    cfg = config_from_kwargs(runs=1, horizon=30, beta=BETA, seed=3, disturbances=("uniform",), power_runs=800)
    det = run_mission(sc, an, cfg, mi=mi_half, faults=True).detection
    assert any(r["verdict"] == "violated" for r in det)


@pytest.mark.slow
def test_manipulator_mission_full():
    sc = fdsim.load_scenario("manipulator")
    an = fdsim.analyse(sc)
    mi = fdsim.mission(an.model, T=T, beta=BETA, persistence=(2, 3), seed=1, analysis=an, samples=100000)
    assert mi.radii["horizon"].radius_ci_high < 0.93 * mi.bonferroni_radius
    rows = healthy(sc, an, mi, 2000, ("uniform", "worst"), seed=11)
    for s in ("bonferroni", "horizon", "persistence_2", "persistence_3"):
        for dist in ("uniform", "worst"):
            assert rows[(s, dist)]["verdict"] == "holds", rows[(s, dist)]
    assert rows[("per_step", "worst")]["verdict"] == "violated"
    for m in (1, 2, 3):
        name = "horizon" if m == 1 else f"persistence_{m}"
        k, n = window_exit_rate(an.model, an.gaussian, T, mi.radii[name].radius_ci_high, m, samples=100000,
                                seed=[41, m])
        # The radius is a 99 % upper bound: the fresh rate is not above beta, and within 20 % of it.
        assert check_rate(k, n, BETA).verdict is not Verdict.VIOLATED and k / n >= 0.8 * BETA, (m, k / n)


def test_mission_verdicts_catch_a_model_mismatch():
    # Negative control through the one pipeline: the Gaussian noise 4 times larger than the model's.
    res = fdsim.validate(fdsim.load_scenario("vehicle"), runs=300, horizon=50, disturbances=("uniform",),
                         methods=("hybrid",), power=False, progress=False, truth={"Q_v_scale": 4})
    rows = {r["set"]: r for r in res.mission.rows}
    assert rows["horizon"]["verdict"] == "violated" and rows["bonferroni"]["verdict"] == "violated"
    assert res.verdict_counts()["violated"] >= 2
    doc = res.summary()
    assert [r["set"] for r in doc["mission"]] == ["per_step", "bonferroni", "horizon"]
    assert set(doc["mission"][0]) >= {"set", "disturbance", "T", "beta", "rate", "ci_low", "ci_high", "verdict",
                                      "arl0", "arl0_ci_low", "arl0_ci_high"}


@pytest.mark.slow
def test_manipulator_small_beta_by_importance_sampling():
    # T = 100, beta = 1e-4 under the window adversary: importance sampling decides, plain
    # Monte Carlo at the same runs cannot; today's per-step set is violated.
    sc = fdsim.load_scenario("manipulator")
    an = fdsim.analyse(sc)
    mi = fdsim.mission(an.model, T=T, beta=1e-4, analysis=an, seed=2)
    rows = {}
    for est in ("is", "mc"):
        cfg = config_from_kwargs(runs=4000, horizon=T, beta=1e-4, seed=9, disturbances=("worst",), estimator=est)
        rows[est] = {r["set"]: r for r in run_mission(sc, an, cfg, mi=mi, faults=False).rows}
    for s in ("bonferroni", "horizon"):
        assert rows["is"][s]["verdict"] == "holds", rows["is"][s]
        assert rows["mc"][s]["verdict"] == "inconclusive", rows["mc"][s]
    assert rows["is"]["per_step"]["verdict"] == "violated"
