"""The result of a study: :class:`Validation`, with its tables, its verdicts and
its files.

Whoever ran the study (:func:`fdsim.validate`, ``fdsim run``, ``fdsim
reproduce`` or ``fdsim plot --recompute``, all through
:func:`fdsim.study.pipeline.run`), the same result gives the same files:
:meth:`Validation.files` names them and their contents, and
:meth:`Validation.write_into` / :meth:`Validation.to_files` write them, the
latter through the staged, locked writer of the command line.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from fdsim.methods.paired import comparison_records
from fdsim.stats import CLAIM, FINDING, GUARANTEE, NOT_CLAIMED, NOT_JUDGED, VERDICT_WORDS, finding_word, verdict_of
from fdsim.study.io import output_dir, write_files

__all__ = ["Validation", "verdict_table", "verdict_summary", "exit_status", "RUN_FILES", "EXIT_OK", "EXIT_VIOLATED",
           "EXIT_INCONCLUSIVE"]

from fdsim.errors import EXIT_INCONCLUSIVE, EXIT_OK, EXIT_VIOLATED, exit_status  # noqa: E402  (re-exported)


def _verdict_word(value) -> str:
    """A verdict cell (a Verdict, a str, a bool or None) as holds / violated / inconclusive / not judged."""
    if value is None or (isinstance(value, float) and math.isnan(value)) or value == "":
        return NOT_JUDGED
    if isinstance(value, bool) or hasattr(value, "item") and isinstance(value.item(), bool):
        return "holds" if bool(value) else "violated"
    return str(getattr(value, "value", value))


def verdict_table(study: Any, comparison: Any = None) -> pd.DataFrame:
    """The verdicts of a study, one row each: what is checked, on which
    configuration, the rate with its interval, the bound and the verdict.

    Rows: the false-alarm rate of each method under each disturbance model
    (bound ``alpha``, Theorem 5.2; for the comparison methods, which carry no
    guarantee, a *finding*: below alpha, above alpha or CI contains alpha,
    :data:`fdsim.stats.FINDING_WORDS`), then the miss rate of each fault at or
    above its MDF (bound ``alpha``), then the parts of the comparison claim when
    there is one.  ``kind`` says which: ``guarantee`` (the verdicts counted by
    :meth:`Validation.verdict_counts` and the exit status), ``finding`` or
    ``paper claim``.  ``runs_to_decide``: for an inconclusive verdict, the runs
    that would decide it if the rate stayed as observed.

    Examples
    --------
    >>> import fdsim
    >>> res = fdsim.validate(fdsim.load_scenario("vehicle").system, runs=200, seed=1,
    ...                      disturbances=("uniform",), progress=False)
    >>> list(res.verdicts.columns)                                # doctest: +NORMALIZE_WHITESPACE
    ['check', 'method', 'disturbance', 'fault', 'rate', 'ci_low', 'ci_high', 'level', 'bound', 'verdict',
     'runs_to_decide', 'kind']
    """
    rows = []
    level = getattr(getattr(study, "options", None), "level", math.nan)
    fa = study.false_alarm
    for i in fa.index:
        g = bool(fa.at[i, "guaranteed"])
        word = _verdict_word(fa.at[i, "verdict"]) if g else _finding(fa.at[i, "ci_low"], fa.at[i, "ci_high"],
                                                                       study.alpha)
        rows.append(_rate_row("false alarm <= alpha" if g else FA_FINDING, fa, i, study.alpha, word,
                              GUARANTEE if g else FINDING))
    det = study.detection
    for i in det.index:            # the miss rate (rate, ci_low, ci_high), judged at >= 1 x MDF only
        word = _verdict_word(det.at[i, "verdict"])
        if word not in (NOT_JUDGED, ""):
            rows.append(_rate_row("miss <= alpha at the MDF", det, i, study.alpha, word, GUARANTEE))
    claim = getattr(comparison, "claim", None)
    claimed = bool(getattr(claim, "claimed", True))
    for p in getattr(claim, "parts", None) or []:
        # A part the paper does not claim for this system is measured, not judged.
        word = _verdict_word(p.verdict)
        rows.append({"check": f"comparison: {p.name}" + ("" if claimed else f" (measured {word})"), "method": "",
                     "disturbance": getattr(comparison, "disturbance", ""), "fault": "", "rate": math.nan,
                     "ci_low": math.nan, "ci_high": math.nan, "level": level, "bound": math.nan,
                     "verdict": word if claimed else NOT_CLAIMED, "runs_to_decide": None, "kind": CLAIM})
    return pd.DataFrame(rows, columns=VERDICT_COLUMNS)


#: The columns of :func:`verdict_table`.
VERDICT_COLUMNS = ["check", "method", "disturbance", "fault", "rate", "ci_low", "ci_high", "level", "bound", "verdict",
                   "runs_to_decide", "kind"]
#: The check of a false-alarm row of a detector without a guarantee.
FA_FINDING = "false alarm (finding)"


def _rate_row(check: str, table: pd.DataFrame, i, bound: float, verdict: str, kind: str) -> dict:
    """A verdict row judging the rate of row ``i`` of ``table`` (false alarms, or misses of one fault)."""
    return {"check": check, "method": table.at[i, "method"], "disturbance": table.at[i, "disturbance"],
            "fault": table.at[i, "fault"] if "fault" in table else "none",
            "rate": float(table.at[i, "rate"]), "ci_low": float(table.at[i, "ci_low"]),
            "ci_high": float(table.at[i, "ci_high"]), "level": float(table.at[i, "level"]), "bound": bound,
            "verdict": verdict, "runs_to_decide": _rtd(table, i), "kind": kind}


def _rtd(frame: pd.DataFrame, i) -> int | None:
    """``runs_to_decide`` of a row (``None`` when absent or empty)."""
    if "runs_to_decide" not in frame:
        return None
    v = frame.at[i, "runs_to_decide"]
    return None if v is None or pd.isna(v) else int(v)


def _finding(lo: float, hi: float, bound: float, name: str = "alpha") -> str:
    """Where the interval ``[lo, hi]`` lies against ``bound`` (a finding, :data:`fdsim.stats.FINDING_WORDS`)."""
    return finding_word(verdict_of(float(lo), float(hi), bound), name)


def verdict_summary(table: pd.DataFrame) -> str:
    """One line on a verdict table: the guarantee verdicts counted by word, then
    the findings, then the paper's claim, each apart (a claim part or a finding
    never counts as a guarantee verdict).

    Examples
    --------
    >>> t = pd.DataFrame({"verdict": ["holds", "below alpha", "violated"],
    ...                   "kind": ["guarantee", "finding", "paper claim"]})
    >>> verdict_summary(t)
    'guarantee verdicts 1 holds, 0 violated, 0 inconclusive; findings 1 below alpha; paper claim parts 1 violated'
    """
    def count(kind, words=None):
        got = [str(w) for w, k in zip(table["verdict"], table["kind"]) if k == kind]
        words = words or list(dict.fromkeys(got))
        return ", ".join(f"{got.count(w)} {w}" for w in words)

    parts = [f"guarantee verdicts {count(GUARANTEE, list(VERDICT_WORDS))}"]
    for kind, name in ((FINDING, "findings"), (CLAIM, "paper claim parts")):
        if (table["kind"] == kind).any():
            parts.append(f"{name} {count(kind)}")
    return "; ".join(parts)


#: Every file of a run's result set (Monte Carlo or importance sampling): a new
#: run replaces the whole set, so that no file of an earlier run is left beside it.
RUN_FILES = ("per_step.csv", "false_alarm.csv", "detection.csv", "confusion.csv", "power.csv", "summary.json",
             "comparison.csv", "comparison_per_step.csv", "fair_comparison.csv", "roc.csv", "power_own_mdf.csv", "false_alarm_is.csv", "miss_is.csv")


@dataclass(frozen=True, eq=False)
class Validation:
    """The result of one study (:func:`fdsim.validate` and every command that runs one).

    Attributes
    ----------
    scenario : Scenario
        What was simulated (a system defined in code is wrapped in one), with the
        configuration's ``alpha`` and confidence set applied.
    analysis : Analysis
        The sets and MDFs the detector used.
    config : StudyConfig
        The configuration the study ran with.
    study : StudyResult or None
        The Monte Carlo study with every table (``None`` under ``estimator = "is"``).
    comparison : ComparisonResult or None
        The paired comparison, when comparison methods were asked for on the nominal model.
    rare : RareStudyResult or None
        The importance-sampling study (``estimator = "is"``).
    provenance : dict
        Versions, the scenario's SHA-256, the seed and the command (see :mod:`fdsim.study.provenance`).
    seconds : float
        Wall time of the simulation.
    notes : tuple of str
        What a reader should know about how the study ran (a model mismatch, a skipped stage).

    Examples
    --------
    >>> import fdsim
    >>> res = fdsim.validate(fdsim.load_scenario("vehicle").system, runs=200, seed=1,
    ...                      disturbances=("uniform",), progress=False)
    >>> res                                                        # doctest: +ELLIPSIS
    Validation('vehicle', alpha=0.05, 200 runs x 100 steps, disturbances uniform, methods hybrid; ...)
    >>> res.false_alarm[["disturbance", "rate"]].shape
    (1, 2)
    """

    scenario: Any
    analysis: Any
    config: Any
    study: Any = None
    comparison: Any = None
    rare: Any = None
    provenance: dict = field(default_factory=dict)
    seconds: float = 0.0
    notes: tuple[str, ...] = ()
    #: The mission check (``horizon`` set): a :class:`fdsim.study.mission.MissionStudy`.
    mission: Any = None

    @property
    def options(self):
        """The configuration (the name the study tables use)."""
        return self.config

    def _table(self, name: str) -> pd.DataFrame:
        if self.study is None:
            raise AttributeError(f"{name}: an importance-sampling study has no such table; see .rare")
        return getattr(self.study, name)

    @property
    def false_alarm(self) -> pd.DataFrame:
        """False-alarm rate at the evaluation step ``K``, per method and disturbance model
        (under importance sampling, the estimates of ``false_alarm_is.csv``)."""
        return self.rare.table if self.rare is not None else self.study.false_alarm

    @property
    def detection(self) -> pd.DataFrame:
        """Detection and miss rates, delays and isolation, per fault, method and disturbance model."""
        return self._table("detection")

    @property
    def per_step(self) -> pd.DataFrame:
        """The alarm rate at every step ``k`` with its interval, per configuration."""
        return self._table("per_step")

    @property
    def power(self) -> pd.DataFrame:
        """The power curve (empty unless ``power=True``)."""
        return self._table("power")

    @property
    def confusion(self) -> pd.DataFrame:
        """Isolation decisions at ``K`` against the true fault."""
        return self._table("confusion")

    @property
    def verdicts(self) -> pd.DataFrame:
        """One row per verdict (see :func:`verdict_table`)."""
        table = _rare_verdicts(self.rare) if self.rare is not None else verdict_table(self.study, self.comparison)
        if self.mission is not None:
            table = pd.concat([table, mission_verdicts(self.mission)], ignore_index=True)
        return table

    def verdict_counts(self) -> dict[str, int]:
        """How many guaranteed verdicts hold, are violated, are inconclusive."""
        counts = dict((self.rare or self.study).verdict_counts())
        for v in self.mission.verdicts() if self.mission is not None else ():
            counts[v["verdict"].value] = counts.get(v["verdict"].value, 0) + 1
        return counts

    def _study_summary(self) -> dict:
        doc = (self.rare or self.study).summary()
        if self.mission is not None:
            doc.update(self.mission.summary())
            doc["verdict_counts"] = self.verdict_counts()
        return doc

    def summary(self) -> dict:
        """The ``summary.json`` document, with the provenance."""
        return {**self._study_summary(), "provenance": self.provenance}

    def document(self) -> dict:
        """The JSON document of ``fdsim run --json``: :meth:`summary` and, with a
        comparison, its table, ``kappa`` and the paper's claim."""
        doc = self._study_summary()
        if self.comparison is not None:
            doc["kappa"] = self.config.kappa
            doc["comparison"] = comparison_records(self.comparison.table)
            doc["paper_claim"] = self.comparison.claim.as_dict() if self.comparison.claim is not None else None
        doc["provenance"] = self.provenance
        return doc

    def files(self) -> dict[str, Any]:
        """The result files by name, each a DataFrame (a CSV file) or a dict (a JSON
        file), in the order they are written.  The columns are described in
        ``docs/outputs.md``."""
        if self.rare is not None:
            out = dict(self.rare.files())
        else:
            st = self.study
            out = {"per_step.csv": st.per_step, "false_alarm.csv": st.false_alarm, "detection.csv": st.detection,
                   "confusion.csv": st.confusion}
            if not st.power.empty:
                out["power.csv"] = st.power
        out["summary.json"] = self.summary()
        if self.comparison is not None:
            out["comparison.csv"] = self.comparison.table
            out["comparison_per_step.csv"] = self.comparison.per_step
            fair = getattr(self.comparison, "fair", None)
            if fair is not None:
                out["fair_comparison.csv"] = fair.table
                out["roc.csv"] = fair.roc
        return out

    def write_into(self, folder: str | Path) -> list[Path]:
        """Write :meth:`files` into ``folder`` (each file atomically); returns the paths.
        The command line calls this inside its staged output folder."""
        return write_files(folder, self.files())

    def to_files(self, out: str | Path) -> list[Path]:
        """Write the files of ``fdsim run`` into the folder ``out``, through the same
        staged and locked writer as the command line: the earlier run set in ``out``
        is replaced whole, every other file there is kept.  Returns the final paths.

        Examples
        --------
        >>> import fdsim, tempfile
        >>> res = fdsim.validate(fdsim.load_scenario("vehicle").system, runs=100, seed=1,
        ...                      disturbances=("uniform",), progress=False)
        >>> sorted(p.name for p in res.to_files(tempfile.mkdtemp()))    # doctest: +NORMALIZE_WHITESPACE
        ['confusion.csv', 'detection.csv', 'false_alarm.csv', 'per_step.csv', 'summary.json']
        """

        with output_dir(out, replaces=RUN_FILES) as stage:
            out = Path(out)
            names = [p.name for p in self.write_into(stage)]
        return [out / n for n in names]

    def __repr__(self) -> str:
        o = self.config
        verdicts = verdict_summary(self.verdicts)
        est = "" if o.estimator == "mc" else ", importance sampling"
        return (f"Validation({self.scenario.name!r}, alpha={self.scenario.alpha:g}, {o.runs} runs x {o.steps} steps, "
                f"disturbances {','.join(o.disturbances)}, methods {','.join(o.methods)}{est}; {verdicts})")


