"""``REPORT.md``: the tables, verdicts and figures of ``fdsim reproduce``.

Every number in the report is read from the computed results passed in (the
analysis, the study, the comparison); nothing is typed in by hand.  Links are
relative to the report's folder, and :func:`broken_links` checks that each one
points to an existing file.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from fdsim._format import percent
from fdsim.methods.claim import claim_summary, render_claim
from fdsim.report.discussion import conservatism_section, glossary
from fdsim.report.fair_markdown import fair_headline, fair_section
from fdsim.report.md import interval, md_table, num  # noqa: F401  (re-exported)
from fdsim.stats import FINDING, combine, finding_word, interval_level, interval_words
from fdsim.study.io import atomic_write_text
from fdsim.study.provenance import file_sha256, provenance, system_sha256
from fdsim.tolerances import RATIO_SPREAD_RTOL

#: ``[text](target)`` and ``![alt](target)``, with an optional title.
_LINK = re.compile(r"!?\[(?P<text>[^\]]*)\]\((?P<target>[^)\s]+)(?:\s+\"[^\"]*\")?\)")
_EXTERNAL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")      # http:, https:, mailto: ...

METHOD_TITLES = {"hybrid": "hybrid (this method)", "bounded": "bounded-only", "chi2": "chi-square"}


@dataclass
class ScenarioResults:
    """What ``fdsim reproduce`` computed for one scenario."""

    scenario: object                 # fdsim.model.scenario.Scenario
    analysis: object                 # fdsim.analysis.Analysis
    mdf_rows: list                   # fdsim.report.tables.mdf_rows
    study: object                    # fdsim.study.core.StudyResult
    comparison: object | None        # fdsim.methods.paired.ComparisonResult, or None
    figures: list                    # fdsim.report.pipeline.FigureFile
    out_dir: Path
    seconds: float
    notes: list = field(default_factory=list)
    #: ``(MissionCurves, FigureFile)`` of the mission-level section, or ``None``.
    mission: object = None
    isolability: object | None = None  # fdsim.analysis.isolability.Isolability
    #: Every confidence set of the scenario (:func:`fdsim.report.discussion.confidence_options`), or ``None``.
    confidence_options: list | None = None


# ------------------------------------------------------------------ links
def markdown_links(text: str) -> list[str]:
    """Every link target in ``text`` (inline links and images)."""
    return [m.group("target") for m in _LINK.finditer(text)]


def broken_links(report: Path) -> list[str]:
    """The relative link targets of ``report`` that are not existing files
    (external links and pure anchors are not checked)."""
    report = Path(report)
    base = report.parent
    bad = []
    for target in markdown_links(report.read_text(encoding="utf-8")):
        if _EXTERNAL.match(target) or target.startswith("#"):
            continue
        path = target.split("#", 1)[0]
        if not path or not (base / path).is_file():
            bad.append(target)
    return bad


def rel(path: Path, start: Path) -> str:
    """``path`` relative to ``start``, with forward slashes (for Markdown)."""
    return Path(os.path.relpath(Path(path).resolve(), Path(start).resolve())).as_posix()


# ------------------------------------------------------------------ format
def _method_title(m: str) -> str:
    return METHOD_TITLES.get(m, m)


def _verdict_word(v, runs_to_decide=None) -> str:
    """A three-way verdict (``holds`` / ``violated`` / ``inconclusive``) in bold."""
    if v is None or (isinstance(v, float) and math.isnan(v)) or v == "":
        return "-"
    v = str(v)
    if v == "inconclusive":
        ok = runs_to_decide is not None and not (isinstance(runs_to_decide, float) and math.isnan(runs_to_decide))
        return "**inconclusive**" + (f" (~{int(runs_to_decide)} runs would decide)" if ok else "")
    return "**VIOLATED**" if v == "violated" else f"**{v}**"


def _verdict_fa(row) -> str:
    """Theorem 5.2 verdict for the hybrid method; for the others, which carry no
    guarantee, the finding (where the interval lies against alpha, by the same
    rule on the same interval: :data:`fdsim.stats.FINDING_WORDS`)."""
    guaranteed = row.get("guaranteed", row["method"] == "hybrid")
    if bool(guaranteed):
        return _verdict_word(row["verdict"], row.get("runs_to_decide"))
    return f"{finding_word(row['verdict'])} ({FINDING})"


def _verdict_miss(row) -> str:
    return _verdict_word(row.get("verdict"), row.get("runs_to_decide"))


# ------------------------------------------------------------------ tables
def mdf_table(res: ScenarioResults) -> str:
    """The Markdown table of the MDF of each fault (with the reference values when given)."""
    sc = res.scenario
    cols = [("fault", "fault"), ("kind", "kind"), ("mdf", "MDF f*"), ("mdf_facets", "facets"),
            ("mdf_lp", "LP"), ("rel_diff", "rel. diff"), ("lambda", "lambda (per unit fault)")]
    rows = []
    for r in res.mdf_rows:
        rows.append({**r, "lambda": "[" + ", ".join(num(v, 4) for v in r["lambda"]) + "]"})
    if sc.reference_mdf:
        src = sc.reference_source or "reference"
        cols += [("reference", src), ("ratio", f"computed / {src}")]
    return md_table(rows, cols)


def table1_sentence(res: ScenarioResults) -> str:
    """The Table 1 caveat, with the computed ratio range ('' without a reference)."""
    sc = res.scenario
    ratios = [r["ratio"] for r in res.mdf_rows if r.get("ratio") is not None]
    if not sc.reference_mdf or not ratios:
        return ""
    src = sc.reference_source or "the reference"
    lo = min(ratios)
    hi = max(ratios)
    lo_f = next(r["fault"] for r in res.mdf_rows if r.get("ratio") == lo)
    hi_f = next(r["fault"] for r in res.mdf_rows if r.get("ratio") == hi)
    spread = ("The ratio differs between faults, so no uniform rescaling closes the gap, and changing alpha "
              "or the confidence box, which moves every MDF nearly alike, does not either" if hi - lo > RATIO_SPREAD_RTOL * lo else
              "The ratio is the same for every fault")
    return (f"{src} of the paper is not reproducible from the printed data (see the README, \"Table 1 is not "
            f"reproduced\"): with the corrections stated in the scenario file and alpha = {sc.alpha:g}, the "
            f"computed MDFs are {num(lo, 3)} ({lo_f}) to {num(hi, 3)} ({hi_f}) times the values of {src}. "
            f"{spread}; fdsim does not tune parameters to hit {src}.")


def false_alarm_table(study) -> str:
    """The Markdown table of the false-alarm rates per method and disturbance, with
    intervals and verdicts against alpha."""
    fa = study.false_alarm
    rows = []
    for _, r in fa.iterrows():
        worst = r.get("headline", "pooled") != "pooled"
        rows.append({"method": _method_title(r["method"]), "disturbance": r["disturbance"],
                     "rate": num(r["rate"]), "ci": interval(r["ci_low"], r["ci_high"]),
                     "mean": num(r["pooled_rate"]) + " " + interval(r["pooled_ci_low"], r["pooled_ci_high"])
                     if worst else "",
                     "any": num(r.get("any_alarm_fraction")), "verdict": _verdict_fa(r)})
    cols = [("method", "method"), ("disturbance", "disturbance"),
            ("rate", f"false-alarm rate at k = {study.options.steps} (`worst`: the worst vertex)"),
            ("ci", f"{percent(interval_level(study.options))} CI (`worst`: simultaneous)"),
            ("mean", "`worst`: average over the vertices"), ("any", "runs with any alarm over the horizon"),
            ("verdict", f"rate <= alpha = {study.alpha:g}")]
    return md_table(rows, cols)


def detection_table(study) -> str:
    """One row per fault and disturbance; the hybrid miss-rate verdict and the
    other methods' detection rates beside it (same runs)."""
    d = study.detection
    if not len(d):
        return "_No fault with a finite MDF was simulated._"
    methods = list(dict.fromkeys(d["method"]))
    others = [m for m in methods if m != "hybrid"]
    rows = []
    for (fault, dist), g in d.groupby(["fault", "disturbance"], sort=False):
        by = {r["method"]: r for _, r in g.iterrows()}
        h = by.get("hybrid")
        row = {"fault": fault, "disturbance": dist}
        if h is not None:
            row |= {"mag": num(h["magnitude_mdf"], 3), "rate": num(h["steady_detection_rate"]),
                    "miss": num(h["rate"]), "miss_upper": num(h["ci_high"]),
                    "verdict": _verdict_miss(h), "delay": num(h.get("median_delay")),
                    "iso": num(h.get("median_isolation_delay"))}
        for m in others:
            if m in by:
                row[f"rate_{m}"] = num(by[m]["steady_detection_rate"])
        rows.append(row)
    cols = [("fault", "fault"), ("disturbance", "disturbance"), ("mag", "magnitude / MDF"),
            ("rate", "hybrid detection rate at k = K"), ("miss", "miss rate"), ("miss_upper", "miss upper"),
            ("verdict", f"miss <= alpha = {study.alpha:g}"), ("delay", "median delay"),
            ("iso", "median isolation delay")]
    cols += [(f"rate_{m}", f"{_method_title(m)} detection rate") for m in others]
    return md_table(rows, cols)


