"""The glossary and the conservatism discussion of ``REPORT.md``.

Every number is read from what ``fdsim reproduce`` computed: the analysis (the
confidence set, the mRPI approximation), the study (the false-alarm rates, the
power curve, the target vertices) and the analyses of the other confidence sets
(:func:`confidence_options`).  Nothing is typed in by hand.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from fdsim._format import number
from fdsim.choices import CONFIDENCE_SETS
from fdsim.report.md import interval, md_table

#: The fraction of the MDF at which the discussion reads the power curve (a fault
#: below its MDF has no guarantee of detection: how often is it detected all the same).
BELOW_MDF = 0.75
#: The hybrid false-alarm rate has slack when even the upper end of its interval
#: under every disturbance model (the adversary included) is at most this fraction of alpha.
SLACK = 0.5


@dataclass(frozen=True)
class ConfidenceOption:
    """One confidence set ``R_g`` of a scenario: its whitened half-width, its
    radius over the paper's, ``P(r_g in R_g)``, the MDFs it gives and, for
    ``calibrated``, the smallest coverage over the vertices of ``R_z``."""

    name: str
    radius: float
    scale: float
    probability: float
    mdf: dict
    min_coverage: float | None = None


def _option(an) -> ConfidenceOption:
    c = an.confidence
    cal = getattr(c, "calibration", None)
    return ConfidenceOption(an.confidence_set, float(c.radius), float(c.scale), float(c.probability),
                            {f.label: float(f.mdf) for f in an.faults},
                            None if cal is None else float(cal.min_coverage))


def confidence_options(sc, analysis) -> list[ConfidenceOption]:
    """Every confidence set of :data:`fdsim.choices.CONFIDENCE_SETS` for ``sc``: the
    scenario's own from ``analysis``, the others analysed here (the calibrated one
    takes seconds on a large ``R_z``)."""
    from fdsim.analysis.core import analyse_scenario  # deferred: only when the report is written

    out = []
    for name in CONFIDENCE_SETS:
        an = analysis if name == analysis.confidence_set else analyse_scenario(replace(sc, confidence_set=name))
        out.append(_option(an))
    return out


def exact_radius(analysis) -> float:
    """The whitened half-width of the eigenbasis box of probability exactly ``1 - alpha``."""
    from fdsim.analysis.gaussian import confidence_radius  # deferred: scipy

    c = analysis.confidence
    return confidence_radius(analysis.alpha, c.rank, analysis.R.dim, "exact-box")


# ------------------------------------------------------------------ glossary
def glossary(results) -> list[str]:
    """``## Glossary``: the terms of the report, then their values per scenario."""
    rows = []
    for r in results:
        an, st = r.analysis, r.study
        c = an.confidence
        verts = max((w["vertices"] for w in getattr(st, "worst_vertices", []) or []), default=None)
        kappa = r.comparison.bounded.kappa if r.comparison is not None else st.options.kappa
        rows.append({"scenario": r.scenario.name, "kappa": number(kappa, 3), "terms": str(an.mrpi.terms),
                     "hd": number(an.mrpi.hausdorff_bound, 3), "verts": "-" if verts is None else str(verts),
                     "set": f"`{an.confidence_set}`", "c": number(c.radius, 4), "rank": str(c.rank),
                     "p": f"{c.probability:.4f}", "exact": number(exact_radius(an), 4),
                     "one": f"{1 - an.alpha:g}"})
    table = md_table(rows, [("scenario", "scenario"), ("kappa", "kappa"), ("terms", "mRPI terms s"),
                            ("hd", "Hausdorff bound of R_z"), ("verts", "target vertices of R_z"),
                            ("set", "confidence set"), ("c", "half-width c"), ("rank", "rank r of Q"),
                            ("p", "P(r_g in R_g)"), ("exact", "c of probability 1 - alpha"),
                            ("one", "1 - alpha")])
    return ["## Glossary", "",
            "- **Steady sets.** R_z (8) is the set of the bounded part of the residual, the minimal robust "
            "positively invariant (mRPI) set of the error dynamics; R_g (Theorem 5.1) is the confidence set of "
            "its stationary Gaussian part; R = R_z + R_g (18a) is the healthy set. They describe the residual "
            "once the initial error is forgotten, so Theorems 5.2 and 5.3 (the false-alarm bound and the MDF) "
            "hold at steady state: the rates are read at k = K, and the fault's transient is reported apart.",
            "- **mRPI terms.** R_z is approximated from outside by the first s terms of its series, "
            "sum over j < s of A_cl^j H_W, scaled by 1 / (1 - a) (Rakovic et al. 2005); s and the bound on the "
            "Hausdorff distance to the true set are below.",
            "- **Target vertices.** Under the `worst` model the adversary picks a vertex of R_z and chooses the "
            "bounded inputs so that the bounded residual reaches it at k = K. The runs cycle through the "
            "vertices and are judged in groups (Bonferroni), since the guarantee is for every admissible "
            "disturbance.",
            "- **kappa.** The bounded-only method (Tan et al. 2019) replaces every Gaussian input by its box of "
            "+-kappa standard deviations: its healthy set R_b is a zonotope with no probability attached.",
            "- **P(r_g in R_g).** The paper's R_g is the box, in the eigenbasis of the residual covariance Q, of "
            "whitened half-width c = sqrt(chi2_{n_y}(1 - alpha)): the half-width of the 1 - alpha ellipsoid. The "
            "box contains the ellipsoid, and its r independent whitened axes give it probability "
            "(2 Phi(c) - 1)^r, which is above 1 - alpha (the table). The box of probability exactly 1 - alpha "
            "(`exact-box`) has the smaller c = Phi^-1((1 + (1 - alpha)^(1/r)) / 2).",
            "- **Verdicts and findings.** A verdict (holds, violated, inconclusive) judges a rate that a theorem "
            "bounds, for the hybrid detector. The comparison detectors have no guarantee: their rates are "
            "findings (below alpha, above alpha, CI contains alpha), by the same rule on the same interval, "
            "never counted as verdicts.",
            "", table, ""]


