"""The cross-entropy pilot of the importance sampler (fdsim.simulation.rare.adapt_by_levels):
the adapted mixture keeps the estimate unbiased and its interval valid, keeps the
weight bound of the box components, and gives the same numbers for any number of workers."""
from __future__ import annotations

import numpy as np
import pytest

from fdsim.analysis.core import analyse
from fdsim.sets.zonotope import Zonotope
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.engine import make_plan
from fdsim.simulation.rare import (
    adapt_by_levels,
    build_mixture,
    estimate_false_alarm,
    pilot_seed,
)


def test_the_adapted_estimate_finds_a_known_probability(vehicle, rebuild_model):
    """With a negligible bounded part P(alarm) = 1 - P(box) is known in closed form
    (Theorem 5.1): the estimate after a pilot (on fresh runs) must cover it and be
    within 8% of it; the negative control, a value 30% off, lies outside the
    interval.  The adaptation keeps the box components and so the weight bound."""
    m = rebuild_model(vehicle.model, W_z=Zonotope.box([1e-12, 1e-12]), V_z=Zonotope.box([1e-12, 1e-12]))
    an = analyse(m, 1e-4)
    exact = 1.0 - an.confidence.probability
    det = SetDetector.from_sets("hybrid", an.R, an.faults)
    plan = make_plan(m, an, steps=15, disturbance="uniform")
    est = estimate_false_alarm(plan, det, 40000, 11, analysis=an, alpha=1e-4, pilot=10000)
    assert est.pilot_runs == 10000 and est.runs == 30000
    assert est.ci_low <= exact <= est.ci_high and abs(est.rate / exact - 1) < 0.08, (est.rate, exact)
    assert not est.ci_low <= 1.3 * exact <= est.ci_high
    mix = build_mixture(plan, an)
    adapted = adapt_by_levels(plan, det, mix, an, 10000, pilot_seed(11))
    assert adapted.weight_bound == pytest.approx(mix.weight_bound)          # the box components are kept
    assert np.allclose(adapted.t[adapted.box], mix.t[mix.box])
    assert np.isclose(adapted.probs.sum(), mix.probs.sum())


def test_the_pilot_gives_the_same_numbers_for_any_number_of_workers(vehicle):
    an = analyse(vehicle.model, 1e-5)
    det = SetDetector.from_sets("hybrid", an.R, an.faults)
    plan = make_plan(vehicle.model, an, steps=15, disturbance="uniform")
    a = estimate_false_alarm(plan, det, 40000, 9, analysis=an, alpha=1e-5, jobs=1, pilot=20000)
    b = estimate_false_alarm(plan, det, 40000, 9, analysis=an, alpha=1e-5, jobs=2, pilot=20000)
    assert (a.rate, a.ci_high, a.ess_alarm) == (b.rate, b.ci_high, b.ess_alarm)
