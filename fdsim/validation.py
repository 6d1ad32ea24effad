"""Monte Carlo validation of a system, as a library call.

:func:`validate` runs the study of ``fdsim run`` (healthy runs under each
bounded-disturbance model, every fault at a multiple of its MDF, optionally the
power curve and the comparison methods) on a :class:`~fdsim.system.System` or
a scenario, and returns a :class:`Validation`: the tables as DataFrames, the
verdicts, and :meth:`Validation.to_files`, which writes the files of
``fdsim run``.
"""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from fdsim.analysis.core import Analysis, analyse
from fdsim.errors import SimulationError
from fdsim.io import write_csv, write_json
from fdsim.provenance import provenance as _provenance
from fdsim.scenario import ComparisonSettings, Scenario, SimulationSettings
from fdsim.simulation.engine import DISTURBANCES

__all__ = ["Validation", "validate", "as_scenario", "write_run_files", "verdict_table"]


def as_scenario(system: Any, *, alpha: float = 0.05, confidence_set: str = "paper", name: str | None = None,
                simulation: SimulationSettings | None = None,
                comparison: ComparisonSettings | None = None) -> Scenario:
    """A :class:`~fdsim.scenario.Scenario` around a system defined in code (a
    scenario is returned as it is).

    Examples
    --------
    >>> import fdsim
    >>> sc = as_scenario(fdsim.load_scenario("vehicle").system, alpha=0.01)
    >>> sc.name, sc.alpha, len(sc.all_faults())
    ('vehicle', 0.01, 4)
    """
    if isinstance(system, Scenario):
        return system
    if not hasattr(system, "A_cl"):
        raise SimulationError(f"system must be a fdsim.System, a Model or a Scenario, got {type(system).__name__}")
    nm = name or getattr(system, "name", "system")
    return Scenario(name=nm, description="", model=system, alpha=alpha, confidence_set=confidence_set,
                    simulation=simulation or SimulationSettings(), comparison=comparison or ComparisonSettings())


def _pick(*values):
    return next(v for v in values if v is not None)


def _verdict_word(value) -> str:
    """A verdict cell (a Verdict, a str, a bool or None) as holds / violated / inconclusive / not judged."""
    if value is None or (isinstance(value, float) and math.isnan(value)) or value == "":
        return "not judged"
    if isinstance(value, bool) or hasattr(value, "item") and isinstance(value.item(), bool):
        return "holds" if bool(value) else "violated"
    return str(getattr(value, "value", value))


