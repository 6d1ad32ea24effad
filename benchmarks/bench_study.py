"""Where a study's time goes (a benchmark, not a test).

On one scenario (default the manipulator) at the size of ``fdsim reproduce``:

* one healthy and one faulty configuration (the first fault at 1 x MDF, every
  method, 20000 runs, uniform disturbances) on 1 and on 2 threads: the
  seconds and the two-thread speed-up, medians of ``--repeat`` runs, for each
  block size of ``--block-runs`` (the engine's is ``BLOCK_RUNS``; another one
  changes the random draws, not the work: 20000 runs in blocks of 16384 are
  one block of 16384 and one of 3616, so two threads can gain at most 1.22);
* the same faulty configuration in two processes at once (each on one
  thread): how long each takes against one alone, the speed-up two cores
  would give if the blocks ran on processes;
* two configurations (the same plan, two seeds) one after another with two
  threads each, against both at once on one thread each
  (:func:`fdsim.simulation.configs.run_configs`, the layout of a study): the
  seconds and the speed-up, for the healthy and the faulty configuration;
* with ``--parts``, the three parts of ``fdsim run``: the study, the paired
  comparison and the fair comparison, each once, with the peak resident memory
  after each;
* with ``--power``, the study's power curves (every simulable fault at every
  magnitude, ``runs / 4`` runs per point, uniform disturbances, two configurations
  at once): the points of a fault from one shared simulation
  (:func:`fdsim.simulation.engine.run_shifted`, what the study does) against one
  simulation per point (what it did before), in turns, medians.

    python benchmarks/bench_study.py [--scenario manipulator] [--runs 20000] [--repeat 3]
                                     [--block-runs 16384,8192,4096,2048] [--parts] [--power] [--only-power]
                                     [--only-parts]
"""
from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fdsim  # noqa: E402
from fdsim.analysis.core import analyse_scenario  # noqa: E402
from fdsim.methods.registry import build_detectors  # noqa: E402
from fdsim.report.reproduce import reproduce_config  # noqa: E402
from fdsim.simulation import engine  # noqa: E402
from fdsim.simulation.engine import FaultInjection, make_plan, run  # noqa: E402

#: One faulty configuration on one thread in a fresh process; prints its seconds.
ONE = """
import sys, time
sys.path.insert(0, sys.argv[1])
from bench_study import setup
from fdsim.simulation.engine import run
plans, dets, runs = setup(sys.argv[2], int(sys.argv[3]))
run(plans["faulty"], dets, 1000, [1], 1)
t = time.perf_counter(); run(plans["faulty"], dets, runs, [1], 1); print(time.perf_counter() - t)
"""


def setup(scenario: str, runs: int):
    """The plans (healthy, faulty at the first fault's MDF), the detectors of every method and the runs."""
    sc = fdsim.load_scenario(scenario)
    an = analyse_scenario(sc)
    cfg, _ = reproduce_config(sc, runs=runs)
    dets = build_detectors(sc, an, cfg, disturbance="uniform")
    f = an.faults[0]
    kw = dict(steps=cfg.steps, onset=cfg.onset, disturbance="uniform", init=cfg.init)
    return ({"healthy": make_plan(sc.model, an, **kw),
             "faulty": make_plan(sc.model, an, fault=FaultInjection(f.kind, f.index, f.mdf), **kw)}, dets, runs)


def _median(xs) -> str:
    return f"{statistics.median(xs):.2f} s (min {min(xs):.2f}, max {max(xs):.2f})"


def threads(a) -> None:
    plans, dets, runs = setup(a.scenario, a.runs)
    run(plans["faulty"], dets, 1000, [1], 1)                  # the compile and the caches
    default = engine.BLOCK_RUNS
    for size in a.block_runs:
        engine.BLOCK_RUNS = size
        for name, plan in plans.items():
            t = {1: [], 2: []}
            for _ in range(a.repeat):
                for jobs in (1, 2):
                    t0 = time.perf_counter()
                    run(plan, dets, runs, [1], jobs)
                    t[jobs].append(time.perf_counter() - t0)
            print(f"blocks of {size}: {name} configuration, {runs} runs: 1 thread {_median(t[1])}, 2 threads "
                  f"{_median(t[2])}; speed-up {statistics.median(t[1]) / statistics.median(t[2]):.2f}")
    engine.BLOCK_RUNS = default


def processes(a) -> None:
    cmd = [sys.executable, "-c", ONE, str(ROOT / "benchmarks"), a.scenario, str(a.runs)]
    alone, pair = [], []
    for _ in range(a.repeat):
        alone.append(float(subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT).stdout))
        ps = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=ROOT) for _ in range(2)]
        pair.append(max(float(p.communicate()[0]) for p in ps))
    print(f"faulty configuration on one thread per process: alone {_median(alone)}, two processes at once "
          f"{_median(pair)} each; two cores as processes would give "
          f"{2 * statistics.median(alone) / statistics.median(pair):.2f}")


