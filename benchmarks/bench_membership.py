"""Throughput of MembershipOracle against a textbook halfspace test.

Run with ``python benchmarks/bench_membership.py``.  For planar zonotopes with
5, 300 and 3000 generators (the largest built like the reachable set of a
stable linear system, ``A^i h`` with complex eigenvalues of modulus 0.97) it
times, on the same batches of 16384 points in the simulator's ``(2, N)``
layout:

* the oracle (``"angular"``);
* the textbook test ``max(A p - b) <= tol`` on the H-representation, evaluated
  in blocks of points so that the temporary stays small.

Each figure is the median of 5 runs, in points per second; BLAS is limited to
one thread, as in the simulation.  The two answers are checked to agree.
"""
from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from fdsim.sets.membership import MembershipOracle
from fdsim.sets.zonotope import Zonotope

N = 16384
BATCHES = 8
RUNS = 5


def reach_set(rng, n_steps, n_inputs=3, modulus=0.97, angle=0.3) -> Zonotope:
    T = np.array([[1.0, 0.6], [0.2, 0.8]])
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    A = T @ (modulus * rot) @ np.linalg.inv(T)
    H = rng.standard_normal((2, n_inputs))
    blocks = []
    for _ in range(n_steps):
        blocks.append(H)
        H = A @ H
    return Zonotope(rng.standard_normal(2), np.hstack(blocks))


def median_rate(fn, points: int) -> float:
    times = []
    for _ in range(RUNS):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return points / float(np.median(times))


def textbook(A, b, tol, P, block=1024):
    out = np.empty(P.shape[1], dtype=bool)
    for s in range(0, P.shape[1], block):
        out[s:s + block] = (A @ P[:, s:s + block] - b[:, None]).max(axis=0) <= tol
    return out


def main() -> None:
    rng = np.random.default_rng(2024)
    sets = {
        "5 generators": Zonotope(rng.standard_normal(2), rng.standard_normal((2, 5))),
        "300 generators": Zonotope(rng.standard_normal(2), rng.standard_normal((2, 300))),
        "3000 generators (A^i h)": reach_set(rng, 1000),
    }
    print(f"batches of N = {N} points, median of {RUNS} runs, BLAS on one thread")
    print(f"{'set':26s} {'facets':>7s} {'build':>8s} {'oracle pts/s':>14s} "
          f"{'halfspace pts/s':>16s} {'speed-up':>9s}")
    with threadpool_limits(limits=1, user_api="blas"):
        for name, Z in sets.items():
            t0 = time.perf_counter()
            oracle = MembershipOracle(Z)
            build = time.perf_counter() - t0
            A, b = Z.halfspaces()
            lo, hi = Z.interval_hull()
            # Points filling the interval hull, many of them near the boundary.
            batches = [np.ascontiguousarray(rng.uniform(lo, hi, (N, 2)).T) for _ in range(BATCHES)]
            out = np.empty(N, dtype=bool)
            for B in batches:
                assert np.array_equal(oracle.contains(B), textbook(A, b, oracle.tol, B))

            def run_oracle():
                for B in batches:
                    oracle.contains(B, out=out)

            def run_textbook():
                textbook(A, b, oracle.tol, batches[0])

            r_oracle = median_rate(run_oracle, N * BATCHES)
            r_text = median_rate(run_textbook, N)
            print(f"{name:26s} {A.shape[0]:7d} {build * 1e3:6.1f}ms {r_oracle:14.3e} "
                  f"{r_text:16.3e} {r_oracle / r_text:8.0f}x   ({oracle.method})")


if __name__ == "__main__":
    main()