def comparison_tables(comp, methods) -> tuple[str, str]:
    """The MDF comparison and the paired delays (Fig. 8 style) for ``methods``."""
    checks = comp.claim.mdf.checks if comp.claim is not None else ()
    mdf_rows = [{"fault": m.fault, "hybrid": num(m.hybrid), "bounded": num(m.bounded),
                 "ratio": num(m.ratio, 3), "smaller": m.verdict.value if m.verdict.value == "holds"
                 else f"**{m.verdict.value}**"} for m in checks]
    t1 = md_table(mdf_rows, [("fault", "fault"), ("hybrid", "hybrid MDF"), ("bounded", "bounded-only MDF"),
                             ("ratio", "hybrid / bounded"), ("smaller", "hybrid smaller")])
    t = comp.table
    t = t[t["method"].isin(methods)]
    rows = []
    for _, r in t.iterrows():
        rows.append({"fault": r["fault"], "basis": str(r["magnitude_basis"]).replace("_mdf", " MDF"),
                     "magnitude": num(r["magnitude"]), "method": _method_title(r["method"]),
                     "rate": num(r["steady_detection_rate"]), "detected": num(r["detected_fraction"]),
                     "delay": num(r["mean_detection_delay"], 3), "iso": num(r["mean_isolation_delay"], 3),
                     "isolated": num(r["isolated_fraction"]), "fa": num(r["steady_false_alarm_rate"])})
    t2 = md_table(rows, [("fault", "fault"), ("basis", "fault at"), ("magnitude", "magnitude"),
                         ("method", "method"), ("rate", "detection rate at k = K"),
                         ("detected", "detected by K"), ("delay", "mean detection delay"),
                         ("isolated", "isolated by K"), ("iso", "mean isolation delay"),
                         ("fa", "healthy false-alarm rate")])
    return t1, t2


