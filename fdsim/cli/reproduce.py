"""``fdsim reproduce``: every result of the shipped scenarios, and ``REPORT.md``.

For each scenario: the MDF table (``mdf.csv``, the code path of ``fdsim mdf``),
the Monte Carlo study under every bounded-disturbance model with every
available method (the files of ``fdsim run``), the paired comparison with the
bounded-only and chi-square detectors (``comparison.csv``), and the figures
(``figures/``, as ``fdsim plot``).  Then ``REPORT.md`` with the tables, the
verdicts and links to every figure.

The default size is chosen so that the whole command finishes within about
three minutes on two cores; ``--runs`` scales it up (the power curve follows
with a quarter of the runs unless ``--power-runs`` is given).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from fdsim.cli.main import format_table, write_mdf
from fdsim.io import result_sets, shown
from fdsim.errors import FdsimError, Interrupted, ScenarioError

#: The shipped scenarios, looked up in ./scenarios and then beside the package.
DEFAULT_SCENARIOS = ("manipulator.toml", "vehicle.toml")
#: Runs per configuration by default: the scenario's own ``runs``, at most this.
#: Both shipped scenarios ask for 20000; the whole command then takes about
#: 100 s on two cores.
DEFAULT_RUNS = 20_000
#: Runs per point of the power curve: this fraction of the runs.
POWER_FRACTION = 4


def log(msg: str, t0: float | None = None) -> None:
    stamp = f"[{time.perf_counter() - t0:6.1f} s] " if t0 is not None else ""
    print(f"{stamp}{msg}", file=sys.stderr, flush=True)


def scenario_paths(arg: str | None) -> list[Path]:
    """The scenario files named on the command line, or the shipped ones."""
    roots = [Path("scenarios"), Path(__file__).resolve().parent.parent / "scenarios"]
    if arg is not None:                        # "" is refused, not read as "the shipped ones"
        paths = []
        for p in (Path(q.strip()) for q in arg.split(",") if q.strip()):
            if not p.exists() and p.suffix == "" and len(p.parts) == 1:
                # a shipped scenario by name: "vehicle" -> scenarios/vehicle.toml
                p = next((r / f"{p}.toml" for r in roots if (r / f"{p}.toml").is_file()), p)
            if p not in paths:
                paths.append(p)
        if not paths:
            raise ScenarioError("--scenarios must name at least one scenario file")
        return paths
    out = []
    for name in DEFAULT_SCENARIOS:
        found = next((r / name for r in roots if (r / name).is_file()), None)
        if found is None:
            raise ScenarioError(f"cannot find the shipped scenario {name} in ./scenarios; run from the repository "
                                f"root or pass --scenarios")
        out.append(found)
    return out


def reproduce_scenario(sc, out_base: Path, *, runs: int | None, power_runs: int | None, jobs: int | None,
                       scale: float, t0: float, progress=None):
    """Everything for one scenario; returns a :class:`fdsim.report.ScenarioResults`."""
    from fdsim.analysis.core import analyse_scenario
    from fdsim.cli.plot import available_methods, draw_figures
    from fdsim.io import write_csv
    from fdsim.report.markdown import ScenarioResults
    from fdsim.simulation.engine import DISTURBANCES
    from fdsim.study import options_from_scenario, run_study

    start = time.perf_counter()
    an = analyse_scenario(sc)
    out = out_base / sc.name
    rows = write_mdf(sc, an, out)
    log(f"{sc.name}: MDF of {len(rows)} faults -> {shown(out / 'mdf.csv')}", t0)
    from fdsim.cli.delays import delay_note, write_delay_mdf

    delays = write_delay_mdf(sc, an, out, max(1, sc.simulation.steps - sc.simulation.onset),
                             figure_dir=out / "figures")
    log(f"{sc.name}: MDF within d = 1..{delays.delays} steps -> {shown(out / 'mdf_delay.csv')}", t0)

    notes = [delay_note(delays, sc.name)]
    own = sc.simulation.runs
    if runs is None:
        n = min(DEFAULT_RUNS, own)
        if n < own:
            notes.append(f"The scenario file asks for {own} runs per configuration; reproduce used its default "
                         f"of {n} so that the whole command stays within about three minutes on two cores "
                         f"(`fdsim reproduce --runs {own}` uses the scenario's size).")
    else:
        n = runs
        if n != own:
            notes.append(f"Runs per configuration set by --runs ({n}; the scenario file asks for {own}).")
    pr = power_runs if power_runs is not None else max(1, n // POWER_FRACTION)
    methods = available_methods(sc.comparison.methods)
    if len(methods) < len(sc.comparison.methods):
        notes.append("The comparison methods are not available in this installation: hybrid only.")
    opts = options_from_scenario(sc, runs=n, power_runs=pr, jobs=jobs, methods=methods, disturbances=DISTURBANCES)
    log(f"{sc.name}: Monte Carlo study, {opts.runs} runs x {opts.steps} steps per configuration, "
        f"disturbances {', '.join(opts.disturbances)}, methods {', '.join(methods)}, power {pr} runs per point", t0)
    res = run_study(sc, an, opts, progress=progress)
    if progress is not None:
        progress.close()
    res.write(out)
    comp = None
    if any(m != "hybrid" for m in methods):
        from fdsim.methods.paired import run_comparison

        log(f"{sc.name}: paired comparison of {', '.join(methods)} ({opts.runs} runs per configuration)", t0)
        comp = run_comparison(sc, an, opts, progress=progress)
        if progress is not None:
            progress.close()
        write_csv(out / "comparison.csv", comp.table)
        write_csv(out / "comparison_per_step.csv", comp.per_step)
    log(f"{sc.name}: figures", t0)
    tables = {"per_step": res.per_step, "power": res.power, "summary": res.summary()}
    figures = draw_figures(sc, an, tables, out / "figures", fdi_scale=scale)
    seconds = time.perf_counter() - start
    log(f"{sc.name}: done in {seconds:.1f} s ({len(figures)} figures)", t0)
    return ScenarioResults(sc, an, rows, res, comp, figures, out, seconds, notes)


def _command(args) -> str:
    """The command line, with scenario file names only and without the output
    folder (the report lives in it), so that the report names no local path."""
    parts = ["fdsim reproduce"]
    for opt in ("runs", "power_runs", "jobs", "scale"):
        v = getattr(args, opt, None)
        if v is not None:
            parts.append(f"--{opt.replace('_', '-')} {v}")
    if args.scenarios:
        parts.append("--scenarios " + ",".join(p.name for p in scenario_paths(args.scenarios)))
    return " ".join(parts)


def _version() -> str:
    from fdsim import __version__

    return __version__


def summary_rows(results) -> list[dict]:
    from fdsim.report.markdown import verdicts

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


def cmd_reproduce(args) -> int:
    from fdsim.cli.plot import _positive_float
    from fdsim.cli.run import Progress, _int, exit_status
    from fdsim.report.markdown import render_report, write_report

    t0 = time.perf_counter()
    runs = None if args.runs is None else _int(args.runs, "--runs", 1)
    power_runs = None if args.power_runs is None else _int(args.power_runs, "--power-runs", 1)
    jobs = None if args.jobs is None else _int(args.jobs, "--jobs", 1)
    scale = 1.0 if args.scale is None else _positive_float(args.scale, "--scale")
    from fdsim.scenario import load_scenario

    # Load (and so validate) every scenario, and check the output folder, before any work.
    scenarios = [load_scenario(p) for p in scenario_paths(args.scenarios)]
    names = [sc.name for sc in scenarios]
    if len(set(names)) < len(names):
        raise ScenarioError(f"--scenarios names two scenarios called {max(names, key=names.count)!r}; "
                            f"their results would overwrite each other")
    # Every scenario folder and REPORT.md are staged and swapped in together at the end.
    base = Path(args.out) if args.out else Path("results")
    with result_sets(base, [*names, "REPORT.md"]) as out_base:
        results = []
        try:
            for sc in scenarios:
                results.append(reproduce_scenario(sc, out_base, runs=runs, power_runs=power_runs, jobs=jobs, scale=scale,
                                                  t0=t0, progress=Progress()))
        except KeyboardInterrupt:
            done = ", ".join(r.scenario.name for r in results) or "none"
            raise Interrupted(f"interrupted; completed scenarios: {done}; REPORT.md was not written") from None
        report = out_base / "REPORT.md"
        seconds = time.perf_counter() - t0
        text = render_report(results, report.parent, command=_command(args), seconds=seconds, version=_version())
        bad = write_report(report, text)
        if bad:
            raise FdsimError(f"{report} links to missing files: {', '.join(bad)}")
        print(format_table(summary_rows(results), ["scenario", "runs", "false_alarm", "max_upper", "miss_at_mdf",
                                                   "paper_claim", "figures", "seconds"]))
        print(f"wrote {shown(report)} ({time.perf_counter() - t0:.0f} s)")
        if getattr(args, "design", False):
            from fdsim.cli.design import write_design

            for sc in scenarios:
                t1 = time.perf_counter()
                res, d = write_design(sc, out_base / sc.name / "design")
                log(f"{sc.name}: gain design ({res.options.objective}), rho {res.rho0:.4f} -> {res.rho:.4f}, "
                    f"objective {res.value0:.4g} -> {res.value:.4g}; wrote {shown(d)} ({time.perf_counter() - t1:.0f} s)",
                    t0)
        counts = {k: sum(r.study.verdict_counts()[k] for r in results) for k in ("holds", "violated", "inconclusive")}
        return exit_status(counts, getattr(args, "strict", False))


def register(sub) -> None:
    import argparse

    from fdsim.cli.run import EXIT_CODES_HELP

    p = sub.add_parser("reproduce", help="every result of the shipped scenarios, and REPORT.md", epilog=EXIT_CODES_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", help=f"runs per configuration (default: the scenario's, at most {DEFAULT_RUNS})")
    p.add_argument("--power-runs", help=f"runs per point of the power curve (default runs / {POWER_FRACTION})")
    p.add_argument("--jobs", help="worker threads (default: scenario, 2)")
    p.add_argument("--scale", help="fault magnitude of the figure trajectories in MDF units (default 1)")
    p.add_argument("--scenarios", help="comma-separated scenario files (default: the shipped ones)")
    p.add_argument("--out", help="results folder (default results/)")
    p.add_argument("--strict", action="store_true", help="exit with status 3 when a verdict is inconclusive")
    p.add_argument("--design", action="store_true",
                   help="also design an observer gain per scenario (fdsim design; several minutes)")
    p.set_defaults(func=cmd_reproduce)
