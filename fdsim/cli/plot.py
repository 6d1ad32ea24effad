"""``fdsim plot``: the figures of a scenario, from the result files of
``fdsim mdf`` and ``fdsim run`` (computing whatever is missing; see
:mod:`fdsim.report.pipeline`)."""
from __future__ import annotations

import math

from fdsim.cli.main import _out_dir
from fdsim.errors import SimulationError
from fdsim.choices import DISTURBANCES
from fdsim.study.io import FIGURE_FILES, output_dir, shown

#: Names of :mod:`fdsim.report.pipeline` that this module gives on first use
#: (``fdsim plot --help`` loads no numerical module).
_PIPELINE = ("FigureFile", "STUDY_FILES", "available_methods", "check_mdf_file", "decision_traces", "draw_figures",
             "ensure_results", "fault_trajectory", "fdi_detectors", "read_study_tables", "read_fair_comparison")


def __getattr__(name: str):
    if name in _PIPELINE:
        from fdsim.report import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ------------------------------------------------------------ command
def _positive_float(value, name) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SimulationError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise SimulationError(f"{name} must be finite and >= 0, got {value!r}")
    return v


def cmd_plot(args) -> int:
    """``fdsim plot``: draw the figures of a scenario, computing the missing result files first; returns the exit
    status."""
    from fdsim.analysis.core import analyse_scenario
    from fdsim.cli.run import _int
    from fdsim.cli.main import load_scenario_args
    from fdsim.report.pipeline import draw_fair_figures, draw_figures, ensure_results, read_fair_comparison

    sc = load_scenario_args(args)
    scale = _positive_float(args.scale, "--scale") if args.scale is not None else 1.0
    runs = None if args.runs is None else _int(args.runs, "--runs", 1)
    jobs = None if args.jobs is None else _int(args.jobs, "--jobs", 1)
    seed = None if args.seed is None else _int(args.seed, "--seed", 0)
    if args.disturbance not in DISTURBANCES:
        raise SimulationError(f"--disturbance must be one of {', '.join(DISTURBANCES)}, got {args.disturbance!r}")
    an = analyse_scenario(sc)
    # Only what plot derives is replaced; the mdf and study files are written when missing, never replaced.
    with output_dir(_out_dir(args, sc), replaces=("power_own_mdf.csv", *FIGURE_FILES)) as out:
        tables = ensure_results(sc, an, out, runs=runs, jobs=jobs)
        files = draw_figures(sc, an, tables, out / "figures", fdi_scale=scale, disturbance=args.disturbance, seed=seed,
                             width=args.width)
        fair = read_fair_comparison(sc, out)        # the fair comparison's figures, when its files are there
        if fair is not None:
            files += draw_fair_figures(sc, an, fair, out / "figures", width=args.width)
        for f in files:
            print(f"wrote {shown(f.png)} and {f.pdf.name}")
        return 0


def register(sub) -> None:
    """Add the ``plot`` sub-command to the sub-parsers ``sub``."""
    from fdsim.cli.main import add_analysis_options, add_scenario_argument

    p = sub.add_parser("plot", help="figures of a scenario (Figs. 1-7 style, coverage, power)",
                       description="The figures of a scenario from the result files of fdsim mdf and fdsim run, "
                                   "computing what is missing; existing results are never replaced (fdsim run "
                                   "recomputes them). With fair_comparison.csv and roc.csv in the results folder "
                                   "(fdsim run with a comparison method), also the fair comparison's figures.")
    add_scenario_argument(p)
    p.add_argument("--out", help="results folder (default: results/)")
    p.add_argument("--scale", help="fault magnitude of the trajectories in MDF units (default: 1)")
    p.add_argument("--disturbance", default="uniform",
                   help=f"bounded disturbances of the trajectories, one of {','.join(DISTURBANCES)} "
                        f"(default: uniform)")
    p.add_argument("--width", default="double", choices=("single", "double"),
                   help="figure width: single (3.5 in, one column) or double (7 in, the text width; default)")
    p.add_argument("--seed", help="seed of the trajectories (default: the scenario's simulation.seed)")
    p.add_argument("--runs", help="runs per configuration of a study computed because none exists; existing "
                                  "results of another size are refused (default: the existing results, else the "
                                  "scenario's simulation.runs)")
    p.add_argument("--jobs", help="worker threads when the study must be computed (default: the scenario's, else 2)")
    add_analysis_options(p)
    p.set_defaults(func=cmd_plot)