# ------------------------------------------------------------------ prose
def _span(values, digits: int = 3) -> str:
    """``"a to b"``, or ``"a"`` when all values print alike."""
    lo, hi = num(min(values), digits), num(max(values), digits)
    return lo if lo == hi else f"{lo} to {hi}"


def _join(items) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def run_paragraph(res: ScenarioResults) -> str:
    """The paragraph describing what was run for a scenario (runs, options, detectors)."""
    sc, an, st = res.scenario, res.analysis, res.study
    o = st.options
    comp = res.comparison
    power_runs = None
    if len(st.power):
        power_runs = int(st.power["runs"].iloc[0])
    text = (f"**What was run.** {o.runs} Monte Carlo runs of K = {o.steps} steps per configuration, seed "
            f"{o.seed}, alpha = {sc.alpha:g}, confidence set `{an.confidence_set}` (P(r_g in R_g) = "
            f"{an.confidence.probability:.4f}), bounded disturbance models {_join([f'`{d}`' for d in o.disturbances])}, "
            f"initial error `{o.init}`, `{o.mode}` mode, detectors {_join([_method_title(m) for m in o.methods])}. "
            f"Healthy for k = 1..{o.onset}, each fault injected after k = {o.onset}; the false-alarm and "
            f"detection rates are evaluated at k = K (one independent sample per run) with "
            f"{interval_words(o)} intervals. R has {an.R.n_generators} generators (mRPI: "
            f"{an.mrpi.terms} terms).")
    if power_runs:
        pd_ = str(st.power["disturbance"].iloc[0])
        mags = ", ".join(f"{m:g}" for m in sorted(set(st.power["magnitude_mdf"])))
        text += f" Power curve: {power_runs} runs per point, `{pd_}` disturbances, magnitudes {mags} x MDF."
    if comp is not None:
        runs = int(comp.table["runs"].iloc[0]) if len(comp.table) else o.runs
        text += (f" Comparison: {runs} paired runs per configuration under `{comp.disturbance}` disturbances, "
                 f"each fault at its hybrid and at its bounded-only MDF, kappa = {comp.bounded.kappa:g}.")
    text += f" Wall-clock time {res.seconds:.0f} s."
    for n in res.notes:
        text += " " + n
    return text