def mission_verdicts(ms) -> pd.DataFrame:
    """The verdict rows of the mission check: any false alarm within ``T`` steps
    against ``beta`` per set and disturbance (the per-step set only set against
    ``beta``: it has no window guarantee).  The faulty windows are reported in
    ``mission_detection`` without entering the verdicts."""
    rows = []
    for r in ms.rows:
        word = r["verdict"] if r["guaranteed"] else _finding(r["ci_low"], r["ci_high"], r["beta"], "beta")
        rows.append({"check": f"any false alarm in {r['T']} steps <= beta" if r["guaranteed"] else
                     f"any false alarm in {r['T']} steps (finding)", "method": r["set"],
                     "disturbance": r["disturbance"], "fault": "none", "rate": r["rate"], "ci_low": r["ci_low"],
                     "ci_high": r["ci_high"], "level": r["level"], "bound": r["beta"], "verdict": word,
                     "runs_to_decide": None, "kind": GUARANTEE if r["guaranteed"] else FINDING})
    return pd.DataFrame(rows, columns=VERDICT_COLUMNS)


def _rare_verdicts(rare) -> pd.DataFrame:
    """The verdict rows of an importance-sampling study (false alarms, then misses at the MDF)."""
    fa = rare.table
    rows = [_rate_row("false alarm <= alpha", fa, i, rare.alpha, _verdict_word(fa.at[i, "verdict"]), GUARANTEE)
            for i in fa.index]
    if rare.misses:
        m = rare.miss_table
        rows += [_rate_row("miss <= alpha at the MDF", m, i, rare.alpha,
                           _verdict_word(m.at[i, "verdict"]) if bool(m.at[i, "guaranteed"]) else NOT_JUDGED,
                           GUARANTEE)
                 for i in m.index]
    return pd.DataFrame(rows, columns=VERDICT_COLUMNS)
