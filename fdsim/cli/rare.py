"""``fdsim run --estimator is`` and the Dask options of ``fdsim run``."""
from __future__ import annotations

import contextlib
import dataclasses
import json
import time

from fdsim._format import format_table
from fdsim._validate import as_float
from fdsim.errors import Interrupted


def scenario_with_alpha(sc, args):
    """The scenario with ``--alpha`` (when given) as its significance level."""
    if getattr(args, "alpha", None) is None:
        return sc
    try:
        value = float(args.alpha)
    except ValueError:
        value = args.alpha
    alpha = as_float(value, "--alpha", low=0, high=1, low_open=True, high_open=True)
    return dataclasses.replace(sc, alpha=alpha)


def cluster_from_args(args, opts):
    """The Dask client of ``--dask`` / ``--scheduler`` (a context manager; ``None`` without them)."""
    if not getattr(args, "dask", False) and not getattr(args, "scheduler", None):
        return contextlib.nullcontext(None)
    from fdsim.simulation.cluster import dask_client

    return dask_client(local=bool(args.dask), scheduler=args.scheduler, workers=opts.jobs)


def format_rare(res) -> str:
    """The importance-sampling false-alarm results ``res`` as terminal text: the table, then the notes per
    disturbance."""
    t = res.table.to_dict("records")
    lines = [f"False alarms at the evaluation step k = {res.options.steps} by importance sampling "
             f"(alpha = {res.alpha:g}, {res.options.level:.0%} empirical-Bernstein interval):",
             format_table(t, ["method", "disturbance", "rate", "ci_low", "ci_high", "verdict", "runs", "alarm_runs",
                              "ess_alarm", "worst_group_ci_high"])]
    for e in res.estimates:
        for n in e.notes:
            lines.append(f"  note ({e.disturbance}): {n}")
        if e.runs_to_decide:
            lines.append(f"  {e.disturbance}: about {e.runs_to_decide} runs would decide")
    if res.misses:
        m = res.miss_table.assign(verdict=[v if g else f"{v} (not judged: transient at K)"
                                           for v, g in zip(res.miss_table["verdict"], res.miss_table["guaranteed"])])
        lines += [f"Misses of each fault at 1 x its MDF at k = {res.options.steps} by importance sampling "
                  f"(bound alpha = {res.alpha:g}):",
                  format_table(m.to_dict("records"), ["fault", "disturbance", "rate", "ci_low", "ci_high", "verdict",
                                                      "runs", "missed_runs", "ess_missed"])]
        for e in res.misses:
            for n in e.notes:
                if "weight" in n and "above the box bound" in n:
                    lines.append(f"  note ({e.fault}, {e.disturbance}): {n}")
    lines.append("  (" + res.summary()["scope"] + ")")
    return "\n".join(lines)


def cmd_run_is(sc, opts, args, prog) -> dict:
    """The importance-sampling study; writes false_alarm_is.csv, miss_is.csv and summary.json.
    ``prog`` is the progress display of ``fdsim run``.  Returns the verdict counts
    (for the exit status of ``fdsim run``)."""
    from fdsim.analysis.core import analyse_scenario
    from fdsim.cli.main import _out_dir
    from fdsim.io import output_dir, shown
    from fdsim.simulation.rare import rare_study

    sc = scenario_with_alpha(sc, args)
    an = analyse_scenario(sc)
    files = ("false_alarm_is.csv", "miss_is.csv")
    with output_dir(_out_dir(args, sc), replaces=files) as out, cluster_from_args(args, opts) as client:
        t0 = time.perf_counter()
        try:
            res = rare_study(sc, an, opts, client=client, progress=prog)
        except KeyboardInterrupt:
            prog.close()
            done = ", ".join(prog.done_configs) or "none"
            raise Interrupted(f"interrupted; completed configurations: {done}; no result file was written") from None
        prog.close()
        seconds = time.perf_counter() - t0
        res.write(out)
        if args.json:
            print(json.dumps(res.summary(), indent=2))
        else:
            print(f"scenario {sc.name}: {opts.runs} importance-sampled runs x {opts.steps} steps per configuration, "
                  f"seed {opts.seed} ({seconds:.1f} s)")
            print(format_rare(res))
            print(f"wrote {shown(out)}/")
    return res.verdict_counts()
