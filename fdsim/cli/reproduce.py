"""``fdsim reproduce``: every result of the shipped scenarios, and ``REPORT.md``
(see :mod:`fdsim.report.reproduce`)."""
from __future__ import annotations

import time

from fdsim.choices import DEFAULT_RUNS, POWER_FRACTION


def _command(args) -> str:
    """The command line, with scenario file names only and without the output
    folder (the report lives in it), so that the report names no local path."""
    from fdsim.report.reproduce import scenario_paths

    parts = ["fdsim reproduce"]
    for opt in ("runs", "power_runs", "jobs", "scale", "alpha", "confidence_set", "isolation"):
        v = getattr(args, opt, None)
        if v is not None:
            parts.append(f"--{opt.replace('_', '-')} {v}")
    if args.scenarios:
        parts.append("--scenarios " + ",".join(p.name for p in scenario_paths(args.scenarios)))
    return " ".join(parts)


def cmd_reproduce(args) -> int:
    """``fdsim reproduce``: every result of the scenarios and ``REPORT.md``; prints a summary table and returns the
    exit status from the verdicts."""
    from fdsim.cli.main import analysis_overrides
    from fdsim.cli.plot import _positive_float
    from fdsim._format import format_table
    from fdsim.cli.run import _int, exit_status
    from fdsim.model.config import FIELDS
    from fdsim.report.reproduce import reproduce, summary_rows

    t0 = time.perf_counter()
    runs = None if args.runs is None else _int(args.runs, "--runs", 1)
    power_runs = None if args.power_runs is None else _int(args.power_runs, "--power-runs", 1)
    jobs = None if args.jobs is None else _int(args.jobs, "--jobs", 1)
    scale = 1.0 if args.scale is None else _positive_float(args.scale, "--scale")
    isolation = None if args.isolation is None else FIELDS["isolation"][0](args.isolation, "--isolation")
    report, results = reproduce(args.scenarios, args.out or "results", runs=runs, power_runs=power_runs,
                                jobs=jobs, scale=scale, progress=None, command=_command(args),
                                design=args.design, isolation=isolation, width=args.width,
                                **analysis_overrides(args))
    print(format_table(summary_rows(results), ["scenario", "runs", "false_alarm", "max_upper", "miss_at_mdf",
                                               "paper_claim", "figures", "seconds"]))
    print(f"wrote {report} ({time.perf_counter() - t0:.0f} s)")
    counts = {k: sum(r.study.verdict_counts()[k] for r in results) for k in ("holds", "violated", "inconclusive")}
    return exit_status(counts, getattr(args, "strict", False))


def register(sub) -> None:
    """Add the ``reproduce`` sub-command to the sub-parsers ``sub``."""
    import argparse

    from fdsim.cli.main import add_analysis_options, add_isolation_option
    from fdsim.cli.run import EXIT_CODES_HELP

    p = sub.add_parser("reproduce", help="every result of the shipped scenarios, and REPORT.md",
                       description="MDF tables, the Monte Carlo validation under every disturbance model, the "
                                   "comparison methods and every figure, for each scenario; then REPORT.md.",
                       epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", help=f"runs per configuration (default: the scenario's, at most {DEFAULT_RUNS})")
    p.add_argument("--power-runs", help=f"runs per point of the power curve (default: runs / {POWER_FRACTION})")
    p.add_argument("--jobs", help="worker threads; results do not depend on it (default: the scenario's, else 2)")
    p.add_argument("--scale", help="fault magnitude of the figure trajectories in MDF units (default: 1)")
    p.add_argument("--width", default="double", choices=("single", "double"),
                   help="figure width: single (3.5 in, one column) or double (7 in, the text width; default)")
    p.add_argument("--scenarios", help="comma-separated scenario files or shipped names, reported in this order "
                                       "(the smallest study runs first, so that its figures render while the "
                                       "others run; default: every shipped scenario: manipulator, vehicle)")
    add_analysis_options(p)
    add_isolation_option(p)
    p.add_argument("--out", help="results folder (default: results/)")
    p.add_argument("--strict", action="store_true", help="exit with status 3 when a verdict is inconclusive")
    p.add_argument("--design", action="store_true",
                   help="also design an observer gain per scenario (fdsim design; several minutes)")
    p.set_defaults(func=cmd_reproduce)
