"""Throughput and memory of the Monte Carlo engine (a benchmark, not a test).

Prints, for the manipulator scenario (Case I, exact membership against R with
its thousands of generators), trajectory-steps per second of

* the engine (healthy runs, uniform bounded disturbance, stationary start);
* a loop that only draws the same random numbers and does nothing else;
* a loop that draws them and does the engine's state products on them (the
  burn-in and the per-step product), without membership or tallies: its ratio
  to the draw-only loop bounds what the engine can reach;
* the filterpy per-trajectory reference;
* the engine with its numpy membership and tally instead of the compiled
  kernels (``fdsim._jit``), the same answers;

the ratios, measured side by side (interleaved repetitions, medians), and the
peak resident memory of a run of 10^7 runs x 100 steps in a child process.

    python benchmarks/bench_engine.py            # full
    python benchmarks/bench_engine.py --quick    # smaller memory run
    python benchmarks/bench_engine.py --json
    python benchmarks/bench_engine.py --block-runs 4096 --no-rss    # another block size

``OPENBLAS_CORETYPE`` forces an OpenBLAS kernel and can slow every product;
the benchmark removes it from its own environment (it re-executes itself
without it, since the library reads it when it loads; ``--keep-coretype``
keeps it) and reports the kernel that runs.  Nothing else is affected.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fdsim import _jit  # noqa: E402
from fdsim.analysis.core import analyse  # noqa: E402
from fdsim.simulation.reference import reference_residuals  # noqa: E402
from fdsim.model.scenario import load_scenario  # noqa: E402
from fdsim.simulation import engine as engine_module  # noqa: E402
from fdsim.simulation.engine import _burn_in_map, _step_map, block_seeds, make_plan, run, simulate_block  # noqa: E402
from fdsim.study.core import hybrid_detector  # noqa: E402


def draw_only_block(plan, seed, n):
    """Exactly the random numbers one engine block draws, and nothing else."""
    rng = np.random.Generator(np.random.SFC64(seed))
    xi = np.empty((plan.p_b, n))
    z = np.empty((plan.p_g, n))
    for _ in range(plan.burn_in):
        rng.random(out=xi)
    rng.standard_normal((plan.e_g_factor.shape[1], n))
    for _ in range(plan.steps):
        rng.random(out=xi)
        rng.standard_normal(out=z)


def products_block(plan, seed, n):
    """The draws of :func:`draw_only_block` and the engine's state products on them
    (the burn-in step (4) and the per-step ``[r_k; e_{k+1}]``), on the same buffers, and
    nothing else: no membership, no tallies.  A healthy, uniform, stationary plan."""
    rng = np.random.Generator(np.random.SFC64(seed))
    n_x, n_y, p_b = plan.n_x, plan.n_y, plan.p_b
    T = _burn_in_map(plan)
    B, Bn = np.empty((n_x + 1 + p_b, n)), np.empty((n_x + 1 + p_b, n))
    B[:n_x] = 0.0
    B[n_x] = Bn[n_x] = 1.0
    for _ in range(plan.burn_in):
        rng.random(out=B[n_x + 1:])
        np.matmul(T, B, out=Bn[:n_x])
        B, Bn = Bn, B
    e = B[:n_x] + plan.e_g_mean[:, None] + plan.e_g_factor @ rng.standard_normal((plan.e_g_factor.shape[1], n))
    ne = n_x + n_y
    rows = ne + 1 + p_b + plan.p_g
    X, Xn = np.empty((rows, n)), np.empty((rows, n))
    X[ne] = Xn[ne] = 1.0
    X[n_y:ne] = e
    fused = _step_map(plan.T_healthy, n_x)
    for _ in range(plan.steps):
        rng.random(out=X[ne + 1:ne + 1 + p_b])
        rng.standard_normal(out=X[ne + 1 + p_b:])
        np.matmul(fused, X[n_y:], out=Xn[:ne])
        X, Xn = Xn, X


def _blocks(f, plan, runs, seed, jobs):
    blocks = block_seeds(seed, runs)
    if jobs == 1:
        for ss, _, n in blocks:
            f(plan, ss, n)
        return
    with ThreadPoolExecutor(jobs) as ex:
        list(ex.map(lambda b: f(plan, b[0], b[2]), blocks))


def draw_only(plan, runs, seed, jobs):
    _blocks(draw_only_block, plan, runs, seed, jobs)


def products_only(plan, runs, seed, jobs):
    _blocks(products_block, plan, runs, seed, jobs)


def timed(f):
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


def peak_rss(runs: int, steps: int) -> dict:
    code = f"""
