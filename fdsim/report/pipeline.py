"""The figures of a scenario from its result files, and the files they need.

The orchestration behind ``fdsim plot`` and ``fdsim reproduce``:
:func:`ensure_results` finds (or computes) ``mdf.csv`` and the study files,
:func:`draw_figures` draws and writes every figure.

The set figures need the sets themselves, which are recomputed from the
scenario (a fraction of a second); the MDFs in ``mdf.csv`` must agree with
them, otherwise the result files belong to another version of the scenario and
the command stops.  The residual trajectories of Figs. 3, 4, 6 and 7 are
simulated here, one seeded run per fault.
"""
from __future__ import annotations

import functools
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

from fdsim.errors import FdsimError
from fdsim.methods.compare import cached_bounded_analysis
from fdsim.methods.registry import DETECTOR_BUILDERS
from fdsim.model.config import config_from_kwargs
from fdsim.report.tables import write_mdf
from fdsim.simulation.configs import run_configs
from fdsim.simulation.engine import FaultInjection, make_plan, run_power_curve, simulate_block
from fdsim.stats import steady_rate
from fdsim.study.core import build_detectors, config_seed, options_from_scenario
from fdsim.study.files import check_study_tables
from fdsim.study.io import shown, write_csv
from fdsim.study import pipeline as study_pipeline
from fdsim.study.provenance import command_line
from fdsim.study.result import RUN_FILES
from fdsim.tolerances import MDF_RTOL

#: Result files of ``fdsim run`` that the figures read.
STUDY_FILES = ("per_step.csv", "summary.json")


@dataclass(frozen=True)
class FigureFile:
    """One figure written: its name, a one-line caption and its files."""

    name: str
    caption: str
    png: Path
    pdf: Path


def log(msg: str) -> None:
    """Print ``msg`` to standard error."""
    print(msg, file=sys.stderr, flush=True)


def available_methods(requested) -> tuple[str, ...]:
    """``requested`` restricted to the methods a study can run."""

    return tuple(m for m in requested if m == "hybrid" or m in DETECTOR_BUILDERS)


# ------------------------------------------------------------ simulation
def trajectory_seed(seed: int, label: str, scale: float, disturbance: str) -> np.random.SeedSequence:
    """The seed sequence of the figure trajectory for fault ``label`` at ``scale``
    times its MDF under ``disturbance``."""

    return np.random.SeedSequence(config_seed(seed, "figure", label, f"{scale:g}", disturbance))


def fault_trajectory(sc, analysis, fault, *, scale: float = 1.0, seed: int | None = None,
                     disturbance: str = "uniform", steps: int | None = None, onset: int | None = None):
    """One seeded residual trajectory ``r_k``, ``k = 1..K`` (array (K, n_y)),
    healthy up to ``onset`` and with ``fault`` at ``scale`` times its MDF after."""
    s = sc.simulation
    steps = s.steps if steps is None else steps
    onset = s.onset if onset is None else onset
    seed = s.seed if seed is None else seed
    mag = scale * fault.mdf if math.isfinite(fault.mdf) else 0.0
    plan = make_plan(sc.model, analysis, steps=steps, onset=onset, disturbance=disturbance, init=s.init,
                     mode=s.mode, fault=FaultInjection(fault.kind, fault.index, mag), feedback=None,
                     u_ref=None if s.u_ref is None else np.array(s.u_ref),
                     initial=sc.initial if s.init == "given" else None)
    _, rec = simulate_block(plan, [], trajectory_seed(seed, fault.label, scale, disturbance), 1, record=True)
    return rec["r"][:, :, 0].copy()


def decision_traces(detectors, r: np.ndarray, true_label: str, onset: int):
    """Detection and isolation decisions of each detector along ``r`` (K, n_y)."""
    from fdsim.report.figures import DecisionTrace  # deferred: matplotlib, only when figures are drawn

    pts = np.ascontiguousarray(r.T)
    out = []
    for d in detectors:
        inside = np.asarray(d.inside(pts), dtype=bool)
        label = np.asarray(d.decide(pts, inside))
        out.append(DecisionTrace.from_decisions(d.name, ~inside, label, d.labels, true_label, onset))
    return out


