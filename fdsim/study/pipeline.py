"""The one run pipeline of a study.

:func:`run` takes a system or a scenario and a :class:`~fdsim.model.config.StudyConfig`
and returns a :class:`~fdsim.study.result.Validation`.  Every way of running a
study goes through it: :func:`validate` (the Python API), ``fdsim run``,
``fdsim reproduce`` and ``fdsim plot --recompute``.  The steps, in order:

1. the scenario, with the configuration's ``alpha`` and confidence set;
2. its analysis (the sets R_z, R_g, R and the MDFs, Theorem 5.3);
3. the workers: local threads, or a Dask cluster (``scheduler``);
4. the study: for comparison methods on the nominal model, the paired
   comparison (:func:`fdsim.methods.paired.run_comparison`), then the Monte Carlo
   study of every configuration (:func:`fdsim.study.core.run_study`), which takes
   from the comparison the configurations both simulate
   (:func:`fdsim.study.core.shares_comparison_runs`), then the fair comparison;
   or, with ``estimator = "is"``, the importance-sampling study
   (:func:`fdsim.simulation.rare.rare_study`);
5. with a ``horizon``, the mission check: any false alarm within ``horizon``
   steps against ``beta`` for the per-step, Bonferroni, horizon and persistence
   sets (:func:`fdsim.study.mission.run_mission`);
6. the provenance.
"""
from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Mapping, Sequence
from typing import Any

from fdsim.analysis.core import analyse_scenario
from fdsim.errors import Interrupted, SimulationError, step
from fdsim.methods.fair import run_fair
from fdsim.methods.paired import run_comparison
from fdsim.model.config import StudyConfig, config_from_kwargs
from fdsim.model.scenario import Scenario, as_scenario  # noqa: F401  (re-exported)
from fdsim.model.truth import Truth, truth_from_table
from fdsim.simulation.rare import rare_study
from fdsim.study.core import run_study, shares_comparison_runs
from fdsim.study.mission import run_mission
from fdsim.study.progress import ProgressBar, study_runs
from fdsim.study.provenance import provenance, system_sha256
from fdsim.study.result import Validation

__all__ = ["run", "validate", "as_scenario", "scenario_for", "truth_of"]


def scenario_for(sc: Scenario, config: StudyConfig) -> Scenario:
    """``sc`` with the configuration's ``alpha`` and confidence set (when given)."""
    changes = {k: getattr(config, k) for k in ("alpha", "confidence_set") if getattr(config, k) is not None}
    changes = {k: v for k, v in changes.items() if getattr(sc, k) != v}
    return dataclasses.replace(sc, **changes) if changes else sc


def truth_of(value: Any, model) -> Any:
    """A :class:`~fdsim.model.truth.Truth` from ``value``: a Truth, or a mapping of the
    keys of ``[truth]`` and ``--truth`` (``{"Q_v_scale": 16}``), checked against ``model``."""

    if value is None or isinstance(value, Truth):
        return value
    if not isinstance(value, Mapping):
        raise SimulationError(f"truth must be a Truth or a table of KEY = VALUE (e.g. {{'Q_v_scale': 4}}), "
                              f"got {value!r}"[:300])
    return truth_from_table(dict(value), model, where="truth")


def check_analysis(analysis: Any, sc: Scenario) -> None:
    """Refuse an analysis that was not made for ``sc``: another system, another
    ``alpha`` or another confidence set would judge the runs against the wrong sets."""
    if not hasattr(analysis, "R") or not hasattr(analysis, "faults"):
        raise SimulationError(f"analysis must be a fdsim Analysis (fdsim.analyse), got {type(analysis).__name__}")
    if analysis.alpha != sc.alpha or analysis.confidence_set != sc.confidence_set:
        raise SimulationError(f"analysis was made for alpha = {analysis.alpha:g}, confidence set "
                              f"{analysis.confidence_set!r}; the study asks for alpha = {sc.alpha:g}, "
                              f"{sc.confidence_set!r} (pass no analysis, or one made with those)")
    if analysis.model is not sc.model and system_sha256(analysis.model) != system_sha256(sc.model):
        raise SimulationError("analysis was made for another system than the one validated (its matrices or "
                              "sets differ); pass no analysis, or fdsim.analyse of this system")


def _client(config: StudyConfig):
    if config.scheduler is None:
        return contextlib.nullcontext(None)
    from fdsim.simulation.cluster import dask_client  # deferred: dask, the optional extra fdsim[dask]

    local = config.scheduler == "local"
    return dask_client(local=local, scheduler=None if local else config.scheduler, workers=config.jobs)


