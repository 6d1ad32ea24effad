"""The detector on recorded data (a benchmark, not a test): ``fdsim.detect`` on a CSV
log read in chunks (samples per second after start-up, CPU time per sample and the
peak resident memory, each run in a fresh process), and ``Monitor.update``
(microseconds per sample, wall and CPU), medians over several runs.

    python benchmarks/bench_detect.py [--rows 10000000] [--repeat 3] [--scenario vehicle] [--cli]

Targets: 2e6 samples/s and a peak RSS of at most 300 MB for a 2-output log of 1e7
rows; at most 20 microseconds per Monitor.update for n_y <= 3.  The rate needs the
second core free: the next chunk is parsed and the detections of the last one are
written on two background threads.  On a shared machine the wall-clock rate follows
the load, so the CPU time per sample (all threads) is printed beside it, with the
load average at the start.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fdsim  # noqa: E402

# One run of fdsim.detect in a fresh process, streaming the detections to a file as
# `fdsim detect` does (or discarding them); prints wall seconds, CPU seconds, alarms
# and the peak RSS in MB, all after start-up (the imports, the analysis, the compile).
RUN = """
import resource, sys, time
import pandas as pd
import fdsim
try:
    from fdsim.study.recorded import DetectionsWriter
except ImportError:                                   # an older layout
    from fdsim.cli.data import DetectionsWriter
sc = fdsim.load_scenario(sys.argv[1]); an = fdsim.analyse(sc)
fdsim.detect(sc, pd.read_csv(sys.argv[2], nrows=1000), analysis=an)
w = DetectionsWriter(sys.argv[3])
sink = w.write if sys.argv[4] == "csv" else (lambda part: None)
t, c = time.perf_counter(), time.process_time()
with w:
    res = fdsim.detect(sc, sys.argv[2], analysis=an, sink=sink)
print(time.perf_counter() - t, time.process_time() - c, res.summary["alarms"],
      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""


def write_log(path: Path, sc, rows: int) -> None:
    """A log of ``rows`` steps in the scenario's shape (healthy: the first 20000 steps of a
    simulated log repeated, so that the detector sees realistic residuals)."""
    base = fdsim.simulate_log(sc, steps=20_000, seed=1).drop(columns=["fault", "magnitude"])
    reps = -(-rows // len(base))
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(base.columns) + "\n")
        block = base.drop(columns=["k"]).to_numpy()
        for j in range(reps):
            n = min(len(base), rows - j * len(base))
            k = np.arange(j * len(base) + 1, j * len(base) + n + 1)
            np.savetxt(fh, np.column_stack([k, block[:n]]), fmt=["%d"] + ["%.17g"] * block.shape[1], delimiter=",")


def _median(xs) -> str:
    return f"{statistics.median(xs):.3g} (min {min(xs):.3g}, max {max(xs):.3g})"


def bench_detect(a, path: Path, folder: Path) -> None:
    for what, label in (("none", "detect, detections discarded"), ("csv", "detect, detections.csv written")):
        rates, cpus, peaks = [], [], []
        for _ in range(a.repeat):
            r = subprocess.run([sys.executable, "-c", RUN, a.scenario, str(path), str(folder / "det.csv"), what],
                               capture_output=True, text=True, check=True, cwd=ROOT)
            wall, cpu, alarms, peak = r.stdout.split()
            rates.append(a.rows / float(wall))
            cpus.append(float(cpu) / a.rows * 1e9)
            peaks.append(float(peak))
        print(f"{label}: {_median(rates)} samples/s; CPU {_median(cpus)} ns per sample; peak RSS "
              f"{_median(peaks)} MB; {alarms} alarms; medians of {a.repeat} runs")
    if a.cli:                                       # the whole command: start-up, analysis, figure included
        walls, peaks = [], []
        for _ in range(a.repeat):
            code = ("import resource, sys, time; from fdsim.cli.main import main; t = time.perf_counter(); "
                    "rc = main(sys.argv[1:]); print(time.perf_counter() - t, "
                    "resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)")
            r = subprocess.run([sys.executable, "-c", code, "detect", a.scenario, str(path), "--out",
                                str(folder / "out")], capture_output=True, text=True, check=True, cwd=ROOT,
                               env=os.environ | {"MPLBACKEND": "Agg"})
            wall, peak = r.stdout.split()[-2:]
            walls.append(float(wall))
            peaks.append(float(peak))
        print(f"fdsim detect (the whole command): {_median(walls)} s, {_median([a.rows / w for w in walls])} "
              f"samples/s; peak RSS {_median(peaks)} MB")


def bench_monitor(a) -> None:
    names = [n for n in ("vehicle", "manipulator", "scenarios/tri3.toml") if (ROOT / n).exists() or "/" not in n]
    for name in names:
        sc = fdsim.load_scenario(str(ROOT / name) if "/" in name else name)
        if sc.model.n_y > 3:
            continue
        log = fdsim.simulate_log(sc, steps=21_000, seed=1)
        Y = log[[f"y{i}" for i in range(1, sc.model.n_y + 1)]].to_numpy()
        U = log[[f"u{i}" for i in range(1, sc.model.B.shape[1] + 1)]].to_numpy()
        an = fdsim.analyse(sc)
        walls, cpus = [], []
        for _ in range(a.repeat):
            mon = fdsim.Monitor(sc, analysis=an)
            for j in range(1000):                  # the compile and the caches
                mon.update(Y[j], u=U[j])
            t, c = time.perf_counter(), time.process_time()
            for j in range(1000, 21_000):
                mon.update(Y[j], u=U[j])
            walls.append((time.perf_counter() - t) / 20_000 * 1e6)
            cpus.append((time.process_time() - c) / 20_000 * 1e6)
        print(f"Monitor.update, {sc.name} (n_y = {sc.model.n_y}): {_median(walls)} us per sample; CPU "
              f"{_median(cpus)} us; medians of {a.repeat} runs")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=10_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", default="vehicle")
    ap.add_argument("--cli", action="store_true", help="also time the whole `fdsim detect` command")
    ap.add_argument("--skip-detect", action="store_true", help="Monitor.update only")
    a = ap.parse_args(argv)
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start (other processes share "
          f"the machine: the wall-clock rates follow their load, the CPU times much less)")
    if not a.skip_detect:
        sc = fdsim.load_scenario(a.scenario)
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "log.csv"
            t = time.perf_counter()
            write_log(path, sc, a.rows)
            print(f"wrote a log of {a.rows} rows ({path.stat().st_size / 2**20:.0f} MB) in "
                  f"{time.perf_counter() - t:.1f} s")
            bench_detect(a, path, Path(d))
    bench_monitor(a)


if __name__ == "__main__":
    main()
