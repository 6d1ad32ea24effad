"""Statistics of simulated runs: Clopper-Pearson intervals and result tables.

Every rate comes with an exact binomial (Clopper-Pearson) interval at a level
the user chooses (99% by default).  A verdict compares that interval with the
bound (:func:`check_rate`): ``holds`` when the whole interval is at or below it,
``violated`` when the whole interval is above it, ``inconclusive`` otherwise.

A leaf of the package: pure functions of counts.  The table functions take the
counts of one configuration as the engine tallies them (any object with the
attributes of :class:`fdsim.simulation.engine.Counts`), without importing it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pandas loads on use (start-up time)
    import pandas as pd

from fdsim._format import percent


def binomial_quantile(q: float, n: int, p: float) -> int:
    """The ``q`` quantile of ``Bin(n, p)``: the least ``k`` with ``P(X <= k) >= q``.

    ``scipy.stats.binom.ppf(q, n, p)`` by its definition, found by bisection on
    the exact binomial distribution function ``scipy.special.bdtr``, so that
    scipy.stats (slow to import, about 40 MB resident) is not loaded for one
    quantile.  At an exact tie (``P(X <= k) = q`` in exact arithmetic, as for
    ``Bin(999, 1/2)`` at ``q = 1/2``) rounding may give ``k + 1``: the larger,
    conservative order statistic.

    >>> binomial_quantile(0.95, 1000, 0.95)
    961
    """
    from scipy.special import bdtr  # deferred: the scenario loader uses this module, and needs no scipy

    n = int(n)
    if not (0.0 < q < 1.0 and 0.0 <= p <= 1.0 and n >= 0):
        raise ValueError(f"binomial quantile needs 0 < q < 1, 0 <= p <= 1 and n >= 0, got q={q}, p={p}, n={n}")
    lo, hi = -1, n                  # P(X <= lo) < q (P(X <= -1) = 0), P(X <= hi) = 1 >= q
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if bdtr(mid, n, p) >= q:
            hi = mid
        else:
            lo = mid
    return hi


def clopper_pearson(k, n, level: float = 0.99):
    """Two-sided exact binomial interval for ``k`` successes in ``n`` trials.

    Returns ``(lo, hi)`` arrays (scalars for scalar input).
    """
    from scipy.special import betaincinv  # deferred: the scenario loader uses this module, and needs no scipy

    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    a = 1.0 - level
    with np.errstate(invalid="ignore", divide="ignore"):
        lo = np.where(k > 0, betaincinv(k, n - k + 1, a / 2), 0.0)          # Beta(k, n - k + 1) quantile
        hi = np.where(k < n, betaincinv(k + 1, n - k, 1 - a / 2), 1.0)
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


class Verdict(str, Enum):
    """The three verdicts on a rate that must not exceed a bound."""

    HOLDS = "holds"
    VIOLATED = "violated"
    INCONCLUSIVE = "inconclusive"

    def __str__(self) -> str:
        return self.value


# ------------------------------------------------------------------ vocabulary
# The words every output (the terminal, REPORT.md, the Python summary) uses, defined once.
#: A verdict on a guarantee (the false-alarm bound of Theorem 5.2, the miss bound
#: at >= 1 x MDF of Theorem 5.3): the values of :class:`Verdict`.
VERDICT_WORDS = tuple(v.value for v in Verdict)
#: A *finding*: where the rate of a detector without a guarantee (the comparison
#: methods, a set made for another window) lies against a bound, by the same
#: interval rule as :func:`verdict_of`.  Not a verdict: it never enters the counts
#: or the exit status.  ``{bound}`` is the bound's name (alpha, beta).
FINDING_WORDS = {Verdict.HOLDS: "below {bound}", Verdict.VIOLATED: "above {bound}",
                 Verdict.INCONCLUSIVE: "CI contains {bound}"}
#: What a row of the verdict table is: a verdict on a guarantee, a finding, or a
#: part of the paper's comparison claim (its own three-way verdict, or ``not claimed``).
GUARANTEE, FINDING, CLAIM = "guarantee", "finding", "paper claim"
#: The word of a claim part that the paper does not make for the system (measured, not judged).
NOT_CLAIMED = "not claimed"
#: The word of a guarantee check that is not made (a fault still in its transient at ``K``).
NOT_JUDGED = "not judged"


def finding_word(verdict, bound: str = "alpha") -> str:
    """The finding (:data:`FINDING_WORDS`) for the interval rule's ``verdict``.

    Examples
    --------
    >>> finding_word("holds"), finding_word(Verdict.INCONCLUSIVE, "beta")
    ('below alpha', 'CI contains beta')
    """
    return FINDING_WORDS[Verdict(str(getattr(verdict, "value", verdict)))].format(bound=bound)


def finding_words(bound: str = "alpha") -> tuple[str, ...]:
    """Every finding word against ``bound``."""
    return tuple(w.format(bound=bound) for w in FINDING_WORDS.values())


@dataclass(frozen=True)
class RateCheck:
    """A failure rate against its bound, with the interval that decides it.

    ``runs_to_decide`` is the number of runs that would decide an
    ``inconclusive`` verdict if the observed rate stayed the same (with zero
    failures: if none occurred); ``None`` when decided, or when the observed
    rate equals the bound (no number of runs decides it).
    """

    failures: int
    runs: int
    rate: float
    ci_low: float
    ci_high: float
    level: float
    bound: float
    verdict: Verdict
    runs_to_decide: int | None = None

    def as_dict(self) -> dict:
        """The check as a plain dict (the verdict as its string value)."""
        return {"failures": self.failures, "runs": self.runs, "rate": self.rate, "ci_low": self.ci_low,
                "ci_high": self.ci_high, "level": self.level, "bound": self.bound, "verdict": self.verdict.value,
                "runs_to_decide": self.runs_to_decide}


def verdict_of(ci_low: float, ci_high: float, bound: float) -> Verdict:
    """The verdict rule: holds if ``ci_high <= bound``, violated if ``ci_low > bound``."""
    if ci_high <= bound:
        return Verdict.HOLDS
    if ci_low > bound:
        return Verdict.VIOLATED
    return Verdict.INCONCLUSIVE


def runs_to_decide(failures: int, runs: int, bound: float, level: float, cap: int = 10**13) -> int | None:
    """Smallest number of runs whose interval decides the verdict when the rate
    stays at ``failures / runs`` (``None`` if the rate equals the bound or more
    than ``cap`` runs are needed)."""
    rate = failures / runs if runs > 0 else 0.0
    if rate == bound:
        return None

    def decided(n: int) -> bool:
        lo, hi = clopper_pearson(round(rate * n), n, level)
        return verdict_of(lo, hi, bound) is not Verdict.INCONCLUSIVE

    if rate == 0.0:                     # closed form: 1 - (a/2)^(1/n) <= bound
        n = math.ceil(math.log((1.0 - level) / 2.0) / math.log1p(-bound)) if bound > 0 else None
        while n is not None and n > 1 and decided(n - 1):
            n -= 1
        return n
    hi = max(1, runs)
    while not decided(hi):
        hi *= 2
        if hi > cap:
            return None
    lo = hi // 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if decided(mid) else (mid, hi)
    return hi


def check_rate(failures: int, runs: int, bound: float, level: float = 0.99) -> RateCheck:
    """The verdict on a failure rate that must stay at or below ``bound``.

    Examples
    --------
    >>> check_rate(0, 50, 0.05).verdict          # too few runs to show anything
    <Verdict.INCONCLUSIVE: 'inconclusive'>
    >>> check_rate(0, 50, 0.05).runs_to_decide
    104
    >>> check_rate(30, 100, 0.05).verdict
    <Verdict.VIOLATED: 'violated'>
    """
    failures, runs = int(failures), int(runs)
    lo, hi = clopper_pearson(failures, runs, level)
    v = verdict_of(lo, hi, bound)
    need = runs_to_decide(failures, runs, bound, level) if v is Verdict.INCONCLUSIVE else None
    return RateCheck(failures, runs, failures / runs, float(lo), float(hi), level, float(bound), v, need)


def combine(*verdicts: Verdict) -> Verdict:
    """The verdict on several claims made together: ``violated`` if any is,
    ``holds`` if all hold, ``inconclusive`` otherwise."""
    vs = [Verdict(v) for v in verdicts]
    if Verdict.VIOLATED in vs:
        return Verdict.VIOLATED
    if all(v is Verdict.HOLDS for v in vs):
        return Verdict.HOLDS
    return Verdict.INCONCLUSIVE


@dataclass(frozen=True)
class GroupCheck:
    """The verdict on a family of rates (one per group), each at the
    Bonferroni-adjusted level ``1 - (1 - level) / groups``.

    ``verdict``: ``holds`` when every group's upper end is at or below the bound
    (the largest upper end, that of ``worst``, decides it), ``violated`` when some
    group's lower end is above it, ``inconclusive`` otherwise.  ``worst`` is the
    group that decides the verdict: the one with the highest lower end among the
    violated groups, or else the one with the highest upper end (not the highest
    rate: a small group with a high rate can have a lower upper end than a large
    group with a slightly lower rate).  ``index`` is its position.

    ``max_rate`` is the largest observed group rate and ``[max_ci_low, max_ci_high]``
    a simultaneous interval at ``level`` for the largest true group rate: all the
    Bonferroni intervals hold together with probability ``>= level``, and then
    ``max lo <= max p <= max hi``.  The verdict is that interval's, against the bound.
    """

    worst: RateCheck
    index: int
    groups: int
    level: float
    verdict: Verdict
    violated_groups: int
    max_rate: float = math.nan
    max_ci_low: float = math.nan
    max_ci_high: float = math.nan


def check_groups(failures, runs, bound: float, level: float = 0.99) -> GroupCheck:
    """Bonferroni-grouped verdict on per-group failure counts (groups with no runs are ignored).

    Examples
    --------
    >>> g = check_groups([0, 5, 1], [400, 400, 100], 0.05)   # rates 0, 0.0125, 0.01
    >>> g.verdict, g.index, g.groups                          # the 100-run group has the highest upper end
    (<Verdict.INCONCLUSIVE: 'inconclusive'>, 2, 3)
    """
    failures = np.asarray(failures, dtype=np.int64)
    runs = np.asarray(runs, dtype=np.int64)
    keep = np.flatnonzero(runs > 0)
    if keep.size == 0:
        raise ValueError("check_groups needs at least one group with runs")
    n_groups = int(keep.size)
    each = 1.0 - (1.0 - level) / n_groups
    lo, hi = clopper_pearson(failures[keep], runs[keep], each)
    lo, hi = np.atleast_1d(lo), np.atleast_1d(hi)
    bad = np.flatnonzero(lo > bound)
    j = int(bad[np.argmax(lo[bad])]) if bad.size else int(np.argmax(hi))
    worst = check_rate(int(failures[keep[j]]), int(runs[keep[j]]), bound, each)
    verdict = Verdict.VIOLATED if bad.size else (Verdict.HOLDS if hi.max() <= bound else Verdict.INCONCLUSIVE)
    rates = failures[keep] / runs[keep]
    return GroupCheck(worst, int(keep[j]), n_groups, each, verdict, int(bad.size), float(rates.max()),
                      float(lo.max()), float(hi.max()))


#: ``--runs auto`` / ``runs = "auto"``: runs of the first round, and the default cap.
AUTO_FIRST_RUNS = 1000
AUTO_MAX_RUNS = 128_000


@dataclass(frozen=True)
class Looks:
    """The sample sizes at which a sequential check looks at its counts, and the
    level of every look.

    The totals double from ``first`` until ``cap`` (the last look is at ``cap``).
    The error is spent evenly over the known number of looks (Bonferroni): every
    interval is at level ``1 - (1 - level) / looks``, so that the probability that
    any look gives a wrong ``holds`` or ``violated`` is at most ``1 - level``
    whatever the stopping rule.  A fixed number of runs is one look at ``level``.

    Examples
    --------
    >>> Looks.doubling(1000, 10000, 0.99).totals
    (1000, 2000, 4000, 8000, 10000)
    >>> round(Looks.doubling(1000, 10000, 0.99).look_level, 6)
    0.998
    """

    totals: tuple[int, ...]
    level: float

    @classmethod
    def fixed(cls, runs: int, level: float) -> "Looks":
        """A single look at ``runs`` runs, at ``level``."""
        return cls((int(runs),), level)

    @classmethod
    def doubling(cls, first: int, cap: int, level: float) -> "Looks":
        """Looks at ``first``, doubling until ``cap`` (the last look is at ``cap``).

        Raises :class:`ValueError` unless ``1 <= first <= cap``."""
        first, cap = int(first), int(cap)
        if first < 1 or cap < first:
            raise ValueError(f"doubling looks need 1 <= first <= cap, got first {first}, cap {cap}")
        totals = [first]
        while totals[-1] < cap:
            totals.append(min(2 * totals[-1], cap))
        return cls(tuple(totals), level)

    @property
    def count(self) -> int:
        """Number of looks."""
        return len(self.totals)

    @property
    def look_level(self) -> float:
        """Confidence level of every look's interval, ``1 - (1 - level) / count`` (Bonferroni)."""
        return 1.0 - (1.0 - self.level) / len(self.totals)

    @property
    def sequential(self) -> bool:
        """Whether there is more than one look."""
        return len(self.totals) > 1

    def describe(self) -> str:
        """The intervals in words: ``"99% Clopper-Pearson"``, or with several looks
        ``"99.875% Clopper-Pearson per look (99% over 8 looks)"``.

        Examples
        --------
        >>> Looks.fixed(1000, 0.99).describe()
        '99% Clopper-Pearson'
        >>> Looks.doubling(1000, 128000, 0.99).describe()
        '99.875% Clopper-Pearson per look (99% over 8 looks)'
        """
        if not self.sequential:
            return f"{percent(self.level)} Clopper-Pearson"
        return f"{percent(self.look_level)} Clopper-Pearson per look ({percent(self.level)} over {self.count} looks)"