def run(source: Any, config: StudyConfig | None = None, *, analysis: Any = None, progress: Any = None,
        command: str | None = None, client: Any = None) -> Validation:
    """Run the study of ``source`` under ``config``; the one pipeline behind
    :func:`validate`, ``fdsim run``, ``fdsim reproduce`` and ``fdsim plot``.

    Parameters
    ----------
    source : System, Model or Scenario
        What to validate.
    config : StudyConfig, optional
        The settings (default: the scenario's own, or the defaults for a system).
    analysis : Analysis, optional
        A finished analysis of the scenario under ``config``'s alpha and confidence set.
    progress : callable, bool or None
        ``progress(label, done, total)``, or ``True``/``False``/``None`` for a ``tqdm``
        bar (``None``: on a terminal only).
    command : str, optional
        The command line, for the provenance.
    client : dask.distributed.Client, optional
        A running client; otherwise ``config.scheduler`` says where the blocks run.

    Returns
    -------
    Validation

    Examples
    --------
    >>> import fdsim
    >>> from fdsim.model.config import config_from_kwargs
    >>> res = run(fdsim.load_scenario("vehicle"), config_from_kwargs(runs=200, disturbances=("uniform",),
    ...                                                              power=False), progress=False)
    >>> res.verdicts.loc[0, ["check", "method", "disturbance"]].tolist()
    ['false alarm <= alpha', 'hybrid', 'uniform']
    """

    sc = as_scenario(source)
    cfg = (config or sc.config).check()
    sc = scenario_for(sc, cfg)
    if analysis is not None:
        check_analysis(analysis, sc)
    an = analysis if analysis is not None else analyse_scenario(sc)
    notes = []
    if cfg.truth is not None:
        notes.append(f"truth (what the simulator draws): {cfg.truth.describe()}; the detector keeps the nominal "
                     f"model")
        if any(m != "hybrid" for m in cfg.methods):
            notes.append("(the paired comparison is defined for the nominal model: skipped under a truth; each "
                         "method's own rates are in the study tables)")
    if cfg.sequential:
        lk = cfg.looks
        shown = lk.totals if lk.count <= 8 else (*lk.totals[:3], "...", lk.totals[-1])
        notes.append(f"runs auto: looks at {', '.join(map(str, shown))} runs, each interval at level "
                     f"{lk.look_level:.5g} (Bonferroni over {lk.count} looks)")
    if progress is None or isinstance(progress, bool):
        total = study_runs(sc, an, cfg, comparison=cfg.compare) if cfg.estimator == "mc" else None
        bar = ProgressBar(total, desc=sc.name, enabled=progress)
    else:
        bar = contextlib.nullcontext(progress)
    study = comparison = rare = mission = None
    t0 = time.perf_counter()
    with (contextlib.nullcontext(client) if client is not None else _client(cfg)) as cl, bar as prog:
        try:
            with step(f"the simulation of {sc.name}"):
                if cfg.estimator == "is":
                    rare = rare_study(sc, an, cfg, client=cl, progress=prog)
                else:
                    # The comparison first: the study takes the configurations both simulate
                    # (shares_comparison_runs holds only with the comparison).
                    comparison = run_comparison(sc, an, cfg, progress=prog) if cfg.compare else None
                    study = run_study(sc, an, cfg, progress=prog, client=cl,
                                      shared=comparison.counts if shares_comparison_runs(cfg) else None)
                    if comparison is not None:
                        comparison.fair = run_fair(sc, an, cfg, comparison, study.false_alarm)
                if cfg.horizon is not None:
                    mission = run_mission(sc, an, cfg, client=cl)
        except KeyboardInterrupt:
            done = ", ".join(getattr(prog, "done_configs", None) or []) or "none"
            raise Interrupted(f"interrupted; completed configurations: {done}; no result file was written") from None
    seconds = time.perf_counter() - t0
    if study is not None:
        notes += study.notes
    prov = provenance(scenario_path=sc.path, model=sc.model, seed=cfg.seed, command=command)
    return Validation(sc, an, cfg, study, comparison, rare, prov, seconds, tuple(notes), mission)


