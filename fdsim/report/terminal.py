"""The terminal summary of ``fdsim run``: the verdicts first, one line each.

By default the summary fits in :data:`MAX_LINES` lines of at most
:data:`WIDTH` characters: a header, the verdicts (each one line: verdict,
what is checked, where, the rate and its interval), the comparison claim's
parts when there is one, and where the full tables are.  When the verdicts do
not fit, the miss-rate verdicts that hold are folded into one line per method
and disturbance model (every other verdict keeps its own line).  ``verbose``
adds the full tables below.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import pandas as pd

from fdsim._format import format_table
from fdsim.methods.paired import format_comparison
from fdsim.stats import FINDING, NOT_CLAIMED, VERDICT_WORDS, finding_word, finding_words, interval_words

__all__ = ["WIDTH", "MAX_LINES", "verdict_lines", "render_run_summary", "render_validation", "clip",
           "verdict_text", "summary_tables", "format_rare", "format_mission_rows"]

WIDTH = 100
MAX_LINES = 40
#: The width of the verdict column: the longest verdict or finding word (fdsim.stats).
WORD = max(len(w) for w in (*VERDICT_WORDS, *finding_words(), NOT_CLAIMED))


def clip(line: str, width: int = WIDTH) -> str:
    """``line`` cut to ``width`` characters (an ellipsis marks the cut).

    Examples
    --------
    >>> clip("x" * 120, 10)
    'xxxxxxx...'
    """
    return line if len(line) <= width else line[: width - 3] + "..."


def _num(x: float, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}g}"


def _where(r) -> str:
    parts = [str(r["method"]), str(r["disturbance"])]
    if r["fault"] not in ("", "none"):
        parts.append(str(r["fault"]))
    return " ".join(p for p in parts if p)


def verdict_lines(verdicts: pd.DataFrame, budget: int | None = None) -> list[str]:
    """One line per verdict of :func:`fdsim.study.result.verdict_table`.

    With ``budget`` (a number of lines) and more verdicts than that, the miss
    verdicts that hold are folded per method and disturbance model.

    Examples
    --------
    >>> v = pd.DataFrame([{"check": "false alarm <= alpha", "method": "hybrid", "disturbance": "uniform",
    ...                    "fault": "none", "rate": 0.031, "ci_low": 0.025, "ci_high": 0.038, "level": 0.99,
    ...                    "bound": 0.05, "verdict": "holds"}])
    >>> verdict_lines(v)
    ['holds             false alarm <= alpha      hybrid uniform    0.031 [0.025, 0.038] vs 0.05']
    """
    def line(r) -> str:
        # a finding names its bound in its word (below alpha, ...)
        finding = (r.get("kind") if hasattr(r, "get") else None) == FINDING
        rate = "" if isinstance(r["rate"], float) and math.isnan(r["rate"]) else (
            f"{_num(r['rate'], 3)} [{_num(r['ci_low'], 3)}, {_num(r['ci_high'], 3)}]"
            + ("" if finding or isinstance(r["bound"], float) and math.isnan(r["bound"]) else
               f" vs {_num(r['bound'])}"))
        word = str(r["verdict"])
        rtd = r.get("runs_to_decide") if hasattr(r, "get") else None
        if word == "inconclusive" and rtd is not None and not (isinstance(rtd, float) and math.isnan(rtd)):
            word += f" (~{int(rtd)} runs)"
        return f"{word:<{WORD}} {str(r['check']):<25} {_where(r):<17} {rate}".rstrip()

    rows = [r for _, r in verdicts.iterrows()]
    if budget is None or len(rows) <= budget:
        return [line(r) for r in rows]
    out, folded = [], {}
    for r in rows:
        if str(r["check"]).startswith("miss") and str(r["verdict"]) == "holds":
            key = (r["method"], r["disturbance"])
            folded.setdefault(key, []).append(r)
            if len(folded[key]) == 1:
                out.append(key)
        else:
            out.append(r)
    lines = []
    for item in out:
        if isinstance(item, tuple):
            g = folded[item]
            worst = max(g, key=lambda x: x["ci_high"])
            lines.append(f"{'holds':<{WORD}} {'miss <= alpha at the MDF':<25} {item[0]} {item[1]:<10} "
                         f"{len(g)} faults, highest ci_high {_num(worst['ci_high'])} ({worst['fault']})")
        else:
            lines.append(line(item))
    return lines


def _claim_lines(comparison: Any) -> list[str]:
    """The verdict of the paper's whole comparison claim (its parts are verdict rows)."""
    claim = getattr(comparison, "claim", None)
    if claim is None:
        return []
    parts = getattr(claim, "parts", None)
    if parts is not None and not isinstance(claim, dict):
        # the parts are verdict rows already (fdsim.study.result.verdict_table); here the whole claim
        if not getattr(claim, "claimed", True):
            return [f"{NOT_CLAIMED:<{WORD}} the paper's comparison claim: not claimed by the paper for this system; "
                    f"measured {str(getattr(claim.verdict, 'value', claim.verdict))} (comparison.csv; --verbose)"]
        return [f"{str(getattr(claim.verdict, 'value', claim.verdict)):<{WORD}} the paper's comparison claim, all parts "
                f"(comparison.csv; --verbose)"]
    if isinstance(claim, dict) and "holds" in claim:
        return [f"{'holds' if claim['holds'] else 'not shown':<{WORD}} the paper's comparison claim "
                f"(comparison.csv; --verbose)"]
    return []