def shows_paragraph(res: ScenarioResults) -> str:
    """What the results show, in sentences built from the numbers."""
    sc, st = res.scenario, res.study
    out = []
    finite = [r for r in res.mdf_rows if r["mdf"] is not None and math.isfinite(r["mdf"])]
    if finite:
        lo = min(finite, key=lambda r: r["mdf"])
        hi = max(finite, key=lambda r: r["mdf"])
        diffs = [r["rel_diff"] for r in finite if r.get("rel_diff") is not None]
        agree = f"; facet enumeration and LP agree to {num(max(diffs), 2)}" if diffs else ""
        out.append(f"The MDFs range from {num(lo['mdf'])} ({lo['fault']}) to {num(hi['mdf'])} ({hi['fault']}){agree}.")
    fa = st.false_alarm
    h = fa[fa["method"] == "hybrid"]
    if len(h):
        worst = h.loc[h["ci_high"].idxmax()]
        if (h["verdict"] == "holds").all():
            out.append(f"Theorem 5.2 holds for the hybrid detector under every disturbance model: the highest "
                       f"steady false-alarm rate is {num(worst['rate'])} (`{worst['disturbance']}`, upper bound "
                       f"{num(worst['ci_high'])} <= alpha = {sc.alpha:g}).")
        bad = h[h["verdict"] == "violated"]
        if len(bad):
            out.append("The hybrid false-alarm rate EXCEEDS alpha under "
                       + _join([f"`{r['disturbance']}` (rate {num(r['rate'])}, lower bound {num(r['ci_low'])})"
                                for _, r in bad.iterrows()]) + ".")
        und = h[h["verdict"] == "inconclusive"]
        if len(und):
            out.append("The hybrid false-alarm verdict is inconclusive under "
                       + _join([f"`{r['disturbance']}` (rate {num(r['rate'])}, interval {interval(r['ci_low'], r['ci_high'])})"
                                for _, r in und.iterrows()]) + ": more runs would decide it.")
        anyf = h["any_alarm_fraction"]
        out.append(f"Over the whole horizon, a fraction {_span(anyf)} of the healthy runs raise at least one "
                   f"alarm, which the per-step theorem does not bound.")
    for m in [x for x in dict.fromkeys(fa["method"]) if x != "hybrid"]:
        g = fa[fa["method"] == m]
        worst = g.loc[g["rate"].idxmax()]
        where = f"highest under `{worst['disturbance']}`; " if g["rate"].nunique() > 1 else ""
        out.append(f"The {_method_title(m)} detector's steady false-alarm rate is {_span(g['rate'])} over the "
                   f"disturbance models ({where}a {FINDING}: the method has no guarantee).")
    d = st.detection
    dh = d[d["method"] == "hybrid"] if len(d) else d
    if len(dh):
        judged = dh[dh["verdict"].isin(["holds", "violated", "inconclusive"])]
        ok = int((judged["verdict"] == "holds").sum())
        out.append(f"At the simulated magnitude ({_join(sorted({num(v, 3) for v in dh['magnitude_mdf']}))} x MDF) "
                   f"the hybrid steady detection rate is {_span(dh['steady_detection_rate'], 4)}; the miss rate's "
                   f"upper bound is <= alpha in {ok} of {len(judged)} fault and disturbance configurations; the "
                   f"median detection delay is {_span(dh['median_delay'])} steps after the onset.")
    if res.comparison is not None and res.comparison.claim is not None:
        c = res.comparison.claim
        ratios = [m.ratio for m in c.mdf.checks if math.isfinite(m.ratio)]
        if ratios:
            out.append(f"The hybrid MDFs are {_span(ratios)} times the bounded-only ones.")
        out.append(f"Paper claim (Section 6.2), part by part: {claim_summary(c)}.")
        if fair_headline(res):
            out.append(fair_headline(res))
    ratios = [r["ratio"] for r in res.mdf_rows if r.get("ratio") is not None]
    if ratios:
        out.append(f"The computed MDFs are {_span(ratios)} times those of {sc.reference_source or 'the reference'}, "
                   f"which is not reproducible from the printed data (below).")
    return "**What it shows.** " + " ".join(out)