def fdi_detectors(sc, analysis, methods=("hybrid", "bounded")):
    """The hybrid detector and, when fdsim.methods.compare is available, the bounded one."""

    use = available_methods(methods)
    opts = options_from_scenario(sc, methods=use)
    return build_detectors(sc, analysis, opts), use


# ------------------------------------------------------------ power at each method's own MDF
#: The comparison methods with an MDF of their own (a set-based detector).
OWN_MDF_METHODS = ("bounded",)


def own_mdf_power(sc, analysis, power: pd.DataFrame, *, jobs: int | None = None, seed: int | None = None,
                  progress=None) -> pd.DataFrame:
    """The power curve of each set-based comparison method at multiples of its
    own MDF (``power.csv`` is in units of the hybrid MDF, where the bounded-only
    method, whose MDF is several times larger, never alarms).

    Same magnitudes (in MDF units), runs per point and disturbance model as
    ``power``; the seeds are keyed apart from the study's.  Columns as
    ``power.csv`` (``rate``, ``ci_low``, ``ci_high``, ``level``) plus ``mdf``
    (the method's own MDF); ``magnitude_mdf`` is in units of that MDF.  Empty when ``power`` has no such method.
    """

    cols = ["method", "disturbance", "fault", "magnitude_mdf", "magnitude", "mdf", "alarms", "runs", "rate", "ci_low",
            "ci_high", "level"]
    methods = [m for m in OWN_MDF_METHODS if len(power) and m in set(power["method"])]
    if not methods:
        return pd.DataFrame(columns=cols)
    opts = options_from_scenario(sc, methods=tuple(methods), jobs=jobs, seed=seed)
    dets = build_detectors(sc, analysis, opts)
    own = {f.label: f for f in cached_bounded_analysis(sc, opts.kappa).faults}
    dist = str(power["disturbance"].iloc[0])
    runs = int(power["runs"].iloc[0])
    mags = sorted(set(float(m) for m in power["magnitude_mdf"]))
    s = sc.simulation

    def make(f, mm):
        return make_plan(sc.model, analysis, steps=opts.steps, onset=opts.onset, disturbance=dist, init=opts.init,
                         mode=opts.mode, fault=None if f is None else FaultInjection(f.kind, f.index, mm * f.mdf),
                         feedback=None, u_ref=None if s.u_ref is None else np.array(s.u_ref),
                         initial=sc.initial if opts.init == "given" else None)

    def curve(f, *, jobs, progress):
        # One simulation shared by the points where the fault only shifts the residuals
        # (fdsim.simulation.engine.run_power_curve), else one per point.
        return run_power_curve(lambda: make(None, 0.0), [make(f, mm) for mm in mags], dets, runs,
                               config_seed(opts.seed, "power-own-mdf", f.label, dist),
                               [config_seed(opts.seed, "power-own-mdf", f.label, mm, dist) for mm in mags],
                               jobs, progress, label=f"power own {f.label}")

    faults = [own[label] for label in dict.fromkeys(power["fault"])
              if label in own and math.isfinite(own[label].mdf) and own[label].mdf > 0]
    # One curve per fault, several at once (fdsim.simulation.configs).
    curves = run_configs([functools.partial(curve, f) for f in faults], opts.jobs, progress)
    rows = []
    for f, counts in zip(faults, curves):
        for mm, res in zip(mags, counts):
            for d in dets:
                st = steady_rate(res[d.name], opts.level)
                rows.append({"method": d.name, "disturbance": dist, "fault": f.label, "magnitude_mdf": mm,
                             "magnitude": mm * f.mdf, "mdf": f.mdf, "alarms": st["alarms"], "runs": st["runs"],
                             "rate": st["rate"], "ci_low": st["lo"], "ci_high": st["upper"],
                             "level": opts.level})
    return pd.DataFrame(rows, columns=cols)