def render_run_summary(*, scenario: str, opts: Any, alpha: float, verdicts: pd.DataFrame, out_dir: Any,
                       seconds: float, comparison: Any = None, files: Iterable[Any] = (), verbose: bool = False,
                       tables: str = "", width: int = WIDTH, max_lines: int = MAX_LINES, size: str | None = None,
                       notes: Iterable[str] = (), findings: Iterable[str] = ()) -> str:
    """The summary printed by ``fdsim run``.

    Parameters
    ----------
    scenario, opts, alpha
        The scenario's name, the study options and ``alpha``.
    verdicts : DataFrame
        :func:`fdsim.study.result.verdict_table` of the study.
    out_dir, files
        Where the files went, and their paths.
    seconds : float
        Wall time.
    comparison
        The comparison result, if any.
    verbose : bool
        Also print ``tables`` (the full text tables) after the summary.
    size : str, optional
        How many runs (default ``"<opts.runs> runs"``).
    notes : iterable of str
        Lines printed under the header (a model mismatch, a skipped stage).
    findings : iterable of str
        Lines printed after the verdicts: what the study found that is not a verdict.
    width, max_lines : int
        The limits of the default summary.

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> o = NS(runs=100, steps=50, seed=1, init="zero", mode="error", level=0.99)
    >>> txt = render_run_summary(scenario="s", opts=o, alpha=0.05, verdicts=pd.DataFrame(
    ...     columns=["check", "method", "disturbance", "fault", "rate", "ci_low", "ci_high", "level", "bound",
    ...              "verdict"]), out_dir="out", seconds=1.0)
    >>> print(txt)
    s: 100 runs x 50 steps, seed 1, init zero, mode error, alpha 0.05 (1.0 s)
    Verdicts (rate [ci_low, ci_high] vs bound, 99% Clopper-Pearson):
      (none)
    wrote the files to out/ (columns: docs/outputs.md); --verbose prints the tables
    """
    size = size or f"{opts.runs} runs"
    head = [f"{scenario}: {size} x {opts.steps} steps, seed {opts.seed}, init {opts.init}, "
            f"mode {opts.mode}, alpha {alpha:g} ({seconds:.1f} s)", *notes,
            f"Verdicts (rate [ci_low, ci_high] vs bound, {interval_words(opts)}):"]
    claim = _claim_lines(comparison)
    findings = list(findings)
    n = len(list(files))
    tail = [f"wrote {n or 'the'} files to {out_dir}/ (columns: docs/outputs.md); --verbose prints the tables"]
    budget = max_lines - len(head) - len(claim) - len(findings) - len(tail) - (1 if claim else 0)
    body = ["  " + x for x in verdict_lines(verdicts, None if verbose else budget)] or ["  (none)"]
    if len(body) > budget and not verbose:
        body = body[: budget - 1] + [f"  ... {len(body) - budget + 1} more verdicts: --verbose"]
    lines = head + body + ([""] + ["  " + c for c in claim] if claim else []) + findings + tail
    text = "\n".join(clip(x, width) for x in lines)
    if verbose and tables:
        text += "\n\n" + tables
    return text


