"""The comparison of Section 6.2 judged fairly: each method at its own MDF, at
a common magnitude above every MDF, and at matched false-alarm rates.

:func:`fdsim.methods.paired.run_comparison` injects every fault at the hybrid
and at the bounded-only MDF.  At the hybrid MDF the bounded-only detector
cannot fire (its healthy set ``R_b`` is several times larger), so "the hybrid
detects faster" follows from the MDFs alone.  This module adds:

``fair_table``
    Each method at *its own* MDF (the hybrid at (18b)'s ``f_i*``, the
    bounded-only method at its ``f_i,b*``; the chi-square test has no MDF of
    its own and is shown at the hybrid MDF, ``magnitude_basis = "hybrid_mdf"``),
    and every method at the common magnitude ``COMMON_FACTOR`` x the larger of
    the two MDFs (``"common"``), paired on the same runs.
``roc_sweep``
    Each detector's threshold swept on common random numbers: the hybrid's
    ``alpha`` (the confidence level of ``R_g``, Theorem 5.1, so
    ``R(alpha) = R_z + R_g(alpha)``, (18a)), the bounded-only ``kappa`` and the
    chi-square ``alpha``.  For every threshold: the steady false-alarm rate of
    healthy runs and the detection rate at ``k = K`` with each fault at 1 x
    its hybrid MDF, at 0.5 x (where the curves separate) and at 1 x its
    bounded-only MDF (nominal ``kappa``).  All
    thresholds of all methods see the same residuals.
``matched_table``
    The detection rate of each method interpolated (linearly in
    ``log10`` of the false-alarm rate) at a common false-alarm rate.

The sweep sizes are fixed (:data:`FAIR_RUNS`, :data:`ROC_RUNS`,
:data:`ROC_HEALTHY_RUNS`; a study of fewer runs uses its own size) so that
``fdsim reproduce`` spends seconds on them at its default of 20000 runs.

References
----------
Section 6.2 and Fig. 8 of the paper; the bounded-only method of Tan, Olaru,
Roman and Xu (2019) (:mod:`fdsim.methods.compare`).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from fdsim.analysis.gaussian import confidence_zonotope
from fdsim.methods.compare import (
    CHI2_MATCHED_MODEL,
    Chi2Detector,
    bounded_only_set,
    cached_bounded_analysis,
    check_kappa,
    residual_moments,
)
from fdsim.methods.paired import comparison_detectors, paired_configs
from fdsim.simulation.configs import run_configs, split_evenly
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.engine import FaultInjection, config_seed, grouped_faults, make_plan, run, run_group
from fdsim.stats import clopper_pearson, delay_summary, isolation_summary, steady_rate

#: The common magnitude, in units of the larger of the hybrid and bounded-only MDFs.
COMMON_FACTOR = 1.1
#: Runs per configuration of the common-magnitude runs and of the threshold sweep
#: (fixed, whatever ``--runs``: the sweep must take seconds).
FAIR_RUNS = 2000
ROC_RUNS = 1000
ROC_HEALTHY_RUNS = 5000        # false-alarm rates down to about 1e-3 need more healthy runs
#: The fault magnitudes of the sweep: (basis, multiple of the hybrid MDF or ``None`` for the bounded-only MDF).
ROC_MAGNITUDES = (("hybrid_mdf", 1.0), ("half_hybrid_mdf", 0.5), ("bounded_mdf", None))
#: Threshold grids (the nominal value of each method is added to its grid).
HYBRID_ALPHAS = (0.5, 0.3, 0.1, 0.05, 0.02, 0.01, 0.003, 0.001)
BOUNDED_KAPPAS = (0.1, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0)
CHI2_ALPHAS = (0.5, 0.3, 0.1, 0.05, 0.02, 0.01, 0.003, 0.001, 3e-4, 1e-4)
#: The method whose threshold each grid sweeps, and the name of that threshold.
ROC_PARAMETER = {"hybrid": "alpha", "bounded": "kappa", "chi2": "alpha"}
#: Which magnitude is each method's own in the fair table.
OWN_BASIS = {"hybrid": "hybrid_mdf", "bounded": "bounded_mdf", "chi2": "hybrid_mdf"}

FAIR_COLUMNS = ("fault", "kind", "index", "method", "magnitude_basis", "own_mdf", "magnitude", "method_mdf",
                "magnitude_over_method_mdf", "disturbance", "runs", "steady_detection_rate", "detection_ci_low",
                "detection_ci_high", "detected_fraction", "mean_detection_delay", "median_detection_delay",
                "isolated_fraction", "mean_isolation_delay", "median_isolation_delay", "steady_false_alarm_rate",
                "note")
ROC_COLUMNS = ("method", "parameter", "value", "nominal", "disturbance", "fault", "kind", "magnitude_basis",
               "magnitude", "runs", "healthy_runs", "false_alarm_rate", "false_alarm_ci_low", "false_alarm_ci_high",
               "detection_rate", "detection_ci_low", "detection_ci_high")


@dataclass(frozen=True, eq=False)
class FairComparison:
    """The fair comparison of one scenario.

    ``table``: :data:`FAIR_COLUMNS`; ``roc``: :data:`ROC_COLUMNS`;
    ``chi2_worst``: the chi-square steady false-alarm rate under the ``worst``
    adversary (keys ``rate``, ``ci_low``, ``ci_high``, ``runs``), or ``None``;
    ``paper_claim``: the paper states its comparison claim for this system.
    """

    table: pd.DataFrame
    roc: pd.DataFrame
    disturbance: str
    alpha: float
    kappa: float
    level: float
    common_factor: float
    paper_claim: bool
    chi2_worst: dict | None = None

    def matched(self, rates=None) -> pd.DataFrame:
        """:func:`matched_table` of :attr:`roc` (default rates: alpha and the
        hybrid's measured nominal rate)."""
        return matched_table(self.roc, rates)


# ------------------------------------------------------- own MDF, common
def own_mdf_rows(comp_table: pd.DataFrame, basis_of: dict | None = None) -> pd.DataFrame:
    """Each method at its own magnitude (:data:`OWN_BASIS`; a chi-square variant
    is at the hybrid MDF) from the table of :func:`fdsim.methods.paired.run_comparison`."""
    basis_of = OWN_BASIS if basis_of is None else basis_of
    rows = []
    for _, r in comp_table.iterrows():
        m = r["method"]
        base = basis_of.get(m, basis_of.get("chi2") if m.startswith("chi2") else None)
        if base is None or r["magnitude_basis"] != base:
            continue
        rows.append(_row(r, own=m in ("hybrid", "bounded") and base == f"{m}_mdf",
                         note="" if m in ("hybrid", "bounded") else "no MDF of its own: at the hybrid MDF"))
    return pd.DataFrame(rows, columns=list(FAIR_COLUMNS))


def _row(r, own: bool, note: str, level: float = 0.99) -> dict:
    runs = int(r["runs"])
    k = round(float(r["steady_detection_rate"]) * runs)
    lo, hi = clopper_pearson(k, runs, level)
    mdf = float(r["mdf"])
    return {"fault": r["fault"], "kind": r["kind"], "index": int(r["index"]), "method": r["method"],
            "magnitude_basis": r["magnitude_basis"], "own_mdf": bool(own), "magnitude": float(r["magnitude"]),
            "method_mdf": mdf, "magnitude_over_method_mdf": float(r["magnitude"]) / mdf if mdf > 0 else math.nan,
            "disturbance": r["disturbance"], "runs": runs, "steady_detection_rate": float(r["steady_detection_rate"]),
            "detection_ci_low": float(lo), "detection_ci_high": float(hi),
            "detected_fraction": float(r["detected_fraction"]),
            "mean_detection_delay": float(r["mean_detection_delay"]),
            "median_detection_delay": float(r["median_detection_delay"]),
            "isolated_fraction": float(r["isolated_fraction"]),
            "mean_isolation_delay": float(r["mean_isolation_delay"]),
            "median_isolation_delay": float(r["median_isolation_delay"]),
            "steady_false_alarm_rate": float(r["steady_false_alarm_rate"]), "note": note}


def common_magnitude(hybrid_mdf: float, bounded_mdf: float, factor: float = COMMON_FACTOR) -> float:
    """``factor`` x the larger of the two MDFs (NaN when either is not finite)."""
    if not (math.isfinite(hybrid_mdf) and math.isfinite(bounded_mdf)):
        return math.nan
    return factor * max(hybrid_mdf, bounded_mdf)


def _plan(sc, analysis, opts, dist, fault):
    u_ref = None if sc.simulation.u_ref is None else np.array(sc.simulation.u_ref)
    return make_plan(sc.model, analysis, steps=opts.steps, onset=opts.onset, disturbance=dist, init=opts.init,
                     mode=opts.mode, fault=fault, feedback=None, u_ref=u_ref,
                     initial=sc.initial if opts.init == "given" else None)


def common_rows(sc, analysis, opts, fa_rates: dict, runs: int = FAIR_RUNS,
                factor: float = COMMON_FACTOR) -> pd.DataFrame:
    """Every method (no chi-square variants) with each fault at
    :func:`common_magnitude`, paired on the same runs: under a uniform or vertex
    disturbance (error mode) each fault a shift of one set of healthy runs (seed key
    ``("fair-common", dist)``, :func:`fdsim.methods.paired.paired_configs`), otherwise
    each on its own (``("fair-common", label, dist)``); ``fa_rates``: method -> steady
    false-alarm rate."""
    dist = opts.disturbances[0]
    bnd = cached_bounded_analysis(sc, opts.kappa)
    dets = comparison_detectors(sc, analysis, opts, variants=False)
    bo = {f.label: f.mdf for f in bnd.faults}
    mdf_of = {"hybrid": {f.label: f.mdf for f in analysis.faults}, "bounded": bo}
    cases = [(f, mag) for f in analysis.faults
             if math.isfinite(mag := common_magnitude(f.mdf, bo.get(f.label, math.nan), factor)) and mag > 0]
    paired = paired_configs(lambda fault: _plan(sc, analysis, opts, dist, fault),
                            [FaultInjection(f.kind, f.index, mag) for f, mag in cases], dets, runs,
                            [config_seed(opts.seed, "fair-common", f.label, dist) for f, _ in cases],
                            config_seed(opts.seed, "fair-common", dist), opts.jobs,
                            grouped=grouped_faults(opts.mode, dist))
    rows = []
    for (f, mag), pr in zip(cases, paired):
        for d in dets:
            c = pr.counts[d.name]
            st, ds, iso = steady_rate(c, opts.level), delay_summary(c, opts.onset), isolation_summary(c)
            mdf = mdf_of.get(d.name, {}).get(f.label, math.nan)
            rows.append({"fault": f.label, "kind": f.kind, "index": f.index, "method": d.name,
                         "magnitude_basis": "common", "own_mdf": False, "magnitude": mag, "method_mdf": mdf,
                         "magnitude_over_method_mdf": mag / mdf if math.isfinite(mdf) and mdf > 0 else math.nan,
                         "disturbance": dist, "runs": c.runs, "steady_detection_rate": st["rate"],
                         "detection_ci_low": float(st["lo"]), "detection_ci_high": float(st["upper"]),
                         "detected_fraction": 1.0 - ds["never_detected_fraction"],
                         "mean_detection_delay": ds["mean_delay"], "median_detection_delay": ds["median_delay"],
                         "isolated_fraction": iso["isolated_runs"] / c.runs,
                         "mean_isolation_delay": iso["mean_isolation_delay"],
                         "median_isolation_delay": iso["median_isolation_delay"],
                         "steady_false_alarm_rate": fa_rates.get(d.name, math.nan),
                         "note": f"{factor:g} x the larger MDF"})
    return pd.DataFrame(rows, columns=list(FAIR_COLUMNS))


def fair_table(sc, analysis, opts, comp_table: pd.DataFrame, runs: int = FAIR_RUNS) -> pd.DataFrame:
    """:func:`own_mdf_rows` then :func:`common_rows`, one table."""
    fa = {m: float(g["steady_false_alarm_rate"].iloc[0]) for m, g in comp_table.groupby("method", sort=False)}
    parts = [p for p in (own_mdf_rows(comp_table), common_rows(sc, analysis, opts, fa, runs)) if len(p)]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=list(FAIR_COLUMNS))


