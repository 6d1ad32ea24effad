"""The mission-level trade-off: P(any false alarm within T) and the MDF against T.

For each window length ``T`` of a grid, the sets of :func:`fdsim.mission` (per-step,
Bonferroni, horizon, persistence ``m``) are calibrated at the same ``beta``.  The
Gaussian bound on ``P(any false alarm within T)`` of each set is the any-exit rate
of its Gaussian box on a fresh Gaussian sample (a line); the simulated rates of the
full residual under ``uniform`` and the window adversary ``worst``, from the study's
mission check (:func:`fdsim.study.mission.run_mission`), are points with their
Clopper-Pearson intervals.  The companion panel is the MDF of each set relative to
today's per-step MDF (the median over the faults: every fault scales alike).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pandas as pd
from matplotlib import rc_context
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from fdsim.model.config import config_from_kwargs
from fdsim.model.persistence import Persistence
from fdsim.report.figures import OKABE_ITO, STYLE, _figure, dimensionless
from fdsim.simulation.configs import run_configs
from fdsim.simulation.engine import config_seed
from fdsim.simulation.mission import mission, window_sample
from fdsim.stats import FINDING, clopper_pearson, finding_word
from fdsim.study.mission import run_mission

#: The window lengths of the figure, those simulated on the full residual, and the sizes
#: (sized so that the section adds seconds to ``fdsim reproduce``).
MISSION_TS = (10, 20, 50, 100, 200)
MISSION_SIM_TS = (20, 100)
MISSION_RUNS = 300
MISSION_SAMPLES = 10_000
MISSION_BETA = 0.05
MISSION_PERSISTENCE = (2, 3)
SET_COLORS = {"per_step": OKABE_ITO["vermillion"], "bonferroni": OKABE_ITO["orange"], "horizon": OKABE_ITO["blue"],
              "persistence_2": OKABE_ITO["green"], "persistence_3": OKABE_ITO["purple"]}
SET_LABELS = {"per_step": "per-step set (Thm 5.2)", "bonferroni": r"Bonferroni ($\alpha = \beta/T$)",
              "horizon": r"horizon set $\rho_T$", "persistence_2": "persistence m = 2",
              "persistence_3": "persistence m = 3"}
DIST_MARKERS = {"uniform": "o", "worst": "^"}
#: The size of the figure's legend texts, points (at least the 7 pt of a printed figure).
FONT = 7.5


@dataclass(frozen=True)
class MissionCurves:
    """The data of the figure: ``gaussian`` (one row per ``T`` and set: radius, Gaussian
    any-exit rate and interval, median MDF ratio), ``simulated`` (the rows of the
    mission check at :data:`MISSION_SIM_TS`) and ``table`` (the sets at ``T = 100``)."""

    beta: float
    gaussian: pd.DataFrame
    simulated: pd.DataFrame
    table: pd.DataFrame
    samples: int
    runs: int


def mission_curves(sc, analysis, *, Ts=MISSION_TS, sim_Ts=MISSION_SIM_TS, beta: float = MISSION_BETA,
                   persistence=MISSION_PERSISTENCE, samples: int = MISSION_SAMPLES, runs: int = MISSION_RUNS,
                   seed: int = 0, jobs: int = 2, level: float = 0.99) -> MissionCurves:
    """The curves of :func:`figure_mission` (module docstring)."""

    def one(T, *, jobs, progress):
        """The Gaussian rows, the simulated rows and the table rows of horizon ``T``."""
        g_rows, s_rows, table = [], [], []
        ms = tuple(p for p in (Persistence.of(m) for m in persistence) if p.n <= T)
        mi = mission(analysis.model, T, beta, ms, seed=seed, samples=samples, analysis=analysis, jobs=jobs)
        base = np.array([f.mdf for f in mi.sets["per_step"].faults if f.simulable])
        # One fresh Gaussian sample per T (independent of the calibration's) for every set.
        fresh = window_sample(analysis.model, analysis.gaussian, T, samples, config_seed(seed, "mission-figure", T),
                              (Persistence(), *ms), jobs)
        for name, an in mi.sets.items():
            m = mi.rule(name)
            k, n = int(np.count_nonzero(fresh[m] > mi.radius(name))), samples
            lo, hi = clopper_pearson(k, n, level)
            ratio = np.array([f.mdf for f in an.faults if f.simulable]) / base
            g_rows.append({"T": T, "set": name, "radius": mi.radius(name), "gaussian_rate": k / n,
                           "gaussian_ci_low": lo, "gaussian_ci_high": hi, "mdf_ratio": float(np.median(ratio))})
        if T in sim_Ts:
            cfg = config_from_kwargs(runs=runs, horizon=T, beta=beta, seed=seed, jobs=jobs, level=level,
                                     disturbances=("uniform", "worst"))
            rows = run_mission(sc, analysis, cfg, mi=mi, faults=False).rows
            s_rows += rows
            if T == 100:
                for r in rows:
                    an = mi.sets[r["set"]]
                    g = next(x for x in g_rows if x["T"] == T and x["set"] == r["set"])
                    table.append({**r, "gaussian_rate": g["gaussian_rate"],
                                  **{f"mdf_{f.label}": f.mdf for f in an.faults}})
        return g_rows, s_rows, table

    # The horizons are independent (each its own seeds): several at once (fdsim.simulation.configs).
    parts = run_configs([functools.partial(one, T) for T in Ts], jobs)
    g_rows, s_rows, table = ([row for part in parts for row in part[i]] for i in range(3))
    return MissionCurves(beta, pd.DataFrame(g_rows), pd.DataFrame(s_rows), pd.DataFrame(table), samples, runs)


def figure_mission(curves: MissionCurves, width: str = "double") -> Figure:
    """Left (top at ``width = "single"``): ``P(any false alarm within T)`` against
    ``T`` (Gaussian bound as lines, simulated rates as points with intervals);
    right (below): MDF / per-step MDF against ``T``.  ``width``: ``single`` (3.5 in,
    the panels stacked) or ``double`` (7 in); every text at least 7 pt."""
    single = width == "single"
    with rc_context(STYLE):
        fig = _figure(width, 7.2 if single else 3.9)
        ax, bx = fig.subplots(2, 1) if single else fig.subplots(1, 2)
        g, s = curves.gaussian, curves.simulated
        names = list(dict.fromkeys(g["set"]))
        offsets = {n: 1.0 + 0.035 * (i - (len(names) - 1) / 2) for i, n in enumerate(names)}
        for name in names:
            d = g[g["set"] == name]
            col = SET_COLORS.get(name, OKABE_ITO["black"])
            # Bonferroni dashed and on top: on a nearly white residual the horizon set is the Bonferroni set.
            ls, z = ("--", 3) if name == "bonferroni" else ("-", 2)
            ax.plot(d["T"], d["gaussian_rate"], ls=ls, color=col, lw=1.2, zorder=z, label=SET_LABELS.get(name, name))
            bx.plot(d["T"], d["mdf_ratio"], ls=ls, marker="o", color=col, ms=3, lw=1.2, zorder=z,
                    label=SET_LABELS.get(name, name))
            for dist, mk in DIST_MARKERS.items():
                p = s[(s["set"] == name) & (s["disturbance"] == dist)] if len(s) else s
                if len(p) == 0:
                    continue
                x = p["T"].to_numpy() * offsets[name] * (1.06 if dist == "worst" else 0.94)
                y = p["rate"].to_numpy()
                err = np.vstack([y - p["ci_low"].to_numpy(), p["ci_high"].to_numpy() - y])
                ax.errorbar(x, y, yerr=err, fmt=mk, color=col, ms=3.5, lw=0.8, capsize=1.5,
                            mfc=col if dist == "uniform" else "white")
        ax.axhline(curves.beta, color=OKABE_ITO["black"], ls="--", lw=0.8)
        ax.annotate(rf"$\beta$ = {curves.beta:g}", (g["T"].min(), curves.beta), textcoords="offset points",
                    xytext=(2, 3), fontsize=FONT)
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.set_ylim(0, 1.0)
        ax.set_ylabel("P(any false alarm within $T$)")
        bx.set_xscale("log")
        bx.set_ylabel("MDF / per-step MDF (median over the faults)")
        for a in (ax, bx):
            a.set_xlabel("window length $T$ [steps]")
            a.grid(True, which="major")
            dimensionless(a.yaxis.label)
        # Marker key: the disturbance models of the simulated points.
        keys = [Line2D([], [], color="0.3", marker="o", ls="none", ms=3.5,
                       label=f"simulated, uniform ({curves.runs} runs)"),
                Line2D([], [], color="0.3", marker="^", mfc="white", ls="none", ms=3.5,
                       label=f"simulated, worst ({curves.runs} runs per period)"),
                Line2D([], [], color="0.3", ls="-", label=f"Gaussian bound ({curves.samples} paths)")]
        # One key below the panels: the sets (their colours in both panels; the MDF ratio is the
        # median over the faults), then the markers and lines of the P panel.
        sets, _ = bx.get_legend_handles_labels()
        fig.legend(handles=[*sets, *keys], loc="outside lower center", ncols=1 if single else 3, fontsize=FONT)
    return fig


def mission_table(curves: MissionCurves, faults) -> str:
    """The Markdown table of the sets at ``T = 100``: radius, Gaussian bound, simulated
    any-alarm rates with their verdicts, ARL0 and the MDFs."""
    t = curves.table
    if t.empty:
        return ""
    head = ["set", "radius", "Gaussian bound", "uniform: rate [CI]", "worst: rate [CI]", "verdict (worst)",
            "ARL0 (worst) [CI]", *[f"MDF {f}" for f in faults]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in dict.fromkeys(t["set"]):
        u = t[(t["set"] == name) & (t["disturbance"] == "uniform")].iloc[0]
        w = t[(t["set"] == name) & (t["disturbance"] == "worst")].iloc[0]
        verdict = w["verdict"] if w["guaranteed"] else f"{finding_word(w['verdict'], 'beta')} ({FINDING})"
        arl = (f"{w['arl0']:.3g} [{w['arl0_ci_low']:.3g}, {w['arl0_ci_high']:.3g}]" if np.isfinite(w["arl0"])
               else f"> {w['arl0_ci_low']:.3g} (no alarm)")
        cells = [name, f"{w['radius']:.4f}", f"{w['gaussian_rate']:.4f}",
                 f"{u['rate']:.4f} [{u['ci_low']:.4f}, {u['ci_high']:.4f}]",
                 f"{w['rate']:.4f} [{w['ci_low']:.4f}, {w['ci_high']:.4f}]", verdict, arl,
                 *[f"{w[f'mdf_{f}']:.4g}" for f in faults]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