def transient_lines(study) -> list[str]:
    """One line on the study's transient misses (:func:`fdsim.stats.miss_windows`), or none."""
    windows = getattr(study, "transient_misses", None) or []
    if not windows:
        return []
    last = max(windows, key=lambda w: w["k_last"])
    # A window: a fault at >= 1 x its steady MDF missed more often than alpha, decisively.
    return [f"transient misses (findings, not verdicts): {len(windows)} windows, the last k = {last['k_first']}.."
            f"{last['k_last']} ({last['fault']}/{last['disturbance']}), in summary.json"]


def verdict_text(verdict, guaranteed: bool = True, runs_to_decide=None) -> str:
    """A verdict for the terminal: ``holds``, ``VIOLATED``, ``inconclusive (~N runs)``;
    for methods without a guarantee, the finding (where the interval lies against
    alpha, :data:`fdsim.stats.FINDING_WORDS`)."""
    v = str(verdict) if verdict is not None and verdict == verdict else ""
    if not v:
        return "-"
    if not guaranteed:
        return finding_word(v)
    if v == "inconclusive":
        ok = runs_to_decide is not None and runs_to_decide == runs_to_decide
        return f"inconclusive (~{int(runs_to_decide)} runs)" if ok else "inconclusive"
    return "VIOLATED" if v == "violated" else v


def summary_tables(res) -> str:
    """The full false-alarm, detection and worst-case tables of the study result ``res``, as terminal text."""
    o = res.options
    lk = o.looks
    how = lk.describe() + (f"; --runs auto: looks at {', '.join(map(str, lk.totals))} runs" if lk.sequential else "")
    fa = res.false_alarm
    fa = fa.assign(verdict=[verdict_text(r["verdict"], bool(r["guaranteed"]), r["runs_to_decide"])
                            for _, r in fa.iterrows()])
    out = []
    if o.truth is not None:
        out.append(f"truth (what the simulator draws): {o.truth.describe()}; the detector keeps the nominal model")
    out += [f"False alarms at the evaluation step k = {o.steps} (alpha = {res.alpha:g}, {how}):",
            format_table(fa.to_dict("records"), ["method", "disturbance", "runs", "rate", "ci_low", "ci_high",
                                                 "verdict", "any_alarm_fraction"]),
            "  (any_alarm_fraction: at least one alarm over the horizon; the theorem bounds the per-step rate)"]
    if len(res.detection):
        d = res.detection
        d = d.assign(miss_verdict=[verdict_text(r["verdict"], True, r["runs_to_decide"]) for _, r in d.iterrows()])
        out += ["", "Detection at the evaluation step (fault after k = %d; rate = miss rate):" % o.onset,
                format_table(d.to_dict("records"), ["method", "fault", "disturbance", "magnitude_mdf", "runs",
                                                    "steady_detection_rate", "ci_high", "miss_verdict",
                                                    "median_delay", "median_isolation_delay"])]
    for w in res.worst_vertices:
        out.append(worst_targets_line(w, w["method"]))
    c = res.verdict_counts()
    out.append(f"guarantee verdicts: {c['holds']} holds, {c['violated']} violated, {c['inconclusive']} inconclusive")
    return "\n".join(out)


def worst_targets_line(w: dict, who: str) -> str:
    """The worst vertex found by successive elimination (:func:`fdsim.stats.elimination_outcome`) in one line."""
    kept = "" if w.get("survivors") is None else f", {len(w['survivors'])} kept by the elimination"
    return (f"worst-case targets ({who}): {w['vertices_covered']} of {w['vertices']} vertices of R_z "
            f"covered in {w['groups']} groups{kept}; deciding group (vertices {w['vertices_from']}-"
            f"{w['vertices_to']}): rate {w['rate']:.4g}, CI [{w['ci_low']:.4g}, {w['ci_high']:.4g}] at level "
            f"{w['level']:.5g}, {w['runs']} runs: {verdict_text(w['verdict'], True, w['runs_to_decide'])}")


