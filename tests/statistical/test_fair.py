"""The comparison of Section 6.2 judged fairly (fdsim.methods.fair): each method
at its own MDF, at a common magnitude, and at matched false-alarm rates.

Seeded runs on the vehicle (Case II) under ``uniform`` disturbances, with
explicit bounds; every check has a negative control that must fail it.
"""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from fdsim.errors import ScenarioError
from fdsim.methods import fair as fr
from fdsim.methods.claim import NOT_CLAIMED, claim_summary, render_claim
from fdsim.methods.paired import run_comparison
from fdsim.methods.registry import hybrid_detector
from fdsim.model.config import config_from_kwargs
from fdsim.model.scenario import load_scenario, scenario_from_dict

RUNS = 2000


@pytest.fixture(scope="module")
def vehicle_fair(vehicle, vehicle_analysis):
    cfg = config_from_kwargs(vehicle.config, runs=RUNS, seed=11, disturbances=("uniform",), power=False)
    comp = run_comparison(vehicle, vehicle_analysis, cfg, variants=False)
    comp.fair = fr.run_fair(vehicle, vehicle_analysis, cfg, comp)
    return vehicle, vehicle_analysis, comp


def _own_guarantee(rows, alpha):
    """Every set-based method at its own MDF detects at K with rate >= 1 - alpha
    (lower Clopper-Pearson end): the miss bound of Theorem 5.3, for each method's sets."""
    own = rows[rows["method"].isin(("hybrid", "bounded"))]
    return bool(len(own)) and bool((own["detection_ci_low"] >= 1 - alpha).all())


# ------------------------------------------------------------ own MDF
def test_bounded_fires_at_its_own_mdf_not_at_the_hybrid_one(vehicle_fair):
    sc, an, comp = vehicle_fair
    t = comp.fair.table
    own = t[(t["method"] == "bounded") & t["own_mdf"]]
    assert len(own) == len(an.faults)
    assert (own["magnitude_basis"] == "bounded_mdf").all()
    assert np.allclose(own["magnitude"], own["method_mdf"])
    assert (own["detection_ci_low"] >= 1 - sc.alpha).all(), own[["fault", "steady_detection_rate"]]
    assert _own_guarantee(t[t["own_mdf"]], sc.alpha)
    # at the hybrid MDF the same detector mostly misses: below 1 - alpha everywhere, below 0.35 on average
    c = comp.table
    at_h = c[(c["method"] == "bounded") & (c["magnitude_basis"] == "hybrid_mdf")]
    assert (at_h["steady_detection_rate"] < 1 - sc.alpha).all(), at_h["steady_detection_rate"].tolist()
    assert at_h["steady_detection_rate"].mean() < 0.35, at_h["steady_detection_rate"].tolist()


def test_planted_bug_bounded_at_the_hybrid_mdf_is_caught(vehicle_fair):
    """Negative control: an 'own MDF' table that takes the bounded-only rows at
    the hybrid MDF breaks the bounded-only method's own guarantee."""
    sc, _, comp = vehicle_fair
    bug = fr.own_mdf_rows(comp.table, {"hybrid": "hybrid_mdf", "bounded": "hybrid_mdf", "chi2": "hybrid_mdf"})
    b = bug[bug["method"] == "bounded"].assign(own_mdf=True)
    assert len(b)
    assert not _own_guarantee(b, sc.alpha)


def test_chi2_has_no_mdf_and_sits_at_the_hybrid_mdf(vehicle_fair):
    _, an, comp = vehicle_fair
    t = comp.fair.table
    c = t[(t["method"] == "chi2") & (t["magnitude_basis"] != "common")]
    assert len(c) == len(an.faults) and not c["own_mdf"].any() and c["method_mdf"].isna().all()
    assert (c["magnitude_basis"] == "hybrid_mdf").all() and c["note"].str.contains("no MDF").all()


def test_common_magnitude_is_above_both_mdfs_and_every_method_detects(vehicle_fair):
    sc, an, comp = vehicle_fair
    t = comp.fair.table
    com = t[t["magnitude_basis"] == "common"]
    bo = {f.label: f.mdf for f in comp.bounded.faults}
    for f in an.faults:
        g = com[com["fault"] == f.label]
        assert set(g["method"]) == {"hybrid", "bounded", "chi2"}
        assert np.allclose(g["magnitude"], fr.COMMON_FACTOR * max(f.mdf, bo[f.label]))
        assert (g["detection_ci_low"] >= 1 - sc.alpha).all()
    assert (com["runs"] == min(RUNS, fr.FAIR_RUNS)).all()


# ---------------------------------------------------------------- ROC
def _curves(roc):
    return roc.groupby(["method", "fault", "magnitude_basis"], sort=False)


def test_roc_curves_are_monotone_in_the_threshold(vehicle_fair):
    roc = vehicle_fair[2].fair.roc
    assert len(roc) and set(roc["method"]) == {"hybrid", "bounded", "chi2"}
    for key, c in _curves(roc):
        assert fr.monotone(c, "false_alarm_rate"), key
        assert fr.monotone(c, "detection_rate"), key