# ---------------------------------------------------------------- ROC
def hybrid_at(analysis, alpha: float, name: str) -> SetDetector:
    """The hybrid detector with ``R(alpha) = R_z + R_g(alpha)`` (18a), ``R_g``
    the confidence set of Theorem 5.1 at level ``1 - alpha`` (the analysis's
    construction; ``calibrated`` falls back to ``paper``).  Detection only."""
    cs = analysis.confidence_set if analysis.confidence_set != "calibrated" else "paper"
    g = analysis.gaussian
    Rg = confidence_zonotope(g.mu, g.Q, alpha, cs).set                  # Theorem 5.1
    return SetDetector.from_sets(name, (analysis.R_z + Rg).compact(), (), isolation="at-mdf")   # (18a)


def roc_detectors(sc, analysis, opts, dist: str, hybrid_alphas=HYBRID_ALPHAS, kappas=BOUNDED_KAPPAS,
                  chi2_alphas=CHI2_ALPHAS) -> list[tuple[str, str, float, bool, object]]:
    """``(method, parameter, value, nominal, detector)`` for every threshold of every method."""
    out = []
    for a in sorted(set(hybrid_alphas) | {float(sc.alpha)}, reverse=True):
        out.append(("hybrid", "alpha", a, math.isclose(a, sc.alpha), hybrid_at(analysis, a, f"hybrid@{a:g}")))
    kap = check_kappa(opts.kappa)
    for k in sorted(set(kappas) | {kap}):
        # R_b(kappa), (8); the MDFs only at the nominal kappa (the comparison's analysis).
        Rb = (cached_bounded_analysis(sc, k).R if math.isclose(k, kap) else
              bounded_only_set(sc.model, sc.alpha, k, sc.mrpi_rtol, sc.confidence_set))
        out.append(("bounded", "kappa", k, math.isclose(k, kap),
                    SetDetector.from_sets(f"bounded@{k:g}", Rb, (), isolation="at-mdf")))
    mo = residual_moments(sc.model, None, CHI2_MATCHED_MODEL[dist])
    for a in sorted(set(chi2_alphas) | {float(sc.alpha)}, reverse=True):
        out.append(("chi2", "alpha", a, math.isclose(a, sc.alpha),
                    Chi2Detector.from_moments(f"chi2@{a:g}", mo.mean, mo.S, a, mo)))
    return out


