"""One vocabulary: the terminal, REPORT.md and the Python summary speak of
guarantee verdicts only as holds / violated / inconclusive, of the comparison
detectors only in the words of a finding, and never count a finding or a part
of the paper's claim among the guarantee verdicts.  Also the glossary and the
conservatism discussion of REPORT.md, read against the results they come from."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import re  # noqa: E402
from dataclasses import replace  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import pytest  # noqa: E402
from scipy import special  # noqa: E402

import fdsim  # noqa: E402
from fdsim.analysis.core import analyse_scenario  # noqa: E402
from fdsim.errors import exit_status  # noqa: E402
from fdsim.report.discussion import (BELOW_MDF, SLACK, ConfidenceOption, confidence_options,  # noqa: E402
                                     conservatism_section, glossary, recommend)
from fdsim.report.markdown import ScenarioResults, render_report  # noqa: E402
from fdsim.report.md import interval, num  # noqa: E402
from fdsim.report.tables import mdf_rows  # noqa: E402
from fdsim.report.terminal import render_validation, summary_tables  # noqa: E402
from fdsim.stats import CLAIM, FINDING, GUARANTEE, NOT_CLAIMED, VERDICT_WORDS, Verdict, finding_words  # noqa: E402

#: Words of the earlier outputs, each a synonym that must be gone.
OLD = ("(no guarantee)", " < alpha", " > alpha", "~ alpha", "consistent with alpha", "rate < alpha", "rate > alpha")


@pytest.fixture(scope="module")
def res():
    return fdsim.validate(fdsim.load_scenario("vehicle"), runs=300, seed=1, disturbances=("uniform", "worst"),
                          methods=("hybrid", "bounded", "chi2"), power=True, power_runs=100, progress=False)


@pytest.fixture(scope="module")
def report(res, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    sc, an = res.scenario, res.analysis
    r = ScenarioResults(sc, an, mdf_rows(sc, an), res.study, res.comparison, [], out, 1.0,
                        confidence_options=confidence_options(sc, an))
    return r, render_report([r], out, command="fdsim reproduce", seconds=1.0)


def _verdict_words(text: str) -> list[str]:
    """The verdict column of the terminal summary's verdict lines."""
    lines = text.splitlines()
    start = next(i for i, x in enumerate(lines) if x.startswith("Verdicts ("))
    out = []
    for x in lines[start + 1:]:
        if not x:
            continue
        if not x.startswith("  "):
            break
        out.append(x[2:])
    return out


def test_the_terminal_uses_only_the_defined_words(res):
    text = render_validation(res, out_dir="out")
    allowed = (*VERDICT_WORDS, "VIOLATED", *finding_words(), NOT_CLAIMED)
    lines = [x for x in _verdict_words(text) if x.strip()]
    assert len(lines) == len(res.verdicts) + 1                   # every row, and the whole claim
    for x in lines:
        word = re.sub(r" \(~\d+ runs\)", "", x)
        assert any(word.startswith(w + " ") for w in allowed), x
    findings = [x for x in lines if "(finding)" in x]
    assert len(findings) == 4 and all(any(x.startswith(w + " ") for w in finding_words()) for x in findings)
    full = text + summary_tables(res.study)
    assert not [w for w in OLD if w in full]


def test_the_python_summary_uses_only_the_defined_words(res):
    v = res.verdicts
    assert set(v["kind"]) == {GUARANTEE, FINDING, CLAIM}
    assert set(v.loc[v["kind"] == GUARANTEE, "verdict"]) <= set(VERDICT_WORDS)
    assert set(v.loc[v["kind"] == FINDING, "verdict"]) <= set(finding_words())
    assert set(v.loc[v["kind"] == CLAIM, "verdict"]) <= {*VERDICT_WORDS, NOT_CLAIMED}
    # the findings are the comparison methods, the guarantee rows the hybrid detector
    assert set(v.loc[v["kind"] == FINDING, "method"]) == {"bounded", "chi2"}
    assert set(v.loc[v["kind"] == GUARANTEE, "method"]) == {"hybrid"}
    # a finding is where its interval lies against alpha, by the verdict rule
    for _, r in v[v["kind"] == FINDING].iterrows():
        want = "below alpha" if r["ci_high"] <= r["bound"] else "above alpha" if r["ci_low"] > r["bound"] else \
            "CI contains alpha"
        assert r["verdict"] == want
    assert not [w for w in OLD if w in repr(res)]


def test_report_uses_only_the_defined_words(report):
    _, text = report
    assert not [w for w in OLD if w in text]
    fa = text.split("### False alarms", 1)[1].split("###", 1)[0]
    rows = [line.split("|") for line in fa.splitlines() if line.startswith("| ") and "---" not in line][1:]
    cells = [r[-2].strip() for r in rows]
    assert len(cells) == 6
    ok = {f"**{w}**" for w in VERDICT_WORDS} | {"**VIOLATED**"} | {f"{w} ({FINDING})" for w in finding_words()}
    assert all(c in ok or c.startswith("**inconclusive**") for c in cells), cells
    assert sum(c.endswith(f"({FINDING})") for c in cells) == 4


def _with_claim(res, verdict: Verdict):
    c = res.comparison.claim
    parts = {p.name: replace(p, verdict=verdict) for p in c.parts}
    claim = replace(c, mdf=parts["mdf"], detection=parts["detection"], isolation=parts["isolation"])
    return replace(res, comparison=replace(res.comparison, claim=claim))


