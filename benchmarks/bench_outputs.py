"""Engine throughput in three output dimensions against two (a benchmark, not a test).

The same 4-state plant (the manipulator of Case I with a faster observer),
once with 2 outputs and once with 3, R with several hundred generators each
(``benchmarks/scenarios/four_states_{2,3}_outputs.toml``).  For each it times,
at 20000 runs x 100 steps on 2 threads, interleaved repetitions, medians:

* ``healthy``: no fault, uniform bounded disturbance, stationary start;
* ``faulty``: the first actuator fault at its MDF, with the isolation decision
  at every step after the onset (one membership test per faulty set and step).

It prints trajectory-steps per second, the ratio of the n_y = 3 throughput to
the n_y = 2 one (the target is at least 1/3), the membership method, its set-up
time and the fraction of points that needed the exact test.

    python benchmarks/bench_outputs.py [--runs 20000] [--repeat 5] [--json]
    python benchmarks/bench_outputs.py --membership bracket   # the n_y = 3 oracle before "lookup"
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fdsim.analysis.core import analyse  # noqa: E402
from fdsim.model.scenario import load_scenario  # noqa: E402
from fdsim.sets.membership import MembershipOracle  # noqa: E402
from fdsim.simulation.engine import FaultInjection, make_plan, run  # noqa: E402
from fdsim.study.core import hybrid_detector  # noqa: E402


def setup(n_y: int, steps: int, membership: str = "auto") -> dict:
    sc = load_scenario(ROOT / f"benchmarks/scenarios/four_states_{n_y}_outputs.toml")
    an = analyse(sc.model, sc.alpha)
    t = time.perf_counter()
    det = hybrid_detector(an)
    if membership != "auto":
        det = dataclasses.replace(det, oracle=MembershipOracle(an.R, method=membership))
    build = time.perf_counter() - t
    f = an.faults[0]
    plans = {
        "healthy": (make_plan(sc.model, an, steps=steps), False),
        "faulty": (make_plan(sc.model, an, steps=steps, fault=FaultInjection(f.kind, f.index, f.mdf)), True),
    }
    return {"det": det, "plans": plans, "R_generators": an.R.n_generators, "oracle_seconds": build}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20000)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--membership", default="auto", help="membership method of the n_y = 3 case (default auto)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cases = {2: setup(2, a.steps), 3: setup(3, a.steps, a.membership)}
    work = a.runs * a.steps
    rates = {(n_y, kind): [] for n_y in cases for kind in ("healthy", "faulty")}
    with threadpool_limits(limits=1, user_api="blas"):
        for c in cases.values():                                   # warm-up
            run(c["plans"]["healthy"][0], [c["det"]], 2000, [0], jobs=2, isolate=False)
            c["det"].oracle.reset_stats()
        for rep in range(a.repeat):
            for kind in ("healthy", "faulty"):
                for n_y, c in cases.items():
                    plan, isolate = c["plans"][kind]
                    t = time.perf_counter()
                    run(plan, [c["det"]], a.runs, [rep], jobs=2, isolate=isolate)
                    rates[(n_y, kind)].append(work / (time.perf_counter() - t))
    out = {"runs": a.runs, "steps": a.steps, "repeat": a.repeat}
    for n_y, c in cases.items():
        st = c["det"].oracle.stats
        out[f"n_y{n_y}"] = {
            "R_generators": c["R_generators"], "membership": st.method, "oracle_seconds": c["oracle_seconds"],
            "exact_fraction": st.exact_fraction, "exact_method": st.exact_method,
            "healthy_steps_per_s": statistics.median(rates[(n_y, "healthy")]),
            "faulty_steps_per_s": statistics.median(rates[(n_y, "faulty")]),
        }
    for kind in ("healthy", "faulty"):
        out[f"ratio_ny3_to_ny2_{kind}"] = out["n_y3"][f"{kind}_steps_per_s"] / out["n_y2"][f"{kind}_steps_per_s"]
    if a.json:
        print(json.dumps(out, indent=2))
        return
    print(f"trajectory-steps per second, {a.runs} runs x {a.steps} steps, 2 threads, median of {a.repeat}:")
    for n_y in (2, 3):
        r = out[f"n_y{n_y}"]
        print(f"  n_y = {n_y}: R {r['R_generators']} generators, membership {r['membership']!r} "
              f"(set-up {r['oracle_seconds']:.2f} s, exact test {r['exact_fraction']:.1e} of the points, "
              f"{r['exact_method']}): healthy {r['healthy_steps_per_s']:.3g}, faulty {r['faulty_steps_per_s']:.3g}")
    print(f"ratio n_y=3 / n_y=2: healthy {out['ratio_ny3_to_ny2_healthy']:.2f}, "
          f"faulty {out['ratio_ny3_to_ny2_faulty']:.2f} (target >= 0.33)")


if __name__ == "__main__":
    main()