def interval_words(options) -> str:
    """How the intervals of a study with these options were made, in words
    (:meth:`Looks.describe`; options without looks are one look at ``options.level``)."""
    looks = getattr(options, "looks", None)
    return looks.describe() if looks is not None else f"{percent(options.level)} Clopper-Pearson"


def interval_level(options) -> float:
    """The level of each interval of a study with these options (per look under ``--runs auto``)."""
    looks = getattr(options, "looks", None)
    return looks.look_level if looks is not None else float(options.level)


def per_step_table(c, level: float, onset: int, **tags) -> "pd.DataFrame":
    """Alarm rate at every step with its interval (``rate, ci_low, ci_high, level``)."""
    import pandas as pd  # deferred: the scenario loader uses this module, and needs no pandas

    K = c.alarms.size
    lo, hi = clopper_pearson(c.alarms, c.runs, level)
    steps = np.arange(1, K + 1)
    return pd.DataFrame({**tags, "k": steps, "phase": np.where(steps > onset, "faulty", "healthy"),
                         "alarms": c.alarms, "runs": c.runs, "rate": c.alarms / c.runs, "ci_low": lo,
                         "ci_high": hi, "level": level})


def steady_rate(c, level: float) -> dict:
    """Alarm rate at the evaluation step ``K`` (one independent sample per run),
    with its interval as ``lo`` and ``upper`` (the keys of the comparison tables;
    the study tables use :func:`check_rate`)."""
    k = int(c.alarms[-1])
    lo, hi = clopper_pearson(k, c.runs, level)
    return {"alarms": k, "runs": c.runs, "rate": k / c.runs, "lo": lo, "upper": hi}


