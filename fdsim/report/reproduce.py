"""Reproduction: every result of the shipped scenarios, and ``REPORT.md``.

For each scenario: the MDF table (``mdf.csv``, the code path of ``fdsim mdf``),
the Monte Carlo study under every bounded-disturbance model with every
available method (the files of ``fdsim run``), the paired comparison with the
bounded-only and chi-square detectors (``comparison.csv``), and the figures
(``figures/``, as ``fdsim plot``), and every confidence set analysed for the
conservatism discussion.  Then ``REPORT.md`` with the glossary, the tables, the
verdicts and links to every figure.

The default size is chosen so that the whole command finishes within about
three minutes on two cores; ``--runs`` scales it up (the power curve follows
with a quarter of the runs unless ``--power-runs`` is given).
"""
from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

from fdsim import __version__
from fdsim.analysis.core import analyse_scenario
from fdsim.analysis.isolability import isolability
from fdsim.errors import FdsimError, Interrupted, ScenarioError
from fdsim.model.config import FIELDS, config_from_kwargs
from fdsim.model.scenario import load_scenario
from fdsim.model.shipped import resolve_scenario, shipped_scenarios
from fdsim.report.delays import delay_note, write_delay_mdf
from fdsim.report.design import write_design
from fdsim.report.discussion import confidence_options
from fdsim.report.markdown import ScenarioResults, render_report, verdicts, write_report
from fdsim.report.pipeline import (FigureFile, available_methods, draw_analysis_figures, draw_fair_figures,
                                   draw_study_figures, own_mdf_power)
from fdsim.report.tables import write_isolability, write_mdf
from fdsim.simulation.engine import DISTURBANCES
from fdsim.study.io import result_sets, shown, write_csv
from fdsim.study.pipeline import run

from fdsim.choices import DEFAULT_RUNS, DEFAULT_SCENARIOS, POWER_FRACTION  # noqa: E402, F401  (re-exported)


#: Gaussian windows per horizon of the mission figure, at least (the horizon radius is an
#: order statistic of them at beta = 0.05).
MISSION_MIN_SAMPLES = 1000


def log(msg: str, t0: float | None = None) -> None:
    """Print ``msg`` to standard error."""
    stamp = f"[{time.perf_counter() - t0:6.1f} s] " if t0 is not None else ""
    print(f"{stamp}{msg}", file=sys.stderr, flush=True)


def scenario_paths(arg: str | None) -> list[Path]:
    """The scenario files named (comma-separated paths or shipped names), or
    every shipped scenario."""

    if arg is not None:                        # "" is refused, not read as "the shipped ones"
        paths = []
        for q in (q.strip() for q in arg.split(",")):
            if q and (p := resolve_scenario(q)) not in paths:
                paths.append(p)
        if not paths:
            raise ScenarioError("--scenarios must name at least one scenario file")
        return paths
    return list(shipped_scenarios().values())


def reproduce_config(sc, *, runs: int | None = None, power_runs: int | None = None, jobs: int | None = None,
                     isolation: str | None = None):
    """The study configuration ``fdsim reproduce`` runs for ``sc``, and the notes on
    how it differs from the scenario file's: the scenario's own settings under every
    disturbance model and with every available method, at most :data:`DEFAULT_RUNS`
    runs per configuration unless ``runs`` says otherwise; ``isolation`` overrides the
    scenario's isolation rule."""

    own = sc.config
    notes = []
    if own.estimator != "mc":
        raise ScenarioError(f"{sc.name}: fdsim reproduce runs the Monte Carlo study (its report and figures need "
                            f"the per-step tables), got simulation.estimator = {own.estimator!r}; use fdsim run "
                            f"for the importance-sampling study")
    if runs is None and not own.sequential and own.runs > DEFAULT_RUNS:
        runs = DEFAULT_RUNS
        notes.append(f"The scenario file asks for {own.runs} runs per configuration; reproduce used its default "
                     f"of {runs} so that the whole command stays within about three minutes on two cores "
                     f"(`fdsim reproduce --runs {own.runs}` uses the scenario's size).")
    elif runs is not None and (runs != own.runs or own.sequential):
        notes.append(f"Runs per configuration set by --runs ({runs}; the scenario file asks for "
                     f"{'auto' if own.sequential else own.runs}).")
    methods = available_methods(own.methods)
    if len(methods) < len(own.methods):
        notes.append("The comparison methods are not available in this installation: hybrid only.")
    cfg = config_from_kwargs(own, runs=runs, power_runs=power_runs, jobs=jobs, methods=methods,
                             disturbances=DISTURBANCES, isolation=isolation)
    return cfg, notes


