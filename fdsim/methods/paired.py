"""Paired comparison runs of Section 6.2 (Fig. 8): every detector on the same
simulated residuals, the comparison tables and the paper's comparison claim.

The detectors themselves live in :mod:`fdsim.methods.compare`.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
from scipy.special import ndtri

from fdsim._format import format_table, json_value
from fdsim.analysis.core import Analysis
from fdsim.errors import SimulationError
from fdsim.methods.claim import Claim, paper_claim, render_claim
from fdsim.methods.compare import (CHI2_VARIANTS, COMPARISON_METHODS, BoundedOnlyAnalysis, ComparisonError,
                                   cached_bounded_analysis, check_kappa, check_methods, chi2_detector)
from fdsim.methods.registry import DETECTOR_BUILDERS, build_detectors
from fdsim.simulation.configs import run_configs, split_evenly
from fdsim.simulation.engine import (Counts, FaultInjection, block_seeds, check_shifted, config_seed, fault_offsets,
                                     grouped_faults, make_plan, map_blocks, simulate_block)
from fdsim.stats import check_rate, delay_summary, isolation_summary, per_step_table, steady_rate


# ------------------------------------------------------------ paired runs
class _Probe:
    """Delegates to a detector and records, per run, the first detection and
    isolation delays (steps after the onset, ``inf`` if never)."""

    def __init__(self, det, plan, n: int):
        self.d = det
        self.name, self.labels, self.can_isolate = det.name, det.labels, det.can_isolate
        self.onset = plan.onset
        f = plan.fault
        self.true_label = 0 if f is None else (det.labels.index(f.label) if f.label in det.labels else -1)
        self.k = -1
        self.det = np.full(n, np.inf)
        self.iso = np.full(n, np.inf)
        if hasattr(det, "decide_rows"):     # the engine labels a subset of the runs where it can
            self.decide_rows = self._decide_rows

    def inside(self, r):
        """The wrapped detector's ``inside`` for this step; records the first-detection delay of the runs alarming
        for the first time after the onset."""
        self.k += 1
        ins = self.d.inside(r)
        if self.k >= self.onset:
            new = ~ins & np.isinf(self.det)
            self.det[new] = self.k - self.onset + 1
        return ins

    def decide(self, r, inside):
        """The wrapped detector's labels for this step; records the first-isolation delay of the runs first labelled
        with the true fault after the onset."""
        lab = self.d.decide(r, inside)
        if self.k >= self.onset and self.true_label > 0:
            new = (lab == self.true_label) & np.isinf(self.iso)
            self.iso[new] = self.k - self.onset + 1
        return lab

    def _decide_rows(self, r, rows):
        """The wrapped detector's labels of the runs ``rows`` (outside R, not yet isolated);
        records the first-isolation delay of those labelled with the true fault."""
        lab = self.d.decide_rows(r, rows)
        if self.k >= self.onset and self.true_label > 0:
            new = rows[(lab == self.true_label) & np.isinf(self.iso[rows])]
            self.iso[new] = self.k - self.onset + 1
        return lab


@dataclass
class PairedRuns:
    """Counts of every detector and the per-run delays (same runs, same order)."""

    counts: dict
    detection_delay: dict           # name -> (runs,) float, inf = never
    isolation_delay: dict


class _PairedTotals:
    """The counts and per-run delays of one configuration, block by block."""

    def __init__(self, plan, detectors, runs: int):
        self.counts = {d.name: Counts.zeros(plan.steps, plan.onset, len(d.labels), plan.n_vertices)
                       for d in detectors}
        self.det = {d.name: np.full(runs, np.inf) for d in detectors}
        self.iso = {d.name: np.full(runs, np.inf) for d in detectors}

    def add(self, first: int, n: int, out: dict, probes) -> None:
        for p in probes:
            self.counts[p.name].add(out[p.name])
            self.det[p.name][first:first + n] = p.det
            self.iso[p.name][first:first + n] = p.iso

    @property
    def runs(self) -> int:
        return next(iter(self.counts.values())).runs

    def result(self) -> PairedRuns:
        return PairedRuns(self.counts, self.det, self.iso)


def _check_paired(detectors, runs: int, jobs: int) -> None:
    if runs < 1:
        raise SimulationError(f"runs must be >= 1, got {runs}")
    if jobs < 1:
        raise SimulationError(f"jobs must be >= 1, got {jobs}")
    names = [d.name for d in detectors]
    if len(set(names)) != len(names):
        raise ComparisonError(f"detector names must be unique, got {', '.join(names)}")


def _probes(detectors, plan, n: int) -> list:
    # Detectors with a per-block state (a Kalman filter) start afresh in every block and configuration.
    return [_Probe(d.fresh() if hasattr(d, "fresh") else d, plan, n) for d in detectors]


def run_paired(plan, detectors, runs: int, seed, jobs: int = 2, progress=None, isolate: bool = True) -> PairedRuns:
    """Like :func:`fdsim.simulation.engine.run` (same blocks, same seeds, so the same
    numbers), and also per-run first-detection and first-isolation delays of
    every detector.  Detectors with a ``fresh()`` method get a new instance
    per block (stateful tests such as :class:`KalmanChi2Detector`)."""
    _check_paired(detectors, runs, jobs)
    return _paired_blocks(plan, [], detectors, runs, seed, jobs, progress, isolate, True)[0]


def run_paired_group(base, plans, detectors, runs: int, seed, jobs: int = 2, progress=None, isolate: bool = True,
                     with_base: bool = True) -> tuple[PairedRuns | None, list[PairedRuns]]:
    """:func:`run_paired` of the healthy plan ``base`` (``None`` unless ``with_base``) and of
    each fault plan in ``plans``, from one set of runs of ``base``: each fault's residuals
    are ``base``'s plus its noise-free residual (:func:`fdsim.simulation.engine.run_group`,
    where :func:`~fdsim.simulation.engine.shifts_apply` holds).  ``base``'s result is that of
    :func:`run_paired` on the same seed; every configuration's detectors start afresh."""
    _check_paired(detectors, runs, jobs)
    check_shifted(base, plans)
    if not (with_base or plans):
        raise SimulationError("nothing to tally: neither the healthy plan's runs nor a fault plan")
    res = _paired_blocks(base, plans, detectors, runs, seed, jobs, progress, isolate, with_base)
    return (res[0], res[1:]) if with_base else (None, res)