def delay_summary(c, onset: int) -> dict:
    """First-detection delay ``k - onset`` (steps after the onset, >= 1)."""
    hist = c.first_detection
    never = int(hist[-1])
    delays = np.arange(1, hist.size)                 # index j -> delay j + 1
    det = hist[:-1]
    n_det = int(det.sum())
    out = {"detected_runs": n_det, "never_detected_fraction": never / c.runs}
    if n_det == 0:
        return out | {"mean_delay": np.nan, "median_delay": np.nan, "q10_delay": np.nan, "q90_delay": np.nan}
    cdf = np.cumsum(det) / n_det
    q = lambda p: float(delays[np.searchsorted(cdf, p)])  # noqa: E731
    return out | {"mean_delay": float((delays * det).sum() / n_det), "median_delay": q(0.5),
                  "q10_delay": q(0.1), "q90_delay": q(0.9)}


def miss_windows(alarms, runs: int, onset: int, alpha: float, level: float = 0.99) -> list[dict]:
    """The windows of consecutive faulty steps (``k > onset``) at which a fault
    is missed more often than ``alpha``, decisively: the lower end of the miss
    rate's Clopper-Pearson interval exceeds ``alpha``.  The intervals are at level
    ``1 - (1 - level) / n`` over the ``n`` faulty steps (Bonferroni), so a window
    found is not an artefact of looking at many steps.

    ``alarms[k - 1]`` counts the runs alarmed at step ``k``.  Each window: ``k_first``,
    ``k_last``, ``d_first``, ``d_last`` (``d = k - onset``), ``steps`` and the largest
    miss rate in it with its interval.  Theorem 5.3's MDF is a steady-state bound;
    in the fault's transient the MDF within d steps (:mod:`fdsim.analysis.transient`)
    is the one that applies, and a window found here is where it exceeds the
    steady MDF."""
    alarms = np.asarray(alarms, dtype=float)
    n = alarms.size - onset
    if n <= 0:
        return []
    step_level = 1.0 - (1.0 - level) / n
    misses = runs - alarms[onset:]
    lo, hi = clopper_pearson(misses, runs, step_level)
    bad = np.atleast_1d(lo) > alpha
    out = []
    j = 0
    while j < n:
        if not bad[j]:
            j += 1
            continue
        e = j
        while e + 1 < n and bad[e + 1]:
            e += 1
        w = j + int(np.argmax(misses[j:e + 1]))
        out.append({"k_first": onset + j + 1, "k_last": onset + e + 1, "d_first": j + 1, "d_last": e + 1,
                    "steps": e - j + 1, "max_miss_rate": float(misses[w] / runs), "max_miss_ci_low": float(lo[w]),
                    "max_miss_ci_high": float(hi[w]), "level": step_level})
        j = e + 1
    return out