def roc_sweep(sc, analysis, opts, runs: int = ROC_RUNS, methods=("hybrid", "bounded", "chi2"),
              healthy_runs: int = ROC_HEALTHY_RUNS, magnitudes=ROC_MAGNITUDES, **grids) -> pd.DataFrame:
    """The threshold sweep (module docstring) under ``opts.disturbances[0]``.

    One healthy simulation (seed key ``("roc", "healthy", dist)``) and, under a
    uniform or vertex disturbance in error mode, one set of ``runs`` runs of the
    healthy plan (``("roc", "faults", dist)``) of which each fault and magnitude basis
    is a shift (:func:`fdsim.simulation.engine.run_group`), otherwise one simulation
    per fault and basis (``("roc", label, basis, dist)``); every threshold of every
    method evaluated on the same residuals, at ``K`` alone (every threshold's detector
    is memoryless: the same counts there as at every step, far less work).
    """
    dist = opts.disturbances[0]
    specs = [s for s in roc_detectors(sc, analysis, opts, dist, **grids) if s[0] in methods]
    dets = [s[4] for s in specs]
    lvl = opts.level
    bnd = cached_bounded_analysis(sc, opts.kappa)
    bo = {f.label: f.mdf for f in bnd.faults}
    cases = [(f, basis, mag) for f in analysis.faults for basis, scale in magnitudes
             if math.isfinite(mag := bo.get(f.label, math.nan) if scale is None else scale * f.mdf) and mag > 0]

    def plan(fault):
        return _plan(sc, analysis, opts, dist, fault)

    def alone(fault, key, n, *, jobs, progress):
        return [run(plan(fault), dets, n, config_seed(opts.seed, *key), jobs, isolate=False, final_only=True)]

    def group(part, *, jobs, progress):
        return run_group(plan(None), [plan(FaultInjection(f.kind, f.index, mag)) for f, _, mag in part], dets, runs,
                         config_seed(opts.seed, "roc", "faults", dist), jobs, isolate=False, final_only=True,
                         with_base=False)[1]

    # The healthy runs and the faults' groups (or each fault alone) several at once.
    tasks = [functools.partial(alone, None, ("roc", "healthy", dist), healthy_runs)]
    if grouped_faults(opts.mode, dist):
        tasks += [functools.partial(group, part) for part in split_evenly(cases, opts.jobs)]
    else:
        tasks += [functools.partial(alone, FaultInjection(f.kind, f.index, mag), ("roc", f.label, basis, dist), runs)
                  for f, basis, mag in cases]
    healthy, *faulty = [{d.name: steady_rate(c[d.name], lvl) for d in dets}
                        for part in run_configs(tasks, opts.jobs) for c in part]
    rows = []
    for (f, basis, mag), det in zip(cases, faulty):
        for (m, par, val, nom, d) in specs:
            h, x = healthy[d.name], det[d.name]
            rows.append({"method": m, "parameter": par, "value": val, "nominal": nom, "disturbance": dist,
                         "fault": f.label, "kind": f.kind, "magnitude_basis": basis, "magnitude": mag,
                         "runs": runs, "healthy_runs": healthy_runs, "false_alarm_rate": h["rate"],
                         "false_alarm_ci_low": float(h["lo"]),
                         "false_alarm_ci_high": float(h["upper"]), "detection_rate": x["rate"],
                         "detection_ci_low": float(x["lo"]), "detection_ci_high": float(x["upper"])})
    return pd.DataFrame(rows, columns=list(ROC_COLUMNS))


