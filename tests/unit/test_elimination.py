"""Successive elimination of worst-case target vertices (fdsim.stats.Elimination),
on vertices whose false-alarm rates are known: each round's alarms are drawn as
binomial counts, so the procedure is checked apart from the simulator."""
from __future__ import annotations

import numpy as np
import pytest

from fdsim.stats import Elimination, check_groups, clopper_pearson


def _sampler(rates, rng):
    """sample(j, vertex_of_run) of Elimination.run with vertex ``v`` alarming at ``rates[v]``."""
    alarms = np.zeros(len(rates), dtype=np.int64)
    runs = np.zeros(len(rates), dtype=np.int64)

    def sample(j, vertex_of_run):
        n = np.bincount(vertex_of_run, minlength=len(rates))
        runs[:] += n
        alarms[:] += rng.binomial(n, rates)
        return alarms, runs
    return sample, alarms, runs


def test_the_schedule_spreads_the_budget_evenly_when_nothing_is_dropped():
    e = Elimination.make(12, 48_000, 0.99)
    assert e.schedule[:3] == (1000, 2000, 4000) and e.each == pytest.approx(1 - 0.01 / (12 * e.rounds))
    assert sum(e.round_cost(j, range(12)) for j in range(3)) == 48_000      # three rounds: budget / arms each
    v = e.vertex_of_run(1, [0, 5])
    assert v.size == 2000 and np.array_equal(np.bincount(v, minlength=12)[[0, 5]], [1000, 1000])
    # More vertices than the budget allows arms for: neighbours share an arm, and the screening reaches all.
    e = Elimination.make(100, 5000, 0.99)
    assert e.arms == 5 and np.all(np.bincount(e.vertex_of_run(0, range(5)), minlength=100) > 0)
    # One arm (one vertex, or runs for one group only): nothing to drop, one look at every run,
    # and the average over the arms is the arm itself (no interval more).
    for n_v, budget in ((1, 20_000), (30, 1500)):
        e = Elimination.make(n_v, budget, 0.99, pooled=True)
        assert e.arms == 1 and e.schedule == (budget,) and e.each == pytest.approx(0.99)
    assert Elimination.make(12, 48_000, 0.99, pooled=True).each == pytest.approx(1 - 0.01 / (13 * 6))


@pytest.mark.parametrize("n_vertices, budget", [(6360, 20_000), (3000, 10_000), (12, 48_000), (100, 5000)])
def test_the_rounds_spend_the_whole_budget_when_nothing_is_dropped(n_vertices, budget):
    """Also when the screening round is enlarged to reach every vertex (the manipulator's
    6360 targets in 20 arms: 318 runs per arm, above the quarter of the budget's 250):
    the schedule halves down from the even share, so the rounds end on budget / arms."""
    e = Elimination.make(n_vertices, budget, 0.99)
    assert list(e.schedule) == sorted(set(e.schedule)) and budget // e.arms in e.schedule
    sample, alarms, runs = _sampler(np.full(n_vertices, 0.02), np.random.default_rng(3))
    out = e.run(sample, bounds=lambda a, n: (np.zeros(e.arms), np.ones(e.arms)))     # nothing is ever dropped
    assert out["runs"] == budget == runs.sum() and len(out["survivors"]) == e.arms
    first = np.bincount(e.vertex_of_run(0, range(e.arms)), minlength=n_vertices)
    assert first.min() >= 1                                    # the screening round reaches every vertex