def isolation_summary(c) -> dict:
    """Isolation delay after the onset (in steps, >= 1): runs isolated, mean and median delay.

    The delays are ``NaN`` when no run isolated the fault."""
    hist = c.first_isolation
    det = hist[:-1]
    n = int(det.sum())
    delays = np.arange(1, hist.size)
    if n == 0:
        return {"isolated_runs": 0, "mean_isolation_delay": np.nan, "median_isolation_delay": np.nan}
    cdf = np.cumsum(det) / n
    return {"isolated_runs": n, "mean_isolation_delay": float((delays * det).sum() / n),
            "median_isolation_delay": float(delays[np.searchsorted(cdf, 0.5)])}


@dataclass(frozen=True)
class Elimination:
    """Successive elimination of worst-case target vertices: the plan of the rounds.

    The target vertices are split into ``arms`` of neighbouring vertices
    (``edges[a]`` to ``edges[a + 1] - 1``; one vertex each when the budget allows
    ``min_runs`` runs per vertex), and an arm's runs cycle through its vertices.
    Round 1 (the screening round) gives every arm ``schedule[0]`` runs; after
    round ``j`` an arm is dropped when its upper bound falls below the largest
    lower bound (the leader's), and round ``j + 1`` brings every surviving arm to
    ``schedule[j]`` runs (the schedule doubles; when the screening round had to
    be enlarged to reach every vertex, it first halves down from every arm's even
    share ``budget / arms``, so that with nothing dropped the rounds spend the
    whole budget).  The rounds stop when the next
    one would exceed the ``budget`` of runs, when one is decided, or after the
    last round of the schedule.

    Why the interval is valid.  Every interval (Clopper-Pearson on counts, or the
    empirical-Bernstein interval of importance sampling) is one at
    ``each = 1 - (1 - level) / (arms * rounds)`` on an arm's first ``schedule[j]``
    runs.  The schedule is fixed before any run (it depends on the budget and the
    number of vertices only) and an arm's runs are a fixed stream (round ``j``
    draws from its own seed), so the ``arms * rounds`` intervals are fixed
    random variables, whether or not the data let the procedure reach them; the
    data decide only which of them are looked at.  By the union bound, all of
    them cover their arm's rate at once with probability at least ``level``.  On
    that event an arm is never dropped wrongly (a dropped arm has
    ``p_a <= hi_a < lo_leader <= p_leader``, so the worst arm is never dropped), and
    with every arm's last interval ``[lo_a, hi_a]`` (on its counts when it was
    dropped, or at the end)

        max_a lo_a  <=  max_a p_a  <=  max_a hi_a,

    the headline interval for the largest arm rate (:meth:`headline`).  The runs
    of one round are independent (each vertex's runs and the arms' runs alike):
    each arm's interval needs no more, and the screening round, which gives every
    arm the same number of runs, gives the pooled average over the arms a plain
    binomial count.

    With ``pooled`` the average over the arms is one more interval in every round
    (on the rounds before the first drop, where every arm has the same runs), so
    ``each = 1 - (1 - level) / ((arms + 1) * rounds)``; the average is at most the
    largest arm rate, so its lower end is a lower end for the maximum too
    (:meth:`decide`'s ``floor``).  The rare-event estimator uses it: the
    empirical-Bernstein interval of one arm pays ``b / n`` for its own runs, and
    the average over every run can show a violation that no single arm can.

    Examples
    --------
    >>> e = Elimination.make(12, 48000, 0.99)
    >>> e.arms, e.schedule, e.rounds
    (12, (1000, 2000, 4000, 8000, 16000, 32000), 6)
    """

    edges: tuple[int, ...]
    schedule: tuple[int, ...]
    budget: int
    level: float
    #: Whether the average over the arms is bounded too, in every round, as one more arm:
    #: a lower bound for the largest rate (:meth:`decide`'s ``floor``).
    pooled: bool = False

    @staticmethod
    def _edges(n_vertices: int, budget: int, min_runs: int) -> tuple[int, ...]:
        """Arm edges: ``min(n_vertices, budget // min_runs)`` arms (at least one) of neighbouring vertices."""
        n_vertices, budget = int(n_vertices), int(budget)
        if n_vertices < 1 or budget < 1:
            raise ValueError(f"elimination needs vertices and runs, got {n_vertices} vertices, {budget} runs")
        arms = int(max(1, min(n_vertices, budget // min_runs)))
        return tuple(int(e) for e in np.linspace(0, n_vertices, arms + 1).astype(int))

    @classmethod
    def make(cls, n_vertices: int, budget: int, level: float, first: int | None = None,
             min_runs: int = 1000, pooled: bool = False) -> "Elimination":
        """The plan for ``n_vertices`` targets and a ``budget`` of runs: ``min(n_vertices,
        budget // min_runs)`` arms (at least one), a screening round of ``first`` runs
        (default a quarter of the budget: with no vertex dropped, three rounds
        give every arm ``budget / arms`` runs, as spreading the runs evenly would;
        at least one run per vertex when the budget allows).  A single arm, with no
        ``first``, gets one round of the whole budget (there is nothing to drop)."""
        edges = cls._edges(n_vertices, budget, min_runs)
        n_vertices, budget = int(n_vertices), int(budget)
        arms = len(edges) - 1
        if arms == 1 and first is None:
            return cls(edges, (budget,), budget, float(level), pooled)   # nothing to drop: one look at every run
        first = budget // 4 if first is None else min(int(first), budget)
        size = -(-n_vertices // arms)           # the screening round reaches every vertex when it can
        m = max(1, first // arms, size if arms * size <= budget else 1)
        schedule = [m]
        if m > first // arms:
            # The screening round was enlarged to reach every vertex: doubling from it would
            # overshoot every arm's even share and leave up to a third of the budget unspent
            # when nothing is dropped, so the rounds halve down from that share to it instead.
            full = max(m, budget // arms)
            schedule = [full]
            while schedule[-1] // 2 >= m:
                schedule.append(schedule[-1] // 2)
            if schedule[-1] > m:
                schedule.append(m)
            schedule.reverse()
        while 2 * schedule[-1] <= budget:
            schedule.append(2 * schedule[-1])
        return cls(edges, tuple(schedule), budget, float(level), pooled)

    @classmethod
    def single(cls, n_vertices: int, runs: int, level: float, min_runs: int = 1000,
               pooled: bool = False) -> "Elimination":
        """One look at ``runs`` runs spread over the arms (no round, nothing dropped): every
        arm's interval at ``1 - (1 - level) / arms``, the Bonferroni check over the groups."""
        edges = cls._edges(n_vertices, runs, min_runs)
        return cls(edges, (max(1, int(runs) // (len(edges) - 1)),), int(runs), float(level), pooled)

    @property
    def arms(self) -> int:
        """Number of arms (groups of neighbouring vertices)."""
        return len(self.edges) - 1

    @property
    def rounds(self) -> int:
        """Number of rounds of the schedule (the Bonferroni count is ``(arms + pooled) * rounds``)."""
        return len(self.schedule)

    @property
    def each(self) -> float:
        """The level of every arm's interval, ``1 - (1 - level) / ((arms + pooled) * rounds)``
        (a single arm is its own average: no interval more)."""
        return 1.0 - (1.0 - self.level) / ((self.arms + int(self.pooled and self.arms > 1)) * self.rounds)

    def round_cost(self, j: int, survivors) -> int:
        """Runs of round ``j`` (0-based) for the surviving arms."""
        prev = self.schedule[j - 1] if j else 0
        return len(survivors) * (self.schedule[j] - prev)

    def vertex_of_run(self, j: int, survivors) -> np.ndarray:
        """The target vertex of every run of round ``j``: each surviving arm's new
        runs in turn, cycling through the arm's vertices from where it stopped."""
        prev = self.schedule[j - 1] if j else 0
        k = np.arange(prev, self.schedule[j])
        return np.concatenate([self.edges[a] + k % (self.edges[a + 1] - self.edges[a]) for a in survivors])

    def arm_sums(self, *per_vertex) -> tuple[np.ndarray, ...]:
        """Every per-vertex array summed over the vertices of each arm."""
        e = list(self.edges[:-1])
        return tuple(np.add.reduceat(np.asarray(x), e) for x in per_vertex)

    def arm_counts(self, vertex_alarms, vertex_runs) -> tuple[np.ndarray, np.ndarray]:
        """Alarms and runs of every arm, from the per-vertex counts."""
        return self.arm_sums(np.asarray(vertex_alarms, dtype=np.int64), np.asarray(vertex_runs, dtype=np.int64))

    def bounds(self, vertex_alarms, vertex_runs) -> tuple[np.ndarray, np.ndarray]:
        """Every arm's Clopper-Pearson interval at :attr:`each` (``[0, 1]`` for an arm without runs)."""
        a, n = self.arm_counts(vertex_alarms, vertex_runs)
        lo, hi = clopper_pearson(a, np.maximum(n, 1), self.each)
        lo, hi = np.atleast_1d(lo).astype(float), np.atleast_1d(hi).astype(float)
        lo[n == 0], hi[n == 0] = 0.0, 1.0
        return lo, hi

    @staticmethod
    def keep(lo, hi, alive) -> list[int]:
        """The arms of ``alive`` whose upper bound is not below the leader's lower bound."""
        lead = max(lo[a] for a in alive)
        return [a for a in alive if hi[a] >= lead]

    def run(self, sample, decided=None, stop=None, bounds=None) -> dict:
        """Run the rounds.  ``sample(j, vertex_of_run)`` simulates round ``j`` and
        returns the per-vertex statistics (by default ``(alarms, runs)``) of the
        detector that steers the elimination, so far (all rounds up to ``j``);
        ``bounds(*statistics)`` gives every arm's interval at :attr:`each` (default
        :meth:`bounds`, Clopper-Pearson on counts; importance sampling passes its
        own); ``decided(*statistics)`` stops after a decided round, ``stop(j, cost)``
        before round ``j`` of ``cost`` runs (a time budget).
        Returns ``rounds`` (taken), ``runs``, ``survivors`` (arms) and
        ``dropped_after`` (per arm: the round after which it was dropped, or ``None``)."""
        bounds = self.bounds if bounds is None else bounds
        alive = list(range(self.arms))
        dropped: list[int | None] = [None] * self.arms
        used = taken = 0
        for j in range(self.rounds):
            cost = self.round_cost(j, alive)
            if j and (used + cost > self.budget or (stop is not None and stop(j, cost))):
                break
            stats = sample(j, self.vertex_of_run(j, alive))
            used += cost
            taken = j + 1
            if decided is not None and decided(*stats):
                break
            keep = self.keep(*bounds(*stats), alive)
            for a in alive:
                if a not in keep:
                    dropped[a] = j + 1
            alive = keep
        return {"rounds": taken, "runs": used, "survivors": alive, "dropped_after": dropped}

    @staticmethod
    def decide(lo, hi, bound: float, floor: float = 0.0) -> dict:
        """The simultaneous interval ``[max(max_a lo_a, floor), max_a hi_a]`` for the largest
        arm rate from every arm's last interval (``floor``: the lower end of the average
        over the arms, with :attr:`pooled`; the average is at most the largest), its
        verdict against ``bound``, ``lead`` (the arm with the largest lower bound) and
        ``index`` (the arm that decides: the leader when violated, else the arm with
        the largest upper bound)."""
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        lead = int(np.argmax(lo))
        low = max(float(lo.max()), float(floor))
        verdict = verdict_of(low, float(hi.max()), bound)
        j = lead if verdict is Verdict.VIOLATED else int(np.argmax(hi))
        return {"index": j, "lead": lead, "verdict": verdict, "violated_groups": int(np.sum(lo > bound)),
                "max_ci_low": low, "max_ci_high": float(hi.max())}

    def headline(self, vertex_alarms, vertex_runs, bound: float) -> dict:
        """The simultaneous interval for the largest arm rate and its verdict against ``bound``:
        ``max_ci_low = max_a lo_a``, ``max_ci_high = max_a hi_a`` (every arm at its last
        counts), ``max_rate`` the rate of the leader (the arm with the largest lower
        bound); ``holds`` when ``max_ci_high <= bound``, ``violated`` when ``max_ci_low > bound``.

        Examples
        --------
        >>> e = Elimination.make(2, 4000, 0.99)
        >>> h = e.headline([10, 90], [1000, 1000], 0.05)
        >>> h["verdict"].value, h["index"], round(h["max_rate"], 3)
        ('violated', 1, 0.09)
        """
        a, n = self.arm_counts(vertex_alarms, vertex_runs)
        d = self.decide(*self.bounds(vertex_alarms, vertex_runs), bound)
        j, lead = d.pop("index"), d.pop("lead")
        worst = check_rate(int(a[j]), max(int(n[j]), 1), bound, self.each)
        return {"index": j, "worst": worst, **d, "max_rate": float(a[lead] / max(n[lead], 1))}


def headline_name(worst: dict | None) -> str:
    """What the headline rate of a false-alarm row is: ``pooled`` (every run), or under the
    adversary the ``worst vertex`` (the ``worst vertex group`` when vertices share a group)."""
    if worst is None:
        return "pooled"
    return "worst vertex" if worst["vertices_per_group"] == 1 else "worst vertex group"


def elimination_outcome(elimination: Elimination, vertex_runs, directions, decision: dict, worst: dict,
                        max_rate: float, rounds: dict | None = None) -> dict:
    """The record of a worst vertex found by ``elimination``, whatever the intervals:
    ``decision`` from :meth:`Elimination.decide`, ``worst`` the deciding arm's
    ``alarms, runs, rate, ci_low, ci_high, level, runs_to_decide`` (its own runs),
    ``max_rate`` the leader's rate, ``rounds`` what :meth:`Elimination.run` returned."""
    vertex_runs = np.asarray(vertex_runs)
    n_v = vertex_runs.size
    j0, j1 = elimination.edges[decision["index"]], elimination.edges[decision["index"] + 1]
    (arm_runs,) = elimination.arm_sums(vertex_runs)
    survivors = list(range(elimination.arms)) if rounds is None else list(rounds["survivors"])
    need = worst["runs_to_decide"]
    return {"vertices_from": j0, "vertices_to": j1 - 1,
            "direction": None if directions is None else [float(v) for v in directions[:, (j0 + j1 - 1) // 2]],
            "alarms": worst["alarms"], "runs": worst["runs"], "rate": worst["rate"], "ci_low": worst["ci_low"],
            "ci_high": worst["ci_high"], "level": worst["level"], "verdict": decision["verdict"].value,
            "violated_groups": decision["violated_groups"],
            # about the runs of the whole configuration (the deciding arm among the survivors)
            "runs_to_decide": (math.ceil(need * max(1, len(survivors)))
                               if decision["verdict"] is Verdict.INCONCLUSIVE and need is not None else None),
            "groups": elimination.arms, "vertices_covered": int(np.count_nonzero(vertex_runs)), "vertices": n_v,
            "max_rate": float(max_rate), "max_ci_low": decision["max_ci_low"], "max_ci_high": decision["max_ci_high"],
            "simultaneous_level": elimination.level,
            "vertices_per_group": int(math.ceil(n_v / elimination.arms)),
            "rounds": None if rounds is None else rounds["rounds"], "survivors": survivors,
            "group_runs": [int(x) for x in arm_runs]}


def worst_vertex(c, directions: np.ndarray | None, elimination: Elimination | None, bound: float,
                 rounds: dict | None = None) -> dict | None:
    """The verdict on the worst-case targets' false-alarm rate at step K, from the
    per-vertex counts of the rounds of ``elimination`` (:class:`Elimination`):
    the headline is a simultaneous interval, at ``elimination.level``, for the
    largest rate over the arms (groups of neighbouring vertices; single
    vertices when the budget allows), and the arm reported is the one that
    decides the verdict (picked by its upper end, or its lower end when violated).
    ``rounds``: what :meth:`Elimination.run` returned (rounds, survivors)."""
    if elimination is None or directions is None or c.vertex_runs.size == 0 or c.vertex_runs.sum() == 0:
        return None
    h = elimination.headline(c.vertex_alarms, c.vertex_runs, bound)
    w = h["worst"]
    worst = {"alarms": w.failures, "runs": w.runs, "rate": w.rate, "ci_low": w.ci_low, "ci_high": w.ci_high,
             "level": w.level, "runs_to_decide": w.runs_to_decide}
    return elimination_outcome(elimination, c.vertex_runs, directions, h, worst, h["max_rate"], rounds)


@dataclass(frozen=True)
class ARL0:
    """Mean steps to the first false alarm from windows censored at ``T`` steps.

    Each run is observed until its first alarm or the end of the window; with a
    constant per-step hazard ``p`` the first alarm is geometric, and the MLE
    under censoring is ``p = alarms / exposure`` (``exposure``: the steps observed,
    the censored runs counting ``T`` each), so ``arl0 = exposure / alarms``.  The
    interval treats ``alarms`` as Poisson in ``exposure`` (the exact chi-square
    interval, at ``level``): ``[2 S / chi2(1 - a/2; 2D + 2), 2 S / chi2(a/2; 2D)]``;
    no alarm gives ``arl0 = inf`` and only the lower end (a lower bound).  The
    hazard is constant for a stationary, weakly correlated residual; a persistence
    rule cannot alarm in its first ``m - 1`` steps, which the estimate ignores.
    """

    arl0: float
    ci_low: float
    ci_high: float
    alarms: int
    exposure: int
    censored: int
    level: float


def arl0_censored(first_alarm, level: float = 0.99) -> ARL0:
    """:class:`ARL0` from the histogram of first alarms: ``first_alarm[j]`` runs with
    their first alarm at step ``j + 1``, the last entry the runs without one (censored
    at ``T = len(first_alarm) - 1``).

    Examples
    --------
    >>> a = arl0_censored([10, 10, 80])        # T = 2: 20 alarms in 10 + 20 + 160 steps
    >>> a.arl0, a.censored
    (9.5, 80)
    """
    h = np.asarray(first_alarm, dtype=np.int64)
    T = h.size - 1
    alarms = int(h[:-1].sum())
    exposure = int((np.arange(1, T + 1) * h[:-1]).sum() + T * h[-1])
    from scipy.special import gammaincinv  # deferred: the scenario loader uses this module, and needs no scipy

    a = 1.0 - level
    # The exact Poisson interval: chi2.ppf(q, 2n) / 2 = gammaincinv(n, q).
    hi_rate = gammaincinv(alarms + 1, 1.0 - a / 2) / exposure
    lo_rate = gammaincinv(alarms, a / 2) / exposure if alarms > 0 else 0.0
    arl = exposure / alarms if alarms > 0 else math.inf
    return ARL0(float(arl), float(1.0 / hi_rate), float(1.0 / lo_rate) if lo_rate > 0 else math.inf, alarms,
                exposure, int(h[-1]), float(level))