def study_size(sc, cfg) -> int:
    """Trajectory-steps of the Monte Carlo study of ``cfg`` on ``sc``, the healthy
    configuration and one per fault under each disturbance model (the comparison and
    the power curves grow with it): the order in which :func:`reproduce` runs the scenarios."""
    runs = cfg.max_runs if cfg.sequential else cfg.runs
    return int(cfg.steps) * int(runs) * (1 + len(sc.all_faults())) * len(cfg.disturbances)


def reproduce_scenario(sc, out_base: Path, *, runs: int | None = None, power_runs: int | None = None,
                       jobs: int | None = None, scale: float = 1.0, t0: float | None = None,
                       progress=None, command: str | None = None, isolation: str | None = None, writer=None,
                       width: str = "double"):
    """Everything for one scenario: ``mdf.csv``, the study and the comparison
    (the files of ``fdsim run``, by the same pipeline) and the figures.

    ``progress``: ``True``/``False``/``None`` (on a terminal only) for a bar,
    or a callback ``progress(label, done, total)``.  ``writer``: a
    :class:`fdsim.report.figures.FigureWriter` that renders the figures on its
    workers (they exist once it is closed); else they are written here.  Returns a
    :class:`fdsim.report.markdown.ScenarioResults`.
    """
    t0 = time.perf_counter() if t0 is None else t0

    start = time.perf_counter()
    cfg, notes = reproduce_config(sc, runs=runs, power_runs=power_runs, jobs=jobs, isolation=isolation)
    an = analyse_scenario(sc)
    out = out_base / sc.name
    rows = write_mdf(sc, an, out)
    iso = isolability(sc, analysis=an, warn=False)
    write_isolability(iso, out)
    log(f"{sc.name}: MDF of {len(rows)} faults -> {shown(out / 'mdf.csv')}", t0)
    delays = write_delay_mdf(sc, an, out, max(1, cfg.steps - cfg.onset), figure_dir=out / "figures", writer=writer,
                             width=width)
    log(f"{sc.name}: MDF within d = 1..{delays.delays} steps -> {shown(out / 'mdf_delay.csv')}", t0)
    notes = [delay_note(delays, sc.name), *notes]
    # The figures that need no study first: they render on the figure workers while the
    # confidence sets of the conservatism section (the calibrated one takes seconds) are
    # analysed and the study runs.
    log(f"{sc.name}: figures of the MDF and of one trajectory per fault", t0)
    figures = draw_analysis_figures(sc, an, out / "figures", steps=cfg.steps, onset=cfg.onset,
                                    fdi_scale=scale, writer=writer, width=width)
    options = confidence_options(sc, an)
    log(f"{sc.name}: confidence sets {', '.join(o.name for o in options)} analysed for the conservatism section", t0)
    size = f"{cfg.runs} to {cfg.max_runs} (auto)" if cfg.sequential else str(cfg.runs)
    log(f"{sc.name}: Monte Carlo study, {size} runs x {cfg.steps} steps per configuration, "
        f"disturbances {', '.join(cfg.disturbances)}, methods {', '.join(cfg.methods)}, power "
        f"{cfg.power_runs or max(1, cfg.runs // POWER_FRACTION)} runs per point", t0)
    res = run(sc, cfg, analysis=an, progress=progress, command=command)
    res.write_into(out)
    tables = {"per_step": res.per_step, "power": res.power, "summary": res.study.summary(), "power_own_mdf": None}
    if len(res.power):
        log(f"{sc.name}: power curves at each method's own MDF", t0)
        own = own_mdf_power(sc, an, res.power, jobs=jobs)
        if len(own):
            write_csv(out / "power_own_mdf.csv", own)
            tables["power_own_mdf"] = own
    log(f"{sc.name}: figures of the study", t0)
    figures += draw_study_figures(sc, an, tables, out / "figures", writer=writer, width=width)
    if res.comparison is not None:
        figures += draw_fair_figures(sc, an, res.comparison, out / "figures", writer=writer, width=width)
    mission = reproduce_mission(sc, an, cfg, out / "figures", t0, writer=writer, width=width)
    seconds = time.perf_counter() - start
    log(f"{sc.name}: done in {seconds:.1f} s ({len(figures) + 1} figures)", t0)
    return ScenarioResults(sc, an, rows, res.study, res.comparison, figures, out, seconds, notes + list(res.notes),
                           mission, isolability=iso, confidence_options=options)


