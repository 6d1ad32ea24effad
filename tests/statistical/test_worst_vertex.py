"""Under the worst-case adversary the headline false-alarm rate is the worst target
vertex's, not the average over vertices.

The independent estimate: the adversary drives the bounded residual to a vertex
``x`` of ``R_z`` at step K, so the rate at that vertex is ``P(x + r_g not in R)``
with ``r_g ~ N(mu, Q)`` (10); a brute-force Monte Carlo over every vertex with common
random numbers gives the worst one.  On the vehicle with the calibrated set (whose
worst vertex sits at alpha by construction) the pooled average is clearly below it.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import fdsim
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.engine import make_plan
from fdsim.simulation.rare import estimate_false_alarm
from fdsim.study.core import options_from_scenario, run_study

DRAWS = 1_000_000


@pytest.fixture(scope="module")
def case():
    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc, confidence_set="calibrated")
    A, b = an.R.halfspaces()
    rng = np.random.default_rng(20261217)
    z = an.gaussian.mu[:, None] + np.linalg.cholesky(an.gaussian.Q) @ rng.standard_normal((2, DRAWS))
    rates = np.array([np.any(A @ (v[:, None] + z) > b[:, None], axis=0).mean()
                      for v in np.asarray(an.R_z.vertices_2d())])
    return sc, an, rates


def test_the_brute_force_finds_a_worst_vertex_above_the_average(case):
    _, _, rates = case
    assert rates.size == 12
    assert rates.max() > rates.mean() + 0.008           # the vertices differ: pooling hides the worst


def test_the_headline_interval_covers_the_worst_vertex(case):
    """Successive elimination (fdsim.stats.Elimination): the simultaneous interval
    for the largest vertex rate covers the brute-force worst; the pooled average
    (the screening round's) misses it; the vertices dropped get fewer runs than
    the survivors; and the numbers do not depend on the number of workers."""
    sc, an, rates = case
    worst = rates.max()
    rows, wvs = [], []
    for jobs in (1, 2):
        res = run_study(sc, an, options_from_scenario(sc, runs=40000, seed=3, disturbances=("worst",),
                                                      methods=("hybrid",), power=False, jobs=jobs))
        rows.append(res.false_alarm)
        wvs.append(res.worst_vertices[0])
    pd.testing.assert_frame_equal(rows[0], rows[1])
    row, wv = rows[0].iloc[0], wvs[0]
    assert row["headline"] == "worst vertex" and row["vertices_per_group"] == 1
    assert row["ci_low"] <= worst <= row["ci_high"], (row["ci_low"], worst, row["ci_high"])
    # Negative control: the pooled interval (the old headline) misses the worst vertex.
    assert row["pooled_ci_high"] < worst
    runs = np.array(wv["group_runs"])
    alive = np.isin(np.arange(runs.size), wv["survivors"])
    assert 0 < alive.sum() < runs.size and runs[alive].min() >= runs[~alive].max() > runs[~alive].min()
    assert set(np.flatnonzero(rates > worst - 0.002)) <= set(wv["survivors"])    # the worst are never dropped


def test_the_importance_sampled_headline_covers_the_worst_vertex(case):
    sc, an, rates = case
    res = fdsim.validate(sc, runs=20000, seed=3, disturbances=("worst",), methods=("hybrid",), power=False,
                         confidence_set="calibrated", estimator="is", progress=False)
    row = res.false_alarm.iloc[0]
    worst = rates.max()
    assert row["headline"] == "worst vertex" and row["vertices_per_group"] == 1
    assert row["ci_low"] <= worst <= row["ci_high"], (row["ci_low"], worst, row["ci_high"])
    # Negative control: the pooled interval (the old headline) misses the worst vertex.
    assert not (row["pooled_ci_low"] <= worst <= row["pooled_ci_high"])
    assert row["pooled_ci_high"] < worst


@pytest.fixture(scope="module")
def case_is():
    """The vehicle with the set calibrated at alpha = 0.01 at K = 20: the brute-force rate of
    every target vertex (as in :func:`case`), whose spread lets the elimination drop some."""
    sc = fdsim.load_scenario("vehicle")
    an = fdsim.analyse(sc, confidence_set="calibrated", alpha=0.01)
    A, b = an.R.halfspaces()
    rng = np.random.default_rng(20261218)
    z = an.gaussian.mu[:, None] + np.linalg.cholesky(an.gaussian.Q) @ rng.standard_normal((2, DRAWS))
    rates = np.array([np.any(A @ (v[:, None] + z) > b[:, None], axis=0).mean()
                      for v in np.asarray(an.R_z.vertices_2d())])
    plan = make_plan(sc.model, an, steps=20, onset=10, disturbance="worst")
    est = estimate_false_alarm(plan, SetDetector.from_sets("hybrid", an.R, an.faults), 200_000, 5, analysis=an,
                               alpha=0.01)
    return sc, an, est, rates


def test_importance_sampling_eliminates_to_the_worst_vertex(case_is):
    """Importance sampling under the adversary (fdsim.simulation.rare._eliminate): the
    headline, a simultaneous interval for the largest vertex rate from empirical-Bernstein
    intervals at the adjusted level, covers the brute-force worst; the pooled estimate (the
    average over the vertices) misses it; the vertices dropped get fewer runs than the
    survivors, the worst are never dropped, and the survivors get most of the runs."""
    _, _, est, rates = case_is
    worst = rates.max()
    assert worst > rates.mean() + 0.002
    row, wv = est.as_dict(), est.worst_vertex
    assert row["headline"] == "worst vertex" and row["groups"] == 12 and row["survivors"] == len(wv["survivors"])
    assert row["ci_low"] <= worst <= row["ci_high"], (row["ci_low"], worst, row["ci_high"])
    assert row["ci_high"] - row["ci_low"] < 0.005
    # Negative control: the pooled interval misses the worst vertex.
    assert row["pooled_ci_high"] < worst
    runs = np.array(wv["group_runs"])
    assert row["pooled_runs"] == 12 * runs.min() < est.runs          # the rounds before the first drop
    alive = np.isin(np.arange(runs.size), wv["survivors"])
    assert 0 < alive.sum() < runs.size and runs[alive].min() >= runs[~alive].max() > runs[~alive].min()
    assert runs[alive].sum() > alive.mean() * runs.sum() and runs.sum() == est.runs
    assert set(np.flatnonzero(rates > worst - 0.0005)) <= set(wv["survivors"])    # the worst are never dropped
    # Each interval is adjusted over the 12 arms and the average (one more) and the rounds of the schedule.
    looks = 0.01 / (1 - wv["level"]) / 13
    assert looks == pytest.approx(round(looks)) and round(looks) >= wv["rounds"] >= 2
    assert row["ess_alarm"] > 30 and not row["low_ess"]


def test_the_terminal_names_the_importance_sampled_worst_vertex(case_is):
    """`fdsim run --estimator is` prints the row's headline and, under it, the deciding group
    of the elimination and the average over the vertices, with the numbers of the estimate."""
    from fdsim.report.terminal import format_rare
    from fdsim.simulation.rare import RareStudyResult

    sc, _, est, _ = case_is
    opts = options_from_scenario(sc, runs=200_000, steps=20, disturbances=("worst",), methods=("hybrid",))
    text = format_rare(RareStudyResult(sc.name, 0.01, opts, [est]))
    wv = est.worst_vertex
    line = next(x for x in text.splitlines() if "worst-case targets (hybrid, importance sampling)" in x)
    assert f"covered in 12 groups, {len(wv['survivors'])} kept by the elimination" in line
    assert f"CI [{wv['ci_low']:.4g}, {wv['ci_high']:.4g}]" in line and f"{wv['runs']} runs" in line
    assert f"average over the vertices {est.rate:.4g} [{est.ci_low:.4g}, {est.ci_high:.4g}] from {est.pooled_runs}" in line
    row = next(x for x in text.splitlines() if x.startswith("hybrid"))
    assert row.split()[-1] == "vertex" and row.split()[1] == "worst" and est.verdict.value in row.split()
