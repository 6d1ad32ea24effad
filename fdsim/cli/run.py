"""``fdsim run``: Monte Carlo validation of a scenario."""
from __future__ import annotations

import json
import sys
import time

from fdsim._validate import as_choice
from fdsim.cli.main import _out_dir, format_table
from fdsim.errors import Interrupted, SimulationError
from fdsim.io import STUDY_FILES, output_dir, shown
from fdsim.simulation.engine import DISTURBANCES, INITS, MODES

#: Exit status of ``fdsim run`` and ``fdsim reproduce`` (2: bad input, 130: interrupted).
EXIT_OK = 0
EXIT_VIOLATED = 1
EXIT_INCONCLUSIVE = 3
EXIT_CODES_HELP = """exit status:
  0    no guaranteed verdict is violated (each holds or is inconclusive)
  1    some verdict is violated: its whole interval lies above alpha
  2    bad input (scenario, option or output folder)
  3    with --strict: none violated, but some verdict is inconclusive
  130  interrupted

Guaranteed verdicts: the hybrid false-alarm rate at k = K (with the worst
vertex groups under the worst-case adversary) and the hybrid miss rate at
>= 1 x MDF.  holds: the interval's upper end is <= alpha; violated: its lower
end is > alpha; inconclusive: neither (more runs would decide it)."""


def exit_status(counts: dict, strict: bool = False) -> int:
    """The exit status for verdict counts ``{"holds": n, "violated": n, "inconclusive": n}``."""
    if counts.get("violated", 0):
        return EXIT_VIOLATED
    if strict and counts.get("inconclusive", 0):
        return EXIT_INCONCLUSIVE
    return EXIT_OK