# ------------------------------------------------------------ result files
def read_study_tables(out: Path) -> dict | None:
    """The frames the figures need, or ``None`` when a file is missing."""
    if not all((out / f).is_file() for f in STUDY_FILES):
        return None
    try:
        per_step = pd.read_csv(out / "per_step.csv", keep_default_na=False, na_values=[""])
        power = pd.read_csv(out / "power.csv", keep_default_na=False, na_values=[""]) \
            if (out / "power.csv").is_file() and (out / "power.csv").stat().st_size > 1 else pd.DataFrame()
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise FdsimError(f"cannot read the results in {out}: {' '.join(str(exc).split())}") from None
    needed = {"method", "disturbance", "fault", "k", "rate"}
    if not ({"lo", "hi"} <= set(per_step.columns) or {"ci_low", "ci_high"} <= set(per_step.columns)):
        needed |= {"ci_low", "ci_high"}
    if not needed <= set(per_step.columns):
        raise FdsimError(f"{out / 'per_step.csv'} lacks the columns {', '.join(sorted(needed - set(per_step.columns)))}")
    own = out / "power_own_mdf.csv"
    power_own = pd.read_csv(own, keep_default_na=False, na_values=[""]) \
        if own.is_file() and own.stat().st_size > 1 else None
    return {"per_step": per_step, "power": power, "summary": summary, "power_own_mdf": power_own}


def check_mdf_file(path: Path, analysis) -> None:
    """Stop when ``mdf.csv`` does not match the recomputed analysis."""
    try:
        frame = pd.read_csv(path)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise FdsimError(f"cannot read {path}: {exc}") from None
    if not {"fault", "mdf"} <= set(frame.columns):
        raise FdsimError(f"{path} lacks the columns fault and mdf")
    stored = dict(zip(frame["fault"], frame["mdf"]))
    for f in analysis.faults:
        v = stored.get(f.label)
        if v is None:
            raise FdsimError(f"{path} has no row for fault {f.label}; rerun fdsim mdf, or give --out another folder")
        v = float(v)
        same = (math.isinf(v) and math.isinf(f.mdf)) or \
            (math.isfinite(v) and math.isfinite(f.mdf) and abs(v - f.mdf) <= MDF_RTOL * max(abs(f.mdf), 1e-300))
        if not same:
            raise FdsimError(f"{path}: MDF of {f.label} is {v:.6g} but the scenario gives {f.mdf:.6g}; the result "
                             f"files are out of date (rerun fdsim mdf and fdsim run, or give --out another folder)")


# ------------------------------------------------------------ figures
def _transient_note(sc) -> str:
    """Why a residual trajectory wanders after the onset: the error dynamics
    ``A - L C`` take the residual to its steady shift through their transient."""
    try:
        A, L, C = (np.asarray(getattr(sc.model, n), dtype=float) for n in ("A", "L", "C"))
        poles = np.linalg.eigvals(A - L @ C)
    except (AttributeError, ValueError, np.linalg.LinAlgError):
        return ""
    rho = float(np.max(np.abs(poles)))
    slow = poles[np.abs(poles) >= rho - 1e-9]
    if rho < 0.9:
        return ""
    kind = "complex" if np.any(np.abs(slow.imag) > 1e-9) else "real"
    settle = math.ceil(math.log(0.05) / math.log(rho)) if 0 < rho < 1 else None
    return (f"After the fault the residual does not jump to the faulty set: it follows the transient of the error "
            f"dynamics A - LC, whose slowest poles are {kind} with |z| = {rho:.3f}, so it "
            + ("swings through a wide loop" if kind == "complex" else "drifts")
            + (f" and settles within about {settle} steps (5 %)." if settle else "."))


