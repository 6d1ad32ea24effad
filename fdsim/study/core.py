"""A validation study of one scenario: every configuration, every detector,
and the verdicts that say whether the guarantee of Theorem 5.2 holds.

Configurations (each with its own seed derived from the scenario seed and a
stable key, the same for every detector so that comparisons are paired; with a
fixed number of runs, in error mode under a uniform or vertex disturbance, each
fault's runs are instead the healthy runs of that model plus the fault's
noise-free residual, :func:`fdsim.simulation.engine.run_group`, so that a model's
healthy and faulty configurations share one simulation):

* healthy runs under each bounded-disturbance model: the steady false-alarm
  rate at the evaluation step ``K`` against ``alpha`` (under ``worst``, the
  largest rate over the target vertices, by successive elimination:
  :class:`fdsim.stats.Elimination`);
* each fault at its magnitude (by default 1 x its MDF) under each model: the
  steady detection rate at ``K``, the miss rate against ``alpha``, the delay and
  isolation-time distributions and the confusion matrix;
* a power curve: each fault over a range of magnitudes (in MDF units).

Every verdict is :func:`fdsim.stats.check_rate` (``holds`` / ``violated`` /
``inconclusive``).  With ``max_runs`` set (``--runs auto``) every configuration
samples in rounds of doubling size (:class:`fdsim.stats.Looks`) until all its
guaranteed verdicts are decided (and, under ``worst``, every target vertex has
been used) or ``max_runs`` is reached; every interval is
then at the level that spends the error evenly over the possible looks.  Round
``j`` draws from its own seed (the configuration's, extended by ``j``), so the
counts, the stopping point and the files do not depend on the number of workers.
With a :class:`fdsim.model.truth.Truth` the simulator draws from the true model while
the detectors keep the nominal sets.
"""
from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pandas as pd

from fdsim._format import json_value
from fdsim.analysis.core import simulation_analysis
from fdsim.analysis.transient import per_step_hybrid
from fdsim.methods.registry import DETECTOR_BUILDERS, build_detectors, hybrid_detector  # noqa: F401  (re-exported)
from fdsim.model.config import StudyConfig, config_from_kwargs
from fdsim.simulation.configs import run_configs, split_evenly
from fdsim.simulation.engine import (  # noqa: F401
    DISTURBANCES,
    INITS,
    MODES,
    FaultInjection,
    config_seed,
    fault_transient,
    grouped_faults,
    make_plan,
    run,
    run_group,
    run_power_curve,
)
from fdsim.stats import (  # noqa: F401  (re-exported)
    AUTO_FIRST_RUNS,
    AUTO_MAX_RUNS,
    Elimination,
    Looks,
    Verdict,
    check_rate,
    clopper_pearson,
    miss_windows,
    combine,
    delay_summary,
    isolation_summary,
    per_step_table,
    headline_name,
    worst_vertex,
)
from fdsim.study.io import write_csv, write_json
from fdsim.tolerances import TRANSIENT_RTOL

ANY_ALARM_NOTE = ("fraction of runs with at least one alarm over the horizon; Theorem 5.2 bounds the "
                  "per-step rate, not this (--horizon T judges it against beta, with sets made for it)")


def options_from_scenario(sc, **overrides) -> StudyConfig:
    """The study configuration of a scenario with ``overrides`` (Python values,
    ``None`` ignored), each checked by :func:`fdsim.model.config.config_from_kwargs`.

    An explicit ``runs`` means that many runs: it turns off the scenario's
    ``runs = "auto"`` unless ``max_runs`` is given too (then ``runs`` is the first round).
    """
    kw = {k: v for k, v in overrides.items() if v is not None}
    if isinstance(kw.get("runs"), int) and "max_runs" in kw:
        first = kw.pop("runs")
        return config_from_kwargs(sc.config, runs="auto", **kw).with_(runs=first)
    return config_from_kwargs(sc.config, **kw)


