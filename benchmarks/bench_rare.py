"""Importance sampling of the steady false-alarm rate (a benchmark, not a test).

Default: alpha = 1e-6 on both shipped scenarios at their own horizon (K = 300
and 60), every disturbance model, and the negative control (R_g scaled by 0.5).
Prints the estimate, the 99% empirical-Bernstein interval, the verdict, the
effective number of alarm runs, the run and trajectory-step counts and the wall
time per scenario (analysis included).

``--agreement`` instead compares the estimator with plain Monte Carlo at
alpha = 1e-2 and 1e-3 (both 99% intervals, which must overlap).

``--ess`` measures how good the proposal is where the rate is far below alpha:
the test plants tank3 and tank4 (``--plants``) at alpha = 1e-3 under uniform,
20000 runs on six seeds (``--seeds``), with the mixture that tilts the bounded draws too and, side by side, the
one that tilts the Gaussian noises alone.  It prints the effective number of
alarm runs (min, median, max), the mean rate and its coefficient of variation
over the seeds, and the seconds per estimate.

    python benchmarks/bench_rare.py                   # alpha = 1e-6
    python benchmarks/bench_rare.py --agreement       # against plain Monte Carlo
    python benchmarks/bench_rare.py --ess             # effective sample sizes on the tanks
    python benchmarks/bench_rare.py --mixtures        # the quick ranking of many facets

``--mixtures`` builds the mixture under ``uniform`` of tank3 and the manipulator
(more facets of R than ``JOINT_CANDIDATES``) with the quick ranking and with every
facet solved exactly, and prints the seconds of each and whether they chose the
same components.
    python benchmarks/bench_rare.py --json
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fdsim.analysis.core import analyse  # noqa: E402
from fdsim.model.scenario import load_scenario  # noqa: E402
from fdsim.simulation.detectors import SetDetector  # noqa: E402
from fdsim.simulation.engine import config_seed, make_plan, run  # noqa: E402
from fdsim.simulation.rare import build_mixture, estimate_false_alarm  # noqa: E402
from fdsim.stats import clopper_pearson  # noqa: E402

DISTS = ("uniform", "vertex", "worst")


def _scenario(name):
    return load_scenario(ROOT / "scenarios" / f"{name}.toml")


def _plant(name):
    """A test plant of ``tests/data`` (tank3, tank4, ...) or a shipped scenario."""
    path = ROOT / "tests" / "data" / f"{name}.toml"
    return load_scenario(path) if path.exists() else _scenario(name)


def small_alpha(name, alpha, runs, scale=1.0, steps=None, jobs=2):
    sc = _scenario(name)
    t0, c0 = time.perf_counter(), time.process_time()
    an = analyse(sc.model, alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method, gaussian_scale=scale)
    det = SetDetector.from_sets("hybrid", an.R, an.faults)
    rows = []
    for dist in DISTS:
        plan = make_plan(sc.model, an, steps=steps or sc.simulation.steps, disturbance=dist)
        e = estimate_false_alarm(plan, det, runs, config_seed(sc.simulation.seed, "is", "healthy", dist),
                                 analysis=an, alpha=alpha, jobs=jobs)
        rows.append({"scenario": name, "scale": scale, "alpha": alpha, "disturbance": dist, "steps": plan.steps,
                     "burn_in": plan.burn_in, "runs": e.runs, "trajectory_steps": e.trajectory_steps,
                     "rate": e.rate, "ci_low": e.ci_low, "ci_high": e.ci_high, "verdict": e.verdict.value,
                     "alarm_runs": e.alarm_runs, "ess_alarm": round(e.ess_alarm, 1), "components": e.components,
                     "weight_bound_over_alpha": e.weight_bound / alpha,
                     "worst_vertex_ci_high": (e.worst_vertex or {}).get("max_ci_high"), "seconds": round(e.seconds, 2)})
    return rows, time.perf_counter() - t0, time.process_time() - c0


def agreement(name, alpha, runs_mc, runs_is, steps, jobs=2):
    sc = _scenario(name)
    an = analyse(sc.model, alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method)
    det = SetDetector.from_sets("hybrid", an.R, an.faults)
    rows = []
    for dist in DISTS:
        plan = make_plan(sc.model, an, steps=steps, disturbance=dist)
        t0 = time.perf_counter()
        e = estimate_false_alarm(plan, det, runs_is, [1, 2], analysis=an, alpha=alpha, jobs=jobs)
        t1 = time.perf_counter()
        c = run(plan, [det], runs_mc, [3, 4], jobs=jobs)["hybrid"]
        t2 = time.perf_counter()
        k = int(c.alarms[-1])
        lo, hi = clopper_pearson(k, c.runs, 0.99)
        rows.append({"scenario": name, "alpha": alpha, "disturbance": dist, "steps": steps,
                     "is_runs": runs_is, "is_rate": e.rate, "is_low": e.ci_low, "is_high": e.ci_high,
                     "is_seconds": round(t1 - t0, 2), "mc_runs": runs_mc, "mc_alarms": k, "mc_rate": k / c.runs,
                     "mc_low": lo, "mc_high": hi, "mc_seconds": round(t2 - t1, 2),
                     "overlap": bool(e.ci_low <= hi and lo <= e.ci_high)})
    return rows


def proposal_quality(name, alpha=1e-3, runs=20_000, seeds=6, jobs=2):
    """The effective alarm runs and the spread of the estimate over seeds, for the
    mixture that tilts the bounded draws too and for the Gaussian-only one, the two
    interleaved seed by seed."""
    sc = _plant(name)
    an = analyse(sc.model, alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method)
    det = SetDetector.from_sets("hybrid", an.R, an.faults)
    plan = make_plan(sc.model, an, steps=sc.simulation.steps, disturbance="uniform")
    mixes = {"bounded and Gaussian": build_mixture(plan, an), "Gaussian only": build_mixture(plan, an, bounded_tilt=False)}
    got = {k: [] for k in mixes}
    for seed in range(seeds):
        for k, mix in mixes.items():
            e = estimate_false_alarm(plan, det, runs, [seed, 1], analysis=an, alpha=alpha, jobs=jobs, mixture=mix)
            got[k].append((e.rate, e.ess_alarm, e.ci_high, e.verdict.value, e.seconds))
    rows = []
    for k, res in got.items():
        rate = np.array([r[0] for r in res])
        ess = np.array([r[1] for r in res])
        rows.append({"plant": name, "tilt": k, "components": mixes[k].n_components, "runs": runs, "seeds": seeds,
                     "ess_min": float(ess.min()), "ess_median": float(np.median(ess)), "ess_max": float(ess.max()),
                     "rate_mean": float(rate.mean()), "rate_cv": float(rate.std(ddof=1) / rate.mean()),
                     "ci_high_max": max(r[2] for r in res), "verdicts": ",".join(sorted({r[3] for r in res})),
                     "seconds": float(np.median([r[4] for r in res]))})
    return rows


def mixture_ranking(name, alpha):
    """Seconds of ``build_mixture`` with the quick ranking of the facets and with every
    facet solved exactly, and whether both chose the same components."""
    from fdsim.simulation import rare

    sc = _plant(name)
    an = analyse(sc.model, alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method)
    plan = make_plan(sc.model, an, steps=sc.simulation.steps, disturbance="uniform")
    out = {"plant": name, "alpha": alpha, "facets": len(an.R.halfspaces()[1])}
    mixes = {}
    for label, limit in (("quick", rare.JOINT_CANDIDATES), ("exact", 10 ** 9)):
        saved, rare.JOINT_CANDIDATES = rare.JOINT_CANDIDATES, limit
        try:
            t0 = time.perf_counter()
            mixes[label] = build_mixture(plan, an)
            out[f"{label}_seconds"] = round(time.perf_counter() - t0, 2)
        finally:
            rare.JOINT_CANDIDATES = saved

    def comps(m):
        return sorted((tuple(np.round(a, 12)), round(float(t), 12), round(float(p), 15))
                      for a, t, p in zip(m.normals, m.t, m.probs))

    out["facet_components"] = int((~mixes["quick"].box).sum())
    out["same_components"] = comps(mixes["quick"]) == comps(mixes["exact"])
    return out


def _print(rows, cols):
    w = {c: max(len(c), *(len(_fmt(r[c])) for r in rows)) for c in cols}
    print("  ".join(c.rjust(w[c]) for c in cols))
    for r in rows:
        print("  ".join(_fmt(r[c]).rjust(w[c]) for c in cols))


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.3g}"
    return "-" if v is None else str(v)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=None,
                    help="importance-sampled runs per model (default 1e5; 2e4 with --ess)")
    ap.add_argument("--alpha", type=float, default=None, help="default 1e-6 (1e-3 with --ess)")
    ap.add_argument("--agreement", action="store_true", help="compare with plain Monte Carlo at 1e-2 and 1e-3")
    ap.add_argument("--mc-runs", type=int, default=1_000_000, help="plain Monte Carlo runs (--agreement)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--scenarios", default="vehicle,manipulator")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--ess", action="store_true", help="effective alarm runs on tank3 and tank4 at alpha = 1e-3")
    ap.add_argument("--plants", default="tank3,tank4", help="--ess: test plants or shipped scenarios")
    ap.add_argument("--seeds", type=int, default=6, help="--ess: seeds per mixture")
    ap.add_argument("--mixtures", action="store_true", help="the quick ranking of many facets against the exact one")
    a = ap.parse_args(argv)
    if a.mixtures:
        rows = [mixture_ranking("tank3", a.alpha or 1e-3), mixture_ranking("manipulator", a.alpha or 1e-6)]
        if a.json:
            print(json.dumps(rows, indent=2))
        else:
            _print(rows, ["plant", "alpha", "facets", "facet_components", "quick_seconds", "exact_seconds",
                          "same_components"])
        return 0
    if a.ess:
        rows = [r for name in a.plants.split(",")
                for r in proposal_quality(name, a.alpha or 1e-3, a.runs or 20_000, a.seeds, a.jobs)]
        if a.json:
            print(json.dumps(rows, indent=2))
        else:
            _print(rows, ["plant", "tilt", "components", "ess_min", "ess_median", "ess_max", "rate_mean", "rate_cv",
                          "ci_high_max", "verdicts", "seconds"])
        return 0
    if a.agreement:
        rows = []
        for alpha in (1e-2, 1e-3):
            for name, steps in (("vehicle", 60), ("manipulator", 40)):
                rows += agreement(name, alpha, a.mc_runs, min(a.runs or 100_000, 50_000), steps, a.jobs)
        if a.json:
            print(json.dumps(rows, indent=2))
        else:
            _print(rows, ["scenario", "alpha", "disturbance", "is_rate", "is_low", "is_high", "is_seconds",
                          "mc_alarms", "mc_runs", "mc_rate", "mc_low", "mc_high", "mc_seconds", "overlap"])
        return 0
    out, totals = [], []
    for name in a.scenarios.split(","):
        for scale in (1.0, 0.5):
            rows, secs, cpu = small_alpha(name, a.alpha or 1e-6, a.runs or 100_000, scale, jobs=a.jobs)
            out += rows
            totals.append({"scenario": name, "scale": scale, "seconds": round(secs, 1), "cpu_seconds": round(cpu, 1),
                           "runs": sum(r["runs"] for r in rows),
                           "trajectory_steps": sum(r["trajectory_steps"] for r in rows)})
    if a.json:
        print(json.dumps({"rows": out, "per_scenario": totals}, indent=2))
    else:
        _print(out, ["scenario", "scale", "disturbance", "steps", "runs", "rate", "ci_low", "ci_high", "verdict",
                     "alarm_runs", "ess_alarm", "worst_vertex_ci_high", "seconds"])
        print()
        for t in totals:
            print(f"{t['scenario']} (R_g x {t['scale']:g}): {t['runs']} runs, {t['trajectory_steps']:.3g} "
                  f"trajectory-steps, {t['seconds']} s including the analysis ({t['cpu_seconds']} CPU-s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