def _paired_blocks(base, plans, detectors, runs, seed, jobs, progress, isolate, with_base) -> list[PairedRuns]:
    """The paired runs of ``base`` (first, if ``with_base``) and of each of ``plans`` as a
    shift of ``base``'s residuals, block by block."""
    offsets = [fault_offsets(p) for p in plans]
    totals = [_PairedTotals(p, detectors, runs) for p in [base] * with_base + list(plans)]

    def one(ss, first, n):
        own = _probes(detectors, base, n) if with_base else []
        groups = [(p, off, _probes(detectors, p, n)) for p, off in zip(plans, offsets)]
        out = simulate_block(base, own, ss, n, first, isolate=isolate, shifted=groups)
        outs, cnts = out if groups else (out, [])
        return first, n, [own] * with_base + [g[2] for g in groups], [outs] * with_base + cnts

    def merge(part):
        first, n, probes, outs = part
        for tot, ps, o in zip(totals, probes, outs):
            tot.add(first, n, o, ps)
        if progress:
            progress(totals[0].runs)

    map_blocks(one, block_seeds(seed, runs), jobs, merge)
    return [t.result() for t in totals]


def paired_configs(make, faults, detectors, runs: int, seeds, group_seed, jobs: int, progress=None,
                   labels=None, *, grouped: bool) -> list[PairedRuns]:
    """:func:`run_paired` of the plan ``make(fault)`` of every fault of ``faults`` (``None``,
    first if at all: the healthy plan), in order.  ``grouped`` (where a fault only shifts
    the healthy residuals, :func:`~fdsim.simulation.engine.grouped_faults`): in ``jobs``
    groups, each from the healthy runs of ``group_seed`` (:func:`run_paired_group`; the
    healthy plan's result is then that of :func:`run_paired` on ``group_seed``); otherwise
    each plan alone on its ``seeds[i]``.  Every plan is built in the task that simulates
    it; the tasks run several at once (:func:`~fdsim.simulation.configs.run_configs`);
    ``progress(labels[i], done, runs)``.  The result does not depend on ``jobs``."""
    labels = list(labels) if labels is not None else [f"config {i}" for i in range(len(faults))]
    if any(f is None for f in faults[1:]):
        raise SimulationError("paired_configs: the healthy configuration (None) can only come first")

    def alone(i, *, jobs, progress):
        cb = (lambda done: progress(labels[i], done, runs)) if progress else None
        return [run_paired(make(faults[i]), detectors, runs, seeds[i], jobs, cb)]

    def group(part, *, jobs, progress):
        plans = [make(faults[i]) for i in part if faults[i] is not None]
        with_base = len(plans) < len(part)

        def cb(done):
            for i in part:
                progress(labels[i], done, runs)

        head, rest = run_paired_group(make(None), plans, detectors, runs, group_seed, jobs,
                                      cb if progress else None, with_base=with_base)
        return [head] * with_base + rest

    if grouped:
        tasks = [functools.partial(group, part) for part in split_evenly(range(len(faults)), jobs)]
    else:
        tasks = [functools.partial(alone, i) for i in range(len(faults))]
    return [r for part in run_configs(tasks, jobs, progress) for r in part]