def format_rare(res) -> str:
    """The importance-sampling false-alarm results ``res`` as terminal text: the table, then the notes per
    disturbance."""
    t = res.table.to_dict("records")
    lines = [f"False alarms at the evaluation step k = {res.options.steps} by importance sampling "
             f"(alpha = {res.alpha:g}, {res.options.level:.0%} empirical-Bernstein interval):",
             format_table(t, ["method", "disturbance", "rate", "ci_low", "ci_high", "verdict", "runs", "alarm_runs",
                              "ess_alarm", "low_ess", "headline"])]
    for e in res.estimates:
        if e.worst_vertex is not None:
            lines.append("  " + worst_targets_line(e.worst_vertex, "hybrid, importance sampling")
                         + f"; average over the vertices {e.rate:.4g} [{e.ci_low:.4g}, {e.ci_high:.4g}] "
                           f"from {e.pooled_runs} runs")
        for n in e.notes:
            lines.append(f"  note ({e.disturbance}): {n}")
        if e.runs_to_decide:
            lines.append(f"  {e.disturbance}: about {e.runs_to_decide} runs would decide")
    if res.misses:
        m = res.miss_table.assign(verdict=[v if g else f"{v} (not judged: transient at K)"
                                           for v, g in zip(res.miss_table["verdict"], res.miss_table["guaranteed"])])
        lines += [f"Misses of each fault at 1 x its MDF at k = {res.options.steps} by importance sampling "
                  f"(bound alpha = {res.alpha:g}):",
                  format_table(m.to_dict("records"), ["fault", "disturbance", "rate", "ci_low", "ci_high", "verdict",
                                                      "runs", "missed_runs", "ess_missed"])]
        for e in res.misses:
            for n in e.notes:
                if "weight" in n and "above the box bound" in n:
                    lines.append(f"  note ({e.fault}, {e.disturbance}): {n}")
    lines.append("  (" + res.summary()["scope"] + ")")
    return "\n".join(lines)


def format_mission_rows(ms) -> str:
    """The healthy-window rows of a mission check as a table (the importance-sampling
    path; the Monte Carlo path prints them among the verdicts)."""
    rows = ms.rows
    if not rows:
        return ""
    r0 = rows[0]
    est = "importance sampling" if r0.get("estimator") == "is" else "Monte Carlo"
    cols = ["set", "disturbance", "rate", "ci_low", "ci_high", "verdict", "runs", "headline"]
    if r0.get("estimator") == "is":
        cols.insert(7, "ess_alarm")
    shown = [{**r, "verdict": r["verdict"] if r["guaranteed"] else f"{r['verdict']} (no window guarantee)"}
             for r in rows]
    return "\n".join([f"Any false alarm within T = {r0['T']} steps by {est} (beta = {r0['beta']:g}, "
                      f"{r0['level']:.0%} interval):", format_table(shown, cols)])


def render_validation(res, *, out_dir: Any, files: Iterable[Any] = (), verbose: bool = False) -> str:
    """The terminal summary of a :class:`~fdsim.study.result.Validation` (``fdsim run``):
    the verdicts first; ``verbose`` adds the full tables."""
    cfg = res.config
    if res.rare is not None:
        return "\n".join([f"scenario {res.scenario.name}: {cfg.runs} importance-sampled runs x {cfg.steps} steps "
                          f"per configuration, seed {cfg.seed} ({res.seconds:.1f} s)", format_rare(res.rare),
                          *([format_mission_rows(res.mission)] if res.mission is not None else []),
                          f"wrote {out_dir}/"])
    tables = ""
    if verbose:
        tables = summary_tables(res.study)
        if res.comparison is not None:
            tables += "\n\n" + format_comparison(res.comparison)
    size = f"{cfg.runs} runs" if cfg.max_runs is None else f"{cfg.runs} to {cfg.max_runs} runs (auto)"
    return render_run_summary(scenario=res.scenario.name, opts=cfg, alpha=res.scenario.alpha,
                              verdicts=res.verdicts, out_dir=out_dir, seconds=res.seconds,
                              comparison=res.comparison, files=files, verbose=verbose, tables=tables, size=size,
                              notes=res.notes, findings=transient_lines(res.study))
