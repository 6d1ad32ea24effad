"""The mission check of a study: any false alarm within ``T`` steps against ``beta``.

For each set of :func:`fdsim.simulation.mission.mission` (``per_step``,
``bonferroni``, ``horizon``, ``persistence_<m>`` and ``persistence_<m>of<n>``) and each bounded-disturbance
model, healthy windows of ``T`` steps start from the stationary law (the bounded
burn-in and the exact Gaussian start of the engine; the configuration refuses an
``init`` other than ``stationary`` with a horizon, whose window bound is for the
stationary error), all sets judged on the same residuals, in the study's ``mode``
(``plant``: plant and observer propagated apart, with the scenario's feedback and
``u_ref``, as the per-step study does); under a model
mismatch (``truth``) the runs are drawn from the true model and the sets stay nominal.  Under ``worst`` the adversary pushes ``r_z`` to the support of ``R_z``
at every ``period``-th step of the window, for the periods of
:func:`fdsim.simulation.mission.adversary_periods` (every step, every quarter
window, the end), each period a group of runs; the verdict combines the pooled
interval and the groups (:func:`fdsim.stats.check_groups`, :func:`fdsim.stats.combine`).

The rate is the fraction of windows with at least one alarm, judged against
``beta`` by :func:`fdsim.stats.check_rate`.  ``per_step`` carries no window
guarantee (Theorem 5.2 is per step), so its verdict does not count.  ARL0 (the
mean steps to the first false alarm) is the censored geometric MLE of
:func:`fdsim.stats.arl0_censored`.

With ``estimator = "is"`` the healthy windows are importance-sampled
(:func:`fdsim.simulation.mission_rare.estimate_window_alarm`, for a small ``beta``):
one estimate per adversary period at level ``1 - (1 - level) / periods``, the
empirical-Bernstein interval, the effective sample sizes; no ARL0.

Faulty windows: each fault at 1 x the MDF of each set, under the first
disturbance model, ``onset`` healthy steps then ``T`` faulty ones; the fraction
detected in the window, the delay, and the miss rate at the last step against
``m alpha_rho`` (union bound over ``m`` steps; for ``m`` of ``n`` also
``n alpha_rho / (n - m + 1)``, the smaller counts), judged only when the last step is
out of the fault's transient.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from fdsim.analysis.core import simulation_analysis
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.engine import FaultInjection, config_seed, fault_transient, make_plan, run
from fdsim.simulation.mission import Mission, adversary_periods, mission, window_worst_plan
from fdsim.simulation.mission_rare import estimate_window_alarm
from fdsim.stats import Verdict, arl0_censored, check_groups, check_rate, combine, delay_summary
from fdsim.tolerances import TRANSIENT_RTOL

#: The sets whose window verdict counts (``per_step`` has no window guarantee).
NOT_GUARANTEED = ("per_step",)
#: The keys of a row of ``summary.json``'s ``mission`` list.
MISSION_KEYS = ("set", "disturbance", "T", "beta", "persistence", "persistence_n", "estimator", "radius", "runs", "alarms", "rate", "ci_low",
                "ci_high", "level", "verdict", "guaranteed", "headline", "arl0", "arl0_ci_low", "arl0_ci_high")


@dataclass
class MissionStudy:
    """The mission rows of a study (``rows``: healthy windows; ``detection``: faulty ones)."""

    mission: Mission
    rows: list = field(default_factory=list)
    detection: list = field(default_factory=list)

    def verdicts(self) -> list[dict]:
        """The guaranteed window verdicts (the detection rows are reported, not counted:
        their bound ``m alpha_rho`` is too small for a feasible number of runs to decide)."""
        return [{"check": "any_false_alarm", "method": r["set"], "disturbance": r["disturbance"], "fault": "none",
                 "verdict": Verdict(r["verdict"]), "runs": r["runs"]} for r in self.rows if r["guaranteed"]]

    def summary(self) -> dict:
        """``horizon``, ``mission`` and ``mission_detection`` of ``summary.json``."""
        return {"horizon": self.mission.document(), "mission": [dict(r) for r in self.rows],
                "mission_detection": [dict(r) for r in self.detection]}


def detectors_of(mi: Mission) -> list[SetDetector]:
    """One detector per set of ``mi``, named after it, with its alarm rule."""
    return [SetDetector.from_sets(name, an.R, an.faults, persistence=mi.rule(name))
            for name, an in mi.sets.items()]


def _is_rows(mi: Mission, dets, plans, cfg, T: int, beta: float, dist: str, progress, client) -> list[dict]:
    """The healthy-window rows of one disturbance model by importance sampling
    (:func:`fdsim.simulation.mission_rare.estimate_window_alarm`), one estimate per
    adversary period, each at level ``1 - (1 - level) / periods`` (Bonferroni): the
    headline is the period with the highest upper bound; any period violated makes the
    row violated, all holding make it hold."""
    level = cfg.level
    lev = 1.0 - (1.0 - level) / len(plans)
    rows = []
    for d in dets:
        ests = []
        for label, plan in plans:
            lab = f"mission/{dist} {label} {d.name} (is)".replace("  ", " ")
            cb = (lambda n, lab=lab: progress(lab, n, cfg.runs)) if progress else None
            ests.append(estimate_window_alarm(plan, d, cfg.runs, config_seed(cfg.seed, "mission-is", T, dist, label,
                                                                               d.name),
                                              analysis=mi.sets[d.name], beta=beta, level=lev, jobs=cfg.jobs,
                                              client=client, progress=cb))
        head = max(ests, key=lambda e: e.ci_high)
        vs = {e.verdict for e in ests}
        verdict = (Verdict.VIOLATED if Verdict.VIOLATED in vs else
                   Verdict.HOLDS if vs == {Verdict.HOLDS} else Verdict.INCONCLUSIVE)
        rows.append({
            "set": d.name, "disturbance": dist, "T": T, "beta": beta, "persistence": d.persistence.m,
            "persistence_n": d.persistence.n, "estimator": "is", "radius": mi.radius(d.name),
            "runs": sum(e.runs for e in ests), "alarms": sum(e.alarm_runs for e in ests), "rate": head.rate,
            "ci_low": head.ci_low, "ci_high": head.ci_high, "level": level, "verdict": verdict.value,
            "guaranteed": d.name not in NOT_GUARANTEED,
            "headline": "pooled" if len(ests) == 1 else "worst adversary period",
            "arl0": None, "arl0_ci_low": None, "arl0_ci_high": None,
            "ess": head.ess, "ess_alarm": head.ess_alarm, "weight_bound": head.weight_bound,
            "interval": head.interval, "notes": "; ".join(head.notes)})
    return rows


def run_mission(sc, analysis, cfg, progress=None, client=None, mi: Mission | None = None,
                faults: bool = True) -> MissionStudy:
    """The mission check of ``sc`` under ``cfg`` (``cfg.horizon`` steps, ``cfg.beta``);
    ``mi``: the mission sets (default: :func:`fdsim.mission` of the analysis); ``faults``:
    also the faulty windows."""
    T, beta = cfg.horizon, (0.05 if cfg.beta is None else cfg.beta)
    if mi is None:
        mi = mission(analysis.model, T, beta, cfg.persistence, seed=cfg.seed, analysis=analysis, jobs=cfg.jobs,
                     level=cfg.level)
    # Under a model mismatch the runs are drawn from the true model; the sets stay nominal.
    sim = simulation_analysis(analysis, cfg.truth, sc.mrpi_rtol)
    model = sim.model
    dets = detectors_of(mi)
    out = MissionStudy(mi)
    level = cfg.level
    # The start and mode of the per-step study (fdsim.study.core.run_study); init is
    # "stationary" (StudyConfig.check refuses another with a horizon).
    mode = {"init": cfg.init, "mode": cfg.mode, "feedback": sc.model.K if cfg.mode == "plant" else None,
            "u_ref": None if cfg.u_ref is None else np.array(cfg.u_ref)}
    for dist in cfg.disturbances:
        base = make_plan(model, sim, steps=T, onset=0, disturbance=dist, **mode)
        plans = ([(f"period {p}", window_worst_plan(base, model, sim, p)) for p in adversary_periods(T)]
                 if dist == "worst" else [("", base)])
        if cfg.estimator == "is":
            out.rows += _is_rows(mi, dets, plans, cfg, T, beta, dist, progress, client)
            continue
        parts = []
        for label, plan in plans:
            cb = (lambda n, lab=f"mission/{dist} {label}".strip(): progress(lab, n, cfg.runs)) if progress else None
            parts.append(run(plan, dets, cfg.runs, config_seed(cfg.seed, "mission", T, dist, label), cfg.jobs, cb,
                             isolate=False, client=client))
        for d in dets:
            counts = [p[d.name] for p in parts]
            alarms = [int(c.first_alarm[:-1].sum()) for c in counts]
            runs = [c.runs for c in counts]
            pooled = check_rate(sum(alarms), sum(runs), beta, level)
            hist = np.sum([c.first_alarm for c in counts], axis=0)
            arl = arl0_censored(hist, level)
            head = (pooled.rate, pooled.ci_low, pooled.ci_high)
            verdict = pooled.verdict
            if len(counts) > 1:
                g = check_groups(alarms, runs, beta, level)
                verdict = combine(pooled.verdict, g.verdict)
                head = (g.max_rate, g.max_ci_low, g.max_ci_high)
            out.rows.append({
                "set": d.name, "disturbance": dist, "T": T, "beta": beta, "persistence": d.persistence.m,
                "persistence_n": d.persistence.n, "estimator": "mc",
                "radius": mi.radius(d.name), "runs": sum(runs), "alarms": sum(alarms), "rate": head[0],
                "ci_low": head[1], "ci_high": head[2], "level": level, "verdict": verdict.value,
                "guaranteed": d.name not in NOT_GUARANTEED,
                "headline": "pooled" if len(counts) == 1 else "worst adversary period",
                "arl0": arl.arl0, "arl0_ci_low": arl.ci_low, "arl0_ci_high": arl.ci_high})
    dist = cfg.disturbances[0]
    f_runs = cfg.power_runs or max(200, cfg.runs // 4)
    steps = cfg.onset + T
    for d in dets if faults else ():
        an = mi.sets[d.name]
        m, n = d.persistence.m, d.persistence.n
        # Not in alarm at the last step: a miss among its last m steps (union bound, m alpha),
        # and n - m + 1 misses among its last n (Markov, n alpha / (n - m + 1)).
        bound = min(1.0, m * float(an.alpha), n * float(an.alpha) / (n - m + 1))
        for f in an.faults:
            if not f.simulable:
                continue
            inj = FaultInjection(f.kind, f.index, f.mdf)
            plan = make_plan(model, dataclasses.replace(an, model=sim.model, mrpi=sim.mrpi, gaussian=sim.gaussian,
                                                        R_z=sim.R_z), steps=steps, onset=cfg.onset,
                             disturbance=dist, fault=inj, **mode)
            c = run(plan, [d], f_runs, config_seed(cfg.seed, "mission-fault", T, d.name, f.label, dist), cfg.jobs,
                    isolate=False, client=client)[d.name]
            transient = fault_transient(model, FaultInjection(f.kind, f.index, 1.0), steps, cfg.onset, f.direction)
            miss = check_rate(c.runs - int(c.alarms[-1]), c.runs, bound, level)
            judged = transient <= TRANSIENT_RTOL
            ds = delay_summary(c, cfg.onset)
            out.detection.append({
                "set": d.name, "disturbance": dist, "fault": f.label, "T": T, "persistence": m,
                "persistence_n": d.persistence.n, "delay_floor": d.persistence.delay_floor,
                "magnitude": f.mdf, "runs": c.runs, "detected_in_window": 1.0 - ds["never_detected_fraction"],
                "mean_delay": ds["mean_delay"], "median_delay": ds["median_delay"], "miss_at_end": miss.rate,
                "ci_low": miss.ci_low, "ci_high": miss.ci_high, "bound": bound, "transient_at_end": transient,
                "verdict": miss.verdict.value if judged else None, "level": level})
    return out

