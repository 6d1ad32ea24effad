"""The detector on a long recorded log keeps the false-alarm rate that the Monte
Carlo study measures for the same model, and a fault of 2 x MDF is alarmed within
the study's delay (seeded; the million-step log runs with the slow tests)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import fdsim


@pytest.fixture(scope="module")
def study():
    sc = fdsim.load_scenario("vehicle")
    res = fdsim.validate(sc, runs=20000, seed=1, disturbances=("uniform",), methods=("hybrid",), magnitude=2.0,
                         power=False, progress=False)
    return sc, res


@pytest.mark.parametrize("steps", [100_000, pytest.param(1_000_000, marks=pytest.mark.slow)])
def test_a_long_healthy_log_alarms_at_the_studys_rate(study, steps):
    sc, res = study
    fa = res.false_alarm.iloc[0]
    log = fdsim.simulate_log(sc, steps=steps, seed=steps)
    s = fdsim.detect(sc, log).summary
    rate = s["alarms"] / (steps - s["burn_in"])
    assert fa["ci_low"] <= rate <= fa["ci_high"], (rate, fa["ci_low"], fa["ci_high"])


def test_a_log_without_the_fault_raises_no_more_alarms_than_a_healthy_one(study):
    # Negative control: the fault column zeroed (magnitude 0) is a healthy log; a fault of
    # half the MDF is not, and the same check tells them apart.
    sc, res = study
    fa = res.false_alarm.iloc[0]
    zero = fdsim.detect(sc, fdsim.simulate_log(sc, steps=50_000, fault="f1", magnitude=0.0, seed=9)).summary
    half = fdsim.detect(sc, fdsim.simulate_log(sc, steps=50_000, fault="f1", magnitude=0.5, seed=9)).summary
    n = 50_000 - zero["burn_in"]
    lo = stats.binomtest(zero["alarms"], n).proportion_ci(0.99).low
    assert lo <= fa["ci_high"]
    assert stats.binomtest(half["alarms"], n).proportion_ci(0.99).low > fa["ci_high"]


@pytest.mark.parametrize("fault", ["f1", "f2", "s1", "s2"])
def test_a_fault_of_twice_the_mdf_is_alarmed_within_the_studys_delay(study, fault):
    sc, res = study
    det = res.detection.set_index("fault")
    delay = float(det.loc[fault, "median_delay"])
    worst = int(np.ceil(delay)) + 2
    log = fdsim.simulate_log(sc, steps=600, fault=fault, magnitude=2.0, fault_onset=300, seed=11)
    steps = [a for a, b in fdsim.detect(sc, log).summary["alarm_steps"] if b > 300]
    first = max(steps[0], 301)
    assert first - 300 <= worst, (fault, first, delay)
