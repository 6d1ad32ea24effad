"""The comparison claim of Section 6.2, part by part, as data.

The paper says of its method against the bounded-only method of Tan, Olaru,
Roman and Xu (2019): "There are smaller values of MDF ... The current method
also has a shorter time delay for FD and fault isolation (FI)."  That is three
claims, and each gets its own three-way verdict (:class:`fdsim.stats.Verdict`):

``mdf``
    every hybrid MDF is smaller than the bounded-only MDF of the same fault.
    A computed comparison, one :class:`MdfCheck` per fault: ``holds`` when
    ``hybrid < bounded (1 - rtol)``, ``violated`` when
    ``hybrid > bounded (1 + rtol)``, ``inconclusive`` in between (equal at the
    precision of the mRPI approximation) or when an MDF is not finite.
``detection`` and ``isolation``
    the hybrid detector alarms (isolates) earlier.  Judged on the paired runs
    of :func:`fdsim.methods.paired.run_comparison`: the same noise and the
    same fault for both methods, each fault at the hybrid and at the
    bounded-only MDF.  One :class:`PairedCheck` per configuration: among the
    runs where the two first-alarm (first-isolation) steps differ, the
    fraction where the hybrid is *later* must stay below 1/2 — a sign test in
    the form of :func:`fdsim.stats.check_rate` (failures = hybrid later,
    runs = discordant runs, bound = 1/2).  ``holds``: significantly faster;
    ``violated``: significantly slower; ``inconclusive``: no significant
    difference, or no discordant run at all (``no_difference``: both methods
    at the same step in every run, e.g. both alarm at the first faulty step).

A part over configurations (faults) is ``violated`` if any configuration is,
``holds`` if none is violated, none is undecided (inconclusive with
discordant runs) and at least one holds, else ``inconclusive``.  The paired
checks of one part are each made at level ``1 - (1 - level) / n`` for ``n``
configurations (Bonferroni), so that the part's verdict has the stated level
jointly.  The whole claim is ``violated`` if any part is, ``holds`` if all do,
``inconclusive`` otherwise; it is always shown with its parts.

Words are produced in one place, :func:`render_claim` (and
:func:`claim_summary` for a one-line form); everything else is data.

References
----------
Section 6.2 and Fig. 8 of the paper; J. Tan, S. Olaru, M. Roman, F. Xu,
"Minimal detectable fault computation for LPV systems via zonotopic invariant
sets" (2019).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import pandas as pd

from fdsim._format import json_value, number
from fdsim.stats import RateCheck, Verdict, check_rate
from fdsim.tolerances import MRPI_RTOL

#: The parts of the claim, in the order the paper states them.
PARTS = ("mdf", "detection", "isolation")
#: What each part says, for the rendered text.
PART_TITLES = {"mdf": "MDF smaller", "detection": "detection faster", "isolation": "isolation faster"}
#: Bound of the sign test: the share of discordant runs in which the hybrid is later.
SIGN_TEST_BOUND = 0.5


@dataclass(frozen=True)
class MdfCheck:
    """Hybrid against bounded-only MDF of one fault (absolute units)."""

    fault: str
    hybrid: float
    bounded: float
    rtol: float
    verdict: Verdict

    @property
    def ratio(self) -> float:
        """Hybrid over bounded-only MDF; NaN when either is not finite or the bounded-only MDF is not positive."""
        ok = math.isfinite(self.hybrid) and math.isfinite(self.bounded) and self.bounded > 0
        return self.hybrid / self.bounded if ok else math.nan

    def as_dict(self) -> dict:
        """JSON-ready form of the check (non-finite values as ``None``)."""
        return {"fault": self.fault, "hybrid": json_value(self.hybrid), "bounded": json_value(self.bounded),
                "ratio": json_value(self.ratio), "rtol": self.rtol, "verdict": self.verdict.value}


def check_mdf(fault: str, hybrid: float, bounded: float, rtol: float = MRPI_RTOL) -> MdfCheck:
    """The MDF part for one fault (see the module docstring)."""
    h, b = float(hybrid), float(bounded)
    if not (math.isfinite(h) and math.isfinite(b)):
        v = Verdict.INCONCLUSIVE
    elif h < b * (1.0 - rtol):
        v = Verdict.HOLDS
    elif h > b * (1.0 + rtol):
        v = Verdict.VIOLATED
    else:
        v = Verdict.INCONCLUSIVE
    return MdfCheck(fault, h, b, float(rtol), v)


@dataclass(frozen=True)
class PairedCheck:
    """Hybrid against bounded-only first-alarm (first-isolation) steps on the
    same runs, one configuration.

    ``earlier``/``later``: runs where the hybrid's step is earlier / later
    (a run where a method never alarms counts as later than any alarm; runs
    where neither does, or both at the same step, are ties).  ``test`` is the
    sign test, ``None`` without discordant runs.
    """

    fault: str
    magnitude_basis: str
    magnitude: float
    runs: int
    earlier: int
    later: int
    level: float
    test: RateCheck | None
    hybrid_mean: float              # mean delay over the runs with an event (steps after the onset)
    bounded_mean: float
    hybrid_fraction: float          # fraction of runs with an event by K
    bounded_fraction: float

    @property
    def no_difference(self) -> bool:
        """No discordant run: both methods at the same step in every run."""
        return self.earlier + self.later == 0

    @property
    def verdict(self) -> Verdict:
        """The sign test's verdict; inconclusive without discordant runs."""
        return Verdict.INCONCLUSIVE if self.test is None else self.test.verdict

    @property
    def runs_to_decide(self) -> int | None:
        """Paired runs that would decide an undecided check at the observed
        shares (the sign test's discordant runs scaled to all runs)."""
        t = self.test
        if t is None or t.runs_to_decide is None:
            return None
        return math.ceil(t.runs_to_decide * self.runs / (self.earlier + self.later))

    @property
    def undecided(self) -> bool:
        """Inconclusive although the methods differ in some runs."""
        return self.verdict is Verdict.INCONCLUSIVE and not self.no_difference

    def as_dict(self) -> dict:
        """JSON-ready form of the check, with the sign test's share of later runs and its interval."""
        t = self.test
        return {"fault": self.fault, "magnitude_basis": self.magnitude_basis, "magnitude": json_value(self.magnitude),
                "runs": self.runs, "hybrid_earlier_runs": self.earlier, "hybrid_later_runs": self.later,
                "level": self.level, "verdict": self.verdict.value, "no_difference": self.no_difference,
                "later_share": None if t is None else json_value(t.rate),
                "later_share_ci_low": None if t is None else json_value(t.ci_low),
                "later_share_ci_high": None if t is None else json_value(t.ci_high),
                "runs_to_decide": self.runs_to_decide,
                "hybrid_mean_delay": json_value(self.hybrid_mean), "bounded_mean_delay": json_value(self.bounded_mean),
                "hybrid_fraction": json_value(self.hybrid_fraction),
                "bounded_fraction": json_value(self.bounded_fraction)}