def monotone(curve: pd.DataFrame, column: str, increasing_in_fa: bool = True) -> bool:
    """Whether ``column`` of one curve (one method, fault and basis) never
    decreases as the threshold loosens, within the intervals: sorted by the
    threshold's looseness (hybrid/chi-square: alpha up; bounded-only: kappa
    down), every later upper end is at least every earlier lower end."""
    c = curve.sort_values("value", ascending=curve["parameter"].iloc[0] != "kappa")
    lo = c[f"{column.replace('_rate', '')}_ci_low"].to_numpy()
    hi = c[f"{column.replace('_rate', '')}_ci_high"].to_numpy()
    return bool(all(hi[j] >= np.max(lo[:j + 1]) for j in range(len(c))))


#: A common false-alarm rate at which :func:`matched_table` always reads the curves.
MATCHED_RATE = 0.01


def matched_table(roc: pd.DataFrame, rates=None) -> pd.DataFrame:
    """Detection rate of each method at each common false-alarm rate in
    ``rates`` (default: the hybrid's measured nominal rate, :data:`MATCHED_RATE`
    and alpha), by linear interpolation in ``log10`` of the false-alarm rate
    along the curve; where thresholds tie at one false-alarm rate, the best
    detection rate among them.  NaN outside a curve's measured range (false-alarm
    rates of 0 are left out: they have no logarithm)."""
    cols = ["fault", "magnitude_basis", "false_alarm_rate", "method", "detection_rate"]
    if not len(roc):
        return pd.DataFrame(columns=cols)
    if rates is None:
        h = roc[(roc["method"] == "hybrid") & roc["nominal"]]
        alpha = roc.loc[(roc["method"] == "chi2") & roc["nominal"], "value"]
        rates = {MATCHED_RATE} | {float(v) for v in alpha.iloc[:1]}
        if len(h) and float(h["false_alarm_rate"].iloc[0]) > 0:
            rates.add(float(h["false_alarm_rate"].iloc[0]))
        rates = sorted(rates)
    rows = []
    for (fault, basis), g in roc.groupby(["fault", "magnitude_basis"], sort=False):
        for target in rates:
            for m, c in g.groupby("method", sort=False):
                c = c[c["false_alarm_rate"] > 0].groupby("false_alarm_rate")["detection_rate"].max()
                x, y = np.log10(c.index.to_numpy(dtype=float)), c.to_numpy(dtype=float)
                t = math.log10(target) if target > 0 else -math.inf
                v = float(np.interp(t, x, y)) if len(x) and x[0] <= t <= x[-1] else math.nan
                rows.append({"fault": fault, "magnitude_basis": basis, "false_alarm_rate": float(target),
                             "method": m, "detection_rate": v})
    return pd.DataFrame(rows, columns=cols)