def draw_fair_figures(sc, analysis, comparison, fig_dir: Path, *, writer=None, width: str = "double") -> list[FigureFile]:
    """The figures of the fair comparison (:mod:`fdsim.report.comparison_figures`)
    of one scenario, ``width`` wide, written as :func:`draw_figures` writes its own."""
    from fdsim.report import figures as pl  # deferred: matplotlib, only when figures are drawn
    from fdsim.report.comparison_figures import draw_comparison_figures  # deferred: matplotlib, as above

    written: list[FigureFile] = []

    def save(fig, name, caption):
        png, pdf = (writer.save if writer is not None else pl.save_figure)(fig, fig_dir, name, caption=caption)[:2]
        written.append(FigureFile(name, caption, png, pdf))

    draw_comparison_figures(sc, analysis, comparison, fig_dir, save, width)
    return written


#: The fair comparison's result files (:mod:`fdsim.methods.fair`) that its figures read.
FAIR_FILES = ("fair_comparison.csv", "roc.csv")


def read_fair_comparison(sc, out: Path):
    """The fair comparison of the result files in ``out`` (``fair_comparison.csv``
    and ``roc.csv``, as ``fdsim run`` with a comparison method and ``fdsim
    reproduce`` write them), in the shape :func:`draw_fair_figures` takes, or
    ``None`` when either file is missing.  ``kappa`` is the bounded-only
    method's nominal threshold in ``roc.csv`` (else the scenario's)."""

    out = Path(out)
    if not all((out / f).is_file() for f in FAIR_FILES):
        return None
    try:
        table, roc = (pd.read_csv(out / f, keep_default_na=False, na_values=[""]) for f in FAIR_FILES)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise FdsimError(f"cannot read the fair comparison in {out}: {' '.join(str(exc).split())}") from None
    need = {"method", "fault", "magnitude_basis", "value", "nominal", "disturbance", "false_alarm_rate",
            "detection_rate", "healthy_runs"}
    if len(roc) and not need <= set(roc.columns):
        raise FdsimError(f"{out / 'roc.csv'} lacks the columns {', '.join(sorted(need - set(roc.columns)))}")
    if len(roc):
        roc = roc.assign(nominal=roc["nominal"].astype(str).str.lower().isin(("true", "1")))
    labels = {f.label for f in sc.all_faults()}
    stale = sorted({str(f) for f in (*table.get("fault", ()), *roc.get("fault", ()))} - labels)
    if stale:
        raise FdsimError(f"{out / 'fair_comparison.csv'} or roc.csv names faults the scenario does not have "
                         f"({', '.join(stale)}); the result files are out of date (rerun fdsim run {sc.name} with "
                         f"a comparison method, or give --out another folder)")
    nominal = roc[(roc["method"] == "bounded") & roc["nominal"]] if len(roc) else roc
    kappa = float(nominal["value"].iloc[0]) if len(nominal) else float(sc.config.kappa)
    dist = str(roc["disturbance"].iloc[0]) if len(roc) else "uniform"
    fair = SimpleNamespace(table=table, roc=roc, alpha=float(sc.alpha), disturbance=dist, kappa=kappa)
    return SimpleNamespace(fair=fair, bounded=cached_bounded_analysis(sc, kappa))


def draw_figures(sc, analysis, tables: dict, fig_dir: Path, *, fdi_scale: float = 1.0,
                 disturbance: str = "uniform", seed: int | None = None, writer=None,
                 width: str = "double") -> list[FigureFile]:
    """Draw and write every figure of one scenario, ``width`` (``single`` or
    ``double``) wide, each with its caption beside it (``name.txt``); returns
    what was written: those of :func:`draw_analysis_figures` (the steps and the
    onset of the study in ``tables``), then those of :func:`draw_study_figures`.

    ``writer``: a :class:`fdsim.report.figures.FigureWriter` (its workers render
    while this goes on; the files exist once it is closed), else each figure is
    written here before the next is drawn."""
    summary = tables.get("summary", {}) or {}
    s = sc.simulation
    early = draw_analysis_figures(sc, analysis, fig_dir, steps=int(summary.get("steps", s.steps)),
                                  onset=int(summary.get("onset", s.onset)), fdi_scale=fdi_scale,
                                  disturbance=disturbance, seed=seed, writer=writer, width=width)
    return early + draw_study_figures(sc, analysis, tables, fig_dir, writer=writer, width=width)