def verdict_table(study: Any, comparison: Any = None) -> pd.DataFrame:
    """The verdicts of a study, one row each: what is checked, on which
    configuration, the rate with its interval, the bound and the verdict.

    Rows: the false-alarm rate of each method under each disturbance model
    (bound ``alpha``, Theorem 5.2; for the comparison methods the rate is only
    set against ``alpha``), then the miss rate of each fault at or above its MDF
    (bound ``alpha``), then the parts of the comparison claim when there is one.
    ``runs_to_decide``: for an inconclusive verdict, the runs that would decide
    it if the rate stayed as observed.

    Examples
    --------
    >>> import fdsim
    >>> res = fdsim.validate(fdsim.load_scenario("vehicle").system, runs=200, seed=1,
    ...                      disturbances=("uniform",), progress=False)
    >>> list(res.verdicts.columns)                                # doctest: +NORMALIZE_WHITESPACE
    ['check', 'method', 'disturbance', 'fault', 'rate', 'ci_low', 'ci_high', 'level', 'bound', 'verdict',
     'runs_to_decide']
    """
    rows = []
    level = getattr(getattr(study, "options", None), "level", math.nan)
    fa = study.false_alarm
    for i in fa.index:
        g = bool(fa.at[i, "guaranteed"])
        word = _verdict_word(fa.at[i, "verdict"])
        rows.append({"check": "false alarm <= alpha" if g else "false alarm vs alpha",
                     "method": fa.at[i, "method"], "disturbance": fa.at[i, "disturbance"], "fault": "none",
                     "rate": float(fa.at[i, "rate"]), "ci_low": float(fa.at[i, "ci_low"]),
                     "ci_high": float(fa.at[i, "ci_high"]), "level": float(fa.at[i, "level"]),
                     "bound": study.alpha,
                     "verdict": word if g else f"rate {_vs_alpha(fa.at[i, 'ci_low'], fa.at[i, 'ci_high'], study.alpha)}",
                     "runs_to_decide": _rtd(fa, i)})
    det = study.detection
    for i in det.index:            # the miss rate (rate, ci_low, ci_high), judged at >= 1 x MDF only
        word = _verdict_word(det.at[i, "verdict"])
        if word in ("not judged", ""):
            continue
        rows.append({"check": "miss <= alpha at the MDF", "method": det.at[i, "method"],
                     "disturbance": det.at[i, "disturbance"], "fault": det.at[i, "fault"],
                     "rate": float(det.at[i, "rate"]), "ci_low": float(det.at[i, "ci_low"]),
                     "ci_high": float(det.at[i, "ci_high"]), "level": float(det.at[i, "level"]),
                     "bound": study.alpha, "verdict": word, "runs_to_decide": _rtd(det, i)})
    claim = getattr(comparison, "claim", None)
    for p in getattr(claim, "parts", None) or []:
        rows.append({"check": f"comparison: {p.name}", "method": "", "disturbance":
                     getattr(comparison, "disturbance", ""), "fault": "", "rate": math.nan, "ci_low": math.nan,
                     "ci_high": math.nan, "level": level, "bound": math.nan,
                     "verdict": _verdict_word(p.verdict), "runs_to_decide": None})
    cols = ["check", "method", "disturbance", "fault", "rate", "ci_low", "ci_high", "level", "bound", "verdict",
            "runs_to_decide"]
    return pd.DataFrame(rows, columns=cols)


def _rtd(frame: pd.DataFrame, i) -> int | None:
    """``runs_to_decide`` of a row (``None`` when absent or empty)."""
    if "runs_to_decide" not in frame:
        return None
    v = frame.at[i, "runs_to_decide"]
    return None if v is None or pd.isna(v) else int(v)


def _vs_alpha(lo: float, hi: float, alpha: float) -> str:
    if hi < alpha:
        return "< alpha"
    if lo > alpha:
        return "> alpha"
    return "~ alpha"


def write_run_files(study: Any, comparison: Any, out: str | Path, provenance: dict | None = None) -> list[Path]:
    """Write the files of ``fdsim run`` into ``out`` (each atomically).

    ``per_step.csv``, ``false_alarm.csv``, ``detection.csv``, ``confusion.csv``,
    ``power.csv`` (when there is a power curve) and ``summary.json`` (with ``provenance`` when given), and,
    with a comparison, ``comparison.csv`` and ``comparison_per_step.csv``.
    Returns the paths written.  The columns are described in ``docs/outputs.md``.
    """
    out = Path(out)
    paths = list(study.write(out))
    if provenance is not None:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        summary["provenance"] = provenance
        write_json(out / "summary.json", summary)
    if comparison is not None:
        write_csv(out / "comparison.csv", comparison.table)
        write_csv(out / "comparison_per_step.csv", comparison.per_step)
        paths += [out / "comparison.csv", out / "comparison_per_step.csv"]
    return paths