def test_elimination_concentrates_the_runs_and_narrows_the_interval():
    """One vertex at 5%, eleven at 1%: the eleven are dropped early, the leader gets
    the runs, and the interval for the largest rate is much narrower than the
    Bonferroni interval over the vertices with the same runs spread evenly."""
    rates = np.array([0.05] + [0.01] * 11)
    e = Elimination.make(12, 48_000, 0.99)
    sample, alarms, runs = _sampler(rates, np.random.default_rng(7))
    out = e.run(sample)
    assert out["survivors"] == [0] and out["rounds"] > 3
    assert runs[0] > 4 * runs[1:].max()                     # survivors get the runs
    h = e.headline(alarms, runs, 0.05)
    assert h["max_ci_low"] <= 0.05 <= h["max_ci_high"]
    even = np.random.default_rng(7).binomial(np.full(12, out["runs"] // 12), rates)
    g = check_groups(even, np.full(12, out["runs"] // 12), 0.05, 0.99)
    assert h["max_ci_high"] - h["max_ci_low"] < 0.75 * (g.max_ci_high - g.max_ci_low), (h, g)


@pytest.mark.parametrize("reps, slow", [(200, False), pytest.param(2000, True, marks=pytest.mark.slow)])
def test_the_interval_for_the_largest_rate_covers_it(reps, slow):
    """Twenty vertices at the same 5% (the hardest case for a maximum: every
    vertex can look like the worst): the simultaneous interval covers 5% in at
    least 99% of seeded repetitions; the negative control, each arm's interval at
    the plain 99% (no adjustment for the vertices and rounds), misses it far more often."""
    rates = np.full(20, 0.05)
    e = Elimination.make(20, 20_000, 0.99)
    miss = naive_miss = 0
    for s in range(reps):
        sample, alarms, runs = _sampler(rates, np.random.default_rng(1000 + s))
        e.run(sample)
        h = e.headline(alarms, runs, 0.05)
        miss += not h["max_ci_low"] <= 0.05 <= h["max_ci_high"]
        a, n = e.arm_counts(alarms, runs)
        lo, hi = clopper_pearson(a, n, 0.99)
        naive_miss += not lo.max() <= 0.05 <= hi.max()
    assert clopper_pearson(miss, reps, 0.99)[0] <= 0.01 and miss <= 0.01 * reps + 2, miss
    assert naive_miss > 0.04 * reps, naive_miss


def _weighted_sampler(means, b, rng, history):
    """sample(j, vertex_of_run) returning the per-vertex sums of importance-sampled
    ``Y = b 1{event}`` (event probability ``means / b``), as the rare-event estimator does;
    ``history`` gets the sums after every round."""
    runs, k = np.zeros(len(means), dtype=np.int64), np.zeros(len(means), dtype=np.int64)

    def sample(j, vertex_of_run):
        n = np.bincount(vertex_of_run, minlength=len(means))
        runs[:] += n
        k[:] += rng.binomial(n, np.asarray(means) / b)
        history.append((runs.copy(), b * k.astype(float), b * b * k.astype(float)))
        return history[-1]
    return sample


@pytest.mark.parametrize("reps", [200, pytest.param(2000, marks=pytest.mark.slow)])
def test_the_bernstein_elimination_covers_the_largest_mean(reps):
    """The elimination of importance sampling (Elimination.run with the empirical-Bernstein
    bounds of fdsim.simulation.rare.arm_intervals, and the average over the arms, of the
    rounds before the first drop, as one more arm whose lower end is the floor): forty
    vertices at the same mean (every one can look like the worst), the headline covers it
    in at least 99% of the repetitions.  Negative control: each arm's CLT interval at the
    plain 99% (no adjustment for the arms and rounds): some interval looked at misses it far
    more often."""
    from fdsim.simulation.rare import arm_intervals, bernstein_interval, clt_interval

    means, b = np.full(40, 0.02), 0.5
    e = Elimination.make(40, 40_000, 0.99, pooled=True)
    assert e.each == pytest.approx(1 - 0.01 / (41 * e.rounds))
    def naive(n, sy, sy2):
        _, _, mean, var, na = arm_intervals(e, n, sy, sy2, b)
        return clt_interval(mean, var, na, 0.99)

    miss = naive_miss = 0
    for s in range(reps):
        history = []
        out = e.run(_weighted_sampler(means, b, np.random.default_rng(2000 + s), history),
                    bounds=lambda n, sy, sy2: arm_intervals(e, n, sy, sy2, b)[:2])
        lo, hi, mean, var, na = arm_intervals(e, *history[-1], b)
        balanced = min([d for d in out["dropped_after"] if d is not None] + [out["rounds"]])
        n, sy, sy2 = (x.sum() for x in history[balanced - 1])
        m = sy / n
        floor = bernstein_interval(m, (sy2 - n * m * m) / (n - 1), int(n), b, e.each)[0]
        h = e.decide(lo, hi, 0.05, floor)
        miss += (not h["max_ci_low"] <= 0.02 <= h["max_ci_high"]
                 or any(arm_intervals(e, *t, b)[0].max() > 0.02 for t in history))    # or a look dropped wrongly
        # Every interval looked at, unadjusted: a lower end above the mean at some round, or no upper end reaching it.
        naive_miss += any(naive(*t)[0].max() > 0.02 for t in history) or naive(*history[-1])[1].max() < 0.02
    assert miss <= 0.01 * reps + 2, miss
    assert naive_miss > 0.04 * reps, naive_miss


def test_arm_intervals_are_bernstein_at_the_adjusted_level():
    """Each arm's interval (fdsim.simulation.rare.arm_intervals) is the empirical-Bernstein
    interval of the arm's runs (its vertices together) at 1 - (1 - level) / ((arms + 1) rounds),
    from the per-vertex sums; an arm with fewer than two runs gets [0, b]."""
    from fdsim.simulation.rare import arm_intervals, bernstein_interval

    e = Elimination.make(12, 6000, 0.99, pooled=True)
    assert e.arms == 6 and e.edges[1] == 2
    rng = np.random.default_rng(5)
    b = 0.3
    ys = [b * rng.random(k) * (rng.random(k) < 0.1) for k in (50, 51, 40, 0, 300, 2, 1, 0, 7, 9, 120, 80)]
    ys[6] = np.zeros(0)                                         # arm 3: vertices 6 and 7, no run
    n = np.array([y.size for y in ys])
    lo, hi, mean, var, na = arm_intervals(e, n, np.array([y.sum() for y in ys]), np.array([(y * y).sum() for y in ys]), b)
    level = 1 - 0.01 / (7 * e.rounds)
    for a in range(6):
        y = np.concatenate(ys[2 * a:2 * a + 2])
        assert na[a] == y.size
        if y.size < 2:
            assert (lo[a], hi[a]) == (0.0, b)
            continue
        want = bernstein_interval(y.mean(), y.var(ddof=1), y.size, b, level)
        assert (lo[a], hi[a]) == pytest.approx(want, rel=1e-9, abs=1e-15), a
        assert mean[a] == pytest.approx(y.mean()) and var[a] == pytest.approx(y.var(ddof=1))