def validate(
    system: Any,
    alpha: float | None = None,
    *,
    runs: int | str | None = None,
    max_runs: int | str | None = None,
    budget: float | None = None,
    seed: int | None = None,
    horizon: int | None = None,
    beta: float | None = None,
    persistence: int | str | None = None,
    disturbances: Sequence[str] | None = None,
    steps: int | None = None,
    onset: int | None = None,
    init: str | None = None,
    mode: str | None = None,
    magnitude: float | None = None,
    level: float | None = None,
    methods: Sequence[str] | None = None,
    kappa: float | None = None,
    power: bool | None = None,
    power_runs: int | None = None,
    truth: Any = None,
    estimator: str | None = None,
    confidence_set: str | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    isolation: str | None = None,
    config: StudyConfig | None = None,
    analysis: Any = None,
    progress: bool | None = True,
) -> Validation:
    """Validate the detector of ``system`` by vectorised Monte Carlo.

    Healthy runs under each bounded-disturbance model give the false-alarm rate
    at the evaluation step ``K`` against ``alpha`` (Theorem 5.2); each fault at
    ``magnitude`` times its MDF gives the detection rate, the miss rate (bound
    ``alpha`` at the MDF, Theorem 5.3), the delays and the isolation.  Every
    rate carries a Clopper-Pearson interval at ``level``.  The same study as
    ``fdsim run``: the same configuration, the same pipeline (:func:`run`), the
    same files (:meth:`Validation.to_files`).

    Parameters
    ----------
    system : System, Model or Scenario
        The system (a scenario supplies every default below from its file).
    alpha : float
        The false-alarm bound of the confidence set (0.05; a scenario's own).
    runs : int or "auto"
        Runs per configuration (20000), or ``"auto"``: rounds of 1000, 2000, ...
        runs up to ``max_runs`` (128000) until every verdict is decided;
        ``max_runs="auto"``: no cap but the time ``budget`` (seconds, 60 by default).
    steps, seed, onset : int
        Horizon ``K`` (100), seed (0), last healthy step (10).
    disturbances : sequence of str
        Bounded-disturbance models among ``uniform``, ``vertex``, ``worst`` (all three).
    init, mode : str
        Initial error (``stationary`` | ``zero`` | ``given``) and simulation mode (``error`` | ``plant``).
    magnitude : float
        Every fault at this multiple of its MDF (1).
    level : float
        Confidence level of the intervals (0.99).
    methods : sequence of str
        Detectors: ``hybrid`` and the comparison methods ``bounded``, ``chi2``,
        ``chi2-gauss-only`` (a system: hybrid only; a scenario: its own).
    kappa : float
        The bounded-only method's Gaussian enclosure, ``+-kappa sigma`` (3).
    power : bool
        Also simulate the power curve (``power_runs`` per point, ``runs / 4`` by
        default); off by default for a system, the scenario's setting for a scenario.
    truth : Truth or mapping
        A model mismatch: the simulator draws from the true model, the detector
        keeps the nominal one; the keys of ``--truth`` (``{"Q_v_scale": 16}``).
    estimator : str
        ``mc`` (plain Monte Carlo) or ``is`` (importance sampling of the steady
        false-alarm rate and of the miss rate at 1 x MDF, hybrid only).
    confidence_set : str
        How the Gaussian confidence set is built (``paper``; see :func:`fdsim.analyse`).
    horizon, beta, persistence
        The mission check: healthy windows of ``horizon`` steps judged against
        ``P(any false alarm) <= beta`` (0.05) for the per-step, Bonferroni, horizon and
        (with ``persistence = m``) ``m``-consecutive-exit sets, or (``persistence = "m/n"``)
        ``m``-of-the-last-``n`` sets (:func:`fdsim.mission`); with ``estimator = "is"``
        the windows are importance-sampled (:mod:`fdsim.simulation.mission_rare`).
    jobs : int
        Worker threads (2); the results do not depend on it.
    scheduler : str
        ``"local"`` (a local Dask cluster of ``jobs`` workers) or ``"tcp://host:port"``
        (needs ``fdsim[dask]``); default: local threads.
    isolation : str
        The isolation rule: ``swept`` (default; a fault is a candidate at any magnitude
        from its MDF on) or ``at-mdf`` (only in its faulty set (18b) at exactly the MDF).
    config : StudyConfig, optional
        A whole configuration instead of (or under) the keywords above.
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
    >>> res = fdsim.validate(fdsim.load_scenario("vehicle").system, runs=400, seed=1, disturbances=("uniform",),
    ...                      methods=("hybrid", "bounded"), truth={"Q_v_scale": 16}, progress=False)
    >>> res.verdicts.loc[res.verdicts["method"] == "hybrid", "verdict"].iloc[0]
    'violated'
    """
    if isinstance(system, Scenario):
        sc = system
        base = config or sc.config
    else:
        sc = as_scenario(system)
        base = config or StudyConfig(power=False)
    cfg = config_from_kwargs(
        base, runs=runs, max_runs=max_runs, seed=seed, disturbances=disturbances, steps=steps, onset=onset,
        init=init, mode=mode, magnitude=magnitude, level=level, methods=methods,
        kappa=kappa, power=power, power_runs=power_runs, truth=truth_of(truth, sc.model), estimator=estimator,
        alpha=alpha, confidence_set=confidence_set, jobs=jobs, scheduler=scheduler, budget=budget,
        isolation=isolation, horizon=horizon, beta=beta, persistence=persistence)
    return run(sc, cfg, analysis=analysis, progress=progress)
