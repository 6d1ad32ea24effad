"""Monte Carlo checks of the transient stage (fdsim.analysis.transient).

* :func:`check_delay_mdf`: at ``f = factor * MDF_d`` the miss rate at step
  ``onset + d`` is at most ``alpha`` under every bounded-disturbance model.  The
  run is ``onset + d`` steps long, so that the evaluation step is its last one and
  the adversary (``worst``) hides the fault there: it drives ``r_z`` across the
  facet of ``R ⊕ -R`` (of the step's healthy set) that ``lambda_d MDF_d`` hits.
* :func:`check_per_step_false_alarm`: healthy runs from the given initial law,
  the per-step detector ``r_k in R_k``: the false-alarm rate at every step
  ``k = 1..K`` is at most ``alpha``.  Under ``uniform`` and ``vertex`` one run of
  ``K`` steps gives every step; the adversary targets one step only, so under
  ``worst`` there is one run of ``k`` steps for each checked step ``k``.

Every verdict is :func:`fdsim.stats.check_rate` of the failures (misses or false
alarms) against ``alpha``; factors below 1 and shrunk or steady sets are the
negative controls (they must be able to come out ``violated``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from fdsim.simulation.detectors import SetDetector
from fdsim.errors import SimulationError
from fdsim.simulation.engine import DISTURBANCES, FaultInjection, config_seed, make_plan, run
from fdsim.stats import check_rate
from fdsim.analysis.transient import DelayMDFTable, HealthySets, PerStepSetDetector


@dataclass(frozen=True)
class CheckSettings:
    """Size and seed of a check.  ``level`` is the confidence of the verdicts."""

    runs: int = 20_000
    seed: int = 0
    level: float = 0.99
    jobs: int = 2
    disturbances: tuple[str, ...] = DISTURBANCES

    def __post_init__(self):
        if self.runs < 1:
            raise SimulationError(f"runs must be >= 1, got {self.runs}")
        for d in self.disturbances:
            if d not in DISTURBANCES:
                raise SimulationError(f"disturbance must be one of {', '.join(DISTURBANCES)}, got {d!r}")


def _detector(analysis, sets: HealthySets | None, name: str = "hybrid"):
    if sets is None:
        return SetDetector.from_sets(name, analysis.R, ())
    return PerStepSetDetector.from_sets(name, sets)


def check_delay_mdf(analysis, table: DelayMDFTable, delays, settings: CheckSettings, *,
                    factor: float = 1.0, sets: HealthySets | None = None, faults=None,
                    detector=None) -> pd.DataFrame:
    """Miss rate at step ``onset + d`` for a fault of ``factor * MDF_d`` from the onset.

    ``sets``: the time-varying sets the table was computed with (``None``: steady,
    stationary start).  ``faults``: labels to check (default every fault with a
    finite MDF_d).  ``detector`` overrides the detector (negative controls).
    One row per (fault, d, disturbance) with the :class:`~fdsim.stats.RateCheck`
    fields.
    """
    model = analysis.model
    if table.sets == "time-varying" and sets is None:
        raise SimulationError("the delay-MDF table uses time-varying sets: pass them as sets=")
    init, initial = ("stationary", None) if sets is None else ("given", sets.initial)
    det = detector if detector is not None else _detector(analysis, sets)
    alpha = analysis.alpha
    rows = []
    for label, recs in table.records.items():
        if faults is not None and label not in faults:
            continue
        for d in delays:
            rec = recs[d - 1]
            if not rec.simulable:
                continue
            steps = table.onset + d
            mag = factor * rec.mdf
            normal = rec.facet_normal if rec.facet_normal is not None else rec.direction
            worst = -(normal / np.linalg.norm(normal))[:, None]
            for dist in settings.disturbances:
                plan = make_plan(model, analysis, steps=steps, onset=table.onset, disturbance=dist, init=init,
                                 fault=FaultInjection(rec.kind, rec.index, mag), initial=initial,
                                 worst_directions=worst if dist == "worst" else None)
                key = ("delay", table.sets, label, d, factor, dist)
                c = run(plan, [det], settings.runs, config_seed(settings.seed, *key), settings.jobs,
                        isolate=False)[det.name]
                miss = c.runs - int(c.alarms[-1])
                rc = check_rate(miss, c.runs, alpha, settings.level)
                rows.append({"fault": label, "kind": rec.kind, "index": rec.index, "d": d, "step": steps,
                             "sets": table.sets, "disturbance": dist, "factor": factor, "mdf_d": rec.mdf,
                             "magnitude": mag, **_rate_fields(rc)})
    return pd.DataFrame(rows)


def check_per_step_false_alarm(analysis, sets: HealthySets, settings: CheckSettings, *, steps: int | None = None,
                               worst_steps=None, detector=None) -> pd.DataFrame:
    """Per-step false-alarm verdicts of healthy runs from ``sets.initial``.

    ``steps``: the horizon (default: every step of ``sets``); ``worst_steps``: the
    steps checked under the adversary (default 1, 2, 3, 5 and the horizon).
    ``detector`` overrides the per-step detector of ``sets`` (negative controls:
    e.g. the steady ``R`` from step 1).
    """
    K = sets.steps if steps is None else steps
    if K > sets.steps:
        raise SimulationError(f"steps must be at most {sets.steps} (the sets' horizon), got {K}")
    det = detector if detector is not None else PerStepSetDetector.from_sets("hybrid", sets)
    alpha = analysis.alpha
    if worst_steps is None:
        worst_steps = sorted({k for k in (1, 2, 3, 5, K) if k <= K})
    rows = []
    for dist in settings.disturbances:
        horizons = [K] if dist != "worst" else list(worst_steps)
        for h in horizons:
            plan = make_plan(analysis.model, analysis, steps=h, onset=0, disturbance=dist, init="given",
                             initial=sets.initial)
            c = run(plan, [det], settings.runs, config_seed(settings.seed, "per-step", dist, h), settings.jobs,
                    isolate=False)[det.name]
            ks = range(1, h + 1) if dist != "worst" else [h]
            for k in ks:
                rc = check_rate(int(c.alarms[k - 1]), c.runs, alpha, settings.level)
                rows.append({"k": k, "disturbance": dist, "detector": det.name, **_rate_fields(rc)})
    return pd.DataFrame(rows)


def _rate_fields(rc) -> dict:
    return rc.as_dict()
