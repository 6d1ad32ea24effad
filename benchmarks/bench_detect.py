"""The detector on recorded data (a benchmark, not a test): ``fdsim.detect`` on a CSV
log read in chunks (samples per second after start-up, and the peak resident memory),
and ``Monitor.update`` (microseconds per sample), medians over several runs.

    python benchmarks/bench_detect.py [--rows 10000000] [--repeat 3] [--scenario vehicle]

Targets: 2e6 samples/s and a peak RSS of at most 300 MB for a 2-output log of 1e7
rows; at most 20 microseconds per Monitor.update for n_y <= 3.
"""
from __future__ import annotations

import argparse
import subprocess
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fdsim  # noqa: E402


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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=10_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", default="vehicle")
    a = ap.parse_args(argv)
    sc = fdsim.load_scenario(a.scenario)
    an = fdsim.analyse(sc)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "log.csv"
        t = time.perf_counter()
        write_log(path, sc, a.rows)
        print(f"wrote a log of {a.rows} rows ({path.stat().st_size / 2**20:.0f} MB) in {time.perf_counter() - t:.1f} s")
        # Each run in a fresh process, streaming the detections to a file as `fdsim detect` does;
        # its peak resident memory and its rate after start-up (the analysis and the compile).
        code = ("import resource, sys, time, fdsim\n"
                "sc = fdsim.load_scenario(sys.argv[1]); an = fdsim.analyse(sc)\n"
                "fdsim.detect(sc, __import__('pandas').read_csv(sys.argv[2], nrows=1000), analysis=an)\n"
                "from fdsim.cli.data import DetectionsWriter\n"
                "w = DetectionsWriter(sys.argv[3])\n"
                "sink = w.write if sys.argv[4] == 'csv' else (lambda p: None)\n"
                "t = time.perf_counter()\n"
                "with w:\n"
                "    res = fdsim.detect(sc, sys.argv[2], analysis=an, sink=sink)\n"
                "dt = time.perf_counter() - t\n"
                "print(dt, res.summary['alarms'], resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)\n")
        for what, label in (("none", "detect, detections discarded"), ("csv", "detect, detections.csv written")):
            rates, peaks = [], []
            for _ in range(a.repeat):
                r = subprocess.run([sys.executable, "-c", code, a.scenario, str(path), str(Path(d) / "det.csv"),
                                    what], capture_output=True, text=True, check=True, cwd=ROOT)
                dt, alarms, peak = r.stdout.split()
                rates.append(a.rows / float(dt))
                peaks.append(float(peak))
            print(f"{label}: median {statistics.median(rates):.3g} samples/s over {a.repeat} runs "
                  f"(min {min(rates):.3g}, max {max(rates):.3g}); {alarms} alarms; peak RSS median "
                  f"{statistics.median(peaks):.0f} MB (max {max(peaks):.0f} MB)")
    mon = fdsim.Monitor(sc, analysis=an)
    y, u = np.zeros(sc.model.n_y), np.zeros(sc.model.B.shape[1])
    for _ in range(1000):
        mon.update(y, u=u)
    per = []
    for _ in range(a.repeat):
        t = time.perf_counter()
        for _ in range(20_000):
            mon.update(y, u=u)
        per.append((time.perf_counter() - t) / 20_000 * 1e6)
    print(f"Monitor.update: median {statistics.median(per):.1f} us per sample over {a.repeat} runs (n_y = "
          f"{sc.model.n_y})")


if __name__ == "__main__":
    main()
