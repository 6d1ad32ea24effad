"""``fdsim run``: Monte Carlo validation of a scenario."""
from __future__ import annotations

import json

from fdsim.choices import DISTURBANCES, INITS, METHODS, MODES
from fdsim.cli.main import _out_dir

from fdsim.errors import EXIT_INCONCLUSIVE, EXIT_OK, EXIT_VIOLATED, exit_status  # noqa: F401, E402

EXIT_CODES_HELP = """exit status:
  0    no guaranteed verdict is violated (each holds or is inconclusive)
  1    some verdict is violated: its whole interval lies above alpha
  2    bad input (scenario, option or output folder)
  3    with --strict: none violated, but some verdict is inconclusive
  4    an internal error (one line says what failed where; --debug shows it)
  130  interrupted

Guaranteed verdicts: the hybrid false-alarm rate at k = K (with the worst
vertex groups under the worst-case adversary) and the hybrid miss rate at
>= 1 x MDF.  holds: the interval's upper end is <= alpha; violated: its lower
end is > alpha; inconclusive: neither (more runs would decide it)."""


def _int(value: str, name: str, low: int, high: int | None = None) -> int:
    """An integer option ``name`` in ``[low, high]`` (for the commands whose options are not a study's)."""
    from fdsim.model.checks import as_int
    from fdsim.model.config import _cli_int

    return as_int(_cli_int(value, name), name, low=low, high=high)


def add_run_options(p) -> None:
    """Add the scenario argument and the options of ``fdsim run`` to the parser ``p``."""
    from fdsim.cli.main import add_analysis_options, add_isolation_option, add_scenario_argument

    add_scenario_argument(p)
    p.add_argument("--runs", help="runs per configuration, or 'auto': rounds of doubling size from 1000 runs "
                                  "until every verdict is decided or --max-runs is reached (default: the "
                                  "scenario's simulation.runs, else 20000)")
    p.add_argument("--max-runs", help="cap on the runs per configuration of --runs auto, or 'auto': no cap but "
                                      "the time budget (--budget) (default: scenario, else 128000)")
    p.add_argument("--budget", help="time budget of sequential sampling, e.g. 60s, 2m: no round starts that would "
                                    "end past it; with --max-runs auto the rounds go on while it lasts (default: "
                                    "none; 60s with --max-runs auto)")
    p.add_argument("--steps", help="horizon K, also the evaluation step (default: the scenario's, else 100)")
    p.add_argument("--seed", help="seed of the study (default: the scenario's, else 0)")
    p.add_argument("--disturbance", help=f"bounded-disturbance models, comma-separated, among "
                                         f"{','.join(DISTURBANCES)} (default: the scenario's, else all)")
    p.add_argument("--init", help=f"initial estimation error, one of {','.join(INITS)} (default: the scenario's, "
                                  f"else stationary)")
    p.add_argument("--mode", help=f"simulation mode, one of {','.join(MODES)} (default: the scenario's, else error)")
    p.add_argument("--methods", help=f"detectors, comma-separated, among {','.join(METHODS)} (default: the "
                                     f"scenario's comparison.methods)")
    p.add_argument("--kappa", help="bounded-only method: Gaussian terms enclosed in +-kappa sigma (default: the "
                                   "scenario's, else 3)")
    p.add_argument("--magnitude", help="every fault at this multiple of its MDF (default: the scenario's faults, "
                                       "else 1)")
    p.add_argument("--jobs", help="worker threads; results do not depend on it (default: the scenario's, else 2)")
    add_analysis_options(p)
    add_isolation_option(p)
    add_mission_options(p)
    p.add_argument("--no-power", action="store_true", help="skip the power curve")
    p.add_argument("--out", help="results folder (default: results/)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--truth", action="append", metavar="KEY=VALUE",
                   help="simulate a model mismatch, the detector keeps the nominal model; repeatable; KEY one of "
                        "Q_w, Q_v, w_mean, v_mean, W_z, V_z (replacement, TOML value) or KEY_scale (factor), e.g. "
                        "--truth Q_v_scale=4 --truth 'V_z={radius = 0.02}' (default: the scenario's [truth])")
    p.add_argument("--strict", action="store_true", help="exit with status 3 when a verdict is inconclusive")
    p.add_argument("--estimator",
                   help="mc (plain Monte Carlo) | is (importance sampling of the steady false-alarm "
                        "rate and of the miss rate at 1 x MDF, for small alpha; hybrid detector only) "
                        "(default: the scenario's simulation.estimator, else mc)")
    p.add_argument("--dask", action="store_true", help="run the simulation blocks on a local Dask cluster "
                                                        "of --jobs single-threaded workers (needs fdsim[dask])")
    p.add_argument("--scheduler", help="run the simulation blocks on a running Dask cluster, tcp://host:port "
                                       "(default: none, local threads)")
    p.add_argument("--verbose", action="store_true", help="print the full tables after the verdicts")


def add_mission_options(p) -> None:
    """``--horizon``, ``--beta`` and ``--persistence``: the mission-level guarantee."""
    p.add_argument("--horizon", help="mission length T in steps: also judge P(any false alarm within T steps) "
                                     "<= beta for the per-step, Bonferroni, horizon and persistence sets "
                                     "(default: the scenario's simulation.horizon, else none)")
    p.add_argument("--beta", help="bound on P(any false alarm within T steps), in (0, 1) (default: 0.05)")
    p.add_argument("--persistence", help="also the set of an alarm after m consecutive exits (m, 1 <= m <= T) "
                                         "or after m of the last n (m/n, n <= T) "
                                         "(default: none)")


def config_from_cli(sc, args):
    """The study configuration of ``fdsim run`` for the scenario ``sc``: its own, with the
    options given (each checked by :mod:`fdsim.model.config`) and ``--truth``."""
    from fdsim.model.config import config_from_args
    from fdsim.model.truth import merge_truth

    truth = merge_truth(sc.truth, getattr(args, "truth", None), sc.model)
    return config_from_args(sc.config, args, truth=truth)


def cmd_run(args) -> int:
    """``fdsim run``: the Monte Carlo (or importance-sampling) validation of a scenario; writes the result files,
    prints the summary and returns the exit status from the verdicts."""
    from fdsim.cli.main import load_scenario_args
    from fdsim.report.terminal import render_validation
    from fdsim.study.io import output_dir, shown
    from fdsim.study.pipeline import run
    from fdsim.study.provenance import command_line
    from fdsim.study.result import RUN_FILES

    sc = load_scenario_args(args)
    cfg = config_from_cli(sc, args)
    with output_dir(_out_dir(args, sc), replaces=RUN_FILES) as out:
        res = run(sc, cfg, progress=None, command=command_line())
        files = res.write_into(out)
        if args.json:
            print(json.dumps(res.document(), indent=2))
        else:
            print(render_validation(res, out_dir=shown(out), files=files, verbose=args.verbose))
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