def reproduce_mission(sc, an, cfg, fig_dir: Path, t0: float | None = None, writer=None, width: str = "double"):
    """The mission-level trade-off of ``sc`` (:mod:`fdsim.report.mission`, sized to take
    seconds), ``width`` wide: ``(curves, figure file)``.  A study smaller than the default
    runs a smaller one too: at most its own runs per simulated window and twice as many
    Gaussian windows per horizon, never more than :mod:`fdsim.report.mission` asks."""
    from fdsim.report.figures import save_figure  # deferred: matplotlib, only when figures are drawn
    from fdsim.report.mission import (MISSION_BETA, MISSION_RUNS, MISSION_SAMPLES,
                                      figure_mission, mission_curves)  # deferred: matplotlib

    t1 = time.perf_counter()
    runs = int(cfg.max_runs if cfg.sequential else cfg.runs)
    curves = mission_curves(sc, an, seed=cfg.seed, jobs=cfg.jobs, level=cfg.level,
                            samples=min(MISSION_SAMPLES, max(MISSION_MIN_SAMPLES, 2 * runs)),
                            runs=min(MISSION_RUNS, runs))
    log(f"{sc.name}: mission-level false alarms at beta = {MISSION_BETA:g} ({time.perf_counter() - t1:.1f} s)", t0)
    caption = (f"P(any false alarm within T) against T for the per-step, Bonferroni, horizon and persistence sets "
               f"(beta = {MISSION_BETA:g}): the Gaussian bound as lines, the simulated rates under uniform and "
               f"worst as points with {cfg.level:.0%} Clopper-Pearson intervals; "
               f"{'below' if width == 'single' else 'right'}: each set's MDF over today's per-step MDF.")
    png, pdf = (writer.save if writer is not None else save_figure)(figure_mission(curves, width), fig_dir,
                                                                    "mission",
                                                                    caption=caption)[:2]
    return curves, FigureFile("mission", caption, png, pdf)


