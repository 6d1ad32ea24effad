"""Transient misses: the windows after the onset where a fault at its steady
MDF is missed more often than alpha (the MDF of Theorem 5.3 is a steady-state
bound).  The window finder on counts built by hand, then on a study."""
from __future__ import annotations

import numpy as np
import pytest

import fdsim
from fdsim.stats import miss_windows


def _alarms(rates, runs, onset):
    return np.concatenate([np.zeros(onset), np.round(np.asarray(rates) * runs)])


def test_a_dip_is_found_at_its_steps():
    runs, onset = 20000, 10
    rates = np.full(50, 0.999)
    rates[[0, 1]] = 0.0                  # the fault has not reached the output yet
    rates[30:34] = 0.90                  # a transient dip: d = 31..34, k = 41..44
    w = miss_windows(_alarms(rates, runs, onset), runs, onset, alpha=0.05)
    assert [(x["k_first"], x["k_last"], x["d_first"], x["d_last"], x["steps"]) for x in w] == \
        [(11, 12, 1, 2, 2), (41, 44, 31, 34, 4)]
    assert w[1]["max_miss_rate"] == pytest.approx(0.10)
    assert w[1]["max_miss_ci_low"] > 0.05 > 0.0 and w[1]["max_miss_ci_high"] > 0.10


def test_no_window_when_every_step_detects():
    runs, onset = 20000, 10
    assert miss_windows(_alarms(np.full(50, 0.99), runs, onset), runs, onset, alpha=0.05) == []


def test_a_miss_rate_within_noise_of_alpha_is_not_a_window():
    # 0.055 against alpha = 0.05 at 20000 runs: decisive at one step (99%), but the Bonferroni interval over the
    # faulty steps contains alpha, so nothing is claimed (the finder looks at many steps).
    runs, onset = 20000, 10
    w = miss_windows(_alarms(np.full(100, 1 - 0.055), runs, onset), runs, onset, alpha=0.05)
    assert w == []
    # Negative control: the same miss rate with many more runs is decisive.
    runs = 400_000
    w = miss_windows(_alarms(np.full(100, 1 - 0.055), runs, onset), runs, onset, alpha=0.05)
    assert len(w) == 1 and w[0]["steps"] == 100


def test_the_study_reports_the_vehicles_onset_window():
    # Case II: an actuator fault enters the state at k = onset + 1 and reaches the
    # output one step later, so at d = 1 nothing can detect it.
    res = fdsim.validate(fdsim.load_scenario("vehicle"), runs=400, disturbances=("uniform",), methods=("hybrid",),
                         power=False, progress=False, seed=3)
    s = res.study.summary()
    f1 = [w for w in s["transient_misses"] if w["fault"] == "f1"]
    assert f1 and f1[0]["k_first"] == s["onset"] + 1 and f1[0]["d_first"] == 1
    assert all(w["k_last"] < s["steps"] for w in s["transient_misses"])     # the steady window is clear
    from fdsim.report.terminal import render_validation

    text = render_validation(res, out_dir="out")
    lines = text.splitlines()
    at = next(i for i, x in enumerate(lines) if x.startswith("transient misses (findings, not verdicts)"))
    assert at > next(i for i, x in enumerate(lines) if x.startswith("Verdicts"))     # after the verdicts
    assert res.study.verdict_counts()["violated"] == 0                      # findings, not verdicts


@pytest.mark.slow
def test_the_manipulators_late_window_under_worst():
    # Case I, f4 at 1 x MDF under the worst-case adversary: the detection rate falls
    # below 1 - alpha around k = 57..63, where MDF_d is 1.30-1.37 x the steady MDF.
    sc = fdsim.load_scenario("manipulator")
    res = fdsim.validate(sc, runs=20000, disturbances=("worst",), methods=("hybrid",), power=False,
                         progress=False)
    late = [w for w in res.study.summary()["transient_misses"] if w["fault"] == "f4" and w["k_last"] >= 50]
    assert late, res.study.summary()["transient_misses"]
    assert any(w["k_first"] <= 63 and w["k_last"] >= 57 for w in late)