def check_paired(fault: str, magnitude_basis: str, magnitude: float, runs: int, earlier: int, later: int,
                 level: float, hybrid_mean: float = math.nan, bounded_mean: float = math.nan,
                 hybrid_fraction: float = math.nan, bounded_fraction: float = math.nan) -> PairedCheck:
    """The sign test of one paired configuration (see the module docstring)."""
    earlier, later = int(earlier), int(later)
    test = check_rate(later, earlier + later, SIGN_TEST_BOUND, level) if earlier + later > 0 else None
    return PairedCheck(fault, magnitude_basis, float(magnitude), int(runs), earlier, later, float(level), test,
                       float(hybrid_mean), float(bounded_mean), float(hybrid_fraction), float(bounded_fraction))


@dataclass(frozen=True)
class ClaimPart:
    """One part of the claim: its verdict and the checks that decide it."""

    name: str
    checks: tuple
    verdict: Verdict

    def count(self, verdict: Verdict) -> int:
        """Number of checks of this part with the verdict ``verdict``."""
        return sum(c.verdict is verdict for c in self.checks)

    @property
    def no_difference(self) -> int:
        """Number of checks without a discordant run."""
        return sum(bool(getattr(c, "no_difference", False)) for c in self.checks)

    def as_dict(self) -> dict:
        """JSON-ready form: the part's verdict and every check."""
        return {"verdict": self.verdict.value, "checks": [c.as_dict() for c in self.checks]}