@dataclass
class StudyResult:
    """The tables of a validation study (per step, false alarms, detection, confusion,
    power), with the worst-vertex checks, skipped faults and timing."""

    scenario: str
    alpha: float
    options: StudyConfig
    per_step: pd.DataFrame
    false_alarm: pd.DataFrame
    detection: pd.DataFrame
    confusion: pd.DataFrame
    power: pd.DataFrame
    worst_vertices: list = field(default_factory=list)
    skipped_faults: list = field(default_factory=list)
    timing: dict = field(default_factory=dict)
    #: What the reader should know about the sampling (a cap too low to decide, a time budget reached).
    notes: list = field(default_factory=list)
    #: Windows of the fault's transient where a fault at >= 1 x its steady MDF is missed more often
    #: than alpha (:func:`fdsim.stats.miss_windows`): findings, not verdicts of the steady guarantee.
    transient_misses: list = field(default_factory=list)

    def verdicts(self) -> list[dict]:
        """Every verdict that checks a guarantee (hybrid false alarms, with the
        worst vertex group, and hybrid miss rates at >= 1 x MDF), one dict each."""
        out = []
        for _, r in self.false_alarm.iterrows():
            if bool(r["guaranteed"]):
                out.append({"check": "false_alarm", "method": r["method"], "disturbance": r["disturbance"],
                            "fault": "none", "verdict": Verdict(r["verdict"]), "runs": int(r["runs"])})
        for _, r in self.detection.iterrows():
            if isinstance(r["verdict"], str) and r["verdict"]:
                out.append({"check": "miss", "method": r["method"], "disturbance": r["disturbance"],
                            "fault": r["fault"], "verdict": Verdict(r["verdict"]), "runs": int(r["runs"])})
        return out

    def verdict_counts(self) -> dict[str, int]:
        """How many guaranteed verdicts are ``holds``, ``violated``, ``inconclusive``."""
        vs = [v["verdict"] for v in self.verdicts()]
        return {v.value: vs.count(v) for v in Verdict}

    def summary(self) -> dict:
        """The contents of ``summary.json``: settings, sampling looks, verdict counts, and
        the false-alarm, fault and worst-vertex results as JSON-ready values."""
        fa = [{k: _py(r[k]) for k in FA_SUMMARY if k in r} for _, r in self.false_alarm.iterrows()]
        faults = [{k: _py(r[k]) for k in DET_SUMMARY if k in r} for _, r in self.detection.iterrows()]
        o = self.options
        lk = o.looks
        return {"scenario": self.scenario, "alpha": self.alpha, "runs": o.runs, "steps": o.steps, "seed": o.seed,
                "onset": o.onset, "init": o.init, "mode": o.mode, "level": o.level, "isolation": o.isolation,
                "sampling": {"mode": "auto" if lk.sequential else "fixed", "first_runs": lk.totals[0],
                             "max_runs": lk.totals[-1], "looks": list(lk.totals), "look_level": lk.look_level,
                             "error_spending": "Bonferroni over the looks", "budget_seconds": o.budget},
                "notes": list(self.notes),
                "truth": None if o.truth is None else {"description": o.truth.describe(), **o.truth.to_dict()},
                "verdict_counts": self.verdict_counts(),
                "evaluation_step": o.steps, "false_alarm": fa, "any_alarm_note": ANY_ALARM_NOTE,
                "faults": faults, "worst_vertex": self.worst_vertices,
                "transient_misses": self.transient_misses, "transient_note": TRANSIENT_NOTE,
                "skipped_faults": self.skipped_faults}

    def write(self, out_dir) -> list:
        """Write every table (each atomically); returns the paths written.  Without
        a power curve (``--no-power``) there is no ``power.csv``."""
        files = {"per_step.csv": self.per_step, "false_alarm.csv": self.false_alarm,
                 "detection.csv": self.detection, "confusion.csv": self.confusion, "power.csv": self.power}
        paths = []
        for name, frame in files.items():
            if name == "power.csv" and frame.empty:
                continue
            write_csv(out_dir / name, frame)
            paths.append(out_dir / name)
        write_json(out_dir / "summary.json", self.summary())
        paths.append(out_dir / "summary.json")
        return paths


_py = json_value
#: What summary.json's transient_misses are.
TRANSIENT_NOTE = ("windows of steps after the onset where a fault at >= 1 x its steady MDF is missed more often than "
                  "alpha (the lower end of a Bonferroni interval over the faulty steps above alpha): the MDF of "
                  "Theorem 5.3 is a steady-state bound, and in the fault's transient the MDF within d steps applies")