import resource, sys, time
sys.path.insert(0, {str(ROOT)!r})
from fdsim.analysis.core import analyse
from fdsim.model.scenario import load_scenario
from fdsim.simulation.engine import make_plan, run
from fdsim.study.core import hybrid_detector
sc = load_scenario({str(ROOT / 'scenarios/manipulator.toml')!r})
an = analyse(sc.model, sc.alpha)
plan = make_plan(sc.model, an, steps={steps}, disturbance="uniform", init="stationary")
t = time.perf_counter()
c = run(plan, [hybrid_detector(an)], {runs}, [1], jobs=2, isolate=False)["hybrid"]
dt = time.perf_counter() - t
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, dt, c.runs)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    return {"runs": int(out[2]), "steps": steps, "peak_rss_mb": int(out[0]) / 1024, "seconds": float(out[1])}


def blas_kernels() -> list[str]:
    """``"openblas:SkylakeX"``-like names of the BLAS libraries loaded (threadpoolctl)."""
    return sorted({f"{i.get('internal_api')}:{i.get('architecture', '?')}" for i in threadpool_info()
                   if i.get("user_api") == "blas"})


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if "OPENBLAS_CORETYPE" in os.environ and "--keep-coretype" not in argv:
        env = dict(os.environ)
        env["FDSIM_BENCH_UNSET_CORETYPE"] = env.pop("OPENBLAS_CORETYPE")
        os.execve(sys.executable, [sys.executable, __file__, *argv], env)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep-coretype", action="store_true",
                    help="keep OPENBLAS_CORETYPE if it is set (default: unset it for this command)")
    ap.add_argument("--runs", type=int, default=65536, help="runs per timing (default 65536)")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="memory run with 10^6 instead of 10^7 runs")
    ap.add_argument("--no-rss", action="store_true", help="skip the memory run")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--block-runs", type=int, default=None,
                    help="runs per block for every timing, engine and draw-only loop alike (default: the "
                         "engine's BLOCK_RUNS; another size draws other numbers, the same amount of work)")
    a = ap.parse_args(argv)
    if a.block_runs is not None:
        engine_module.BLOCK_RUNS = a.block_runs

    sc = load_scenario(ROOT / "scenarios/manipulator.toml")
    t0 = time.perf_counter()
    an = analyse(sc.model, sc.alpha)
    t_an = time.perf_counter() - t0
    det = hybrid_detector(an)
    plan = make_plan(sc.model, an, steps=a.steps, disturbance="uniform", init="stationary")
    work = a.runs * a.steps
    rows = {k: [] for k in ("engine_2", "engine_1", "draws_2", "draws_1", "engine_2_numpy", "products_2")}
    jit = _jit.ENABLED
    with threadpool_limits(limits=1, user_api="blas"):
        run(plan, [det], 8192, [0], jobs=2, isolate=False)          # warm-up
        for rep in range(a.repeat):
            seed = [rep]
            rows["engine_2"].append(work / timed(lambda: run(plan, [det], a.runs, seed, jobs=2, isolate=False)))
            if jit:                       # the same engine with its numpy references instead of the kernels
                _jit.ENABLED = False
                try:
                    rows["engine_2_numpy"].append(
                        work / timed(lambda: run(plan, [det], a.runs, seed, jobs=2, isolate=False)))
                finally:
                    _jit.ENABLED = True
            rows["draws_2"].append(work / timed(lambda: draw_only(plan, a.runs, seed, 2)))
            rows["products_2"].append(work / timed(lambda: products_only(plan, a.runs, seed, 2)))
            rows["engine_1"].append(work / timed(lambda: run(plan, [det], a.runs, seed, jobs=1, isolate=False)))
            rows["draws_1"].append(work / timed(lambda: draw_only(plan, a.runs, seed, 1)))
    med = {k: statistics.median(v) if v else None for k, v in rows.items()}
    # filterpy reference: a few trajectories on recorded draws.
    n_ref = 20
    _, rec = simulate_block(plan, [det], np.random.SeedSequence(3), n_ref, record=True)
    t_ref = timed(lambda: [reference_residuals(plan, rec["draws"][:, :, j], rec["e0"][:, j]) for j in range(n_ref)])
    ref_rate = n_ref * a.steps / t_ref
    out = {
        "scenario": "manipulator", "R_generators": an.R.n_generators, "membership": det.oracle.method,
        "blas_kernels": blas_kernels(),
        "openblas_coretype_unset": os.environ.get("FDSIM_BENCH_UNSET_CORETYPE"),
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
        "analysis_seconds": t_an, "runs": a.runs, "steps": a.steps, "repeat": a.repeat,
        "engine_2_cores": med["engine_2"], "engine_1_core": med["engine_1"],
        "draw_only_2_cores": med["draws_2"], "draw_only_1_core": med["draws_1"],
        "draws_and_products_2_cores": med["products_2"],
        "ratio_products2_to_draws2": med["products_2"] / med["draws_2"],
        "ratio_engine2_to_products2": med["engine_2"] / med["products_2"],
        "ratio_engine2_to_draws1": med["engine_2"] / med["draws_1"],
        "ratio_engine2_to_draws2": med["engine_2"] / med["draws_2"],
        "ratio_engine1_to_draws1": med["engine_1"] / med["draws_1"],
        "filterpy_reference": ref_rate, "ratio_engine2_to_filterpy": med["engine_2"] / ref_rate,
        "compiled_kernels": _jit.numba_version(), "engine_2_cores_numpy_kernels": med["engine_2_numpy"],
        "ratio_compiled_to_numpy_kernels": med["engine_2"] / med["engine_2_numpy"] if med["engine_2_numpy"] else None,
    }
    if not a.no_rss:
        out["memory"] = peak_rss(10**6 if a.quick else 10**7, 100)
    if a.json:
        print(json.dumps(out, indent=2))
        return
    print(f"manipulator: R has {out['R_generators']} generators, membership '{out['membership']}', "
          f"analysis {t_an:.3f} s")
    unset = out["openblas_coretype_unset"]
    print(f"BLAS: {', '.join(out['blas_kernels'])}"
          + (f" (OPENBLAS_CORETYPE={unset} unset for this command)" if unset else "")
          + (f" (OPENBLAS_CORETYPE={out['openblas_coretype']} kept)" if out["openblas_coretype"] else ""))
    print(f"trajectory-steps per second (median of {a.repeat}, {a.runs} runs x {a.steps} steps):")
    for k, label in [("engine_2_cores", "engine, 2 cores"), ("engine_1_core", "engine, 1 core"),
                     ("engine_2_cores_numpy_kernels", "engine, 2 cores, numpy kernels"),
                     ("draw_only_2_cores", "draw-only loop, 2 cores"), ("draw_only_1_core", "draw-only loop, 1 core"),
                     ("draws_and_products_2_cores", "draws and products, 2 cores"),
                     ("filterpy_reference", "filterpy reference, 1 core")]:
        if out[k] is not None:
            print(f"  {label:<31} {out[k]:12.4g}")
    print(f"ratios: engine(2)/draws(1) = {out['ratio_engine2_to_draws1']:.2f}, "
          f"engine(2)/draws(2) = {out['ratio_engine2_to_draws2']:.2f}, "
          f"engine(1)/draws(1) = {out['ratio_engine1_to_draws1']:.2f}, "
          f"engine(2)/filterpy = {out['ratio_engine2_to_filterpy']:.0f}")
    print(f"the draws and the state products alone: their loop / draw-only loop = "
          f"{out['ratio_products2_to_draws2']:.2f} (the most the engine could reach), "
          f"engine / their loop = {out['ratio_engine2_to_products2']:.2f} (membership and tallies), both on 2 cores")
    if out["ratio_compiled_to_numpy_kernels"]:
        print(f"compiled kernels (numba {out['compiled_kernels']}) / numpy kernels, both on 2 cores: "
              f"{out['ratio_compiled_to_numpy_kernels']:.2f}")
    if "memory" in out:
        m = out["memory"]
        print(f"peak RSS for {m['runs']:.0e} runs x {m['steps']} steps: {m['peak_rss_mb']:.0f} MB "
              f"({m['seconds']:.0f} s)")


if __name__ == "__main__":
    main()