def combine_part(name: str, checks) -> ClaimPart:
    """A part's verdict from its checks (rule in the module docstring)."""
    checks = tuple(checks)
    vs = [c.verdict for c in checks]
    undecided = any(getattr(c, "undecided", c.verdict is Verdict.INCONCLUSIVE) for c in checks)
    if Verdict.VIOLATED in vs:
        v = Verdict.VIOLATED
    elif checks and not undecided and Verdict.HOLDS in vs:
        v = Verdict.HOLDS
    else:
        v = Verdict.INCONCLUSIVE
    return ClaimPart(name, checks, v)


def combine_claim(parts) -> Verdict:
    """The whole claim: violated if any part is, holds if all do."""
    vs = [p.verdict for p in parts]
    if Verdict.VIOLATED in vs:
        return Verdict.VIOLATED
    if vs and all(v is Verdict.HOLDS for v in vs):
        return Verdict.HOLDS
    return Verdict.INCONCLUSIVE


@dataclass(frozen=True)
class Claim:
    """The claim of Section 6.2 on one scenario, part by part.

    ``false_alarm`` (method -> :class:`~fdsim.stats.RateCheck` against alpha)
    and ``own_mdf`` (each method at its own MDF, unpaired, as in Fig. 8) are
    reported beside the verdicts and do not decide them.
    """

    scenario: str
    disturbance: str
    kappa: float
    alpha: float
    level: float
    mdf: ClaimPart
    detection: ClaimPart
    isolation: ClaimPart
    false_alarm: dict = field(default_factory=dict)
    own_mdf: tuple = ()
    isolation_rule: str = "swept"     # the isolation rule of both detectors
    #: The paper states the claim for this system (``[comparison] paper_claim``; Section 6.2
    #: states it for Case II, the vehicle).  Otherwise the parts are measured, not judged.
    claimed: bool = True

    @property
    def parts(self) -> tuple[ClaimPart, ...]:
        """The three parts in the paper's order: MDF, detection, isolation."""
        return (self.mdf, self.detection, self.isolation)

    @property
    def verdict(self) -> Verdict:
        """The verdict of the whole claim, combined from its parts."""
        return combine_claim(self.parts)

    @property
    def statement(self) -> str:
        """The claim and its verdicts as rendered text."""
        return render_claim(self)

    def as_dict(self) -> dict:
        """JSON-ready form: the verdicts, every check and the rendered text."""
        return {"scenario": self.scenario, "disturbance": self.disturbance, "kappa": self.kappa,
                "alpha": self.alpha, "level": self.level, "claimed_by_paper": self.claimed,
                "verdict": self.verdict.value,
                "parts": {p.name: p.as_dict() for p in self.parts},
                "false_alarm": {m: c.as_dict() for m, c in self.false_alarm.items()},
                "own_mdf": [dict(o) for o in self.own_mdf], "statement": render_claim(self)}


# ------------------------------------------------------------ from the table
def _pairs(df: pd.DataFrame, earlier_col: str, later_col: str, mean_col: str, frac_col: str, level: float):
    """Paired checks of every configuration of the comparison table."""
    have = len(df) > 0 and {"hybrid", "bounded"} <= set(df["method"])
    if not have:
        return []
    sub = df[df["method"] == "bounded"]
    n = len(sub)
    lvl = 1.0 - (1.0 - level) / max(n, 1)                 # Bonferroni over the configurations
    out = []
    for _, r in sub.iterrows():
        h = df[(df["method"] == "hybrid") & (df["fault"] == r["fault"]) &
               (df["magnitude_basis"] == r["magnitude_basis"])].iloc[0]
        runs = int(r["runs"])
        fe, fl = float(r[earlier_col]), float(r[later_col])
        # The table stores counts / runs; both NaN when neither method ever isolates (all ties).
        e = int(round(fe * runs)) if math.isfinite(fe) else 0
        l_ = int(round(fl * runs)) if math.isfinite(fl) else 0
        out.append(check_paired(r["fault"], r["magnitude_basis"], float(r["magnitude"]), runs, e, l_, lvl,
                                h[mean_col], r[mean_col], h[frac_col], r[frac_col]))
    return out