# ------------------------------------------------------------------ conservatism
def below_mdf_detection(power, fraction: float = BELOW_MDF, method: str = "hybrid"):
    """The rows of the power curve of ``method`` at ``fraction`` x MDF (empty when not simulated)."""
    if power is None or not len(power):
        return power.iloc[0:0] if power is not None else None
    return power[(power["method"] == method) & ((power["magnitude_mdf"] - fraction).abs() < 1e-9)]


def recommend(alpha: float, fa_upper: float, options: list[ConfidenceOption], current: str,
              fa_rate: float | None = None) -> tuple[str, str]:
    """The confidence set the numbers recommend, and why in one sentence.

    ``fa_upper``: the largest upper end of the hybrid false-alarm intervals over
    the disturbance models (the adversary included); ``fa_rate``, the highest
    observed rate, is quoted beside it.  With slack (``fa_upper <=
    SLACK * alpha``) the smallest set that keeps the guarantee is recommended: the
    calibrated one, whose coverage is at least 1 - alpha at every vertex of R_z
    (Theorem 5.2's condition).  Without it the current set is kept.

    Examples
    --------
    >>> o = [ConfidenceOption("paper", 2.45, 1.0, 0.97, {"f": 1.0}),
    ...      ConfidenceOption("calibrated", 1.81, 0.74, 0.87, {"f": 0.8}, 0.95)]
    >>> recommend(0.05, 0.004, o, "paper")[0], recommend(0.05, 0.049, o, "paper")[0]
    ('calibrated', 'paper')
    """
    by = {o.name: o for o in options}
    cal = by.get("calibrated")
    if fa_upper > alpha:
        return current, (f"the hybrid false-alarm rate is not shown to be at most alpha (upper end "
                         f"{number(fa_upper, 3)} > {alpha:g}): no smaller set is supported, keep `{current}` and "
                         f"check the model")
    if fa_upper <= SLACK * alpha and cal is not None and current != "calibrated":
        cur = by.get(current)
        shrink = [cal.mdf[k] / cur.mdf[k] for k in cal.mdf if cur and k in cur.mdf and math.isfinite(cal.mdf[k])
                  and math.isfinite(cur.mdf[k]) and cur.mdf[k] > 0]
        span = "" if not shrink else (f"; its MDFs are {number(min(shrink), 3)} to {number(max(shrink), 3)} x "
                                      f"those of `{current}`")
        cov = "" if cal.min_coverage is None else f" (computed {cal.min_coverage:.4f})"
        return "calibrated", (f"even the adversary's false-alarm rate is at most {number(fa_upper, 3)} (upper "
                              f"end), at most {SLACK:g} x alpha = {SLACK * alpha:g}, so `{current}` spends little "
                              f"of its alpha; `calibrated` is the smallest eigenbasis box whose coverage is at "
                              f"least 1 - alpha at every vertex of R_z{cov}, the condition of Theorem 5.2, with "
                              f"half-width {number(cal.scale, 3)} x the paper's{span}")
    seen = "" if fa_rate is None else f" (the highest observed rate is {number(fa_rate, 3)})"
    return current, (f"the upper end {number(fa_upper, 3)} of the hybrid false-alarm interval{seen} is within a "
                     f"factor {1 / SLACK:g} of alpha = {alpha:g}: the runs do not show the slack a smaller set "
                     f"would spend (more runs may), keep `{current}`")


