"""Importance sampling of the mission window: the weights, agreement with plain Monte
Carlo at a moderate beta, a decision at a small beta where plain Monte Carlo cannot
decide, and negative controls."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import fdsim
from fdsim.errors import ScenarioError
from fdsim.model.config import config_from_kwargs
from fdsim.simulation.engine import make_plan, run
from fdsim.simulation.mission import window_worst_plan
from fdsim.simulation.mission_rare import build_window_tilt, estimate_window_alarm, simulate_window_is_block
from fdsim.study.mission import detectors_of, run_mission


@pytest.fixture(scope="module")
def vehicle():
    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc)
    return sc, an


@pytest.mark.parametrize("dist", ["uniform", "worst"])
def test_weights_average_to_one_and_stay_below_the_bound(vehicle, dist):
    # E_q[w] = 1 for an exact likelihood ratio; w <= 1 / pi_0 always, and on the alarm set
    # w <= the box bound.  A shift of the wrong step (lag off by one) breaks the mean.
    sc, an = vehicle
    mi = fdsim.mission(an.model, T=12, beta=0.2, persistence="2/3", analysis=an, samples=4000)
    plan = make_plan(an.model, an, steps=12, onset=0, disturbance=dist)
    if dist == "worst":
        plan = window_worst_plan(plan, an.model, an, 1)
    for d in detectors_of(mi):
        tilt = build_window_tilt(plan, mi.sets[d.name])
        blk, rec = simulate_window_is_block(plan, d, tilt, np.random.SeedSequence([6, 1]), 40000, record=True)
        w = np.exp(rec["log_weight"])
        sd = w.std() / np.sqrt(w.size)
        assert abs(w.mean() - 1.0) < max(5 * sd, 0.01), (d.name, w.mean(), sd)
        assert w.max() <= 1.0 / tilt.defensive + 1e-9
        assert blk.max_alarm_weight <= tilt.weight_bound * (1 + 1e-9)
        assert (rec["component"] == -1).mean() == pytest.approx(tilt.defensive, abs=0.01)


@pytest.mark.parametrize("name, dist", [("vehicle", "uniform"), ("manipulator", "worst")])
def test_is_interval_covers_plain_monte_carlo_at_a_moderate_beta(name, dist):
    sc = fdsim.load_scenario(name)
    an = fdsim.analyse(sc)
    T, beta = 40, 0.05
    mi = fdsim.mission(an.model, T=T, beta=beta, persistence="2/3", analysis=an, samples=8000)
    plan = make_plan(an.model, an, steps=T, onset=0, disturbance=dist)
    if dist == "worst":
        plan = window_worst_plan(plan, an.model, an, 1)
    dets = detectors_of(mi)
    counts = run(plan, dets, 30000, [11, 2], 2, None, isolate=False)
    for d in dets:
        e = estimate_window_alarm(plan, d, 3000, [12, 3], analysis=mi.sets[d.name], beta=beta)
        mc = int(counts[d.name].first_alarm[:-1].sum()) / counts[d.name].runs
        assert e.ci_low <= mc <= e.ci_high, (d.name, e.ci_low, mc, e.ci_high)
        # The estimate itself is close (the sets far apart in rate: 0.001 to 0.15).
        assert abs(e.rate - mc) <= 0.35 * mc + 5e-4, (d.name, e.rate, mc)
        assert e.ess > 100 and e.runs == 3000


def test_is_decides_at_a_small_beta_where_plain_monte_carlo_cannot(vehicle):
    sc, an = vehicle
    T, beta = 50, 1e-4
    mi = fdsim.mission(an.model, T=T, beta=beta, analysis=an, samples=100000)
    # Negative controls: a horizon set for beta = 0.05 judged against 1e-4, and today's per-step set.
    loose = fdsim.mission(an.model, T=T, beta=0.05, analysis=an, samples=8000).sets["horizon"]
    mi = dataclasses.replace(mi, sets={**mi.sets, "loose": loose})
    rows = {}
    for est in ("is", "mc"):
        cfg = config_from_kwargs(runs=4000, horizon=T, beta=beta, seed=5, disturbances=("uniform",), estimator=est)
        rows[est] = {r["set"]: r for r in run_mission(sc, an, cfg, mi=mi, faults=False).rows}
    for s in ("bonferroni", "horizon"):
        i, m = rows["is"][s], rows["mc"][s]
        assert i["verdict"] == "holds" and i["ci_high"] < beta and i["estimator"] == "is", i
        assert m["verdict"] == "inconclusive" and m["ci_high"] > 10 * beta, m
        assert i["ess_alarm"] > 30 and i["weight_bound"] < 50 * beta
        assert i["arl0"] is None
    # The loose set's rate (about 1e-3 by plain Monte Carlo at beta = 0.05) is far above 1e-4: the
    # estimate says so and the verdict never holds (its weight bound is large, so it may not decide).
    assert rows["is"]["loose"]["rate"] > 3 * beta and rows["is"]["loose"]["verdict"] != "holds"
    assert rows["is"]["per_step"]["verdict"] == "violated"


def test_is_through_the_pipeline_and_its_refusals(vehicle):
    sc, _ = vehicle
    res = fdsim.validate(sc, runs=600, horizon=20, beta=1e-3, estimator="is", disturbances=("worst",),
                         progress=False)
    doc = res.summary()
    rows = {r["set"]: r for r in doc["mission"]}
    assert set(rows) == {"per_step", "bonferroni", "horizon"}
    assert all(r["estimator"] == "is" and r["headline"] == "worst adversary period" for r in rows.values())
    assert rows["horizon"]["runs"] == 600 * 3                    # three adversary periods
    counted = [v for v in res.mission.verdicts()]
    assert {v["method"] for v in counted} == {"bonferroni", "horizon"}
    with pytest.raises(ScenarioError, match=r"^estimator is needs init = stationary and mode = error"):
        config_from_kwargs(horizon=20, estimator="is", mode="plant")
