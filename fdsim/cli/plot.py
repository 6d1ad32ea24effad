"""``fdsim plot``: the figures of a scenario, from the result files of
``fdsim mdf`` and ``fdsim run`` (computing whatever is missing).

The set figures need the sets themselves, which are recomputed from the
scenario (a fraction of a second); the MDFs in ``mdf.csv`` must agree with
them, otherwise the result files belong to another version of the scenario and
the command stops.  The residual trajectories of Figs. 3, 4, 6 and 7 are
simulated here, one seeded run per fault.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from fdsim.cli.main import _out_dir, write_mdf
from fdsim.io import FIGURE_FILES, MDF_FILES, output_dir, shown
from fdsim.io import STUDY_FILES as IO_STUDY_FILES
from fdsim.errors import FdsimError, SimulationError
from fdsim.simulation.engine import DISTURBANCES, FaultInjection, make_plan, simulate_block

#: Result files of ``fdsim run`` that the figures read (``power.csv`` as well when present).
STUDY_FILES = ("per_step.csv", "summary.json")
#: Relative tolerance between the MDFs in ``mdf.csv`` and the recomputed ones.
MDF_RTOL = 1e-6


@dataclass(frozen=True)
class FigureFile:
    """One figure written: its name, a one-line caption and its files."""

    name: str
    caption: str
    png: Path
    pdf: Path


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def available_methods(requested) -> tuple[str, ...]:
    """``requested`` restricted to the methods a study can run."""
    from fdsim.methods.registry import DETECTOR_BUILDERS

    return tuple(m for m in requested if m == "hybrid" or m in DETECTOR_BUILDERS)


# ------------------------------------------------------------ simulation
def trajectory_seed(seed: int, label: str, scale: float, disturbance: str) -> np.random.SeedSequence:
    from fdsim.study import config_seed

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
    from fdsim.report.figures import DecisionTrace

    pts = np.ascontiguousarray(r.T)
    out = []
    for d in detectors:
        inside = np.asarray(d.inside(pts), dtype=bool)
        label = np.asarray(d.decide(pts, inside))
        out.append(DecisionTrace.from_decisions(d.name, ~inside, label, d.labels, true_label, onset))
    return out


def fdi_detectors(sc, analysis, methods=("hybrid", "bounded")):
    """The hybrid detector and, when fdsim.methods.compare is available, the bounded one."""
    from fdsim.study import build_detectors, options_from_scenario

    use = available_methods(methods)
    opts = options_from_scenario(sc, methods=use)
    return build_detectors(sc, analysis, opts), use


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
    needed = {"method", "disturbance", "fault", "k", "rate", "ci_low", "ci_high"}
    if not needed <= set(per_step.columns):
        raise FdsimError(f"{out / 'per_step.csv'} lacks the columns {', '.join(sorted(needed - set(per_step.columns)))}")
    return {"per_step": per_step, "power": power, "summary": summary}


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
            raise FdsimError(f"{path} has no row for fault {f.label}; rerun fdsim mdf or use --recompute")
        v = float(v)
        same = (math.isinf(v) and math.isinf(f.mdf)) or \
            (math.isfinite(v) and math.isfinite(f.mdf) and abs(v - f.mdf) <= MDF_RTOL * max(abs(f.mdf), 1e-300))
        if not same:
            raise FdsimError(f"{path}: MDF of {f.label} is {v:.6g} but the scenario gives {f.mdf:.6g}; the result "
                             f"files are out of date (rerun fdsim mdf and fdsim run, or use --recompute)")


# ------------------------------------------------------------ figures
def draw_figures(sc, analysis, tables: dict, fig_dir: Path, *, fdi_scale: float = 1.0,
                 disturbance: str = "uniform", seed: int | None = None) -> list[FigureFile]:
    """Draw and write every figure of one scenario; returns what was written."""
    from fdsim.report import figures as pl

    s = sc.simulation
    summary = tables.get("summary", {}) or {}
    onset = int(summary.get("onset", s.onset))
    steps = int(summary.get("steps", s.steps))
    runs = summary.get("runs")
    written: list[FigureFile] = []

    def save(fig, name, caption):
        png, pdf = pl.save_figure(fig, fig_dir, name)
        written.append(FigureFile(name, caption, png, pdf))

    kinds = [k for k in ("actuator", "sensor") if any(f.kind == k for f in analysis.faults)]
    proj = " (2-D projections)" if analysis.R.dim > 2 else ""
    for kind in kinds:
        fig, _ = pl.figure_mdf(sc.name, analysis, kind)
        save(fig, f"mdf_{kind}", f"MDF geometry of the {kind} faults: <0, H~>, the direction lambda and the "
                                 f"boundary point lambda f*{proj} (Figs. 1, 2, 5 style).")

    detectors, methods = fdi_detectors(sc, analysis)
    trajectories, traces = {}, {}
    for f in analysis.faults:
        if not math.isfinite(f.mdf):
            continue
        r = fault_trajectory(sc, analysis, f, scale=fdi_scale, seed=seed, disturbance=disturbance, steps=steps,
                             onset=onset)
        trajectories[f.label] = r
        traces[f.label] = decision_traces(detectors, r, f.label, onset)
    note = (f"One seeded run per fault, {disturbance} bounded disturbances, fault {fdi_scale:g} x its MDF "
            f"after k = {onset}.")
    for kind in kinds:
        fig, _ = pl.figure_separation(sc.name, analysis, kind, trajectories, onset=onset, magnitude_note=note)
        save(fig, f"separation_{kind}", f"Healthy set R, faulty set at the MDF and a residual trajectory, {kind} "
                                        f"faults{proj} (Figs. 3, 4, 6 style). {note}")
    if traces:
        missing = "" if "bounded" in methods else " The bounded-only method is unavailable: hybrid only."
        fig, _ = pl.figure_fdi(sc.name, traces, note=note + missing)
        save(fig, "fdi", f"Detection and isolation decisions against k on the trajectories of the separation "
                         f"figures, {' vs '.join(methods)} (Fig. 7 style). {note}")

    per_step, power = tables["per_step"], tables["power"]
    level = summary.get("level")
    for m in dict.fromkeys(per_step["method"]):
        fig, _ = pl.figure_coverage(sc.name, per_step, sc.alpha, method=m, onset=onset, level=level, runs=runs)
        save(fig, f"coverage_{m}", f"Per-step false-alarm rate of healthy runs against alpha, per disturbance "
                                   f"model, and the detection rate after the fault, {m} detector.")
    if len(power):
        pdist = str(power["disturbance"].iloc[0])
        fig, _ = pl.figure_power(sc.name, power, sc.alpha, runs=int(power["runs"].iloc[0]), disturbance=pdist)
        save(fig, "power", f"Steady detection rate at k = K against the fault magnitude in units of the hybrid "
                           f"MDF ({pdist} disturbances), one panel per method.")
    return written


# ------------------------------------------------------------ command
def _positive_float(value, name) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SimulationError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise SimulationError(f"{name} must be finite and >= 0, got {value!r}")
    return v


def ensure_results(sc, analysis, out: Path, *, recompute: bool = False, runs: int | None = None,
                   jobs: int | None = None, power_runs: int | None = None) -> dict:
    """mdf.csv and the study files in ``out``, computing what is missing."""
    from fdsim.study import options_from_scenario, run_study

    mdf_path = out / "mdf.csv"
    if recompute or not mdf_path.is_file():
        log(f"{sc.name}: writing {shown(mdf_path)}")
        write_mdf(sc, analysis, out)
    else:
        check_mdf_file(mdf_path, analysis)
    tables = None if recompute else read_study_tables(out)
    if tables is not None:
        from fdsim.results import check_study_tables

        check_study_tables(sc, out, tables)
    if tables is None:
        methods = available_methods(sc.comparison.methods)
        opts = options_from_scenario(sc, runs=runs, jobs=jobs, power_runs=power_runs, methods=methods)
        log(f"{sc.name}: running the Monte Carlo study ({opts.runs} runs x {opts.steps} steps, "
            f"{', '.join(methods)}; results missing in {shown(out)})")
        res = run_study(sc, analysis, opts)
        res.write(out)
        tables = read_study_tables(out)
    return tables


def cmd_plot(args) -> int:
    from fdsim.analysis.core import analyse_scenario
    from fdsim.cli.run import _int
    from fdsim.scenario import load_scenario

    sc = load_scenario(args.scenario)
    scale = _positive_float(args.scale, "--scale") if args.scale is not None else 1.0
    runs = None if args.runs is None else _int(args.runs, "--runs", 1)
    jobs = None if args.jobs is None else _int(args.jobs, "--jobs", 1)
    seed = None if args.seed is None else _int(args.seed, "--seed", 0)
    if args.disturbance not in DISTURBANCES:
        raise SimulationError(f"--disturbance must be one of {', '.join(DISTURBANCES)}, got {args.disturbance!r}")
    an = analyse_scenario(sc)
    replaces = (*MDF_FILES, *IO_STUDY_FILES, *FIGURE_FILES) if args.recompute else FIGURE_FILES
    with output_dir(_out_dir(args, sc), replaces=replaces) as out:
        tables = ensure_results(sc, an, out, recompute=args.recompute, runs=runs, jobs=jobs)
        files = draw_figures(sc, an, tables, out / "figures", fdi_scale=scale, disturbance=args.disturbance, seed=seed)
        for f in files:
            print(f"wrote {shown(f.png)} and {f.pdf.name}")
        return 0


def register(sub) -> None:
    p = sub.add_parser("plot", help="figures of a scenario (Figs. 1-7 style, coverage, power)")
    p.add_argument("scenario")
    p.add_argument("--out", help="results folder (default results/)")
    p.add_argument("--scale", help="fault magnitude of the trajectories in MDF units (default 1)")
    p.add_argument("--disturbance", default="uniform", help=f"bounded disturbances of the trajectories "
                                                            f"({'|'.join(DISTURBANCES)}, default uniform)")
    p.add_argument("--seed", help="seed of the trajectories (default: the scenario's)")
    p.add_argument("--runs", help="runs per configuration when the study must be computed (default: scenario)")
    p.add_argument("--jobs", help="worker threads when the study must be computed")
    p.add_argument("--recompute", action="store_true", help="recompute mdf.csv and the study even if present")
    p.set_defaults(func=cmd_plot)