def conservatism_section(r, options: list[ConfidenceOption] | None) -> list[str]:
    """``### Conservatism`` of one scenario: the observed false-alarm rate against
    alpha, detection below the MDF, the confidence sets and the one recommended."""
    st, sc = r.study, r.scenario
    alpha = float(sc.alpha)
    fa = st.false_alarm[st.false_alarm["method"] == "hybrid"]
    if not len(fa):
        return []
    rows = [{"dist": x["disturbance"], "rate": number(x["rate"]), "ci": interval(x["ci_low"], x["ci_high"]),
             "ratio": "-" if x["rate"] <= 0 else number(alpha / x["rate"], 3)} for _, x in fa.iterrows()]
    out = ["### Conservatism", "",
           f"Observed hybrid false-alarm rate at k = {st.options.steps} against alpha = {alpha:g} (confidence set "
           f"`{r.analysis.confidence_set}`, P(r_g in R_g) = {r.analysis.confidence.probability:.4f}):", "",
           md_table(rows, [("dist", "disturbance"), ("rate", "rate"), ("ci", "interval"),
                           ("ratio", "alpha / rate")]), ""]
    fa_upper = float(fa["ci_high"].max())
    below = below_mdf_detection(st.power)
    if below is not None and len(below):
        worst = below.loc[below["rate"].idxmin()]
        dist = str(below["disturbance"].iloc[0])
        out += [f"At {BELOW_MDF:g} x MDF, where no detection is guaranteed, the power curve (`{dist}` "
                f"disturbances, {int(below['runs'].iloc[0])} runs per fault) detects each fault at k = K in "
                f"{number(below['rate'].min(), 3)} to {number(below['rate'].max(), 3)} of the runs (lowest: "
                f"{worst['fault']}, {interval(worst['ci_low'], worst['ci_high'])}). The MDF is a worst case over "
                f"the bounded inputs and the confidence box; random inputs rarely reach it.", ""]
    else:
        out += [f"The power curve has no point at {BELOW_MDF:g} x MDF (run with the power curve on).", ""]
    if options:
        cur = next((o for o in options if o.name == r.analysis.confidence_set), None)
        orows = []
        for o in options:
            ratio = [o.mdf[k] / cur.mdf[k] for k in o.mdf if cur and k in cur.mdf and cur.mdf[k] > 0
                     and math.isfinite(o.mdf[k]) and math.isfinite(cur.mdf[k])]
            orows.append({"set": f"`{o.name}`", "c": number(o.radius, 4), "scale": number(o.scale, 3),
                          "p": f"{o.probability:.4f}",
                          "mdf": "-" if not ratio else (number(min(ratio), 3) if number(min(ratio), 3) ==
                                                        number(max(ratio), 3) else
                                                        f"{number(min(ratio), 3)} to {number(max(ratio), 3)}"),
                          "cov": "-" if o.min_coverage is None else f"{o.min_coverage:.4f}"})
        name, why = recommend(alpha, fa_upper, options, r.analysis.confidence_set, float(fa["rate"].max()))
        check = (f" `fdsim run {sc.name} --confidence-set {name}` validates it by simulation."
                 if name != r.analysis.confidence_set else "")
        out += [md_table(orows, [("set", "confidence set"), ("c", "half-width c"), ("scale", "c / paper's"),
                                 ("p", "P(r_g in R_g)"), ("mdf", f"MDF / `{r.analysis.confidence_set}` MDF"),
                                 ("cov", "min coverage over R_z's vertices")]), "",
                f"**Recommended confidence set: `{name}`**: {why}.{check}", ""]
    return out
