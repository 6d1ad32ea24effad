"""The comparison claim of Section 6.2, part by part: the verdict rules on
synthetic numbers, closed forms of the sign test, and the rendering."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from fdsim.methods import claim as cl
from fdsim.methods.paired import COLUMNS
from fdsim.stats import Verdict


# ------------------------------------------------------------------ MDF part
@pytest.mark.parametrize("hybrid, bounded, verdict", [
    (0.3, 0.9, Verdict.HOLDS),
    (0.9, 0.3, Verdict.VIOLATED),
    (0.5, 0.5 * (1 + 1e-9), Verdict.INCONCLUSIVE),          # equal at the mRPI precision
    (0.5, 0.5 * (1 - 1e-9), Verdict.INCONCLUSIVE),
    (0.5, 0.5 * (1 + 1e-4), Verdict.HOLDS),
    (math.inf, 0.5, Verdict.INCONCLUSIVE),
    (0.5, math.nan, Verdict.INCONCLUSIVE),
])
def test_mdf_check(hybrid, bounded, verdict):
    c = cl.check_mdf("f1", hybrid, bounded, rtol=1e-6)
    assert c.verdict is verdict
    if math.isfinite(hybrid) and math.isfinite(bounded):
        assert c.ratio == pytest.approx(hybrid / bounded)


# ------------------------------------------------------------ paired checks
def test_sign_test_closed_forms():
    """later = 0 of n discordant runs: the upper end is 1 - (a/2)^(1/n), so the
    check holds from n = ceil(log(a/2) / log(1/2)) = 8 discordant runs at level
    0.99; with n = 7 it is undecided."""
    assert math.ceil(math.log(0.005) / math.log(0.5)) == 8
    c8 = cl.check_paired("f1", "hybrid_mdf", 1.0, 100, 8, 0, 0.99)
    c7 = cl.check_paired("f1", "hybrid_mdf", 1.0, 100, 7, 0, 0.99)
    assert c8.verdict is Verdict.HOLDS and c8.test.ci_high == pytest.approx(1 - 0.005 ** (1 / 8))
    assert c7.verdict is Verdict.INCONCLUSIVE and c7.undecided
    assert c7.test.runs_to_decide == 8 and c7.runs_to_decide == math.ceil(8 * 100 / 7)
    # All discordant runs slower: violated by the mirror rule.
    assert cl.check_paired("f1", "bounded_mdf", 1.0, 100, 0, 8, 0.99).verdict is Verdict.VIOLATED
    # Balanced: undecided, and no number of runs decides it.
    even = cl.check_paired("f1", "bounded_mdf", 1.0, 100, 30, 30, 0.99)
    assert even.verdict is Verdict.INCONCLUSIVE and even.undecided and even.runs_to_decide is None


def test_sign_test_agrees_with_the_binomial_test():
    """The interval rule is a two-sided sign test: a decided verdict means the
    exact binomial test rejects p = 1/2 at 1 - level (Clopper-Pearson is
    conservative, so not conversely)."""
    rng = np.random.default_rng(4)
    for _ in range(200):
        n = int(rng.integers(1, 400))
        later = int(rng.integers(0, n + 1))
        c = cl.check_paired("f", "hybrid_mdf", 1.0, 1000, n - later, later, 0.99)
        p = stats.binomtest(later, n, 0.5).pvalue
        if c.verdict is not Verdict.INCONCLUSIVE:
            assert p < 0.01, (n, later, p)
            assert (c.verdict is Verdict.VIOLATED) == (later > n - later)


def test_no_discordant_run_is_no_difference():
    c = cl.check_paired("s1", "bounded_mdf", 0.9, 1500, 0, 0, 0.99, 1.0, 1.0, 1.0, 1.0)
    assert c.no_difference and not c.undecided and c.test is None
    assert c.verdict is Verdict.INCONCLUSIVE and c.runs_to_decide is None


def _p(verdict: str, i: int = 0):
    """A paired check with the given outcome: holds (12 earlier), violated
    (12 later), undecided (6 / 6) or none (no discordant run)."""
    e, l_ = {"holds": (12, 0), "violated": (0, 12), "undecided": (6, 6), "none": (0, 0)}[verdict]
    return cl.check_paired(f"f{i}", "hybrid_mdf", 1.0, 100, e, l_, 0.99)


@pytest.mark.parametrize("outcomes, verdict", [
    (["holds", "holds"], Verdict.HOLDS),
    (["holds", "none"], Verdict.HOLDS),                     # no difference is neutral
    (["none", "none"], Verdict.INCONCLUSIVE),               # nothing shows "faster"
    (["holds", "undecided"], Verdict.INCONCLUSIVE),
    (["holds", "violated"], Verdict.VIOLATED),
    (["violated", "undecided", "none"], Verdict.VIOLATED),
    ([], Verdict.INCONCLUSIVE),
])
def test_part_rule(outcomes, verdict):
    part = cl.combine_part("detection", [_p(o, i) for i, o in enumerate(outcomes)])
    assert part.verdict is verdict


@pytest.mark.parametrize("parts, verdict", [
    ((Verdict.HOLDS, Verdict.HOLDS, Verdict.HOLDS), Verdict.HOLDS),
    ((Verdict.HOLDS, Verdict.INCONCLUSIVE, Verdict.HOLDS), Verdict.INCONCLUSIVE),
    ((Verdict.HOLDS, Verdict.HOLDS, Verdict.VIOLATED), Verdict.VIOLATED),
    ((Verdict.INCONCLUSIVE, Verdict.VIOLATED, Verdict.HOLDS), Verdict.VIOLATED),
])
def test_claim_rule(parts, verdict):
    assert cl.combine_claim([cl.ClaimPart(n, (), v) for n, v in zip(cl.PARTS, parts)]) is verdict


# -------------------------------------------------- from a synthetic table
def _table(pairs: dict, runs: int = 1000) -> pd.DataFrame:
    """A comparison table with hybrid and bounded rows; ``pairs`` maps
    (fault, basis) to (det_earlier, det_later, iso_earlier, iso_later) counts."""
    rows = []
    for (fault, basis), (de, dl, ie, il) in pairs.items():
        for m in ("hybrid", "bounded"):
            r = dict.fromkeys(COLUMNS, math.nan)
            r |= {"fault": fault, "magnitude_basis": basis, "magnitude": 1.0, "method": m, "runs": runs,
                  "steady_false_alarm_rate": 0.01 if m == "hybrid" else 0.0, "mean_detection_delay": 2.0,
                  "detected_fraction": 1.0, "mean_isolation_delay": 3.0, "isolated_fraction": 0.5}
            if m == "bounded":
                r |= {"hybrid_earlier_fraction": de / runs, "hybrid_later_fraction": dl / runs,
                      "hybrid_isolated_earlier_fraction": ie / runs, "hybrid_isolated_later_fraction": il / runs}
            rows.append(r)
    return pd.DataFrame(rows, columns=list(COLUMNS))


def _analyses(hybrid: dict, bounded: dict):
    f = lambda d: [SimpleNamespace(label=k, mdf=v) for k, v in d.items()]  # noqa: E731
    return SimpleNamespace(faults=f(hybrid), alpha=0.05), SimpleNamespace(faults=f(bounded), kappa=3.0)


def test_claim_from_table_bonferroni_and_counts():
    """Four configurations: each check is made at 1 - 0.01 / 4.  9 earlier and 0
    later decides at 0.99 (8 suffice) but not at 0.9975 (that needs ceil(log
    0.00125 / log 0.5) = 10), so that configuration is undecided."""
    assert math.ceil(math.log(0.00125) / math.log(0.5)) == 10
    t = _table({("f1", "hybrid_mdf"): (300, 0, 200, 0), ("f1", "bounded_mdf"): (9, 0, 0, 0),
                ("s1", "hybrid_mdf"): (400, 0, 0, 150), ("s1", "bounded_mdf"): (0, 0, 0, 0)})
    h, b = _analyses({"f1": 0.2, "s1": 0.3}, {"f1": 0.6, "s1": 0.9})
    c = cl.paper_claim(t, h, b, scenario="toy", level=0.99)
    assert all(x.level == pytest.approx(0.9975) for x in c.detection.checks)
    det = {x.fault + x.magnitude_basis: x for x in c.detection.checks}
    assert det["f1bounded_mdf"].undecided and det["f1bounded_mdf"].test.runs_to_decide == 10
    assert det["s1bounded_mdf"].no_difference
    assert c.mdf.verdict is Verdict.HOLDS
    assert c.detection.verdict is Verdict.INCONCLUSIVE
    assert c.isolation.verdict is Verdict.VIOLATED
    assert c.verdict is Verdict.VIOLATED
    assert set(c.false_alarm) == {"hybrid", "bounded"}
    assert c.false_alarm["hybrid"].failures == 10 and c.false_alarm["hybrid"].verdict is Verdict.HOLDS
    d = c.as_dict()
    assert d["parts"]["detection"]["verdict"] == "inconclusive" and d["verdict"] == "violated"
    assert d["parts"]["isolation"]["checks"][2]["hybrid_later_runs"] == 150


def test_rendering_one_line_per_part():
    t = _table({("f1", "hybrid_mdf"): (300, 0, 200, 0), ("f1", "bounded_mdf"): (100, 0, 0, 60)})
    h, b = _analyses({"f1": 0.2}, {"f1": 0.6})
    c = cl.paper_claim(t, h, b, scenario="toy", level=0.99, disturbance="uniform", isolation="at-mdf")
    lines = cl.render_claim(c).splitlines()
    assert lines[0].startswith("Paper claim (Section 6.2) on toy, part by part (kappa = 3, alpha = 0.05")
    assert lines[1] == "  MDF smaller: holds (smaller for 1 of 1 faults; hybrid / bounded-only 0.333 to 0.333)"
    assert lines[2] == ("  detection faster: holds (faster in 2, slower in 0, no difference in 0, undecided in 0 "
                        "of 2 paired configurations)")
    assert lines[3].startswith("  isolation faster: violated (faster in 1, slower in 1, no difference in 0, "
                               "undecided in 0 of 2 paired configurations; slower at f1 at the bounded MDF "
                               "(isolated in 50% vs 50% of runs): a fault of the bounded-only MDF's size")
    assert cl.claim_summary(c) == "MDF smaller holds; detection faster holds; isolation faster violated"
    assert cl.claim_summary(None) == "-"
    # Under the swept rule a fault of any size is in its swept set: that explanation does not apply.
    swept = cl.render_claim(cl.paper_claim(t, h, b, scenario="toy", level=0.99, disturbance="uniform"))
    assert "slower at f1 at the bounded MDF" in swept and "beyond the hybrid faulty sets" not in swept


def test_claim_without_the_bounded_method_is_not_evaluated():
    t = _table({("f1", "hybrid_mdf"): (3, 0, 2, 0)})
    t = t[t["method"] == "hybrid"]
    h, b = _analyses({"f1": 0.2}, {"f1": 0.6})
    c = cl.paper_claim(t, h, b)
    assert c.detection.checks == () and c.detection.verdict is Verdict.INCONCLUSIVE
    assert "not evaluated" in cl.render_part(c, c.detection)
