"""A validation study of one scenario: every configuration, every detector,
and the tables that say whether the guarantee of Theorem 5.2 holds.

Configurations (each with its own seed derived from the scenario seed and a
stable key, the same for every detector so that comparisons are paired):

* healthy runs under each bounded-disturbance model: the steady false-alarm
  rate at the evaluation step ``K`` against ``alpha``;
* each fault at its magnitude (by default 1 x its MDF) under each model: the
  steady detection rate at ``K``, the miss rate against ``alpha``, the delay and
  isolation-time distributions and the confusion matrix;
* a power curve: each fault over a range of magnitudes (in MDF units).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from fdsim._format import json_value
from fdsim.errors import SimulationError
from fdsim.io import write_csv, write_json
from fdsim.methods.compare import check_kappa, check_methods
from fdsim.methods.registry import DETECTOR_BUILDERS, build_detectors, hybrid_detector  # noqa: F401  (re-exported)
from fdsim.simulation.engine import DISTURBANCES, INITS, MODES, FaultInjection, config_seed, make_plan, run
from fdsim.stats import (clopper_pearson, delay_summary, isolation_summary, per_step_table, steady_rate,
                    worst_vertex)

#: The miss-rate verdict needs the noise-free residual at step K within this
#: relative distance of its steady value lambda f.
TRANSIENT_RTOL = 1e-3
ANY_ALARM_NOTE = ("fraction of runs with at least one alarm over the horizon; Theorem 5.2 bounds the "
                  "per-step rate, not this")


@dataclass(frozen=True)
class StudyOptions:
    runs: int
    steps: int
    seed: int
    onset: int = 10
    disturbances: tuple[str, ...] = DISTURBANCES
    init: str = "stationary"
    mode: str = "error"
    jobs: int = 2
    level: float = 0.99
    magnitudes: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0)
    power_runs: int | None = None
    power: bool = True
    magnitude_scale: float | None = None
    methods: tuple[str, ...] = ("hybrid",)
    kappa: float = 3.0

    def validate(self) -> "StudyOptions":
        if self.runs < 1:
            raise SimulationError(f"runs must be >= 1, got {self.runs}")
        if self.jobs < 1:
            raise SimulationError(f"jobs must be >= 1, got {self.jobs}")
        if self.steps <= self.onset:
            raise SimulationError(f"steps must be after the fault onset ({self.onset}), got {self.steps}")
        for d in self.disturbances:
            if d not in DISTURBANCES:
                raise SimulationError(f"disturbance must be one of {', '.join(DISTURBANCES)}, got {d!r}")
        if self.init not in INITS:
            raise SimulationError(f"init must be one of {', '.join(INITS)}, got {self.init!r}")
        if self.mode not in MODES:
            raise SimulationError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.magnitude_scale is not None and not (math.isfinite(self.magnitude_scale) and self.magnitude_scale >= 0):
            raise SimulationError(f"magnitude must be finite and >= 0, got {self.magnitude_scale}")
        for m in self.magnitudes:
            if not (math.isfinite(m) and m >= 0):
                raise SimulationError(f"magnitudes must be finite and >= 0, got {m}")

        check_kappa(self.kappa)
        check_methods(self.methods, ("hybrid", *DETECTOR_BUILDERS))
        return self


def options_from_scenario(sc, **overrides) -> StudyOptions:
    s = sc.simulation
    base = StudyOptions(runs=s.runs, steps=s.steps, seed=s.seed, onset=s.onset, disturbances=s.disturbance,
                        init=s.init, mode=s.mode, jobs=s.jobs, level=s.level, magnitudes=s.magnitudes,
                        methods=sc.comparison.methods, kappa=sc.comparison.kappa)
    return replace(base, **{k: v for k, v in overrides.items() if v is not None}).validate()


def fault_transient(model, fault: FaultInjection, steps: int, onset: int, direction: np.ndarray) -> float:
    """Relative distance of the noise-free faulty residual at step K from its steady
    value ``lambda f``: how far from steady state the evaluation step is."""
    col = model.fault_column(fault.kind, fault.index)
    fe, fr = (col, 0 * direction) if fault.kind == "actuator" else (-model.L @ col, col)
    e = np.zeros(model.n_x)
    r = np.zeros(model.n_y)
    for k in range(steps):
        on = k >= onset
        r = model.C @ e + (fr if on else 0)
        e = model.A_cl @ e + (fe if on else 0)
    nrm = np.linalg.norm(direction)
    return float(np.linalg.norm(r - direction) / nrm) if nrm > 0 else 0.0


@dataclass
class StudyResult:
    scenario: str
    alpha: float
    options: StudyOptions
    per_step: pd.DataFrame
    false_alarm: pd.DataFrame
    detection: pd.DataFrame
    confusion: pd.DataFrame
    power: pd.DataFrame
    worst_vertices: list = field(default_factory=list)
    skipped_faults: list = field(default_factory=list)
    timing: dict = field(default_factory=dict)

    def summary(self) -> dict:
        fa = [{k: _py(r[k]) for k in ("method", "disturbance", "rate", "lo", "upper", "alpha", "holds",
                                      "guaranteed", "vs_alpha", "runs", "any_alarm_fraction")}
              for _, r in self.false_alarm.iterrows()]
        faults = [{k: _py(r[k]) for k in ("method", "disturbance", "kind", "index", "fault", "magnitude",
                                          "magnitude_mdf", "steady_detection_rate", "miss_rate", "miss_upper",
                                          "miss_holds", "median_delay", "mean_delay", "never_detected_fraction",
                                          "median_isolation_delay")} for _, r in self.detection.iterrows()]
        o = self.options
        return {"scenario": self.scenario, "alpha": self.alpha, "runs": o.runs, "steps": o.steps, "seed": o.seed,
                "onset": o.onset, "init": o.init, "mode": o.mode, "level": o.level,
                "evaluation_step": o.steps, "false_alarm": fa, "any_alarm_note": ANY_ALARM_NOTE,
                "faults": faults, "worst_vertex": self.worst_vertices,
                "skipped_faults": self.skipped_faults}

    def write(self, out_dir) -> list:
        """Write every table (each atomically); returns the paths written."""
        files = {"per_step.csv": self.per_step, "false_alarm.csv": self.false_alarm,
                 "detection.csv": self.detection, "confusion.csv": self.confusion, "power.csv": self.power}
        paths = []
        for name, frame in files.items():
            write_csv(out_dir / name, frame)
            paths.append(out_dir / name)
        write_json(out_dir / "summary.json", self.summary())
        paths.append(out_dir / "summary.json")
        return paths


_py = json_value


def run_study(sc, analysis, opts: StudyOptions, progress=None, detectors=None) -> StudyResult:
    """Run every configuration of a study.  ``progress(label, done, total)``."""
    model = sc.model
    dets = detectors if detectors is not None else build_detectors(sc, analysis, opts)
    level, alpha = opts.level, sc.alpha
    feedback = model.K
    u_ref = None if sc.simulation.u_ref is None else np.array(sc.simulation.u_ref)
    steps_frames, fa_rows, det_rows, conf_rows, pow_rows, worst, skipped = [], [], [], [], [], [], []

    def simulate(label, fault, disturbance, runs, key, isolate=True):
        plan = make_plan(model, analysis, steps=opts.steps, onset=opts.onset, disturbance=disturbance,
                         init=opts.init, mode=opts.mode, fault=fault, feedback=feedback, u_ref=u_ref)
        cb = (lambda done: progress(label, done, runs)) if progress else None
        return plan, run(plan, dets, runs, config_seed(opts.seed, *key), opts.jobs, cb, isolate)

    for dist in opts.disturbances:
        plan, res = simulate(f"healthy/{dist}", None, dist, opts.runs, ("healthy", dist))
        for d in dets:
            c = res[d.name]
            st = steady_rate(c, level)
            steps_frames.append(per_step_table(c, level, opts.onset, method=d.name, disturbance=dist,
                                               fault="none", magnitude=0.0))
            wv = worst_vertex(c, plan.worst_directions, level)
            # Under the adversary the guarantee is for every target vertex: the verdict
            # also needs the worst group of vertices (Bonferroni-adjusted) below alpha.
            holds = bool(st["upper"] <= alpha) and (wv is None or wv["upper"] <= alpha)
            fa_rows.append({"method": d.name, "disturbance": dist, **st, "alpha": alpha,
                            "holds": holds,
                            "worst_group_rate": None if wv is None else wv["rate"],
                            "worst_group_upper": None if wv is None else wv["upper"],
                            # Only the hybrid method guarantees rate <= alpha (Theorem 5.2); for the
                            # others the interval is compared with alpha and no guarantee is implied.
                            "guaranteed": d.name == "hybrid", "vs_alpha": vs_alpha(st, alpha),
                            "any_alarm_fraction": float(c.first_alarm[:-1].sum() / c.runs),
                            "any_alarm_note": ANY_ALARM_NOTE})
            conf_rows.append(_confusion_row(d, c, "healthy", dist, 0.0))
            if wv is not None:
                worst.append({"method": d.name, **wv})

    mdfs = {(f.kind, f.index): f for f in analysis.faults}
    for spec in sc.all_faults():
        m = mdfs[(spec.kind, spec.index)]
        mag_mdf = spec.magnitude if opts.magnitude_scale is None else opts.magnitude_scale
        if spec.unit == "mdf" or opts.magnitude_scale is not None:
            if not m.simulable:
                skipped.append({"fault": spec.label, "mdf": _py(m.mdf), "method": m.method,
                                "reason": "MDF infinite: the fault does not move the steady residual"
                                if m.method == "none" else "MDF degenerate (flat R)"})
                continue
            mag = mag_mdf * m.mdf
        else:
            mag = spec.magnitude
            mag_mdf = mag / m.mdf if m.simulable else math.nan
        fault = FaultInjection(spec.kind, spec.index, mag)
        transient = fault_transient(model, FaultInjection(spec.kind, spec.index, 1.0), opts.steps, opts.onset,
                                    m.direction)
        for dist in opts.disturbances:
            _, res = simulate(f"{spec.label}/{dist}", fault, dist, opts.runs, ("fault", spec.label, mag, dist))
            for d in dets:
                c = res[d.name]
                st = steady_rate(c, level)
                miss = c.runs - st["alarms"]
                lo, hi = clopper_pearson(miss, c.runs, level)
                steps_frames.append(per_step_table(c, level, opts.onset, method=d.name, disturbance=dist,
                                                   fault=spec.label, magnitude=mag))
                det_rows.append({
                    "method": d.name, "disturbance": dist, "fault": spec.label, "kind": spec.kind,
                    "index": spec.index, "magnitude": mag, "magnitude_mdf": mag_mdf,
                    "steady_detection_rate": st["rate"], "detection_lo": st["lo"], "detection_hi": st["upper"],
                    "miss_rate": miss / c.runs, "miss_upper": hi, "alpha": alpha,
                    # magnitude_mdf is in units of the hybrid MDF: the miss bound applies to hybrid only.
                    # Not judged when the evaluation step is still in the fault's transient.
                    "miss_holds": bool(hi <= alpha) if (mag_mdf >= 1.0 and d.name == "hybrid"
                                                        and transient <= TRANSIENT_RTOL) else None,
                    "pre_onset_alarm_fraction": c.pre_onset_alarm_runs / c.runs,
                    "transient_at_K": transient, **delay_summary(c, opts.onset), **isolation_summary(c),
                    "runs": c.runs,
                })
                conf_rows.append(_confusion_row(d, c, spec.label, dist, mag))

    if opts.power and opts.magnitudes:
        dist = opts.disturbances[0]
        runs = opts.power_runs or max(1, opts.runs // 4)
        for spec in sc.all_faults():
            m = mdfs[(spec.kind, spec.index)]
            if not m.simulable:
                continue
            for mm in opts.magnitudes:
                fault = FaultInjection(spec.kind, spec.index, mm * m.mdf)
                _, res = simulate(f"power {spec.label} x{mm:g}", fault, dist, runs,
                                  ("power", spec.label, mm, dist), isolate=False)
                for d in dets:
                    c = res[d.name]
                    st = steady_rate(c, level)
                    pow_rows.append({"method": d.name, "disturbance": dist, "fault": spec.label,
                                     "magnitude_mdf": mm, "magnitude": mm * m.mdf, "detection_rate": st["rate"],
                                     "lo": st["lo"], "hi": st["upper"], "runs": c.runs})
    return StudyResult(sc.name, alpha, opts, pd.concat(steps_frames, ignore_index=True),
                       pd.DataFrame(fa_rows), pd.DataFrame(det_rows), pd.DataFrame(conf_rows),
                       pd.DataFrame(pow_rows), worst, skipped)


def vs_alpha(st: dict, alpha: float) -> str:
    """The rate against ``alpha``: ``below`` (interval under alpha), ``consistent``
    (interval contains alpha) or ``above`` (interval over alpha)."""
    if st["upper"] < alpha:
        return "below"
    if st["lo"] > alpha:
        return "above"
    return "consistent"


def _confusion_row(det, c, truth: str, dist: str, mag: float) -> dict:
    row = {"method": det.name, "disturbance": dist, "true": truth, "magnitude": mag, "runs": c.runs}
    for lab, cnt in zip(det.labels, c.final_decision):
        row[f"decided_{lab}"] = int(cnt)
    return row
