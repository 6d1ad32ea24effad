"""Figures of the calibrated confidence sets and of the coverage-argued adversaries.

Prints, for the shipped scenarios: per confidence set (paper, exact-box,
calibrated) the scale relative to the paper's radius, P(r_g in R_g), the
smallest coverage over the vertices of R_z and every MDF; per fault the miss
probability at the Frank-Wolfe target and at the facet-normal point; the
facet/LP agreement; and the analysis times.  ``--tri3`` adds the n_y = 3 case:
the healthy vertex search on ``scenarios/tri3.toml``, and the faulty targets
found on the sampled coverage for it and for the 4-state, 3-output benchmark
plant.

    python benchmarks/bench_coverage.py [--tri3] [--mc]

``--mc``: seeded Monte Carlo (60 000 runs) of the steady false-alarm rate with the
``worst`` adversary aimed at the worst vertex, paper box against calibrated set.
"""
from __future__ import annotations

import sys
import time

from fdsim.analysis import analyse
from fdsim.analysis.calibration import worst_vertex
from fdsim.model.scenario import load_scenario
from fdsim.simulation.adversary import faulty_target, healthy_target


def main(tri3: bool) -> None:
    for name in ("vehicle", "manipulator"):
        sc = load_scenario(f"scenarios/{name}.toml")
        print(f"## {name}")
        print("set | scale | P(r_g in R_g) | min vertex coverage | " + " | ".join(
            f.label for f in analyse(sc.model, sc.alpha).faults) + " | seconds")
        base = None
        for cs in ("paper", "exact-box", "calibrated"):
            t = time.perf_counter()
            an = analyse(sc.model, sc.alpha, cs)
            dt = time.perf_counter() - t
            g = an.gaussian
            w = worst_vertex(an.R_z, g.mu, g.Q, an.confidence.radius)
            base = base or an
            mdfs = " | ".join(f"{f.mdf:.4g} ({f.mdf / b.mdf - 1:+.1%})" for f, b in zip(an.faults, base.faults))
            print(f"{cs} | {an.confidence.scale:.4f} | {an.confidence.probability:.4f} | {w.coverage:.6f} "
                  f"(+-{w.error:.1e}) | {mdfs} | {dt:.1f}")
        print("fault | miss P at Frank-Wolfe target | at facet-normal point | ratio | FW gap | facets/LP rel. diff")
        for fm in base.faults:
            tg = faulty_target(sc.model, base, fm, fm.mdf, sc.simulation.steps)
            print(f"{fm.label} | {tg.coverage:.6g} | {tg.facet_coverage:.6g} | {tg.coverage / tg.facet_coverage:.3f} "
                  f"| {tg.gap:.1e} | {fm.agreement:.1e}")
    if tri3:
        sc = load_scenario("scenarios/tri3.toml")
        an = analyse(sc.model, sc.alpha)
        print("## tri3")
        print("facets", an.facet_count, "agreement", max(f.agreement for f in an.faults))
        t = time.perf_counter()
        h = healthy_target(an)
        print(f"healthy vertex search: chosen {h.coverage:.6f} (+-{h.error:.1e}), best of 512 random "
              f"{h.random_coverage:.6f}, {time.perf_counter() - t:.1f} s")
        # n_y = 3 faulty targets: Frank-Wolfe on the importance-sampled coverage.
        for path in ("scenarios/tri3.toml", "benchmarks/scenarios/four_states_3_outputs.toml"):
            sc = load_scenario(path)
            an = analyse(sc.model, sc.alpha)
            print(f"{sc.name}: fault | miss P at sampled Frank-Wolfe target | at facet-normal point | "
                  f"standard error | ratio | seconds")
            for fm in an.faults:
                if not fm.simulable:
                    continue
                t = time.perf_counter()
                tg = faulty_target(sc.model, an, fm, fm.mdf, sc.simulation.steps)
                print(f"{fm.label} | {tg.coverage:.3g} | {tg.facet_coverage:.3g} | {tg.coverage_error:.1e} | "
                      f"{tg.coverage / tg.facet_coverage:.2f} | {time.perf_counter() - t:.1f}")


def false_alarms() -> None:
    from dataclasses import replace

    from fdsim.simulation.engine import _worst_case_tables, make_plan, run
    from fdsim.stats import check_rate
    from fdsim.study.core import hybrid_detector

    for name, steps in (("vehicle", 12), ("manipulator", 300)):
        sc = load_scenario(f"scenarios/{name}.toml")
        for cs in ("paper", "calibrated"):
            an = analyse(sc.model, sc.alpha, cs)
            g = an.gaussian
            w = worst_vertex(an.R_z, g.mu, g.Q, an.confidence.radius)
            plan = make_plan(sc.model, an, steps=steps, onset=10, disturbance="worst")
            signs, init = _worst_case_tables(sc.model, an, steps, w.direction[:, None])
            plan = replace(plan, worst_signs=signs, worst_init=init, worst_directions=w.direction[:, None])
            c = next(iter(run(plan, [hybrid_detector(an)], 60_000, 2026, jobs=1).values()))
            r = check_rate(int(c.alarms[-1]), c.runs, sc.alpha, 0.99)
            print(f"{name} {cs}: false alarms {r.failures}/{r.runs} = {r.rate:.4f}, 99% CI "
                  f"[{r.ci_low:.4f}, {r.ci_high:.4f}], {r.verdict}; worst-vertex coverage {w.coverage:.6f}")


if __name__ == "__main__":
    main("--tri3" in sys.argv)
    if "--mc" in sys.argv:
        false_alarms()