FA_SUMMARY = ("method", "disturbance", "runs", "looks", "rate", "ci_low", "ci_high", "level", "alpha", "verdict",
              "runs_to_decide", "guaranteed", "headline", "vertices_per_group", "groups", "survivors",
              "pooled_rate", "pooled_ci_low", "pooled_ci_high", "pooled_runs", "any_alarm_fraction")
DET_SUMMARY = ("method", "disturbance", "kind", "index", "fault", "magnitude", "magnitude_mdf", "magnitude_unit",
               "runs", "looks", "steady_detection_rate", "rate", "ci_low", "ci_high", "level", "alpha", "verdict",
               "runs_to_decide", "median_delay", "mean_delay", "never_detected_fraction", "median_isolation_delay")


def _decided(*checks) -> bool:
    return all(c is not Verdict.INCONCLUSIVE for c in checks)


def _need(*items) -> int | None:
    """The runs that would decide the inconclusive parts (the largest), if known."""
    need = [n for v, n in items if v is Verdict.INCONCLUSIVE]
    return None if not need or any(n is None for n in need) else max(need)


def false_alarm_check(c, plan, alpha: float, level: float, elimination=None, screen=None, rounds=None) -> dict:
    """The verdict on the steady false-alarm rate of one detector.  Without the
    adversary: the pooled interval.  Under it (``elimination``, a
    :class:`fdsim.stats.Elimination`): the simultaneous interval for the largest
    rate over the target vertices (:func:`fdsim.stats.worst_vertex`; the guarantee
    is for every admissible disturbance), which alone gives the verdict; the
    pooled average over the vertices is then that of the screening round
    (``screen``, where every vertex group has the same runs), reported beside it."""
    base = c if screen is None else screen
    pooled = check_rate(int(base.alarms[-1]), base.runs, alpha, level)
    wv = worst_vertex(c, plan.worst_directions, elimination, alpha, rounds)
    if wv is None:
        return {"pooled": pooled, "worst": None, "verdict": pooled.verdict,
                "runs_to_decide": pooled.runs_to_decide}
    return {"pooled": pooled, "worst": wv, "verdict": Verdict(wv["verdict"]), "runs_to_decide": wv["runs_to_decide"]}


def shares_comparison_runs(opts: StudyConfig) -> bool:
    """Whether the study can take, from the paired comparison (:func:`fdsim.methods.paired.run_comparison`),
    the configurations both simulate: the healthy one and each fault at 1 x its MDF under the
    first disturbance model, both with the healthy runs of the same seed key, plan, blocks and
    detectors and each fault a shift of them (:func:`fdsim.simulation.engine.run_group`), so
    the same counts.  Only with a fixed number of runs, the nominal model in error mode, a
    random start and a random disturbance model (the adversary aims at each fault)."""
    return (opts.compare and opts.truth is None and opts.init != "given" and not opts.sequential
            and opts.budget is None and grouped_faults(opts.mode, opts.disturbances[0]))


def shared_configurations(sc, analysis, opts: StudyConfig) -> int:
    """How many configurations the study takes from the comparison (:func:`shares_comparison_runs`)."""
    if not shares_comparison_runs(opts):
        return 0
    mdf = {(f.kind, f.index): f for f in analysis.faults}
    # The comparison injects each simulable fault at its hybrid MDF: the study's key is the same
    # when its magnitude is exactly that MDF.
    at_mdf = {s.label for s in sc.all_faults() if (m := mdf[(s.kind, s.index)]).simulable
              and fault_magnitude(s, m, opts)[0] == m.mdf}
    return 1 + len(at_mdf)


def fault_magnitude(spec, m, opts: StudyConfig) -> tuple[float, float, str]:
    """``(magnitude, magnitude in units of the MDF, unit)`` at which the study injects the
    fault ``spec`` (``m`` its :class:`~fdsim.analysis.mdf.FaultMDF`): ``opts.magnitude_scale``
    or the scenario's magnitude, in MDF units (``unit = "mdf"``; infinite when the MDF is)
    or absolute."""
    if spec.unit == "mdf" or opts.magnitude_scale is not None:
        mag_mdf = spec.magnitude if opts.magnitude_scale is None else opts.magnitude_scale
        return mag_mdf * m.mdf, mag_mdf, "mdf"
    return spec.magnitude, spec.magnitude / m.mdf if m.simulable else math.nan, "absolute"