def configs(a) -> None:
    from fdsim.simulation.configs import run_configs

    plans, dets, runs = setup(a.scenario, a.runs)
    run(plans["faulty"], dets, 1000, [1], 1)                  # the compile and the caches
    for name, plan in plans.items():
        tasks = [lambda *, jobs, progress, s=s: run(plan, dets, runs, [s], jobs) for s in (1, 2)]
        seq, par = [], []
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            run_configs(tasks, 2, concurrent=False)
            seq.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            run_configs(tasks, 2)
            par.append(time.perf_counter() - t0)
        print(f"two {name} configurations of {runs} runs: one after another on 2 threads each {_median(seq)}, "
              f"both at once on 1 thread each {_median(par)}; speed-up "
              f"{statistics.median(seq) / statistics.median(par):.2f}")


def parts(a) -> None:
    from fdsim.study import pipeline as P  # the names the pipeline calls

    sc = fdsim.load_scenario(a.scenario)
    cfg, _ = reproduce_config(sc, runs=a.runs)
    for name in ("run_study", "run_comparison", "run_fair"):
        def timed(*args, _f=getattr(P, name), _n=name, **kw):
            t0 = time.perf_counter()
            out = _f(*args, **kw)
            print(f"  {_n}: {time.perf_counter() - t0:.1f} s, peak RSS "
                  f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
            return out
        setattr(P, name, timed)
    print(f"fdsim run {a.scenario}, {cfg.runs} runs, methods {', '.join(cfg.methods)}:")
    P.run(sc, cfg, progress=False)


def power(a) -> None:
    import functools

    from fdsim.choices import POWER_FRACTION
    from fdsim.simulation.configs import run_configs

    sc = fdsim.load_scenario(a.scenario)
    an = analyse_scenario(sc)
    cfg, _ = reproduce_config(sc, runs=a.runs)
    runs = cfg.power_runs or max(1, cfg.runs // POWER_FRACTION)
    dets = build_detectors(sc, an, cfg, disturbance="uniform")
    kw = dict(steps=cfg.steps, onset=cfg.onset, disturbance="uniform", init=cfg.init)
    base = make_plan(sc.model, an, **kw)
    curves = [[make_plan(sc.model, an, fault=FaultInjection(f.kind, f.index, mm * f.mdf), **kw)
               for mm in cfg.magnitudes] for f in an.faults if f.simulable]

    def shared(plans, *, jobs, progress):
        return engine.run_shifted(base, plans, dets, runs, [1], jobs, isolate=False)

    def apart(plan, *, jobs, progress):
        return run(plan, dets, runs, [1], jobs, None, False)

    ways = {"one simulation per fault": [functools.partial(shared, c) for c in curves],
            "one per point": [functools.partial(apart, p) for c in curves for p in c]}
    shared(curves[0][:1], jobs=1, progress=None)            # the compile and the caches
    t = {k: [] for k in ways}
    for _ in range(a.repeat):
        for name, tasks in ways.items():
            t0 = time.perf_counter()
            run_configs(tasks, 2)
            t[name].append(time.perf_counter() - t0)
    n_pts = sum(len(c) for c in curves)
    print(f"power curves of {a.scenario}: {len(curves)} faults x {len(cfg.magnitudes)} magnitudes, {runs} runs per "
          f"point, methods {', '.join(d.name for d in dets)}, 2 threads: "
          + "; ".join(f"{k} {_median(v)}" for k, v in t.items())
          + f"; speed-up {statistics.median(t['one per point']) / statistics.median(t['one simulation per fault']):.2f}"
          + f" ({n_pts} points)")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="manipulator")
    ap.add_argument("--runs", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--block-runs", type=lambda v: [int(x) for x in v.split(",")], default=[engine.BLOCK_RUNS],
                    help="comma-separated block sizes to time the threads with (default: the engine's)")
    ap.add_argument("--parts", action="store_true", help="also time the parts of fdsim run")
    ap.add_argument("--power", action="store_true", help="also time the power curves, shared against per point")
    ap.add_argument("--only-power", action="store_true", help="time the power curves only")
    ap.add_argument("--only-parts", action="store_true", help="time the parts of fdsim run only")
    a = ap.parse_args(argv)
    if a.only_parts:
        return parts(a)
    if not a.only_power:
        threads(a)
        configs(a)
        processes(a)
        if a.parts:
            parts(a)
    if a.power or a.only_power:
        power(a)


if __name__ == "__main__":
    main()