def _own_mdf(df: pd.DataFrame) -> tuple[dict, ...]:
    """Hybrid at the hybrid MDF beside bounded at the bounded MDF (as in Fig. 8;
    different magnitudes, so not paired and not part of the verdict)."""
    out = []
    for lab in dict.fromkeys(df["fault"]) if len(df) else []:
        h = df[(df["fault"] == lab) & (df["method"] == "hybrid") & (df["magnitude_basis"] == "hybrid_mdf")]
        b = df[(df["fault"] == lab) & (df["method"] == "bounded") & (df["magnitude_basis"] == "bounded_mdf")]
        if len(h) and len(b):
            h, b = h.iloc[0], b.iloc[0]
            out.append({"fault": lab, "hybrid_mean_delay": json_value(float(h["mean_detection_delay"])),
                        "bounded_mean_delay": json_value(float(b["mean_detection_delay"])),
                        "hybrid_mean_isolation_delay": json_value(float(h["mean_isolation_delay"])),
                        "bounded_mean_isolation_delay": json_value(float(b["mean_isolation_delay"])),
                        "hybrid_isolated_fraction": json_value(float(h["isolated_fraction"])),
                        "bounded_isolated_fraction": json_value(float(b["isolated_fraction"]))})
    return tuple(out)


def paper_claim(df: pd.DataFrame, analysis_hybrid, analysis_bounded, false_alarm: dict | None = None,
                scenario: str = "", level: float = 0.99, disturbance: str = "",
                mdf_rtol: float = MRPI_RTOL, isolation: str = "swept", claimed: bool = True) -> Claim:
    """The claim of Section 6.2 from the comparison table ``df`` (the columns
    of :data:`fdsim.methods.paired.COLUMNS`) and the two analyses.

    ``false_alarm``: method -> :class:`~fdsim.stats.RateCheck` of its steady
    false-alarm rate against alpha (otherwise taken from the table's columns).
    ``isolation``: the isolation rule the detectors used (it words the explanation).
    ``claimed``: whether the paper states the claim for this system (it words the verdicts).
    """
    bo = {f.label: f.mdf for f in analysis_bounded.faults}
    mdf = combine_part("mdf", [check_mdf(f.label, f.mdf, bo.get(f.label, math.nan), mdf_rtol)
                               for f in analysis_hybrid.faults])
    det = combine_part("detection", _pairs(df, "hybrid_earlier_fraction", "hybrid_later_fraction",
                                           "mean_detection_delay", "detected_fraction", level))
    iso = combine_part("isolation", _pairs(df, "hybrid_isolated_earlier_fraction", "hybrid_isolated_later_fraction",
                                           "mean_isolation_delay", "isolated_fraction", level))
    alpha = float(analysis_hybrid.alpha)
    fa = dict(false_alarm or {})
    if not fa and len(df):
        for m, g in df.groupby("method", sort=False):
            r = g.iloc[0]
            runs = int(r["runs"])
            fa[m] = check_rate(int(round(float(r["steady_false_alarm_rate"]) * runs)), runs, alpha, level)
    return Claim(scenario, disturbance, float(analysis_bounded.kappa), alpha, float(level), mdf, det, iso, fa,
                 _own_mdf(df), isolation, bool(claimed))


# ------------------------------------------------------------------- words
def _where(c: PairedCheck) -> str:
    return f"{c.fault} at the {c.magnitude_basis.split('_')[0]} MDF"


