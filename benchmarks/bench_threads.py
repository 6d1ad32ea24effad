"""Why the engine compiles its membership test: short numpy calls on two threads
(a benchmark, not a test).

Times ``np.multiply`` into a preallocated array, 3e6 elements of work split into
calls of ``n`` elements, on one thread and on two threads (each doing the same
work), and prints the time per call and the two-thread scaling (2 x one-thread
time / two-thread time; 2 is perfect).  Numpy releases the interpreter lock
inside each call and takes it back at the end: calls of a few microseconds,
like the ~20 calls per step of the numpy membership test on a block of 16384
runs, scale poorly or not at all; long calls scale.  Then the same for the
planar membership of the manipulator's R, numpy reference against the compiled
kernel (``fdsim._jit``), 100 batches of 16384 residual-like points.

    python benchmarks/bench_threads.py [--repeat 7]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fdsim import _jit  # noqa: E402
from fdsim.analysis.core import analyse  # noqa: E402
from fdsim.model.scenario import load_scenario  # noqa: E402
from fdsim.study.core import hybrid_detector  # noqa: E402


def scaling(make, repeat: int) -> tuple[float, float]:
    """(one-thread seconds, scaling) of the work ``make()`` returns, medians of ``repeat``."""
    def timed(threads):
        jobs = [make() for _ in range(threads)]
        ts = []
        with ThreadPoolExecutor(threads) as ex:
            for _ in range(repeat):
                t = time.perf_counter()
                list(ex.map(lambda f: f(), jobs))
                ts.append(time.perf_counter() - t)
        return statistics.median(ts)

    one, two = timed(1), timed(2)
    return one, 2.0 * one / two


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args(argv)
    print("np.multiply, calls of n elements: microseconds per call, two-thread scaling")
    for n in (2048, 16384, 65536, 262144):
        calls = 3_000_000 // n

        def make(n=n, calls=calls):
            x, y, out = np.random.rand(n), np.random.rand(n), np.empty(n)
            return lambda: [np.multiply(x, y, out=out) for _ in range(calls)]

        one, sc = scaling(make, a.repeat)
        print(f"  n = {n:6d}: {one / calls * 1e6:7.1f} us, scaling {sc:.2f}")
    sc_ = load_scenario(ROOT / "scenarios/manipulator.toml")
    oracle = hybrid_detector(analyse(sc_.model, sc_.alpha)).oracle
    rng = np.random.default_rng(0)
    scale = np.abs(oracle.zonotope.generators).sum(axis=1)[:, None] / 3
    batches = [np.ascontiguousarray(rng.standard_normal((2, 16384)) * scale) for _ in range(100)]
    print(f"planar membership of the manipulator's R ({oracle.zonotope.n_generators} generators), "
          f"100 batches of 16384 points: one-thread seconds, two-thread scaling")
    for label, enabled in (("numpy reference", False), ("compiled kernel", True)):
        _jit.ENABLED = enabled
        oracle.contains(batches[0])
        one, sc = scaling(lambda: (lambda: [oracle.contains(b) for b in batches]), a.repeat)
        print(f"  {label:16s} {one:.4f} s, scaling {sc:.2f}")
    _jit.ENABLED = True


if __name__ == "__main__":
    main()