# ------------------------------------------------------ comparison table
MAGNITUDE_BASES = ("hybrid_mdf", "bounded_mdf")
COLUMNS = ("fault", "kind", "index", "magnitude_basis", "magnitude", "method", "mdf", "magnitude_over_mdf",
           "disturbance", "runs", "steady_detection_rate", "detected_fraction", "mean_detection_delay",
           "median_detection_delay", "isolated_fraction", "mean_isolation_delay", "median_isolation_delay",
           "steady_false_alarm_rate", "false_alarm_ci_low", "false_alarm_ci_high", "alpha",
           "hybrid_earlier_fraction",
           "hybrid_later_fraction", "paired_delay_diff_mean", "paired_delay_diff_ci_low", "paired_delay_diff_ci_high",
           "hybrid_isolated_earlier_fraction", "hybrid_isolated_later_fraction")


@dataclass
class ComparisonResult:
    """The Fig. 8 style table, the per-step alarm rates (Fig. 7 style) and the
    two analyses it compares."""

    table: pd.DataFrame
    per_step: pd.DataFrame
    hybrid: Analysis
    bounded: BoundedOnlyAnalysis
    disturbance: str
    alpha: float
    claim: Claim | None = None
    #: The fair comparison (:class:`fdsim.methods.fair.FairComparison`), when it was run.
    fair: object = None
    #: The counts of every configuration, by its seed key (``("healthy", dist)``,
    #: ``("fault", label, magnitude, dist)``): the study takes those it shares.
    counts: dict = field(default_factory=dict, repr=False)


def comparison_detectors(sc, analysis, opts, variants: bool = True) -> list:
    """Every detector of the comparison: ``opts.methods`` in order, and, when
    ``chi2`` is among them and ``variants``, every chi-square variant."""
    known = ("hybrid", *COMPARISON_METHODS)
    methods = list(check_methods(opts.methods, known))
    if variants and "chi2" in methods:
        methods += [v for v in CHI2_VARIANTS if v not in methods]
    plain = [m for m in methods if m == "hybrid" or m in _stateless()]
    built = dict(zip(plain, build_detectors(sc, analysis, replace(opts, methods=tuple(plain)))))
    dist = opts.disturbances[0]
    for m in methods:
        if m not in built:
            built[m] = chi2_detector(sc.model, sc.alpha, m, dist)
    return [built[m] for m in methods]


def _stateless():
    return set(DETECTOR_BUILDERS)


