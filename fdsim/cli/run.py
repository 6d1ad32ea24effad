"""``fdsim run``: Monte Carlo validation of a scenario."""
from __future__ import annotations

import json
import sys
import time

from fdsim._validate import as_choice
from fdsim.cli.main import _out_dir, format_table
from fdsim.errors import Interrupted, SimulationError
from fdsim.io import output_dir
from fdsim.simulation.engine import DISTURBANCES, INITS, MODES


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
        if done >= total:
            self.done_configs.append(label)

    def close(self) -> None:
        if self.on:
            self.stream.write("\r" + " " * 79 + "\r")
            self.stream.flush()


def _int(value: str, name: str, low: int) -> int:
    try:
        v = int(value)
    except ValueError:
        raise SimulationError(f"{name} must be an integer, got {value!r}") from None
    if v < low:
        raise SimulationError(f"{name} must be >= {low}, got {v}")
    return v


def add_run_options(p) -> None:
    p.add_argument("scenario")
    p.add_argument("--runs", help="runs per configuration")
    p.add_argument("--steps", help="horizon K (evaluation step)")
    p.add_argument("--seed")
    p.add_argument("--disturbance", help=f"{'|'.join(DISTURBANCES)}, comma-separated (default: scenario)")
    p.add_argument("--init", help="|".join(INITS))
    p.add_argument("--mode", help="|".join(MODES))
    p.add_argument("--methods", help="hybrid,bounded,chi2 (default: scenario)")
    p.add_argument("--kappa", help="bounded-only method: Gaussian terms enclosed in +-kappa sigma (default: scenario)")
    p.add_argument("--magnitude", help="fault magnitude in MDF units for every fault (default: scenario)")
    p.add_argument("--jobs", help="worker threads (default 2)")
    p.add_argument("--no-power", action="store_true", help="skip the power curve")
    p.add_argument("--out", help="results folder (default results/)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def options_from_args(sc, args):
    from fdsim.study import options_from_scenario

    dist = None
    if args.disturbance:
        dist = tuple(as_choice(d.strip(), "--disturbance", DISTURBANCES) for d in args.disturbance.split(","))
    methods = None
    if getattr(args, "methods", None):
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
    return options_from_scenario(
        sc,
        runs=None if args.runs is None else _int(args.runs, "--runs", 1),
        steps=None if args.steps is None else _int(args.steps, "--steps", 1),
        seed=None if args.seed is None else _int(args.seed, "--seed", 0),
        disturbances=dist,
        init=None if args.init is None else as_choice(args.init, "--init", INITS),
        mode=None if args.mode is None else as_choice(args.mode, "--mode", MODES),
        jobs=None if args.jobs is None else _int(args.jobs, "--jobs", 1),
        methods=methods, magnitude_scale=mag, power=not args.no_power, kappa=kappa,
    )


def summary_tables(res) -> str:
    fa = res.false_alarm
    verdict = fa["holds"].map({True: "holds", False: "VIOLATED"})
    if "guaranteed" in fa:      # no guarantee for the comparison methods: where alpha lies instead
        verdict = verdict.where(fa["guaranteed"], "rate " + fa["vs_alpha"].map(
            {"below": "< alpha", "consistent": "~ alpha", "above": "> alpha"}))
    fa = fa.assign(verdict=verdict)
    out = [f"False alarms at the evaluation step k = {res.options.steps} (alpha = {res.alpha:g}, "
           f"{res.options.level:.0%} Clopper-Pearson):",
           format_table(fa.to_dict("records"), ["method", "disturbance", "rate", "lo", "upper", "verdict",
                                                "any_alarm_fraction"]),
           "  (any_alarm_fraction: at least one alarm over the horizon; the theorem bounds the per-step rate)"]
    if len(res.detection):
        d = res.detection.assign(miss_verdict=res.detection["miss_holds"].map(
            {True: "holds", False: "VIOLATED", None: "-"}))
        out += ["", "Detection at the evaluation step (fault after k = %d):" % res.options.onset,
                format_table(d.to_dict("records"), ["method", "fault", "disturbance", "magnitude_mdf",
                                                    "steady_detection_rate", "miss_upper", "miss_verdict",
                                                    "median_delay", "median_isolation_delay"])]
    for w in res.worst_vertices:
        out.append(f"worst-case targets ({w['method']}): {w['vertices_covered']} of {w['vertices']} vertices of R_z "
                   f"covered; highest false-alarm rate {w['rate']:.4g} (upper {w['upper']:.4g}, {w['runs']} runs) "
                   f"at vertices {w['vertices_from']}-{w['vertices_to']} of {w['groups']} groups")
    return "\n".join(out)


def cmd_run(args) -> int:
    from fdsim.analysis.core import analyse_scenario
    from fdsim.scenario import load_scenario
    from fdsim.study import run_study

    sc = load_scenario(args.scenario)
    opts = options_from_args(sc, args)
    an = analyse_scenario(sc)
    with output_dir(_out_dir(args, sc)) as out:
        prog = Progress()
        t0 = time.perf_counter()
        comparison = None
        try:
            res = run_study(sc, an, opts, progress=prog)
            if any(m != "hybrid" for m in opts.methods):
                from fdsim.methods.paired import run_comparison

                comparison = run_comparison(sc, an, opts, progress=prog)
        except KeyboardInterrupt:
            prog.close()
            done = ", ".join(prog.done_configs) or "none"
            raise Interrupted(f"interrupted; completed configurations: {done}; no result file was written") from None
        prog.close()
        res.timing["seconds"] = time.perf_counter() - t0
        res.write(out)
        if comparison is not None:
            from fdsim.io import write_csv

            write_csv(out / "comparison.csv", comparison.table)
            write_csv(out / "comparison_per_step.csv", comparison.per_step)
        if args.json:
            doc = res.summary()
            if comparison is not None:
                from fdsim.methods.paired import comparison_records

                doc["kappa"] = opts.kappa
                doc["comparison"] = comparison_records(comparison.table)
                doc["paper_claim"] = comparison.claim
            print(json.dumps(doc, indent=2))
        else:
            print(f"scenario {sc.name}: {opts.runs} runs x {opts.steps} steps per configuration, seed {opts.seed}, "
                  f"init {opts.init}, mode {opts.mode} ({res.timing['seconds']:.1f} s)")
            print(summary_tables(res))
            if comparison is not None:
                from fdsim.methods.paired import format_comparison

                print()
                print(format_comparison(comparison))
            print(f"wrote {out}/")
        return 0


def register(sub) -> None:
    p = sub.add_parser("run", help="Monte Carlo validation of a scenario")
    add_run_options(p)
    p.set_defaults(func=cmd_run)
