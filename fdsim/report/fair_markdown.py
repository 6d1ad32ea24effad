"""The fair comparison in ``REPORT.md``: each method at its own MDF and at a
common magnitude, at matched false-alarm rates, and the chi-square test under
the ``worst`` adversary (:mod:`fdsim.methods.fair`)."""
from __future__ import annotations

import math

from fdsim.report.md import interval, md_table, num

_TITLES = {"hybrid": "hybrid", "bounded": "bounded-only", "chi2": "chi-square"}
_BASIS = {"hybrid_mdf": "1 x hybrid MDF", "half_hybrid_mdf": "0.5 x hybrid MDF", "bounded_mdf": "1 x bounded-only MDF",
          "common": "common"}


def own_mdf_table(fair) -> str:
    """Each method at its own MDF (chi-square at the hybrid MDF), then at the common magnitude."""
    t = fair.table
    t = t[t["method"].isin(tuple(_TITLES))]
    rows = []
    for _, r in t.iterrows():
        at = ("own MDF" if r["own_mdf"] else
              ("hybrid MDF (no MDF of its own)" if r["magnitude_basis"] == "hybrid_mdf" else
               f"common: {fair.common_factor:g} x the larger MDF"))
        rows.append({"fault": r["fault"], "method": _TITLES[r["method"]], "at": at, "mag": num(r["magnitude"]),
                     "rate": (f"{num(r['steady_detection_rate'])} "
                              f"{interval(r['detection_ci_low'], r['detection_ci_high'])}"),
                     "mean": num(r["mean_detection_delay"], 3), "median": num(r["median_detection_delay"], 3),
                     "iso": num(r["isolated_fraction"], 3), "iso_delay": num(r["mean_isolation_delay"], 3),
                     "fa": num(r["steady_false_alarm_rate"], 3), "runs": str(int(r["runs"]))})
    return md_table(rows, [("fault", "fault"), ("method", "method"), ("at", "fault at"), ("mag", "magnitude"),
                         ("runs", "runs"), ("rate", "detection rate at k = K [interval]"),
                         ("mean", "mean detection delay"), ("median", "median detection delay"),
                         ("iso", "isolated by K"), ("iso_delay", "mean isolation delay"),
                         ("fa", "healthy false-alarm rate")])


def matched_rows(fair, bases=("half_hybrid_mdf", "hybrid_mdf")) -> list[dict]:
    """One row per fault and common false-alarm rate: each method's interpolated
    detection rate with the fault at each magnitude of ``bases``."""
    m = fair.matched()
    m = m[m["magnitude_basis"].isin(bases)]
    rows = []
    for (fault, rate), g in m.groupby(["fault", "false_alarm_rate"], sort=False):
        row = {"fault": fault, "fa": num(rate, 3)}
        for _, r in g.iterrows():
            row[f"{r['method']}@{r['magnitude_basis']}"] = num(r["detection_rate"], 3)
        rows.append(row)
    return rows


def matched_table(fair, bases=("half_hybrid_mdf", "hybrid_mdf")) -> str:
    """The detection rates at matched false-alarm rates (linear in log10 of the rate along each swept curve)."""
    methods = [m for m in _TITLES if m in set(fair.roc["method"])]
    cols = [("fault", "fault"), ("fa", "false-alarm rate")]
    cols += [(f"{m}@{b}", f"{_TITLES[m]}, {_BASIS[b]}") for b in bases for m in methods]
    return md_table(matched_rows(fair, bases), cols)


def worst_sentence(fair, false_alarm) -> str:
    """The chi-square (and hybrid) steady false-alarm rates under the ``worst`` adversary."""
    c = fair.chi2_worst
    if c is None:
        return ""
    text = (f"**Chi-square under the worst-case bounded disturbance.** Against the `worst` adversary (the bounded "
            f"residual driven to the vertices of R_z) the chi-square test's steady false-alarm rate is "
            f"{num(c['rate'], 3)} {interval(c['ci_low'], c['ci_high'])}, against alpha = {fair.alpha:g}")
    h = false_alarm[(false_alarm["method"] == "hybrid") & (false_alarm["disturbance"] == "worst")]
    if len(h):
        r = h.iloc[0]
        text += f"; the hybrid detector's is {num(r['rate'], 3)} {interval(r['ci_low'], r['ci_high'])}"
        if float(r["ci_high"]) <= fair.alpha:
            text += ", within the bound of Theorem 5.2, which holds for every admissible bounded disturbance"
    return text + ". The chi-square test is matched to random disturbances and has no such guarantee."


def fair_section(res, roc_link: str = "roc.csv") -> list[str]:
    """The Markdown lines of the fair comparison of one scenario (empty without one);
    ``roc_link``: the link to its ``roc.csv``, relative to the report."""
    comp = res.comparison
    fair = getattr(comp, "fair", None) if comp is not None else None
    if fair is None or not len(fair.table):
        return []
    claim = ("The paper states its comparison claim for this system (Section 6.2, Case II)." if fair.paper_claim else
             "The paper does not claim the comparison for this system (its claim is for Case II, the vehicle); "
             "the measurement is shown all the same.")
    runs = sorted({int(v) for v in fair.roc["runs"]}) if len(fair.roc) else []
    hruns = sorted({int(v) for v in fair.roc["healthy_runs"]}) if len(fair.roc) else []
    out = ["#### Each method at its own MDF, and all at a common magnitude", "",
           (f"At the hybrid MDF the bounded-only detector can hardly fire (its healthy set R_b is larger), so the "
           f"paired rows above favour the hybrid method by construction. Here each method is at its own MDF (the "
           f"chi-square test has no MDF of its own: it is at the hybrid MDF), and every method at a common "
           f"magnitude, {fair.common_factor:g} x the larger of the two MDFs (paired runs). {claim}"), "",
           own_mdf_table(fair), ""]
    if len(fair.roc):
        out += ["#### At matched false-alarm rates", "",
                (f"Each detector's threshold swept on common random numbers (hybrid: alpha of R_g; bounded-only: "
                f"kappa; chi-square: alpha), {'/'.join(map(str, hruns))} healthy and {'/'.join(map(str, runs))} "
                f"faulty runs per point, `{fair.disturbance}` disturbances "
                f"([roc.csv]({roc_link})). The detection rate at k = K of each method is "
                f"read off its curve (linear in log10 of the false-alarm rate) at the hybrid detector's measured "
                f"nominal rate, at 0.01 and at alpha, with each fault at 0.5 x and 1 x its hybrid MDF; `-` where a "
                f"curve does not reach that rate (a rate of 0 in the healthy runs has no logarithm)."), "",
                matched_table(fair), ""]
    w = worst_sentence(fair, res.study.false_alarm)
    if w:
        out += [w, ""]
    return out


def fair_headline(res) -> str:
    """One sentence for the scenario's summary paragraph: chi-square under ``worst``."""
    comp = res.comparison
    fair = getattr(comp, "fair", None) if comp is not None else None
    c = None if fair is None else fair.chi2_worst
    if c is None or not math.isfinite(c["rate"]):
        return ""
    return (f"Under the `worst` adversary the chi-square false-alarm rate is {num(c['rate'], 3)} "
            f"{interval(c['ci_low'], c['ci_high'])} (alpha = {fair.alpha:g}).")
