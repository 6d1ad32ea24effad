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
import pytest

import fdsim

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


@pytest.mark.parametrize("estimator, runs", [("mc", 20000), ("is", 20000)])
def test_the_headline_interval_covers_the_worst_vertex(case, estimator, runs):
    sc, an, rates = case
    res = fdsim.validate(sc, runs=runs, seed=3, disturbances=("worst",), methods=("hybrid",), power=False,
                         confidence_set="calibrated", estimator=estimator, progress=False)
    row = res.false_alarm.iloc[0]
    worst = rates.max()
    assert row["headline"] == "worst vertex group" and row["vertices_per_group"] == 1
    assert row["ci_low"] <= worst <= row["ci_high"], (row["ci_low"], worst, row["ci_high"])
    # Negative control: the pooled interval (the old headline) misses the worst vertex.
    assert not (row["pooled_ci_low"] <= worst <= row["pooled_ci_high"])
    assert row["pooled_ci_high"] < worst