def _saver(fig_dir: Path, writer, written: list):
    from fdsim.report import figures as pl  # deferred: matplotlib, only when figures are drawn

    def save(fig, name, caption):
        paths = (writer.save if writer is not None else pl.save_figure)(fig, fig_dir, name, caption=caption)
        written.append(FigureFile(name, caption, paths[0], paths[1]))

    return save


def draw_analysis_figures(sc, analysis, fig_dir: Path, *, steps: int, onset: int, fdi_scale: float = 1.0,
                          disturbance: str = "uniform", seed: int | None = None, writer=None,
                          width: str = "double") -> list[FigureFile]:
    """The figures that need no study (:func:`draw_figures`): the MDF of each
    fault kind (``mdf_<kind>``), and on one seeded trajectory per fault of
    ``steps`` steps with the fault after ``onset``, the separation of the sets
    (``separation_<kind>``) and the decisions (``fdi``).  ``fdsim reproduce``
    draws them before its study, so that they render while it runs."""
    from fdsim.report import figures as pl  # deferred: matplotlib, only when figures are drawn

    pl.figure_width(width)
    written: list[FigureFile] = []
    save = _saver(fig_dir, writer, written)
    units, fault_units = getattr(sc, "output_units", None), getattr(sc, "fault_units", None) or {}
    kinds = [k for k in ("actuator", "sensor") if any(f.kind == k for f in analysis.faults)]
    for kind in kinds:
        fig, _ = pl.figure_mdf(sc.name, analysis, kind, units=units, fault_units=fault_units, width=width)
        save(fig, f"mdf_{kind}", pl.caption_mdf(analysis, kind))

    detectors, methods = fdi_detectors(sc, analysis)
    trajectories, traces = {}, {}
    for f in analysis.faults:
        if not math.isfinite(f.mdf):
            continue
        r = fault_trajectory(sc, analysis, f, scale=fdi_scale, seed=seed, disturbance=disturbance, steps=steps,
                             onset=onset)
        trajectories[f.label] = r
        traces[f.label] = decision_traces(detectors, r, f.label, onset)
    first_alarms = {lab: next((t.detection_time for t in tr if t.method == "hybrid"), None)
                    for lab, tr in traces.items()}
    note = (f"One seeded run per fault, {disturbance} bounded disturbances, fault {fdi_scale:g} x its MDF "
            f"after k = {onset}.")
    transient = _transient_note(sc)
    for kind in kinds:
        fig, _ = pl.figure_separation(sc.name, analysis, kind, trajectories, onset=onset, units=units,
                                      first_alarms=first_alarms, width=width)
        save(fig, f"separation_{kind}", pl.caption_separation(analysis, kind, note + " The first alarm is the "
                                                              "hybrid detector's.", transient))
    if traces:
        missing = "" if "bounded" in methods else " The bounded-only method is unavailable: hybrid only."
        fig, _ = pl.figure_fdi(sc.name, traces, width=width)
        save(fig, "fdi", f"Detection and isolation decisions against k on the trajectories of the separation "
                         f"figures, {' vs '.join(methods)} (Fig. 7 style), over the 50 steps after the fault. "
                         f"Unknown: an alarm with r_k in no faulty set; ambiguous: r_k in several. {note}{missing}")
    return written