def _pct(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{100 * v:.3g}%"


def _paired_counts(p: ClaimPart) -> str:
    n = len(p.checks)
    return (f"faster in {p.count(Verdict.HOLDS)}, slower in {p.count(Verdict.VIOLATED)}, no difference in "
            f"{p.no_difference}, undecided in {sum(c.undecided for c in p.checks)} of {n} paired configurations")


def render_part(claim: Claim, p: ClaimPart) -> str:
    """One line: the part, its verdict and the numbers behind it."""
    head = f"{PART_TITLES[p.name]}: {p.verdict.value}"
    if p.name == "mdf":
        ratios = [c.ratio for c in p.checks if math.isfinite(c.ratio)]
        out = f"{head} (smaller for {p.count(Verdict.HOLDS)} of {len(p.checks)} faults"
        if ratios:
            out += f"; hybrid / bounded-only {min(ratios):.3g} to {max(ratios):.3g}"
        bad = [c.fault for c in p.checks if c.verdict is not Verdict.HOLDS]
        return out + (f"; not smaller: {', '.join(bad)}" if bad else "") + ")"
    if not p.checks:
        return f"{head} (not evaluated: the comparison needs both the hybrid and the bounded-only method)"
    what = "isolated" if p.name == "isolation" else "detected"
    out = f"{head} ({_paired_counts(p)}"
    slow = [c for c in p.checks if c.verdict is Verdict.VIOLATED]
    if slow:
        out += "; slower at " + ", ".join(
            f"{_where(c)} ({what} in {_pct(c.hybrid_fraction)} vs {_pct(c.bounded_fraction)} of runs)" for c in slow)
        if p.name == "isolation" and claim.isolation_rule == "at-mdf" and all(c.magnitude_basis == "bounded_mdf"
                                                                          for c in slow):
            out += ": a fault of the bounded-only MDF's size lies beyond the hybrid faulty sets, which sit at " \
                   "the hybrid's own, smaller MDFs"
    und = [c for c in p.checks if c.undecided]
    if und:
        out += "; undecided at " + ", ".join(
            f"{_where(c)} (about {c.runs_to_decide} runs would decide it)" if c.runs_to_decide else
            f"{_where(c)} (hybrid earlier and later equally often)" for c in und)
    return out + ")"


def render_claim(claim: Claim) -> str:
    """The claim as text: a header line, then one line per part, then the
    false-alarm rates beside it."""
    on = f" on {claim.scenario}" if claim.scenario else ""
    dist = f", disturbance {claim.disturbance}" if claim.disturbance else ""
    lines = [f"Paper claim (Section 6.2){on}, part by part (kappa = {claim.kappa:g}, alpha = {claim.alpha:g}{dist}; "
             f"paired sign tests at joint level {claim.level:g} per part):"]
    if not claim.claimed:
        lines[0] = (f"Paper claim (Section 6.2){on}: {NOT_CLAIMED} (it is stated for Case II, the vehicle); "
                    f"measured part by part all the same (kappa = {claim.kappa:g}, alpha = {claim.alpha:g}{dist}; "
                    f"paired sign tests at joint level {claim.level:g} per part):")
    lines += [f"  {render_part(claim, p)}" for p in claim.parts]
    if claim.own_mdf:
        lines.append("  each method at its own MDF (unpaired, not judged): mean detection delay hybrid vs "
                     "bounded-only " + ", ".join(f"{o['fault']} {number(o['hybrid_mean_delay'], 3)} vs "
                                                 f"{number(o['bounded_mean_delay'], 3)}" for o in claim.own_mdf))
    if claim.false_alarm:
        lines.append("  steady false-alarm rate (not judged here): " + ", ".join(
            f"{m} {number(c.rate, 3)} [{number(c.ci_low, 3)}, {number(c.ci_high, 3)}]"
            for m, c in claim.false_alarm.items()))
    return "\n".join(lines)


def claim_summary(claim: Claim | None) -> str:
    """One line for overview tables: each part's verdict."""
    if claim is None:
        return "-"
    parts = "; ".join(f"{PART_TITLES[p.name]} {p.verdict.value}" for p in claim.parts)
    return parts if claim.claimed else f"{NOT_CLAIMED} (measured: {parts})"


#: How a claim the paper does not make for a system is worded.
NOT_CLAIMED = "not claimed by the paper"