def isolability_table(res: ScenarioResults) -> str:
    """One row per fault: its isolation magnitude (above it the swept-set rule
    names it whenever the residual is in its faulty set) and the faults it can
    never be told from."""
    iso = res.isolability
    rows = []
    for fault, mdf in iso.mdf.items():
        m = iso.isolation_magnitude(fault)
        never = [p.against for p in iso.never_isolable if p.fault == fault]
        rows.append({"fault": fault, "mdf": num(mdf), "m": num(m), "x": "never" if not math.isfinite(m) else
                     num(m / mdf, 3), "never": ", ".join(never) or "none"})
    return md_table(rows, [("fault", "fault"), ("mdf", "MDF"), ("m", "isolation magnitude"),
                           ("x", "x MDF"), ("never", "never isolable from")])


def transient_table(st) -> str:
    """The windows after the onset where a fault at >= 1 x its steady MDF is missed
    more often than alpha (:func:`fdsim.stats.miss_windows`)."""
    rows = [{"fault": w["fault"], "dist": w["disturbance"], "k": f"{w['k_first']}..{w['k_last']}",
             "d": f"{w['d_first']}..{w['d_last']}", "rate": num(w["max_miss_rate"], 4),
             "ci": interval(w["max_miss_ci_low"], w["max_miss_ci_high"])} for w in st.transient_misses]
    return md_table(rows, [("fault", "fault"), ("dist", "disturbance"), ("k", "steps k"),
                           ("d", "d = k - onset"), ("rate", "largest miss rate"), ("ci", "its interval")])


# ------------------------------------------------------------------ report
def scenario_section(res: ScenarioResults, report_dir: Path) -> str:
    """The Markdown section of one scenario; links are relative to ``report_dir``."""
    sc, st = res.scenario, res.study
    parts = [f"## {sc.name}", ""]
    if sc.description:
        parts += [f"_{sc.description}_", ""]
    parts += [run_paragraph(res), "", shows_paragraph(res), ""]
    parts += ["### Minimal detectable faults", "", mdf_table(res), ""]
    t1 = table1_sentence(res)
    if t1:
        parts += [t1, ""]
    if res.isolability is not None:
        parts += ["### Isolability", "", isolability_table(res), "",
                  "Above its isolation magnitude a fault is named by the swept-set rule whenever the residual is in "
                  "its faulty set (probability >= 1 - alpha at steady state); below it, it may be called "
                  "`ambiguous`. The pairwise matrix is in "
                  f"[isolability.csv]({rel(res.out_dir / 'isolability.csv', report_dir)}).", ""]
    parts += [f"### False alarms (healthy runs, k = {st.options.steps})", "", false_alarm_table(st), ""]
    parts += ["### Detection (faults at their simulated magnitude)", "", detection_table(st), "",
              "Miss-rate verdicts apply to the hybrid method at >= 1 x its MDF; delays are in steps after the "
              "onset (1 = the first faulty step).", ""]
    if getattr(st, "transient_misses", None):
        parts += ["### Transient misses", "",
                  "Windows after the onset where a fault at >= 1 x its steady MDF (hybrid) is missed more often "
                  "than alpha, decisively (Clopper-Pearson, Bonferroni over the faulty steps). The MDF of Theorem "
                  "5.3 is a steady-state bound: in these windows the MDF within d steps (the delay figure) is above "
                  "it. Findings, not verdicts.", "", transient_table(st), ""]
    parts += conservatism_section(res, res.confidence_options)
    comp = res.comparison
    if comp is not None:
        t1c, t2c = comparison_tables(comp, st.options.methods)
        parts += ["### Comparison with the bounded-only method (Fig. 8 style)", "", t1c, "", t2c, "",
                  "```", render_claim(comp.claim) if comp.claim is not None else "", "```", ""]
        parts += fair_section(res, rel(res.out_dir / "roc.csv", report_dir))
        if any(m not in st.options.methods for m in dict.fromkeys(comp.table["method"])):
            parts += ["The chi-square variants (Kalman gain, Gaussian terms only) are in "
                      f"[comparison.csv]({rel(res.out_dir / 'comparison.csv', report_dir)}).", ""]
    else:
        parts += ["### Comparison", "", "_The comparison methods are not available in this installation._", ""]
    parts += ["### Figures", ""]
    for f in res.figures:
        parts += [f"**{f.name}** — {f.caption} [PDF]({rel(f.pdf, report_dir)}) "
                  f"[caption]({rel(f.png.with_suffix('.txt'), report_dir)})", "",
                  f"![{f.name}]({rel(f.png, report_dir)})", ""]
    files = sorted(p for p in res.out_dir.iterdir() if p.is_file() and p.suffix in (".csv", ".json"))
    if files:
        parts += ["### Result files", "", " ".join(f"[{p.name}]({rel(p, report_dir)})" for p in files), ""]
    return "\n".join(parts)


