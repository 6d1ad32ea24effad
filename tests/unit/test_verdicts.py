"""The verdict rule on synthetic counts: holds / violated / inconclusive, the
runs that would decide, the Bonferroni-grouped worst case, and the error spent
over the looks of a sequential check."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fdsim.stats import (Looks, Verdict, check_groups, check_rate, clopper_pearson, combine, runs_to_decide,
                         verdict_of)

ALPHA = 0.05


# ------------------------------------------------------------------ one rate
@pytest.mark.parametrize("failures, runs, expected", [
    (0, 200, Verdict.HOLDS),            # upper 1 - 0.005^(1/200) = 0.026
    (30, 100, Verdict.VIOLATED),        # lower 0.18
    (0, 50, Verdict.INCONCLUSIVE),      # upper 0.10: too few runs to show anything
    (5, 100, Verdict.INCONCLUSIVE),     # the rate is alpha itself
    (49_600, 1_000_000, Verdict.INCONCLUSIVE),   # 0.0496: true rate alpha, never violated
])
def test_three_verdicts(failures, runs, expected):
    c = check_rate(failures, runs, ALPHA, 0.99)
    lo, hi = clopper_pearson(failures, runs, 0.99)
    assert (c.ci_low, c.ci_high) == (lo, hi) and c.rate == failures / runs
    assert c.verdict is expected
    assert (c.runs_to_decide is None) == (expected is not Verdict.INCONCLUSIVE or c.rate == ALPHA)


def test_the_rule_is_on_the_interval_ends():
    assert verdict_of(0.01, 0.05, 0.05) is Verdict.HOLDS            # upper end at the bound: holds
    assert verdict_of(0.05, 0.09, 0.05) is Verdict.INCONCLUSIVE     # lower end at the bound: not violated
    assert verdict_of(0.0501, 0.09, 0.05) is Verdict.VIOLATED


def test_zero_failures_decide_from_104_runs():
    """The closed form 1 - (a/2)^(1/n) <= alpha gives n >= ln(0.005) / ln(0.95) = 103.3."""
    assert check_rate(0, 50, ALPHA).runs_to_decide == 104 == math.ceil(math.log(0.005) / math.log(0.95))
    assert check_rate(0, 104, ALPHA).verdict is Verdict.HOLDS
    assert check_rate(0, 103, ALPHA).verdict is Verdict.INCONCLUSIVE


@pytest.mark.parametrize("failures, runs, decided_as", [(3, 100, Verdict.HOLDS), (8, 100, Verdict.VIOLATED),
                                                        (46, 1000, Verdict.HOLDS), (62, 1000, Verdict.VIOLATED)])
def test_runs_to_decide_at_the_observed_rate(failures, runs, decided_as):
    c = check_rate(failures, runs, ALPHA)
    assert c.verdict is Verdict.INCONCLUSIVE
    n = c.runs_to_decide
    rate = failures / runs
    assert n > runs
    # The smallest such number: decided at n, not at n - 1 (same rate).
    assert check_rate(round(rate * n), n, ALPHA).verdict is decided_as
    assert check_rate(round(rate * (n - 1)), n - 1, ALPHA).verdict is Verdict.INCONCLUSIVE


def test_rate_at_the_bound_is_never_decided():
    assert runs_to_decide(5, 100, ALPHA, 0.99) is None
    assert check_rate(5, 100, ALPHA).runs_to_decide is None


def test_combine():
    H, V, I = Verdict.HOLDS, Verdict.VIOLATED, Verdict.INCONCLUSIVE
    assert combine(H, H) is H
    assert combine(H, I) is I
    assert combine(I, V) is V and combine(H, V) is V
    assert combine("holds", "inconclusive") is I


# ------------------------------------------------------------------ groups
def test_worst_group_is_picked_by_its_upper_end_not_its_rate():
    # 5 in 400 (rate 0.0125) and 1 in 100 (rate 0.01): the second group has the
    # lower rate but, with fewer runs, the higher upper end, and it is the one
    # that decides whether every group holds.
    g = check_groups([5, 1], [400, 100], ALPHA, 0.99)
    rates = np.array([5 / 400, 1 / 100])
    assert int(np.argmax(rates)) == 0 and g.index == 1
    each = 1 - 0.01 / 2
    assert g.level == pytest.approx(each) and g.worst.level == pytest.approx(each)
    assert g.worst.ci_high == pytest.approx(clopper_pearson(1, 100, each)[1])
    assert g.worst.ci_high > clopper_pearson(5, 400, each)[1]


def test_group_verdicts():
    each3 = 1 - 0.01 / 3
    # All upper ends below alpha: holds.
    g = check_groups([10, 12, 9], [2000, 2000, 2000], ALPHA)
    assert g.verdict is Verdict.HOLDS and g.groups == 3 and g.worst.ci_high <= ALPHA
    assert g.worst.ci_high == max(clopper_pearson(k, 2000, each3)[1] for k in (10, 12, 9))
    # One group clearly above: violated, and that group is reported even though
    # another group has a higher upper end.
    g = check_groups([10, 300, 3], [2000, 2000, 20], ALPHA)
    assert g.verdict is Verdict.VIOLATED and g.index == 1 and g.violated_groups == 1
    assert clopper_pearson(3, 20, each3)[1] > g.worst.ci_high
    # Neither: inconclusive.
    g = check_groups([10, 12, 2], [2000, 2000, 40], ALPHA)
    assert g.verdict is Verdict.INCONCLUSIVE and g.index == 2
    # Groups without runs are not counted.
    g = check_groups([0, 10, 12], [0, 2000, 2000], ALPHA)
    assert g.groups == 2 and g.level == pytest.approx(1 - 0.01 / 2) and g.index in (1, 2)


def test_bonferroni_makes_the_group_verdict_stricter():
    """The same counts hold alone but are inconclusive among ten groups."""
    assert check_rate(30, 1000, ALPHA, 0.99).verdict is Verdict.HOLDS
    g = check_groups([30] + [10] * 9, [1000] * 10, ALPHA, 0.99)
    assert g.verdict is Verdict.INCONCLUSIVE and g.index == 0


# ------------------------------------------------------------------ looks
def test_looks_schedule():
    lk = Looks.doubling(1000, 10_000, 0.99)
    assert lk.totals == (1000, 2000, 4000, 8000, 10_000) and lk.count == 5 and lk.sequential
    assert lk.look_level == pytest.approx(1 - 0.01 / 5)
    assert Looks.doubling(1000, 1000, 0.99).totals == (1000,)
    assert Looks.doubling(1000, 8000, 0.99).totals == (1000, 2000, 4000, 8000)
    fixed = Looks.fixed(500, 0.99)
    assert fixed.totals == (500,) and fixed.look_level == 0.99 and not fixed.sequential
    with pytest.raises(ValueError, match="first <= cap"):
        Looks.doubling(1000, 999, 0.99)


def _sequential_errors(looks: Looks, level_of_look: float, p: float, bound: float, n_seq: int, seed: int):
    """Fraction of sequences, at true rate ``p``, that stop with ``holds`` and with
    ``violated`` under the stopping rule of the study (stop at the first decided look)."""
    rng = np.random.default_rng(seed)
    sizes = np.diff((0,) + looks.totals)
    fails = np.cumsum(rng.binomial(sizes[:, None], p, (len(sizes), n_seq)), axis=0)
    pending = np.ones(n_seq, dtype=bool)
    holds = np.zeros(n_seq, dtype=bool)
    violated = np.zeros(n_seq, dtype=bool)
    for j, n in enumerate(looks.totals):
        lo, hi = clopper_pearson(fails[j], n, level_of_look)
        h, v = pending & (hi <= bound), pending & (lo > bound)
        holds |= h
        violated |= v
        pending &= ~(h | v)
    return holds.mean(), violated.mean()


def test_sequential_error_is_spent_over_the_looks():
    """At a true rate equal to the bound every decided verdict is wrong.  With the
    error spread over the looks (Bonferroni) the wrong decisions stay below
    1 - level; looking at each round with the plain level (the negative control)
    makes more of them than 1 - level allows.  Seeded; decided by the
    Clopper-Pearson interval of the observed fraction."""
    level, n_seq = 0.9, 20_000
    looks = Looks.doubling(100, 12_800, level)                  # 8 looks
    assert looks.count == 8
    h, v = _sequential_errors(looks, looks.look_level, ALPHA, ALPHA, n_seq, seed=11)
    k = round((h + v) * n_seq)
    assert clopper_pearson(k, n_seq, 0.999)[1] <= 1 - level, (h, v)
    h0, v0 = _sequential_errors(looks, level, ALPHA, ALPHA, n_seq, seed=11)
    k0 = round((h0 + v0) * n_seq)
    assert clopper_pearson(k0, n_seq, 0.999)[0] > 1 - level, (h0, v0)


def test_sequential_check_decides_clear_cases_early():
    looks = Looks.doubling(1000, 128_000, 0.99)
    # A rate far below the bound holds at the first look, far above is violated there.
    for p, which in ((0.005, 0), (0.2, 1)):
        out = _sequential_errors(Looks((looks.totals[0],), 0.99), looks.look_level, p, ALPHA, 2000, seed=3)
        assert out[which] == 1.0


# ------------------------------------------------------------------ one detector's false alarms
def _healthy_counts(vertex_runs, vertex_alarms):
    from fdsim.simulation.engine import Counts

    c = Counts.zeros(20, 10, 4, len(vertex_runs))
    c.runs = int(np.sum(vertex_runs))
    c.vertex_runs[:] = vertex_runs
    c.vertex_alarms[:] = vertex_alarms
    c.alarms[-1] = int(np.sum(vertex_alarms))
    return c


def test_false_alarm_verdict_is_the_worst_vertex_s():
    """Pooled over all targets the rate holds, but one target is above alpha: the
    row's verdict is violated, and the vertex is the one reported; the pooled
    average does not enter the verdict."""
    from types import SimpleNamespace

    from fdsim.stats import Elimination
    from fdsim.study.core import false_alarm_check

    plan = SimpleNamespace(worst_directions=np.eye(2)[:, [0] * 10])
    elim = Elimination.make(10, 10_000, 0.99)
    c = _healthy_counts([1000] * 10, [10] * 9 + [150])
    chk = false_alarm_check(c, plan, ALPHA, 0.99, elim)
    assert chk["pooled"].verdict is Verdict.HOLDS
    assert chk["worst"]["verdict"] == "violated" and chk["worst"]["vertices_from"] == 9
    assert chk["verdict"] is Verdict.VIOLATED and chk["runs_to_decide"] is None
    # Every vertex at 3.7%: pooled (10000 runs) holds, the largest vertex rate is undecided.
    c = _healthy_counts([1000] * 10, [37] * 10)
    chk = false_alarm_check(c, plan, ALPHA, 0.99, elim)
    assert chk["pooled"].verdict is Verdict.HOLDS and chk["worst"]["verdict"] == "inconclusive"
    assert chk["verdict"] is Verdict.INCONCLUSIVE and chk["runs_to_decide"] > 10_000
    # Without the adversary there is no elimination: the pooled verdict alone.
    chk = false_alarm_check(c, SimpleNamespace(worst_directions=None), ALPHA, 0.99)
    assert chk["worst"] is None and chk["verdict"] is Verdict.HOLDS


@pytest.mark.slow
def test_sequential_error_at_the_default_schedule():
    """The default schedule (1000 to 128000 runs, 8 looks at 99.875%): at a true
    rate equal to alpha the wrong decisions stay below 1%, and the plain 99% on
    every look exceeds it.  Seeded, 200000 sequences."""
    looks = Looks.doubling(1000, 128_000, 0.99)
    n_seq = 200_000
    h, v = _sequential_errors(looks, looks.look_level, ALPHA, ALPHA, n_seq, seed=5)
    assert clopper_pearson(round((h + v) * n_seq), n_seq, 0.999)[1] <= 0.01, (h, v)
    h0, v0 = _sequential_errors(looks, 0.99, ALPHA, ALPHA, n_seq, seed=5)
    assert clopper_pearson(round((h0 + v0) * n_seq), n_seq, 0.999)[0] > 0.01, (h0, v0)


def test_the_headline_of_the_groups_is_a_simultaneous_interval_for_the_largest_rate():
    g = check_groups([5, 1, 30], [400, 100, 1000], ALPHA, 0.99)
    each = 1 - 0.01 / 3
    lo, hi = zip(*(clopper_pearson(k, n, each) for k, n in ((5, 400), (1, 100), (30, 1000))))
    assert g.max_rate == pytest.approx(0.03) and g.max_ci_low == pytest.approx(max(lo))
    assert g.max_ci_high == pytest.approx(max(hi)) and g.max_ci_low <= g.max_rate <= g.max_ci_high