def test_wrong_threshold_order_fails_the_monotonicity_check(vehicle_fair):
    """Negative control: the same curve with its thresholds assigned in reverse
    (a detector paired with the wrong threshold) is not monotone."""
    roc = vehicle_fair[2].fair.roc
    failed = 0
    for key, c in _curves(roc):
        if key[2] != "half_hybrid_mdf":
            continue
        wrong = c.assign(value=c["value"].to_numpy()[::-1])
        failed += not fr.monotone(wrong, "detection_rate")
    assert failed >= 10                      # 3 methods x 4 faults, the bounded curves of s1/s2 may tie at 0


def test_hybrid_nominal_point_is_the_hybrid_detector(vehicle_fair, vehicle_analysis):
    """The sweep's hybrid detector at the nominal alpha is the study's detector
    (R(alpha) of (18a) rebuilt from R_z and R_g(alpha)), and its point lies on
    the curve, between its neighbours within the intervals."""
    sc, an, comp = vehicle_fair
    rng = np.random.default_rng(5)
    lo, hi = an.R.interval_hull()
    r = rng.uniform(1.3 * np.asarray(lo)[:, None], 1.3 * np.asarray(hi)[:, None], size=(an.R.dim, 20000))
    nominal = fr.hybrid_at(an, sc.alpha, "x").inside(r)
    assert np.array_equal(nominal, hybrid_detector(an).inside(r))
    assert not np.array_equal(fr.hybrid_at(an, 0.5, "y").inside(r), nominal)      # control: another alpha
    roc = comp.fair.roc
    for (_, basis), c in roc[roc["method"] == "hybrid"].groupby(["fault", "magnitude_basis"], sort=False):
        c = c.sort_values("value").reset_index(drop=True)
        j = int(np.flatnonzero(c["nominal"])[0])
        assert 0 < j < len(c) - 1
        for col in ("false_alarm", "detection"):
            assert c.at[j, f"{col}_ci_high"] >= c.at[j - 1, f"{col}_ci_low"]
            assert c.at[j, f"{col}_ci_low"] <= c.at[j + 1, f"{col}_ci_high"]


def test_at_matched_false_alarm_the_hybrid_does_not_beat_chi2_on_the_vehicle(vehicle_fair):
    """What the sweep shows under ``uniform`` (the paper makes no such claim):
    at matched false-alarm rates (0.01, 0.05) and a fault at 0.5 x its hybrid
    MDF, the chi-square test detects as well as the hybrid detector (within
    0.06) for every fault, and better for f2 at 0.01 (by >= 0.05).  The hybrid
    method's advantage is its guarantee (the chi-square rate under ``worst``),
    not power at a matched rate.  Control: the bounded-only curve, tested the
    same way, is clearly worse than chi-square on a sensor fault."""
    m = vehicle_fair[2].fair.matched([0.01, 0.05])
    m = m[m["magnitude_basis"] == "half_hybrid_mdf"].pivot_table(index=["fault", "false_alarm_rate"],
                                                                 columns="method", values="detection_rate")
    assert m[["hybrid", "chi2"]].notna().all().all()
    assert (m["chi2"] >= m["hybrid"] - 0.06).all(), m
    assert m.loc[("f2", 0.01), "chi2"] >= m.loc[("f2", 0.01), "hybrid"] + 0.05, m
    assert not (m["bounded"] >= m["chi2"] - 0.06).all(), m                      # the check can fail


# -------------------------------------------------- where the paper claims it
def test_the_paper_claims_the_comparison_for_the_vehicle_only(vehicle_fair):
    _, _, comp = vehicle_fair
    assert load_scenario("vehicle").paper_claim and not load_scenario("manipulator").paper_claim
    assert comp.claim.claimed and comp.fair.paper_claim
    assert NOT_CLAIMED not in render_claim(comp.claim) and NOT_CLAIMED not in claim_summary(comp.claim)
    assert comp.claim.as_dict()["claimed_by_paper"] is True


def test_an_unclaimed_comparison_is_measured_and_says_so(vehicle_fair):
    from dataclasses import replace
    c = replace(vehicle_fair[2].claim, claimed=False)
    text = render_claim(c)
    assert NOT_CLAIMED in text.splitlines()[0] and "MDF smaller: holds" in text
    assert claim_summary(c).startswith(NOT_CLAIMED + " (measured: MDF smaller holds")


def test_paper_claim_key_must_be_a_boolean():
    with open("scenarios/vehicle.toml", "rb") as fh:
        doc = tomllib.load(fh)
    doc["comparison"]["paper_claim"] = "yes"
    with pytest.raises(ScenarioError, match="comparison.paper_claim must be true or false"):
        scenario_from_dict(doc, "vehicle")
    doc["comparison"]["paper_claim"] = False
    assert scenario_from_dict(doc, "vehicle").paper_claim is False


def test_chi2_under_worst_is_read_from_the_study_table():
    import pandas as pd
    fa = pd.DataFrame([{"method": "chi2", "disturbance": "worst", "rate": 0.12, "ci_low": 0.11, "ci_high": 0.13,
                        "runs": 20000},
                       {"method": "chi2", "disturbance": "uniform", "rate": 0.05, "ci_low": 0.04, "ci_high": 0.06,
                        "runs": 20000}])
    assert fr.chi2_under_worst(fa) == {"rate": 0.12, "ci_low": 0.11, "ci_high": 0.13, "runs": 20000}
    assert fr.chi2_under_worst(fa[fa["disturbance"] == "uniform"]) is None