class Progress:
    """A one-line progress display on a terminal; silent otherwise."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.on = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.done_configs: list[str] = []

    def __call__(self, label: str, done: int, total: int) -> None:
        if self.on:
            w = 30
            fill = int(w * done / max(total, 1))
            self.stream.write(f"\r{label:<28.28} [{'#' * fill}{'.' * (w - fill)}] {done}/{total}   ")
            self.stream.flush()
        if done >= total and (not self.done_configs or self.done_configs[-1] != label):
            self.done_configs.append(label)

    def close(self) -> None:
        """Erase the progress line (on a terminal only)."""
        if self.on:
            self.stream.write("\r" + " " * 79 + "\r")
            self.stream.flush()


def _int(value: str, name: str, low: int, high: int | None = None) -> int:
    try:
        v = int(value)
    except ValueError:
        raise SimulationError(f"{name} must be an integer, got {value!r}"[:300]) from None
    if v < low:
        raise SimulationError(f"{name} must be >= {low}, got {v}")
    if high is not None and v > high:
        raise SimulationError(f"{name} must be <= {high}, got {v}")
    return v


def add_run_options(p) -> None:
    """Add the scenario argument and the options of ``fdsim run`` to the parser ``p``."""
    from fdsim.cli.main import add_analysis_options, add_scenario_argument

    add_scenario_argument(p)
    p.add_argument("--runs", help="runs per configuration, or 'auto': rounds of doubling size from 1000 runs "
                                  "until every verdict is decided or --max-runs is reached (default: the "
                                  "scenario's simulation.runs, else 20000)")
    p.add_argument("--max-runs", help="cap on the runs per configuration of --runs auto (default: scenario, "
                                      "else 128000)")
    p.add_argument("--steps", help="horizon K, also the evaluation step (default: the scenario's, else 100)")
    p.add_argument("--seed", help="seed of the study (default: the scenario's, else 0)")
    p.add_argument("--disturbance", help=f"bounded-disturbance models, comma-separated, among "
                                         f"{','.join(DISTURBANCES)} (default: the scenario's, else all)")
    p.add_argument("--init", help=f"initial estimation error, one of {','.join(INITS)} (default: the scenario's, "
                                  f"else stationary)")
    p.add_argument("--mode", help=f"simulation mode, one of {','.join(MODES)} (default: the scenario's, else error)")
    p.add_argument("--methods", help="detectors, comma-separated, among hybrid,bounded,chi2 (default: the "
                                     "scenario's comparison.methods)")
    p.add_argument("--kappa", help="bounded-only method: Gaussian terms enclosed in +-kappa sigma (default: the "
                                   "scenario's, else 3)")
    p.add_argument("--magnitude", help="every fault at this multiple of its MDF (default: the scenario's faults, "
                                       "else 1)")
    p.add_argument("--jobs", help="worker threads; results do not depend on it (default: the scenario's, else 2)")
    add_analysis_options(p)
    p.add_argument("--no-power", action="store_true", help="skip the power curve")
    p.add_argument("--out", help="results folder (default: results/)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--truth", action="append", metavar="KEY=VALUE",
                   help="simulate a model mismatch, the detector keeps the nominal model; repeatable; KEY one of "
                        "Q_w, Q_v, w_mean, v_mean, W_z, V_z (replacement, TOML value) or KEY_scale (factor), e.g. "
                        "--truth Q_v_scale=4 --truth 'V_z={radius = 0.02}' (default: the scenario's [truth])")
    p.add_argument("--strict", action="store_true", help="exit with status 3 when a verdict is inconclusive")
    p.add_argument("--estimator", default="mc",
                   help="mc (plain Monte Carlo) | is (importance sampling of the steady false-alarm "
                        "rate, for small alpha; healthy runs of the hybrid detector only) (default: mc)")
    p.add_argument("--dask", action="store_true", help="run the simulation blocks on a local Dask cluster "
                                                        "of --jobs single-threaded workers (needs fdsim[dask])")
    p.add_argument("--scheduler", help="run the simulation blocks on a running Dask cluster, tcp://host:port "
                                       "(default: none, local threads)")
    p.add_argument("--verbose", action="store_true", help="print the full tables after the verdicts")


def options_from_args(sc, args):
    """The study options of ``fdsim run``: the scenario's settings overridden by the parsed arguments ``args``
    (validated)."""
    from fdsim.scenario import MAX_JOBS, MAX_RUNS, MAX_SEED, MAX_STEPS
    from fdsim.study import options_from_scenario

    dist = None
    if args.disturbance is not None:           # "" is refused, not ignored
        dist = tuple(as_choice(d.strip(), "--disturbance", DISTURBANCES) for d in args.disturbance.split(","))
    methods = None
    if getattr(args, "methods", None) is not None:
        from fdsim.scenario import METHODS

        methods = tuple(as_choice(m.strip(), "--methods", METHODS) for m in args.methods.split(","))
    kappa = None
    if getattr(args, "kappa", None) is not None:
        from fdsim.methods.compare import check_kappa

        kappa = check_kappa(args.kappa)
    mag = None
    if args.magnitude is not None:
        try:
            mag = float(args.magnitude)
        except ValueError:
            raise SimulationError(f"--magnitude must be a number, got {args.magnitude!r}") from None
    runs, max_runs = _runs(sc, args)
    from dataclasses import replace

    from fdsim.truth import merge_truth

    opts = options_from_scenario(
        sc,
        runs=runs,
        steps=None if args.steps is None else _int(args.steps, "--steps", 1, MAX_STEPS),
        seed=None if args.seed is None else _int(args.seed, "--seed", 0, MAX_SEED),
        disturbances=dist,
        init=None if args.init is None else as_choice(args.init, "--init", INITS),
        mode=None if args.mode is None else as_choice(args.mode, "--mode", MODES),
        jobs=None if args.jobs is None else _int(args.jobs, "--jobs", 1, MAX_JOBS),
        methods=methods, magnitude_scale=mag, power=not args.no_power, kappa=kappa,
    )
    truth = merge_truth(getattr(sc, "truth", None), getattr(args, "truth", None), sc.model)
    return replace(opts, max_runs=max_runs, truth=truth).validate()


def _runs(sc, args) -> tuple[int, int | None]:
    """(runs of the first round, cap) from ``--runs``/``--max-runs`` and the
    scenario: a cap means sequential sampling (``--runs auto``)."""
    from fdsim.scenario import MAX_RUNS
    from fdsim.study import AUTO_FIRST_RUNS, AUTO_MAX_RUNS

    cap = None if getattr(args, "max_runs", None) is None else _int(args.max_runs, "--max-runs", 1, MAX_RUNS)
    scenario_cap = getattr(sc.simulation, "max_runs", None)
    if args.runs is not None and str(args.runs).strip().lower() == "auto":
        cap = cap or scenario_cap or AUTO_MAX_RUNS
        return min(AUTO_FIRST_RUNS, cap), cap
    if args.runs is not None:
        if cap is not None:
            raise SimulationError(f"--max-runs needs --runs auto, got --runs {args.runs}")
        try:
            int(args.runs)
        except ValueError:
            raise SimulationError(f"--runs must be an integer or 'auto', got {args.runs!r}") from None
        return _int(args.runs, "--runs", 1, MAX_RUNS), None
    if scenario_cap is None:
        if cap is not None:
            raise SimulationError("--max-runs needs --runs auto (or runs = \"auto\" in [simulation]), got neither")
        return sc.simulation.runs, None
    cap = cap or scenario_cap
    return min(sc.simulation.runs, cap), cap


def verdict_text(verdict, guaranteed: bool = True, runs_to_decide=None) -> str:
    """A verdict for the terminal: ``holds``, ``VIOLATED``, ``inconclusive (~N runs)``;
    for methods without a guarantee, where the interval lies against alpha."""
    v = str(verdict) if verdict is not None and verdict == verdict else ""
    if not v:
        return "-"
    if not guaranteed:
        return {"holds": "< alpha", "violated": "> alpha", "inconclusive": "~ alpha"}[v] + " (no guarantee)"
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
        out.append(f"worst-case targets ({w['method']}): {w['vertices_covered']} of {w['vertices']} vertices of R_z "
                   f"covered in {w['groups']} groups; deciding group (vertices {w['vertices_from']}-"
                   f"{w['vertices_to']}): rate {w['rate']:.4g}, CI [{w['ci_low']:.4g}, {w['ci_high']:.4g}] at level "
                   f"{w['level']:.5g}, {w['runs']} runs: {verdict_text(w['verdict'], True, w['runs_to_decide'])}")
    c = res.verdict_counts()
    out.append(f"verdicts: {c['holds']} holds, {c['violated']} violated, {c['inconclusive']} inconclusive")
    return "\n".join(out)


def cmd_run(args) -> int:
    """``fdsim run``: the Monte Carlo (or importance-sampling) validation of a scenario; writes the result files,
    prints the summary and returns the exit status from the verdicts."""
    from fdsim.analysis.core import analyse_scenario
    from fdsim.cli.main import load_scenario_args
    from fdsim.progress import ProgressBar, study_runs
    from fdsim.provenance import command_line, provenance
    from fdsim.report.terminal import render_run_summary
    from fdsim.study import run_study
    from fdsim.validation import verdict_table, write_run_files

    from fdsim.cli.rare import cluster_from_args, cmd_run_is

    estimator = as_choice(args.estimator, "--estimator", ("mc", "is"))
    sc = load_scenario_args(args)
    opts = options_from_args(sc, args)
    if estimator == "is":
        return exit_status(cmd_run_is(sc, opts, args, Progress()), getattr(args, "strict", False))
    an = analyse_scenario(sc)
    with output_dir(_out_dir(args, sc), replaces=STUDY_FILES) as out, cluster_from_args(args, opts) as client:
        compare = any(m != "hybrid" for m in opts.methods) and opts.truth is None
        prog = ProgressBar(study_runs(sc, an, opts, comparison=compare), desc=sc.name, enabled=None)
        t0 = time.perf_counter()
        comparison = None
        try:
            res = run_study(sc, an, opts, progress=prog, client=client)
            if compare:
                from fdsim.methods.paired import run_comparison

                comparison = run_comparison(sc, an, opts, progress=prog)
        except KeyboardInterrupt:
            prog.close()
            done = ", ".join(prog.done_configs) or "none"
            raise Interrupted(f"interrupted; completed configurations: {done}; no result file was written") from None
        prog.close()
        res.timing["seconds"] = time.perf_counter() - t0
        prov = provenance(scenario_path=sc.path, model=sc.model, seed=opts.seed, command=command_line())
        files = write_run_files(res, comparison, out, prov)
        if args.json:
            doc = res.summary()
            if comparison is not None:
                from fdsim.methods.paired import comparison_records

                doc["kappa"] = opts.kappa
                doc["comparison"] = comparison_records(comparison.table)
                doc["paper_claim"] = comparison.claim.as_dict() if comparison.claim is not None else None
            doc["provenance"] = prov
            print(json.dumps(doc, indent=2))
        else:
            tables = ""
            if args.verbose:
                tables = summary_tables(res)
                if comparison is not None:
                    from fdsim.methods.paired import format_comparison

                    tables += "\n\n" + format_comparison(comparison)
            notes = []
            if opts.truth is not None:
                notes.append(f"truth (what the simulator draws): {opts.truth.describe()}; the detector keeps the "
                             f"nominal model")
                if any(m != "hybrid" for m in opts.methods):
                    notes.append("(the paired comparison is defined for the nominal model: skipped under --truth)")
            lk = opts.looks
            if lk.sequential:
                notes.append(f"--runs auto: looks at {', '.join(map(str, lk.totals))} runs, each interval at level "
                             f"{lk.look_level:.5g} (Bonferroni over {lk.count} looks)")
            size = f"{opts.runs} runs" if opts.max_runs is None else f"{opts.runs} to {opts.max_runs} runs (auto)"
            print(render_run_summary(scenario=sc.name, opts=opts, alpha=sc.alpha,
                                     verdicts=verdict_table(res, comparison), out_dir=shown(out),
                                     seconds=res.timing["seconds"], comparison=comparison, files=files,
                                     verbose=args.verbose, tables=tables, size=size, notes=notes))
        return exit_status(res.verdict_counts(), getattr(args, "strict", False))


def register(sub) -> None:
    """Add the ``run`` sub-command to the sub-parsers ``sub``."""
    import argparse

    p = sub.add_parser("run", help="Monte Carlo validation of a scenario", epilog=EXIT_CODES_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Monte Carlo validation: false alarms against alpha per disturbance model, "
                                   "detection, delays and isolation at the MDF, the power curve and the "
                                   "comparison methods.")
    add_run_options(p)
    p.set_defaults(func=cmd_run)