@dataclass(frozen=True, eq=False)
class Validation:
    """The result of :func:`validate`.

    Attributes
    ----------
    scenario : Scenario
        What was simulated (a system defined in code is wrapped in one).
    analysis : Analysis
        The sets and MDFs the detector used.
    study : StudyResult
        The study with every table.
    comparison : ComparisonResult or None
        The paired comparison, when comparison methods were asked for.
    provenance : dict
        Versions, the scenario's SHA-256 and the seed (see :mod:`fdsim.provenance`).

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

    scenario: Scenario
    analysis: Analysis
    study: Any
    comparison: Any = None
    provenance: dict = field(default_factory=dict)

    @property
    def false_alarm(self) -> pd.DataFrame:
        """False-alarm rate at the evaluation step ``K``, per method and disturbance model."""
        return self.study.false_alarm

    @property
    def detection(self) -> pd.DataFrame:
        """Detection and miss rates, delays and isolation, per fault, method and disturbance model."""
        return self.study.detection

    @property
    def per_step(self) -> pd.DataFrame:
        """The alarm rate at every step ``k`` with its interval, per configuration."""
        return self.study.per_step

    @property
    def power(self) -> pd.DataFrame:
        """The power curve (empty unless ``power=True``)."""
        return self.study.power

    @property
    def confusion(self) -> pd.DataFrame:
        """Isolation decisions at ``K`` against the true fault."""
        return self.study.confusion

    @property
    def verdicts(self) -> pd.DataFrame:
        """One row per verdict (see :func:`verdict_table`)."""
        return verdict_table(self.study, self.comparison)

    def summary(self) -> dict:
        """The ``summary.json`` document, with the provenance."""
        return {**self.study.summary(), "provenance": self.provenance}

    def to_files(self, out: str | Path) -> list[Path]:
        """Write the files of ``fdsim run`` into the folder ``out``; returns their paths.

        Examples
        --------
        >>> import fdsim, tempfile
        >>> res = fdsim.validate(fdsim.load_scenario("vehicle").system, runs=100, seed=1,
        ...                      disturbances=("uniform",), progress=False)
        >>> sorted(p.name for p in res.to_files(tempfile.mkdtemp()))    # doctest: +NORMALIZE_WHITESPACE
        ['confusion.csv', 'detection.csv', 'false_alarm.csv', 'per_step.csv', 'summary.json']
        """
        return write_run_files(self.study, self.comparison, out, self.provenance)

    def __repr__(self) -> str:
        o = self.study.options
        counts: dict[str, int] = {}
        for w in self.verdicts["verdict"]:
            counts[w] = counts.get(w, 0) + 1
        verdicts = ", ".join(f"{n} {w}" for w, n in counts.items()) or "no verdicts"
        return (f"Validation({self.scenario.name!r}, alpha={self.scenario.alpha:g}, {o.runs} runs x {o.steps} steps, "
                f"disturbances {','.join(o.disturbances)}, methods {','.join(o.methods)}; {verdicts})")


def validate(
    system: Any,
    alpha: float | None = None,
    *,
    runs: int | None = None,
    seed: int | None = None,
    disturbances: Sequence[str] | None = None,
    steps: int | None = None,
    onset: int | None = None,
    init: str | None = None,
    mode: str | None = None,
    magnitude: float | None = None,
    level: float | None = None,
    methods: Sequence[str] | None = None,
    kappa: float | None = None,
    power: bool = False,
    power_runs: int | None = None,
    confidence_set: str | None = None,
    jobs: int | None = None,
    analysis: Analysis | None = None,
    progress: bool | None = True,
) -> Validation:
    """Validate the detector of ``system`` by vectorised Monte Carlo.

    Healthy runs under each bounded-disturbance model give the false-alarm rate
    at the evaluation step ``K`` against ``alpha`` (Theorem 5.2); each fault at
    ``magnitude`` times its MDF gives the detection rate, the miss rate (bound
    ``alpha`` at the MDF, Theorem 5.3), the delays and the isolation.  Every
    rate carries a Clopper-Pearson interval at ``level``.

    Parameters
    ----------
    system : System, Model or Scenario
        The system (a scenario supplies every default below from its file).
    alpha : float
        The false-alarm bound of the confidence set (0.05; a scenario's own).
    runs, steps, seed, onset : int
        Runs per configuration (20000), horizon ``K`` (100), seed (0), last
        healthy step (10).
    disturbances : sequence of str
        Bounded-disturbance models among ``uniform``, ``vertex``, ``worst`` (all three).
    init, mode : str
        Initial error (``stationary`` | ``zero``) and simulation mode (``error`` | ``plant``).
    magnitude : float
        Every fault at this multiple of its MDF (1).
    level : float
        Confidence level of the intervals (0.99).
    methods : sequence of str
        Detectors: ``hybrid`` and the comparison methods ``bounded``, ``chi2`` (hybrid only).
    kappa : float
        The bounded-only method's Gaussian enclosure, ``+-kappa sigma`` (3).
    power : bool
        Also simulate the power curve (``power_runs`` per point, ``runs / 4`` by default).
    confidence_set : str
        How the Gaussian confidence set is built (``paper``; see :func:`fdsim.analyse`).
    jobs : int
        Worker threads (2); the results do not depend on it.
    analysis : Analysis, optional
        A finished analysis of ``system`` to reuse.
    progress : bool or None
        One ``tqdm`` bar across every configuration; ``False`` silences it,
        ``None`` shows it on a terminal only.

    Returns
    -------
    Validation

    Examples
    --------
    >>> import fdsim
    >>> res = fdsim.validate(fdsim.load_scenario("vehicle"), runs=400, seed=1, disturbances=("uniform",),
    ...                      methods=("hybrid",), progress=False)
    >>> res.verdicts.loc[0, ["check", "disturbance"]].tolist()
    ['false alarm <= alpha', 'uniform']
    """
    from fdsim.progress import ProgressBar, study_runs
    from fdsim.study import options_from_scenario, run_study

    if isinstance(system, Scenario):
        sc = system
        if alpha is not None or confidence_set is not None:
            from dataclasses import replace

            sc = replace(sc, alpha=_pick(alpha, sc.alpha), confidence_set=_pick(confidence_set, sc.confidence_set))
        path = sc.path
    else:
        d = SimulationSettings()
        sim = SimulationSettings(runs=_pick(runs, d.runs), steps=_pick(steps, d.steps), seed=_pick(seed, d.seed),
                                 onset=_pick(onset, d.onset),
                                 disturbance=tuple(_pick(disturbances, d.disturbance)),
                                 init=_pick(init, d.init), mode=_pick(mode, d.mode), jobs=_pick(jobs, d.jobs),
                                 level=_pick(level, d.level))
        sc = as_scenario(system, alpha=_pick(alpha, 0.05), confidence_set=_pick(confidence_set, "paper"),
                         simulation=sim, comparison=ComparisonSettings(methods=("hybrid",)))
        path = None
    if disturbances is not None:
        disturbances = tuple(disturbances)
        for x in disturbances:
            if x not in DISTURBANCES:
                raise SimulationError(f"disturbances must be among {', '.join(DISTURBANCES)}, got {x!r}")
    opts = options_from_scenario(
        sc, runs=runs, steps=steps, seed=seed, onset=onset, disturbances=disturbances, init=init, mode=mode,
        level=level, jobs=jobs, methods=None if methods is None else tuple(methods), kappa=kappa,
        magnitude_scale=magnitude, power=power, power_runs=power_runs)
    an = analysis if analysis is not None else analyse(sc)
    compare = any(m != "hybrid" for m in opts.methods)
    bar = ProgressBar(study_runs(sc, an, opts, comparison=compare), desc=sc.name, enabled=progress)
    with bar:
        study = run_study(sc, an, opts, progress=bar)
        comparison = None
        if compare:
            from fdsim.methods.paired import run_comparison

            comparison = run_comparison(sc, an, opts, progress=bar)
    prov = _provenance(scenario_path=path, model=sc.model, seed=opts.seed)
    return Validation(sc, an, study, comparison, prov)