def test_a_violated_claim_does_not_enter_the_guarantee_counts(res):
    bad = _with_claim(res, Verdict.VIOLATED)
    v = bad.verdicts
    assert (v.loc[v["kind"] == CLAIM, "verdict"] == "violated").sum() == 3
    assert bad.verdict_counts() == res.verdict_counts() and bad.verdict_counts()["violated"] == 0
    n = sum(res.verdict_counts().values())
    assert f"guarantee verdicts {res.verdict_counts()['holds']} holds, 0 violated" in repr(bad)
    assert "paper claim parts 3 violated" in repr(bad)
    assert (v["kind"] == GUARANTEE).sum() == n
    assert exit_status(bad.verdict_counts()) == 0
    assert "guarantee verdicts: " in summary_tables(bad.study)


def test_a_violated_guarantee_is_counted(res):
    """Negative control: the same count sees a guarantee row that fails."""
    fa = res.study.false_alarm.copy()
    i = fa.index[(fa["method"] == "hybrid") & (fa["disturbance"] == "worst")][0]
    fa.loc[i, "verdict"] = "violated"
    bad = replace(res, study=replace(res.study, false_alarm=fa))
    assert bad.verdict_counts()["violated"] == 1
    assert ", 1 violated" in repr(bad).split("; findings")[0]
    assert exit_status(bad.verdict_counts()) == 1


# ------------------------------------------------------------ glossary
@pytest.mark.parametrize("alpha", [0.05, 0.1])
def test_glossary_prints_the_computed_probability_of_the_box(alpha):
    sc = replace(fdsim.load_scenario("vehicle"), alpha=alpha)
    an = analyse_scenario(sc)
    st = SimpleNamespace(worst_vertices=[{"vertices": 7}], options=SimpleNamespace(kappa=3.0))
    text = "\n".join(glossary([SimpleNamespace(scenario=sc, analysis=an, study=st, comparison=None)]))
    c, r = an.confidence.radius, an.confidence.rank
    p = (2 * special.ndtr(c) - 1) ** r                          # the box's r independent whitened axes
    assert c == pytest.approx(special.chdtri(an.R.dim, alpha) ** 0.5)
    assert p > 1 - alpha + 0.01
    row = next(x for x in text.splitlines() if x.startswith(f"| {sc.name} |"))
    cells = [x.strip() for x in row.split("|")[1:-1]]
    assert cells[8] == f"{p:.4f}" and cells[2] == str(an.mrpi.terms) and cells[4] == "7"
    exact = special.ndtri((1 + (1 - alpha) ** (1 / r)) / 2)    # NOTES: the box of probability exactly 1 - alpha
    assert cells[9] == num(exact, 4) and exact < c
    for term in ("kappa", "Steady sets", "Target vertices", "mRPI terms", "P(r_g in R_g)"):
        assert term in text


# ------------------------------------------------------------ conservatism
def test_conservatism_reads_the_study(report):
    r, text = report
    sec = text.split("### Conservatism", 1)[1].split("\n### ", 1)[0]
    fa = r.study.false_alarm[r.study.false_alarm["method"] == "hybrid"]
    for _, x in fa.iterrows():
        assert f"| {x['disturbance']} | {num(x['rate'])} | {interval(x['ci_low'], x['ci_high'])} |" in sec
    p = r.study.power
    at = p[(p["method"] == "hybrid") & (p["magnitude_mdf"] == BELOW_MDF)]
    assert len(at) == 4
    assert f"in {num(at['rate'].min(), 3)} to {num(at['rate'].max(), 3)} of the runs" in sec
    name, why = recommend(r.scenario.alpha, float(fa["ci_high"].max()), r.confidence_options, "paper",
                          float(fa["rate"].max()))
    assert f"**Recommended confidence set: `{name}`**: {why}." in sec
    assert (f"--confidence-set {name}" in sec) == (name != "paper")
    for o in r.confidence_options:
        assert f"| `{o.name}` | {num(o.radius, 4)} |" in sec


def test_recommendation_follows_the_numbers():
    opts = [ConfidenceOption("paper", 2.45, 1.0, 0.971, {"f1": 1.0, "f2": 2.0}),
            ConfidenceOption("exact-box", 2.24, 0.91, 0.95, {"f1": 0.93, "f2": 1.86}),
            ConfidenceOption("calibrated", 1.81, 0.74, 0.865, {"f1": 0.8, "f2": 1.7}, 0.95)]
    name, why = recommend(0.05, SLACK * 0.05, opts, "paper")            # slack: at the edge
    assert name == "calibrated" and "0.8 to 0.85 x those of `paper`" in why and "0.9500" in why
    name, why = recommend(0.05, SLACK * 0.05 * 1.01, opts, "paper", 0.004)   # little slack: keep
    assert name == "paper" and "highest observed rate is 0.004" in why
    name, why = recommend(0.05, 0.06, opts, "paper")                    # not shown to hold
    assert name == "paper" and "check the model" in why
    assert recommend(0.05, 0.001, opts, "calibrated")[0] == "calibrated"


def test_conservatism_without_power_says_so(res):
    r = SimpleNamespace(study=replace(res.study, power=res.study.power.iloc[0:0]), scenario=res.scenario,
                        analysis=res.analysis)
    text = "\n".join(conservatism_section(r, None))
    assert f"no point at {BELOW_MDF:g} x MDF" in text and "Recommended" not in text