def _paired_columns(pr: PairedRuns, name: str, ref: str | None, level: float) -> dict:
    nan = math.nan
    out = dict.fromkeys(("hybrid_earlier_fraction", "hybrid_later_fraction", "paired_delay_diff_mean",
                         "paired_delay_diff_ci_low", "paired_delay_diff_ci_high", "hybrid_isolated_earlier_fraction",
                         "hybrid_isolated_later_fraction"), nan)
    if ref is None or name == ref:
        return out
    a, b = pr.detection_delay[ref], pr.detection_delay[name]
    n = a.size
    out["hybrid_earlier_fraction"] = float(np.count_nonzero(a < b) / n)
    out["hybrid_later_fraction"] = float(np.count_nonzero(a > b) / n)
    both = np.isfinite(a) & np.isfinite(b)
    if np.count_nonzero(both) >= 2:
        d = b[both] - a[both]
        m, se = float(d.mean()), float(d.std(ddof=1) / math.sqrt(d.size))
        z = float(ndtri(0.5 + level / 2))
        out |= {"paired_delay_diff_mean": m, "paired_delay_diff_ci_low": m - z * se,
                "paired_delay_diff_ci_high": m + z * se}
    ia, ib = pr.isolation_delay[ref], pr.isolation_delay[name]
    if np.any(np.isfinite(ia)) or np.any(np.isfinite(ib)):
        out["hybrid_isolated_earlier_fraction"] = float(np.count_nonzero(ia < ib) / n)
        out["hybrid_isolated_later_fraction"] = float(np.count_nonzero(ia > ib) / n)
    return out


def run_comparison(sc, analysis, opts, progress=None, variants: bool = True) -> ComparisonResult:
    """Fig. 8 style comparison of every method, paired.

    One disturbance model (``opts.disturbances[0]``).  A healthy run (seed key
    ``("healthy", dist)``, as in :func:`fdsim.study.core.run_study`) gives each
    method's steady false-alarm rate at the evaluation step.  Then each fault
    is injected once at its hybrid MDF and once at its bounded-only MDF and
    *every* method is evaluated on the same residuals: the same magnitude and
    the same noise draws, so that delays are paired run by run.  Under a uniform
    or vertex disturbance in error mode each faulty configuration is the healthy
    runs plus the fault's noise-free residual (:func:`run_paired_group`: common
    random numbers, one simulation per group of configurations); otherwise it
    has its own seed key ``("fault", label, magnitude, dist)``, as before.
    Detection delays count steps after the
    onset (1 = the first faulty step); the paired columns compare each method
    with ``hybrid`` run by run (never detected counts as later than any
    detection; ``paired_delay_diff`` is method minus hybrid over the runs both
    detect, with a normal interval at ``opts.level``).
    """
    opts = replace(opts, kappa=check_kappa(opts.kappa))
    model = sc.model
    dist = opts.disturbances[0]
    bnd = cached_bounded_analysis(sc, opts.kappa)
    dets = comparison_detectors(sc, analysis, opts, variants)
    names = [d.name for d in dets]
    ref = "hybrid" if "hybrid" in names else None
    mdf_of = {"hybrid": {f.label: f.mdf for f in analysis.faults}, "bounded": {f.label: f.mdf for f in bnd.faults}}
    u_ref = None if sc.simulation.u_ref is None else np.array(sc.simulation.u_ref)
    level, alpha = opts.level, sc.alpha

    def plan_of(fault):
        return make_plan(model, analysis, steps=opts.steps, onset=opts.onset, disturbance=dist, init=opts.init,
                         mode=opts.mode, fault=fault, feedback=None, u_ref=u_ref,
                         initial=sc.initial if opts.init == "given" else None)

    # The healthy configuration, then each fault at each basis.
    items = [(f"compare healthy/{dist}", None, ("healthy", dist))]
    faults = []
    seen = set()
    for spec in sc.all_faults():
        if (spec.kind, spec.index) in seen:
            continue
        seen.add((spec.kind, spec.index))
        label = spec.label
        for basis in MAGNITUDE_BASES:
            mag = mdf_of["hybrid" if basis == "hybrid_mdf" else "bounded"][label]
            if not (math.isfinite(mag) and mag > 0):
                continue
            faults.append((spec, basis, mag))
            items.append((f"compare {label}@{basis}", FaultInjection(spec.kind, spec.index, mag),
                          ("fault", label, mag, dist)))
    healthy, *paired = paired_configs(plan_of, [f for _, f, _ in items], dets, opts.runs,
                                      [config_seed(opts.seed, *key) for _, _, key in items],
                                      config_seed(opts.seed, "healthy", dist), opts.jobs, progress,
                                      [label for label, _, _ in items], grouped=grouped_faults(opts.mode, dist))

    steps_frames = []
    fa = {}
    for n in names:
        c = healthy.counts[n]
        fa[n] = steady_rate(c, level)
        steps_frames.append(per_step_table(c, level, opts.onset, method=n, disturbance=dist, fault="none",
                                           magnitude_basis="none", magnitude=0.0))
    rows = []
    for (spec, basis, mag), pr in zip(faults, paired):
        label = spec.label
        for n in names:
            c = pr.counts[n]
            st = steady_rate(c, level)
            ds, iso = delay_summary(c, opts.onset), isolation_summary(c)
            mdf = mdf_of[n][label] if n in mdf_of else math.nan
            rows.append({
                "fault": label, "kind": spec.kind, "index": spec.index, "magnitude_basis": basis,
                "magnitude": mag, "method": n, "mdf": mdf,
                "magnitude_over_mdf": mag / mdf if math.isfinite(mdf) and mdf > 0 else math.nan,
                "disturbance": dist, "runs": c.runs, "steady_detection_rate": st["rate"],
                "detected_fraction": 1.0 - ds["never_detected_fraction"],
                "mean_detection_delay": ds["mean_delay"], "median_detection_delay": ds["median_delay"],
                "isolated_fraction": iso["isolated_runs"] / c.runs if c.runs else math.nan,
                "mean_isolation_delay": iso["mean_isolation_delay"],
                "median_isolation_delay": iso["median_isolation_delay"],
                "steady_false_alarm_rate": fa[n]["rate"], "false_alarm_ci_low": fa[n]["lo"],
                "false_alarm_ci_high": fa[n]["upper"], "alpha": alpha,
                **_paired_columns(pr, n, ref, level),
            })
            steps_frames.append(per_step_table(c, level, opts.onset, method=n, disturbance=dist, fault=label,
                                               magnitude_basis=basis, magnitude=mag))
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    res = ComparisonResult(table, pd.concat(steps_frames, ignore_index=True), analysis, bnd, dist, alpha)
    res.counts = {("healthy", dist): healthy.counts,
                  **{("fault", spec.label, mag, dist): pr.counts for (spec, _, mag), pr in zip(faults, paired)}}
    fa_checks = {n: check_rate(v["alarms"], v["runs"], alpha, level) for n, v in fa.items()}
    res.claim = paper_claim(table, analysis, bnd, false_alarm=fa_checks, scenario=sc.name, level=level,
                            disturbance=dist, isolation=opts.isolation,
                            claimed=bool(getattr(sc, "paper_claim", False)))
    return res