def verdicts(r: ScenarioResults) -> dict:
    """The headline verdicts of one scenario: does the hybrid false-alarm bound
    hold (and its highest upper end), how many miss verdicts hold, the claim."""
    fa = r.study.false_alarm
    h = fa[fa["method"] == "hybrid"]
    d = r.study.detection
    dh = d[(d["method"] == "hybrid") & d["verdict"].isin(["holds", "violated", "inconclusive"])] if len(d) else d
    claim = r.comparison.claim if r.comparison is not None else None

    return {"fa_verdict": combine(*h["verdict"]).value if len(h) else None,
            "max_ci_high": float(h["ci_high"].max()) if len(h) else None,
            "miss_held": int((dh["verdict"] == "holds").sum()) if len(dh) else None,
            "miss_violated": int((dh["verdict"] == "violated").sum()) if len(dh) else None,
            "miss_total": len(dh),
            "claim": claim_summary(claim)}


def overview_table(results: list[ScenarioResults]) -> str:
    """The Markdown overview table: one row of verdicts per scenario."""
    rows = []
    for r in results:
        v = verdicts(r)
        rows.append({
            "scenario": f"[{r.scenario.name}](#{r.scenario.name})",
            "fa": "-" if v["fa_verdict"] is None else
            _verdict_word(v["fa_verdict"]) + f" (max upper {num(v['max_ci_high'], 3)})",
            "miss": "-" if v["miss_held"] is None else f"{v['miss_held']} of {v['miss_total']} hold",
            "claim": v["claim"],
            "runs": str(r.study.options.runs), "time": f"{r.seconds:.0f} s",
        })
    return md_table(rows, [("scenario", "scenario"), ("fa", "hybrid false alarm <= alpha"),
                           ("miss", "hybrid miss <= alpha at 1 x MDF"), ("claim", "paper claim (Sec. 6.2)"),
                           ("runs", "runs per configuration"), ("time", "time")])