def draw_study_figures(sc, analysis, tables: dict, fig_dir: Path, *, writer=None,
                       width: str = "double") -> list[FigureFile]:
    """The figures of the study in ``tables`` (:func:`draw_figures`): the per-step
    coverage of each method (``coverage_<method>``) and the power curves (``power``)."""
    from fdsim.report import figures as pl  # deferred: matplotlib, only when figures are drawn

    pl.figure_width(width)
    written: list[FigureFile] = []
    save = _saver(fig_dir, writer, written)
    fault_units = getattr(sc, "fault_units", None) or {}
    summary = tables.get("summary", {}) or {}
    onset = int(summary.get("onset", sc.simulation.onset))
    runs = summary.get("runs")
    per_step, power = tables["per_step"], tables["power"]
    # The level the per-step bands were computed at (per look under --runs auto).
    level = float(per_step["level"].iloc[0]) if "level" in per_step and len(per_step) else summary.get("level")
    for m in dict.fromkeys(per_step["method"]):
        transient = summary.get("transient_misses") or []
        fig, _ = pl.figure_coverage(sc.name, per_step, sc.alpha, method=m, onset=onset, level=level, runs=runs,
                                    fault_units=fault_units, width=width, transient=transient)
        save(fig, f"coverage_{m}", pl.caption_coverage(m, runs, level, transient))
    if len(power):
        pdist = str(power["disturbance"].iloc[0])
        own = tables.get("power_own_mdf")
        prun = int(power["runs"].iloc[0])
        fig, _ = pl.figure_power(sc.name, power, sc.alpha, runs=prun, disturbance=pdist, own_mdf=own, width=width)
        save(fig, "power", pl.caption_power(pdist, prun))
    return written


def ensure_results(sc, analysis, out: Path, *, runs: int | None = None, jobs: int | None = None,
                   power_runs: int | None = None, progress: bool | None = None) -> dict:
    """``mdf.csv`` and the study files in ``out``, computing what is missing.

    Results that exist are never replaced: a study of another size than
    ``runs`` asks for, or for another alpha, or an incomplete set of study
    files, stops with a one-line error that says which ``fdsim run`` command
    recomputes them.  ``mdf.csv`` must agree with the analysis
    (:func:`check_mdf_file`).

    Returns the tables :func:`draw_figures` takes.
    """
    out = Path(out)
    mdf_path = out / "mdf.csv"
    if not mdf_path.is_file():
        log(f"{sc.name}: writing {shown(mdf_path)}")
        write_mdf(sc, analysis, out)
    else:
        check_mdf_file(mdf_path, analysis)
    tables = read_study_tables(out)
    how = (f"fdsim plot never replaces results: recompute them with fdsim run {sc.name}"
           f"{f' --runs {runs}' if runs is not None else ''} --out {shown(out.parent)}, or give --out another folder")
    if tables is not None:
        check_study_tables(sc, out, tables)
        have = tables["summary"].get("runs")
        if runs is not None and have != runs:
            raise FdsimError(f"{shown(out)} holds a study of {have} runs per configuration, --runs asks for {runs}; "
                             f"{how}")
        if tables["summary"].get("alpha") not in (None, sc.alpha):
            raise FdsimError(f"{shown(out)} holds a study for alpha = {tables['summary'].get('alpha')}, not "
                             f"{sc.alpha:g}; {how}")
        log(f"{sc.name}: using the results in {shown(out)} ({have} runs per configuration)")
    else:
        partial = [name for name in RUN_FILES if (out / name).exists()]
        if partial:
            raise FdsimError(f"{shown(out)} holds an incomplete study ({', '.join(partial)}, without "
                             f"{' or '.join(f for f in STUDY_FILES if not (out / f).is_file())}); {how}")
        cfg = config_from_kwargs(sc.config, runs=runs, jobs=jobs, power_runs=power_runs, estimator="mc",
                                 methods=available_methods(sc.comparison.methods))
        log(f"{sc.name}: running the Monte Carlo study ({cfg.runs} runs x {cfg.steps} steps, "
            f"{', '.join(cfg.methods)}; results missing in {shown(out)})")
        res = study_pipeline.run(sc, cfg, analysis=analysis, progress=progress, command=command_line())
        res.write_into(out)
        tables = read_study_tables(out)
    if tables.get("power_own_mdf") is None and len(tables["power"]):
        own = own_mdf_power(sc, analysis, tables["power"], jobs=jobs)
        if len(own):
            log(f"{sc.name}: power curves at each method's own MDF -> {out / 'power_own_mdf.csv'}")
            write_csv(out / "power_own_mdf.csv", own)
            tables["power_own_mdf"] = own
    return tables
