"""Scaling of the Dask backend from 1 to 2 workers (a benchmark, not a test).

The same healthy configuration (manipulator, uniform bounded disturbance,
stationary start) is simulated on a LocalCluster of 1 and of 2 single-threaded
worker processes on the loopback interface, on 1 and 2 worker threads (the
cluster ``--dask`` starts), and, for reference, locally on 1 and 2 threads.  Each cluster is warmed up first (worker imports, the block
function sent once); the repetitions are interleaved and the medians reported,
in trajectory-steps per second of wall time and per CPU-second of the processes
doing the work (the latter is what one dedicated core does, even on a loaded
machine).  The last lines extrapolate a study of 1e9 trajectory-steps to N
workers from the one-worker rate per CPU-second (each worker with a core of its
own), and with the measured 1 -> 2 wall-clock efficiency as well.

    python benchmarks/bench_dask.py
    python benchmarks/bench_dask.py --json
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fdsim.analysis.core import analyse  # noqa: E402
from fdsim.model.scenario import load_scenario  # noqa: E402
from fdsim.simulation.engine import BLOCK_RUNS, make_plan, run  # noqa: E402
from fdsim.study.core import hybrid_detector  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=4, help=f"blocks of {BLOCK_RUNS} runs per timing (default 8)")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    import distributed

    sc = load_scenario(ROOT / "scenarios" / "manipulator.toml")
    an = analyse(sc.model, sc.alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method)
    det = hybrid_detector(an)
    plan = make_plan(sc.model, an, steps=a.steps, disturbance="uniform")
    runs = a.blocks * BLOCK_RUNS
    work = runs * (a.steps + plan.burn_in)
    clusters, clients = {}, {}
    kinds = {"dask": True, "dask_threads": False}          # worker processes / worker threads
    for kind, processes in kinds.items():
        for w in (1, 2):
            cl = distributed.LocalCluster(n_workers=w, threads_per_worker=1, processes=processes,
                                          host="127.0.0.1", protocol="tcp://", dashboard_address=None,
                                          silence_logs=50)
            clusters[kind + str(w)] = cl
            clients[kind + str(w)] = distributed.Client(cl)
            run(plan, [det], BLOCK_RUNS * w, 0, client=clients[kind + str(w)])          # warm-up
    times = {k: [] for k in (*clients, "local1", "local2")}
    cpu = {k: [] for k in times}

    def cpu_now(key):                   # CPU seconds of the processes doing the work
        if key.startswith("dask") and "threads" not in key:
            return sum(clients[key].run(time.process_time).values())
        return time.process_time()

    ref = None
    try:
        for r in range(a.repeat):
            ref = None
            for key in times:
                c0 = cpu_now(key)
                t0 = time.perf_counter()
                if key in clients:
                    res = run(plan, [det], runs, r, client=clients[key])
                else:
                    res = run(plan, [det], runs, r, jobs=int(key[-1]))
                times[key].append(time.perf_counter() - t0)
                cpu[key].append(cpu_now(key) - c0)
                if ref is None:
                    ref = res["hybrid"].alarms.copy()
                elif not (res["hybrid"].alarms == ref).all():
                    raise SystemExit(f"{key}: counts differ from the first run")
    finally:
        for k in clients:
            clients[k].close()
            clusters[k].close()
    med = {k: statistics.median(v) for k, v in times.items()}
    rate = {k: work / v for k, v in med.items()}
    # Per CPU-second of the workers: what one dedicated core does, whatever else runs on the machine.
    cpu_rate = {k: work / statistics.median(v) for k, v in cpu.items()}
    per_core = cpu_rate["dask1"]
    eff = rate["dask2"] / (2 * rate["dask1"])
    eff_threads = rate["dask_threads2"] / (2 * rate["dask_threads1"])
    out = {"scenario": "manipulator", "runs": runs, "steps": a.steps, "burn_in": plan.burn_in,
           "trajectory_steps": work, "repeat": a.repeat, "median_seconds": med,
           "trajectory_steps_per_s": rate, "speedup_1_to_2_workers": rate["dask2"] / rate["dask1"],
           "efficiency_2_workers": eff,
           "speedup_1_to_2_thread_workers": rate["dask_threads2"] / rate["dask_threads1"],
           "trajectory_steps_per_cpu_s": cpu_rate,
           "seconds_for_1e9_per_core_rate": {n: 1e9 / (per_core * n) for n in (1, 2, 8, 32, 128)},
           "seconds_for_1e9_measured_efficiency": {n: 1e9 / (per_core * n * min(1.0, eff) if n > 1 else per_core)
                                                   for n in (1, 2, 8, 32, 128)}}
    if a.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"manipulator, {runs} runs x ({a.steps} steps + {plan.burn_in} burn-in) = {work:.3g} trajectory-steps, "
          f"medians of {a.repeat}")
    for k in times:
        print(f"  {k:13s} {med[k]:7.2f} s  {rate[k]:.3g} trajectory-steps/s wall, {cpu_rate[k]:.3g} per CPU-s")
    print(f"  speed-up 1 -> 2 worker processes: {out['speedup_1_to_2_workers']:.2f} (efficiency {eff:.2f})")
    print(f"  speed-up 1 -> 2 worker threads:   {2 * eff_threads:.2f} (efficiency {eff_threads:.2f})")
    for n, sec in out["seconds_for_1e9_per_core_rate"].items():
        print(f"  1e9 trajectory-steps on {n:3d} workers (one core each, {per_core:.3g}/s per core): {sec:7.0f} s "
              f"(with the measured 2-worker efficiency: {out['seconds_for_1e9_measured_efficiency'][n]:7.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