# -------------------------------------------------------------- entry
def chi2_under_worst(false_alarm: pd.DataFrame, method: str = "chi2") -> dict | None:
    """The steady false-alarm rate of ``method`` under ``worst`` from the study's
    false-alarm table (columns ``method``, ``disturbance``, ``rate``, ``ci_low``, ``ci_high``, ``runs``)."""
    if false_alarm is None or not len(false_alarm):
        return None
    r = false_alarm[(false_alarm["method"] == method) & (false_alarm["disturbance"] == "worst")]
    if not len(r):
        return None
    r = r.iloc[0]
    return {"rate": float(r["rate"]), "ci_low": float(r["ci_low"]), "ci_high": float(r["ci_high"]),
            "runs": int(r["runs"]) if "runs" in r else None}


def run_fair(sc, analysis, opts, comparison, false_alarm: pd.DataFrame | None = None,
             fair_runs: int = FAIR_RUNS, roc_runs: int = ROC_RUNS) -> FairComparison:
    """The fair comparison of ``sc`` beside a finished
    :func:`fdsim.methods.paired.run_comparison` (``comparison``; its
    disturbance model and settings); ``false_alarm``: the study's false-alarm
    table, for the chi-square rate under ``worst``."""
    opts = replace(opts, kappa=check_kappa(opts.kappa), disturbances=(comparison.disturbance,))
    n = int(opts.runs)                    # a smaller study runs smaller sweeps (never larger than asked)
    table = fair_table(sc, analysis, opts, comparison.table, min(n, fair_runs))
    methods = tuple(m for m in ("hybrid", "bounded", "chi2") if m in set(comparison.table["method"]))
    roc = roc_sweep(sc, analysis, opts, min(n, roc_runs), methods, healthy_runs=min(n, ROC_HEALTHY_RUNS))
    return FairComparison(table, roc, comparison.disturbance, float(sc.alpha), float(opts.kappa), float(opts.level),
                          COMMON_FACTOR, bool(getattr(sc, "paper_claim", False)), chi2_under_worst(false_alarm))