def reproduce(scenarios: str | None = None, out: str | Path = "results", *, runs: int | None = None,
              power_runs: int | None = None, jobs: int | None = None, scale: float = 1.0,
              progress: bool | None = None, command: str = "fdsim reproduce", alpha: float | None = None,
              confidence_set: str | None = None, design: bool = False,
              isolation: str | None = None, width: str = "double") -> tuple[Path, list]:
    """Reproduce every result of the scenarios (default: the shipped ones) and
    write ``REPORT.md`` into ``out``.

    Every scenario is loaded and validated, and the output folder checked,
    before any work.  ``width``: the figures' width, ``single`` (3.5 in) or
    ``double`` (7 in).  ``alpha`` and ``confidence_set`` override every
    scenario's ``[analysis]``; ``isolation`` every scenario's isolation rule.  With ``design``, an observer gain is also
    designed for each scenario (:func:`fdsim.analysis.design.design_gain`, in
    ``<out>/<name>/design/``; several minutes).  Returns the report's path and
    the per-scenario results.

    Examples
    --------
    >>> import tempfile
    >>> path, results = reproduce("vehicle", tempfile.mkdtemp(), runs=64, power_runs=16,
    ...                           progress=False)    # doctest: +SKIP
    >>> path.name                                     # doctest: +SKIP
    'REPORT.md'
    """

    t0 = time.perf_counter()

    from fdsim.report.figures import figure_width  # deferred: matplotlib, once the arguments are read

    figure_width(width)                   # a bad width stops before any work
    changes = {}
    if alpha is not None:
        changes["alpha"] = FIELDS["alpha"][0](alpha, "alpha")
    if confidence_set is not None:
        changes["confidence_set"] = FIELDS["confidence_set"][0](confidence_set, "confidence_set")
    loaded = [replace(load_scenario(p), **changes) for p in scenario_paths(scenarios)]
    # every configuration checked before any work
    configs = [reproduce_config(sc, runs=runs, power_runs=power_runs, jobs=jobs, isolation=isolation)[0]
               for sc in loaded]
    names = [sc.name for sc in loaded]
    if len(set(names)) < len(names):
        raise ScenarioError(f"--scenarios names two scenarios called {max(names, key=names.count)!r}; "
                            f"their results would overwrite each other")
    # Every scenario folder and REPORT.md are staged and swapped in together at the end.
    from fdsim.report.figures import FigureWriter  # deferred: matplotlib, once the checks have passed

    # The figures render on their own processes (as many as the study's threads)
    # while the next scenario runs; all are written before the report.
    with result_sets(Path(out), [*names, "REPORT.md"]) as out_base, \
            FigureWriter(max(c.jobs for c in configs)) as writer:
        done: dict[int, object] = {}
        try:
            # The smallest studies first: their figures render on the workers while the
            # larger ones run.  The report keeps the order of --scenarios.
            for i in sorted(range(len(loaded)), key=lambda i: study_size(loaded[i], configs[i])):
                done[i] = reproduce_scenario(loaded[i], out_base, runs=runs, power_runs=power_runs, jobs=jobs,
                                             scale=scale, t0=t0, progress=progress, command=command,
                                             isolation=isolation, writer=writer, width=width)
            results = [done[i] for i in range(len(loaded))]
            writer.wait()
            log(f"figures written ({sum(len(r.figures) for r in results)})", t0)
        except KeyboardInterrupt:
            names_done = ", ".join(loaded[i].name for i in sorted(done)) or "none"
            raise Interrupted(f"interrupted; completed scenarios: {names_done}; REPORT.md was not written") from None
        report = out_base / "REPORT.md"
        text = render_report(results, report.parent, command=command, seconds=time.perf_counter() - t0,
                             version=_version())
        bad = write_report(report, text)
        if bad:
            raise FdsimError(f"{shown(report)} links to missing files: {', '.join(bad)}")
        if design:
            for sc in loaded:
                t1 = time.perf_counter()
                res, d = write_design(sc, out_base / sc.name / "design")
                log(f"{sc.name}: gain design ({res.options.objective}), rho {res.rho0:.4f} -> {res.rho:.4f}, "
                    f"objective {res.value0:.4g} -> {res.value:.4g}; wrote {shown(d)} "
                    f"({time.perf_counter() - t1:.0f} s)", t0)
    return Path(out) / "REPORT.md", results


def _version() -> str:
    return __version__


def summary_rows(results) -> list[dict]:
    """One summary dict per scenario result (verdicts, runs, figures, seconds)."""

    rows = []
    for r in results:
        v = verdicts(r)
        rows.append({"scenario": r.scenario.name, "runs": r.study.options.runs,
                     "false_alarm": "-" if v["fa_verdict"] is None else
                     ("VIOLATED" if v["fa_verdict"] == "violated" else v["fa_verdict"]),
                     "max_upper": v["max_ci_high"],
                     "miss_at_mdf": "-" if v["miss_held"] is None else f"{v['miss_held']}/{v['miss_total']} hold",
                     "paper_claim": v["claim"], "figures": len(r.figures), "seconds": round(r.seconds, 1)})
    return rows