def render_report(results: list[ScenarioResults], report_dir: Path, *, command: str, seconds: float,
                  version: str = "") -> str:
    """The whole Markdown report: header, overview, one section per scenario and
    the provenance."""
    head = ["# fdsim: reproduction report", "",
            f"Generated by `{command}`" + (f" (fdsim {version})" if version else "")
            + f" in {seconds:.0f} s. Every number below was computed by this run, and its tables are also "
            "written as CSV next to this report; rerunning the command with the same options gives the same "
            "numbers (wall-clock times aside).", "",
            overview_table(results), "",
            "Theorem 5.2 bounds the per-step false-alarm rate of the hybrid detector by alpha at steady state, "
            "for every admissible bounded disturbance; `worst` is the adversary that drives the bounded "
            "residual to the vertices of R_z. The bounded-only and chi-square detectors carry no such "
            "guarantee; their rates are reported for comparison, as findings.", "", *glossary(results)]
    body = [scenario_section(r, report_dir) for r in results]
    if any(r.mission is not None for r in results):
        body.append(mission_section(results, report_dir))
    return "\n".join(head + body + [provenance_section(results, command)]).rstrip() + "\n"


def mission_section(results: list[ScenarioResults], report_dir: Path) -> str:
    """``## Mission-level false alarms``: the figure and the table at ``T = 100`` of each scenario."""
    from fdsim.report.mission import mission_table  # deferred: matplotlib, only when the report has the section

    parts = ["## Mission-level false alarms", "",
             "Theorem 5.2 bounds the false-alarm probability at one step. Over a window of T steps, "
             "r_k = r_z,k + r_g,k with r_z,k in R_z for every admissible bounded sequence, so "
             "P(some r_k outside R_z + R_g) <= P(some r_g,k outside R_g): a bound of the stationary Gaussian "
             "process alone. The sets below keep the box of Theorem 5.1 and change its whitened radius: "
             "`per_step` (today's), `bonferroni` (exact box at alpha = beta / T), `horizon` (the 99 % upper "
             "confidence bound of the 1 - beta quantile of the window maximum, capped at Bonferroni's) and "
             "`persistence_<m>` (an alarm after m consecutive exits). The simulated rates are the fraction of "
             "healthy windows (stationary start) with at least one alarm; `worst` is the window adversary "
             "that pushes r_z to the support of R_z every step, every quarter window and at the end, each a "
             "group of runs. ARL0: mean steps to the first false alarm, the censored geometric MLE with its "
             "exact Poisson interval. `per_step` carries no window guarantee: its row is a finding (below beta, "
             "above beta or CI contains beta), the negative control.", ""]
    for r in results:
        if r.mission is None:
            continue
        curves, fig = r.mission
        parts += [f"### {r.scenario.name}", "",
                  f"![mission]({rel(fig.png, report_dir)})", "", f"{fig.caption} [PDF]({rel(fig.pdf, report_dir)}), "
                  f"[caption]({rel(fig.png.with_suffix('.txt'), report_dir)})",
                  "", f"T = 100, beta = {curves.beta:g}; {curves.runs} runs per disturbance (per adversary period "
                  f"under worst), the Gaussian bound from {curves.samples} fresh Gaussian paths:", "",
                  mission_table(curves, [f.label for f in r.analysis.faults]), ""]
    return "\n".join(parts)


def provenance_section(results: list[ScenarioResults], command: str) -> str:
    """Versions, the command line, and each scenario's SHA-256 and seed."""

    p = provenance(command=command)
    lines = ["## Provenance", "",
             f"fdsim {p['fdsim']}, Python {p['python']}, numpy {p['numpy']}, scipy {p['scipy']}, "
             f"highspy {p['highspy']}, "
             f"{'numba ' + p['numba'] if p['numba'] else 'no compiled kernels'} "
             f"({p['platform']}); command `{command}`.", ""]
    rows = []
    for r in results:
        sc = r.scenario
        sha = ""
        if getattr(sc, "path", None) is not None:

            sha = file_sha256(sc.path)
        rows.append({"scenario": sc.name, "file": sc.path.name if sc.path is not None else "(in code)",
                     "sha": f"`{sha}`" if sha else "-", "system": f"`{system_sha256(sc.model)[:16]}`",
                     "seed": str(r.study.options.seed)})
    lines.append(md_table(rows, [("scenario", "scenario"), ("file", "file"), ("sha", "SHA-256 of the file"),
                                 ("system", "SHA-256 of the matrices (first 16)"), ("seed", "seed")]))
    return "\n".join(lines) + "\n"


def write_report(path: Path, text: str) -> list[str]:
    """Write the report atomically; returns its broken links (none expected)."""
    atomic_write_text(Path(path), text)
    return broken_links(Path(path))