def comparison_study(sc, analysis, opts, progress=None) -> pd.DataFrame:
    """The Fig. 8 style table of :func:`run_comparison`."""
    return run_comparison(sc, analysis, opts, progress).table


def _num(v):
    return None if v is None else json_value(float(v))


def comparison_records(df: pd.DataFrame) -> list[dict]:
    """The table as JSON-ready records (NaN and infinities become ``None``)."""
    out = []
    for rec in df.to_dict("records"):
        out.append({k: (_num(v) if isinstance(v, (float, np.floating)) else
                        (v.item() if isinstance(v, np.generic) else v)) for k, v in rec.items()})
    return out


def format_comparison(res: ComparisonResult) -> str:
    """The Fig. 8 style table as text, and the claim."""
    cols = ["fault", "magnitude_basis", "magnitude", "method", "mdf", "steady_detection_rate",
            "mean_detection_delay", "median_detection_delay", "mean_isolation_delay", "median_isolation_delay",
            "steady_false_alarm_rate"]
    rows = comparison_records(res.table)
    head = (f"Comparison (Fig. 8 style; disturbance {res.disturbance}, kappa = {res.bounded.kappa:g}, "
            f"alpha = {res.alpha:g}; delays in steps after the onset, paired runs):")
    return "\n".join([head, format_table(rows, cols), render_claim(res.claim) if res.claim is not None else ""])