def run_study(sc, analysis, opts: StudyConfig, progress=None, detectors=None, client=None,
              shared=None) -> StudyResult:
    """Run every configuration of a study.  ``progress(label, done, total)``; ``client``:
    a Dask client that runs the simulation blocks (same results as a local run);
    ``shared``: the counts of configurations already simulated, by seed key (those of the
    paired comparison, where :func:`shares_comparison_runs` allows), taken instead of
    simulating them again."""
    model = sc.model
    dets = detectors if detectors is not None else build_detectors(sc, analysis, opts)
    initial = sc.initial if opts.init == "given" else None
    if detectors is None and initial is not None:
        # A run from a given initial law: the hybrid detector uses R_k at step k (fdsim.analysis.transient).
        dets = per_step_hybrid(dets, analysis, initial, opts.steps)
    alpha = sc.alpha
    looks = opts.looks
    level = looks.look_level
    truth = opts.truth
    sim_model = model if truth is None else truth.model
    sim_analysis = simulation_analysis(analysis, truth, sc.mrpi_rtol)
    # Detectors per disturbance model (a chi-square test is moment-matched to each); same names and labels.
    per_model = {} if detectors is None else None
    notes: list[str] = []
    transient_misses: list[dict] = []

    def dets_for(disturbance):
        if per_model is None:
            return dets
        if disturbance not in per_model:
            built = build_detectors(sc, analysis, opts, disturbance=disturbance)
            if initial is not None:         # keep the per-step hybrid detector of a given start
                built = [next(x for x in dets if x.name == "hybrid") if d.name == "hybrid" else d for d in built]
            per_model[disturbance] = built
        return per_model[disturbance]
    feedback = model.K if opts.mode == "plant" else None     # "lqr" is solved only when used
    u_ref = None if sc.simulation.u_ref is None else np.array(sc.simulation.u_ref)
    steps_frames, fa_rows, det_rows, conf_rows, pow_rows, worst, skipped = [], [], [], [], [], [], []
    guaranteed = [d.name for d in dets if d.name == "hybrid"]

    def make(fault, disturbance):
        return make_plan(sim_model, sim_analysis, steps=opts.steps, onset=opts.onset, disturbance=disturbance,
                         init=opts.init, mode=opts.mode, fault=fault, feedback=feedback, u_ref=u_ref,
                         initial=initial)

    t_start = time.perf_counter()
    # The configurations run several at once (fdsim.simulation.configs): each has its own
    # seed, so the counts are those of one after another.  Not with a Dask client (it
    # spreads the blocks) nor with a time budget (it stops the configurations in order).
    concurrent = client is None and opts.budget is None
    for dist in opts.disturbances:
        dets_for(dist)                      # built once, before the configurations share them

    def simulate(label, plan, key, decided=None, isolate=True, totals=None, need=None, *, jobs, progress, notes):
        """Sample the configuration at the looks until ``decided(counts)`` (one
        look when ``decided`` is None or the looks are fixed), or until the time
        budget would be exceeded; returns the counts and the number of looks taken.
        ``need(counts)``: the runs that would decide, for the note when above the cap."""
        totals = looks.totals if totals is None else totals
        counts, done = None, 0
        for j, target in enumerate(totals):
            if j and opts.budget is not None:
                spent = time.perf_counter() - t_start
                # The next round is as large as all before it: it takes about as long again.
                if spent + (time.perf_counter() - t_round) * (target - done) / max(done, 1) > opts.budget:
                    notes.append(f"{label}: the time budget of {opts.budget:g} s stopped the sampling at {done} "
                                 f"runs (the stopping point depends on the machine's speed)")
                    j -= 1
                    break
            t_round = time.perf_counter()
            seed = config_seed(opts.seed, *key) + ([j] if j else [])
            cb = (lambda n, d0=done, t=target: progress(label, d0 + n, t)) if progress else None
            part = run(plan, dets_for(plan.disturbance), target - done, seed, jobs, cb, isolate, first_run=done,
                       client=client)
            if counts is None:
                counts = part
            else:
                for name, c in part.items():
                    counts[name].add(c)
            done = target
            if decided is None or decided(counts):
                break
            if j == 0 and need is not None and len(totals) > 1:
                n = need(counts)
                if n is not None and n > totals[-1]:
                    notes.append(_cap_note(label, n, totals[-1]))
        return counts, j + 1

    def simulate_worst(label, plan, key, decided, *, jobs, progress, notes):
        """The healthy runs under the adversary, by successive elimination of the target
        vertices (:class:`fdsim.stats.Elimination`, steered by the guaranteed detector):
        round ``j`` draws from the configuration's seed extended by ``j``, as the looks do.
        Returns the counts, those of the screening round, the plan and its outcome."""
        elim = Elimination.make(plan.n_vertices, looks.totals[-1], opts.level,
                                first=looks.totals[0] if looks.sequential else None)
        steer = guaranteed[0] if guaranteed else dets[0].name
        state = {"counts": None, "screen": None, "t_round": time.perf_counter()}

        def sample(j, vertex_of_run):
            state["t_round"] = time.perf_counter()
            n = state["last_n"] = len(vertex_of_run)
            done = 0 if state["counts"] is None else state["counts"][steer].runs
            # Progress against the budget of the configuration (the rounds may stop short of it).
            cb = (lambda m, d0=done: progress(label, d0 + m, elim.budget)) if progress else None
            seed = config_seed(opts.seed, *key) + ([j] if j else [])
            part = run(plan, dets_for(plan.disturbance), n, seed, jobs, cb, True, client=client,
                       vertex_of_run=vertex_of_run)
            if state["counts"] is None:
                state["counts"] = part
                state["screen"] = {name: _copy_counts(c) for name, c in part.items()}
            else:
                for name, c in part.items():
                    state["counts"][name].add(c)
            c = state["counts"][steer]
            return c.vertex_alarms, c.vertex_runs

        def stop(j, cost):
            if opts.budget is None:
                return False
            runs = state["counts"][steer].runs
            # A run of the next round takes about as long as one of the last round did.
            per_run = (time.perf_counter() - state["t_round"]) / max(state["last_n"], 1)
            if time.perf_counter() - t_start + per_run * cost > opts.budget:
                notes.append(f"{label}: the time budget of {opts.budget:g} s stopped the sampling at {runs} "
                             f"runs (the stopping point depends on the machine's speed)")
                return True
            return False

        out = elim.run(sample, (lambda a, n: decided(state["counts"], elim, state["screen"]))
                       if looks.sequential else None, stop)
        if progress and out["runs"] < elim.budget:
            progress(label, elim.budget, elim.budget)          # the configuration is done
        chk = false_alarm_check(state["counts"][steer], plan, alpha, opts.level, elim, None, out)
        n = chk["runs_to_decide"]
        if looks.sequential and n is not None and n > looks.totals[-1]:
            notes.append(_cap_note(label, n, looks.totals[-1]))
        return state["counts"], state["screen"], elim, out

    def healthy_task(dist, *, jobs, progress):
        """One healthy configuration: (plan, counts, looks or rounds taken, screen, elimination, rounds, notes)."""
        plan = make(None, dist)
        local: list[str] = []

        def fa_decided(res, elim=None, screen=None):
            # Under the adversary the guarantee is for every target: sample until each
            # has been used at least once, as well as until the verdicts are decided.
            if guaranteed and plan.n_vertices and np.any(res[guaranteed[0]].vertex_runs == 0):
                return False
            return _decided(*(false_alarm_check(res[n], plan, alpha, level, elim,
                                                None if screen is None else screen[n])["verdict"]
                              for n in guaranteed))

        def fa_need(res):
            needs = [false_alarm_check(res[n], plan, alpha, level)["runs_to_decide"] for n in guaranteed]
            needs = [x for x in needs if x is not None]
            return max(needs) if needs else None

        label, key = f"healthy/{dist}", ("healthy", dist)
        if dist == "worst" and plan.n_vertices > 0:
            res, screen, elim, rounds = simulate_worst(label, plan, key, fa_decided, jobs=jobs, progress=progress,
                                                       notes=local)
            return plan, res, rounds["rounds"], screen, elim, rounds, local
        res, taken = simulate(label, plan, key, fa_decided, need=fa_need, jobs=jobs, progress=progress, notes=local)
        return plan, res, taken, None, None, None, local

    def miss(c):
        return check_rate(c.runs - int(c.alarms[-1]), c.runs, alpha, level)

    def fault_task(label, fault, key, dist, judged, *, jobs, progress):
        """One faulty configuration: (counts, looks taken, notes)."""
        local: list[str] = []

        def miss_decided(res):
            return _decided(*(miss(res[n]).verdict for n in judged))

        def miss_need(res):
            return max([x for x in (miss(res[n]).runs_to_decide for n in judged) if x is not None], default=None)

        res, taken = simulate(label, make(fault, dist), key, miss_decided, need=miss_need, jobs=jobs,
                              progress=progress, notes=local)
        return res, taken, local

    def power_task(label, spec, faults, dist, runs, *, jobs, progress):
        """The power curve of one fault, its counts at every magnitude: one simulation of the
        healthy plan shared by the points where the fault only shifts the residuals (common
        random numbers, a seed key without the magnitude), else one per point."""
        return run_power_curve(lambda: make(None, dist), [make(f, dist) for f in faults], dets_for(dist), runs,
                               config_seed(opts.seed, "power", spec.label, dist),
                               [config_seed(opts.seed, "power", spec.label, mm, dist) for mm in opts.magnitudes],
                               jobs, progress, client, label)

    def from_comparison(key, dist):
        """The counts of ``key`` that the comparison has (the same healthy runs and shifts,
        the same detectors: the same counts), if it has them at this size."""
        got = (shared or {}).get(key)
        if got is None or len(looks.totals) != 1 or next(iter(got.values())).runs != looks.totals[0]:
            return None
        return {d.name: _copy_counts(got[d.name]) for d in dets_for(dist)}

    def group_task(dist, part, *, jobs, progress):
        """The configurations ``part`` (the healthy one and faults) under ``dist`` from one
        simulation of the healthy runs (seed key ``("healthy", dist)``): each fault's
        residuals are the healthy ones plus its noise-free residual (:func:`run_group`)."""
        base = make(None, dist)
        faults_here = [c for c in part if c.fault is not None]
        with_base = len(faults_here) < len(part)

        def cb(done):
            for c in part:
                progress(c.label, done, looks.totals[0])

        head, rest = run_group(base, [make(c.fault, dist) for c in faults_here], dets_for(dist), looks.totals[0],
                               config_seed(opts.seed, "healthy", dist), jobs, cb if progress else None, True,
                               client, with_base)
        rest = iter(rest)
        return [one_look(base, head) if c.fault is None else one_look(None, next(rest)) for c in part]

    def one_look(plan, counts):
        """The result of a configuration sampled in one look, as :func:`healthy_task` (with
        its ``plan``) or :func:`fault_task` (``plan`` None) returns it."""
        return (counts, 1, []) if plan is None else (plan, counts, 1, None, None, None, [])

    # Every configuration of the study, in the order of its tables.
    configs = [_Config(f"healthy/{dist}", ("healthy", dist), dist, None, functools.partial(healthy_task, dist))
               for dist in opts.disturbances]
    mdfs = {(f.kind, f.index): f for f in analysis.faults}
    faulty = []
    for spec in sc.all_faults():
        m = mdfs[(spec.kind, spec.index)]
        mag, mag_mdf, unit = fault_magnitude(spec, m, opts)
        if unit == "mdf" and not m.simulable:
            skipped.append({"fault": spec.label, "mdf": _py(m.mdf), "method": m.method,
                            "reason": "MDF infinite: the fault does not move the steady residual"
                            if m.method == "none" else "MDF degenerate (flat R)"})
            continue
        fault = FaultInjection(spec.kind, spec.index, mag)
        transient = fault_transient(model, FaultInjection(spec.kind, spec.index, 1.0), opts.steps, opts.onset,
                                    m.direction)
        # magnitude_mdf is in units of the hybrid MDF: the miss bound applies to hybrid only.
        # Not judged when the evaluation step is still in the fault's transient.
        judged = [n for n in guaranteed if mag_mdf >= 1.0 and transient <= TRANSIENT_RTOL]
        faulty.append((spec, mag, mag_mdf, unit, transient, judged))
        for dist in opts.disturbances:
            key = ("fault", spec.label, mag, dist)
            configs.append(_Config(f"{spec.label}/{dist}", key, dist, fault,
                                   functools.partial(fault_task, f"{spec.label}/{dist}", fault, key, dist, judged)))
    powered = []
    if opts.power and opts.magnitudes:
        dist = opts.disturbances[0]
        runs = opts.power_runs or max(1, opts.runs // 4)
        for spec in sc.all_faults():
            m = mdfs[(spec.kind, spec.index)]
            if not m.simulable:
                continue
            powered.append((spec, m.mdf))
            configs.append(_Config(f"power {spec.label}", None, dist, None, functools.partial(
                power_task, f"power {spec.label}", spec,
                [FaultInjection(spec.kind, spec.index, mm * m.mdf) for mm in opts.magnitudes], dist, runs)))
    # With a fixed number of runs, the faults under a uniform or vertex disturbance are shifts
    # of the healthy runs: in ``jobs`` groups per model, each simulating them once.
    results: list = [None] * len(configs)
    tasks, filled = [], []
    for dist in opts.disturbances:
        if not (grouped_faults(opts.mode, dist) and not looks.sequential and opts.budget is None):
            continue
        todo = []
        for i, c in enumerate(configs):
            if c.key is None or c.dist != dist:
                continue
            got = from_comparison(c.key, dist)
            if got is None:
                todo.append(i)
            else:
                results[i] = one_look(make(None, dist) if c.fault is None else None, got)
        for part in split_evenly(todo, opts.jobs if concurrent else 1):
            tasks.append(functools.partial(group_task, dist, [configs[i] for i in part]))
            filled.append(part)
    grouped = {i for part in filled for i in part} | {i for i, r in enumerate(results) if r is not None}
    for i, c in enumerate(configs):
        if i not in grouped:
            tasks.append(functools.partial(_one, c.task))
            filled.append([i])
    for part, res in zip(filled, run_configs(tasks, opts.jobs, progress, concurrent=concurrent)):
        for i, r in zip(part, res):
            results[i] = r
    results = iter(results)

    for dist in opts.disturbances:
        plan, res, taken, screen, elim, rounds, local = next(results)
        notes += local
        adversary = elim is not None
        for d in dets:
            c = res[d.name]
            chk = false_alarm_check(c, plan, alpha, opts.level if adversary else level, elim,
                                    None if screen is None else screen[d.name], rounds)
            p, wv = chk["pooled"], chk["worst"]
            steps_frames.append(per_step_table(c, level, opts.onset, method=d.name, disturbance=dist,
                                               fault="none", magnitude=0.0, magnitude_mdf=0.0))
            # Under the adversary the headline is the largest rate over the target vertices (a
            # simultaneous interval from successive elimination), the pooled average beside it.
            head = (p.rate, p.ci_low, p.ci_high) if wv is None else (wv["max_rate"], wv["max_ci_low"],
                                                                    wv["max_ci_high"])
            fa_rows.append({"method": d.name, "disturbance": dist, "alarms": int(c.alarms[-1]), "runs": c.runs,
                            "looks": taken, "rate": head[0], "ci_low": head[1], "ci_high": head[2],
                            "level": p.level if wv is None else wv["simultaneous_level"], "alpha": alpha,
                            "verdict": chk["verdict"].value, "runs_to_decide": chk["runs_to_decide"],
                            # Only the hybrid method guarantees rate <= alpha (Theorem 5.2); the others
                            # get the same rule, and their verdicts do not enter the exit status.
                            "guaranteed": d.name in guaranteed,
                            "headline": headline_name(wv),
                            "vertices_per_group": None if wv is None else wv["vertices_per_group"],
                            "groups": None if wv is None else wv["groups"],
                            "survivors": None if wv is None else len(wv["survivors"]),
                            "pooled_rate": p.rate, "pooled_ci_low": p.ci_low, "pooled_ci_high": p.ci_high,
                            "pooled_runs": p.runs,
                            "any_alarm_fraction": float(c.first_alarm[:-1].sum() / c.runs)})
            conf_rows.append(_confusion_row(d, c, "healthy", dist, 0.0))
            if wv is not None:
                worst.append({"method": d.name, "disturbance": dist, **wv})

    for spec, mag, mag_mdf, unit, transient, judged in faulty:
        for dist in opts.disturbances:
            res, taken, local = next(results)
            notes += local
            for d in dets:
                c = res[d.name]
                ms = miss(c)
                if d.name in guaranteed and mag_mdf >= 1.0:
                    transient_misses += [{"method": d.name, "disturbance": dist, "fault": spec.label,
                                          "magnitude_mdf": mag_mdf, **w}
                                         for w in miss_windows(c.alarms, c.runs, opts.onset, alpha, level)]
                steps_frames.append(per_step_table(c, level, opts.onset, method=d.name, disturbance=dist,
                                                   fault=spec.label, magnitude=mag, magnitude_mdf=mag_mdf))
                det_rows.append({
                    "method": d.name, "disturbance": dist, "fault": spec.label, "kind": spec.kind,
                    "index": spec.index, "magnitude": mag, "magnitude_mdf": mag_mdf, "magnitude_unit": unit,
                    "runs": c.runs, "looks": taken, "steady_detection_rate": 1.0 - ms.rate,
                    "misses": ms.failures, "rate": ms.rate, "ci_low": ms.ci_low, "ci_high": ms.ci_high,
                    "level": ms.level, "alpha": alpha,
                    "verdict": ms.verdict.value if d.name in judged else None,
                    "runs_to_decide": ms.runs_to_decide if d.name in judged else None,
                    "pre_onset_alarm_fraction": c.pre_onset_alarm_runs / c.runs,
                    "transient_at_K": transient, **delay_summary(c, opts.onset), **isolation_summary(c),
                })
                conf_rows.append(_confusion_row(d, c, spec.label, dist, mag))

    for spec, mdf in powered:
        for mm, res in zip(opts.magnitudes, next(results)):
            for d in dets:
                c = res[d.name]
                k = int(c.alarms[-1])         # one look, so the nominal level; no verdict
                lo, hi = clopper_pearson(k, c.runs, opts.level)
                pow_rows.append({"method": d.name, "disturbance": opts.disturbances[0], "fault": spec.label,
                                 "magnitude_mdf": mm, "magnitude": mm * mdf, "alarms": k, "runs": c.runs,
                                 "rate": k / c.runs, "ci_low": lo, "ci_high": hi, "level": opts.level})
    return StudyResult(sc.name, alpha, opts, pd.concat(steps_frames, ignore_index=True),
                       pd.DataFrame(fa_rows), pd.DataFrame(det_rows), pd.DataFrame(conf_rows),
                       pd.DataFrame(pow_rows), worst, skipped, notes=notes, transient_misses=transient_misses)


class _Config(NamedTuple):
    """One configuration of a study: its progress label, seed key (``None``: a power
    curve), disturbance model, fault (``None``: healthy) and the task that runs it alone."""

    label: str
    key: tuple | None
    dist: str
    fault: FaultInjection | None
    task: Callable


def _one(task, *, jobs, progress):
    """A task's result as the one-element list of a group of configurations."""
    return [task(jobs=jobs, progress=progress)]


def _cap_note(label: str, need: int, cap: int) -> str:
    return (f"{label}: at the observed rate about {need} runs would decide it, more than the cap of {cap}; "
            f"raise max_runs (--max-runs) to about {need}, give --max-runs auto with a --budget, or use the "
            f"importance-sampling estimator (--estimator is) for a small alpha")


def _copy_counts(c):
    """A copy of one configuration's counts (they are added to in place)."""
    out = type(c).zeros(c.alarms.size, c.alarms.size - c.first_detection.size + 1, c.final_decision.size,
                        c.vertex_runs.size)
    out.add(c)
    return out


def _confusion_row(det, c, truth: str, dist: str, mag: float) -> dict:
    row = {"method": det.name, "disturbance": dist, "true": truth, "magnitude": mag, "runs": c.runs}
    for lab, cnt in zip(det.labels, c.final_decision):
        row[f"decided_{lab}"] = int(cnt)
    return row
