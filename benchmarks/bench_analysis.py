"""Time to analyse each shipped scenario (a benchmark, not a test): the mRPI
outer approximation at relative precision 1e-6 plus the MDF of every fault by
both methods (facet enumeration and zonotope-norm LP); then large systems whose
bounded input has exactly n generators (E_z = 0.01 I, L = 0), the parallelotope
case (target: n = 300 within 10 s).

With ``--calibrated``, instead: each shipped scenario analysed with the
calibrated confidence set (Brent's search over the planar coverage of R_z's
vertices), the median seconds and the peak of the traced allocations of one
analysis; ``--point-chunk`` sets how many points the planar coverage evaluates
at a time (``fdsim.analysis.coverage._POINT_CHUNK``), so that two sizes can be
compared in one run.

    python benchmarks/bench_analysis.py [--repeat 7] [--square 150,300] [--json]
    python benchmarks/bench_analysis.py --calibrated [--point-chunk 16,64] [--repeat 3]

With ``--lp``, instead: the linear programmes of each shipped scenario (the certified
MDF of every fault, the isolability matrix, the zonotope norm of 200 seeded points)
solved by HiGHS with its presolve off (fdsim's default) and on, in interleaved
repetitions, with the medians and the largest difference of the results.

    python benchmarks/bench_analysis.py --lp [--repeat 5]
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


def square_w_system(n: int):
    """A stable n-state system whose bounded input has exactly n generators and no noise path (L = 0)."""
    import numpy as np

    from fdsim.model.system import System

    rng = np.random.default_rng(0)
    M = rng.standard_normal((n, n))
    A = 0.5 * M / np.max(np.abs(np.linalg.eigvals(M)))
    return System(A=A, C=np.eye(2, n), L=np.zeros((n, 2)), G=np.eye(n, 1), P=np.eye(2), E_z=0.01 * np.eye(n),
                  F_z=np.eye(2), W_z=1.0, V_z=0.01, E_g=np.eye(n), F_g=np.eye(2), Q_w=1e-6 * np.eye(n),
                  Q_v=1e-6 * np.eye(2))


def calibrated(repeat: int, chunks: list[int]) -> None:
    """Seconds (median of ``repeat``, the chunk sizes in turns) and traced peak memory of the
    calibrated analysis of each shipped scenario."""
    import tracemalloc

    from fdsim.analysis import coverage

    chunks = chunks or [coverage._POINT_CHUNK]
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        sc = load_scenario(path)
        analyse(sc.model, sc.alpha, sc.confidence_set, 1e-6)            # warm: imports, caches
        times = {c: [] for c in chunks}
        peak, radius = {}, {}
        for _ in range(repeat):
            for c in chunks:
                coverage._POINT_CHUNK = c
                t = time.perf_counter()
                an = analyse(sc.model, sc.alpha, "calibrated", 1e-6)
                times[c].append(time.perf_counter() - t)
                radius[c] = an.confidence.radius
        for c in chunks:
            coverage._POINT_CHUNK = c
            tracemalloc.start()
            analyse(sc.model, sc.alpha, "calibrated", 1e-6)
            peak[c] = tracemalloc.get_traced_memory()[1] / 2 ** 20
            tracemalloc.stop()
        for c in chunks:
            print(f"{sc.name:<12} calibrated, {c:3d} points at a time: median {statistics.median(times[c]):.3f} s "
                  f"over {repeat}, traced peak {peak[c]:.0f} MB, half-width c = {radius[c]!r}")


def linear_programmes(repeat: int) -> None:
    """``--lp``: the LPs of each shipped scenario with HiGHS's presolve off and on."""
    import functools

    import numpy as np

    from fdsim.analysis.isolability import isolability
    from fdsim.analysis.mdf import mdf_lp_certified
    from fdsim.sets import lp
    from fdsim.sets.zonotope import Zonotope

    solve = lp.solve
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        sc = load_scenario(path)
        an = analyse(sc.model, sc.alpha, sc.confidence_set, 1e-6)
        pts = an.R.center + 0.5 * np.random.default_rng(0).standard_normal((200, an.R.dim))
        D = Zonotope(np.zeros(an.R.dim), 2.0 * an.R.generators)           # R ⊕ (-R), as the analysis
        tasks = {
            "MDF LPs": lambda: [mdf_lp_certified(D, f.direction).mdf for f in an.faults if np.isfinite(f.mdf)],
            "isolability": lambda: [p.min_isolable_magnitude for p in isolability(sc, analysis=an, warn=False).pairs],
            "norm of 200 points": lambda: list(an.R.norm(pts)),
        }
        for name, task in tasks.items():
            times = {False: [], True: []}
            values = {}
            for _ in range(repeat):
                for presolve in (False, True):
                    lp.solve = functools.partial(solve, presolve=presolve)
                    try:
                        t = time.perf_counter()
                        values[presolve] = np.array(task(), dtype=float)
                        times[presolve].append(time.perf_counter() - t)
                    finally:
                        lp.solve = solve
            a, b = values[False], values[True]
            fin = np.isfinite(a) & np.isfinite(b)
            rel = float(np.max(np.abs(a[fin] - b[fin]) / np.maximum(np.abs(b[fin]), 1e-300), initial=0.0))
            off, on = statistics.median(times[False]), statistics.median(times[True])
            print(f"{sc.name:<12} {name:<20} presolve off {off:7.3f} s, on {on:7.3f} s (ratio {off / on:.2f}), "
                  f"largest relative difference {rel:.1e}, same infinities: {bool(np.all(np.isfinite(a) == np.isfinite(b)))}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=None, help="repetitions (default 7; 5 with --lp)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--square", default="150,300", help="state dimensions of the square-W systems")
    ap.add_argument("--calibrated", action="store_true", help="time the calibrated confidence set instead")
    ap.add_argument("--point-chunk", default=None, help="with --calibrated: points per planar evaluation, e.g. 16,64")
    ap.add_argument("--lp", action="store_true", help="time the LPs with HiGHS's presolve off and on instead")
    a = ap.parse_args(argv)
    if a.lp:
        linear_programmes(a.repeat or 5)
        return
    a.repeat = a.repeat or 7
    if a.calibrated:
        calibrated(a.repeat, [int(x) for x in (a.point_chunk or "").split(",") if x])
        return
    out = []
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        sc = load_scenario(path)
        times = []
        for _ in range(a.repeat):
            t = time.perf_counter()
            an = analyse(sc.model, sc.alpha, sc.confidence_set, 1e-6)
            times.append(time.perf_counter() - t)
        out.append({"scenario": sc.name, "median_seconds": statistics.median(times), "min_seconds": min(times),
                    "mrpi_terms": an.mrpi.terms, "R_generators": an.R.n_generators,
                    "faults": len(an.faults), "facets": an.facet_count})
    for n in [int(x) for x in a.square.split(",") if x]:
        system = square_w_system(n)
        times = []
        for _ in range(max(1, a.repeat // 3)):
            t = time.perf_counter()
            an = analyse(system, 0.05)
            times.append(time.perf_counter() - t)
        out.append({"scenario": f"square W, n = {n}", "median_seconds": statistics.median(times),
                    "min_seconds": min(times), "mrpi_terms": an.mrpi.terms, "R_generators": an.R.n_generators,
                    "faults": len(an.faults), "facets": an.facet_count})
    if a.json:
        print(json.dumps(out, indent=2))
        return
    for r in out:
        print(f"{r['scenario']:<12} median {r['median_seconds']:.3f} s (min {r['min_seconds']:.3f}) over {a.repeat}: "
              f"{r['mrpi_terms']} mRPI terms, R with {r['R_generators']} generators, {r['facets']} facets, "
              f"{r['faults']} MDFs by facets and LP")


if __name__ == "__main__":
    main()
