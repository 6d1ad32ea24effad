"""Figures of the fair comparison (Section 6.2, Fig. 8): the healthy sets ``R``
and ``R_b`` overlaid, the MDF and detection delay of each method per fault,
and the detection rate against the false-alarm rate of each method
(:mod:`fdsim.methods.fair`).  Plotting only; the numbers come from the tables."""
from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import NullFormatter

from fdsim.report.figures import (MAX_HEIGHT, METHOD_COLORS, _fault_symbol, dimensionless, figure_width, plot_zonotope,
                                  projector)

_NAMES = {"hybrid": "hybrid", "bounded": "bounded-only", "chi2": r"$\chi^2$"}
_BASIS_STYLE = {"half_hybrid_mdf": "-", "hybrid_mdf": "--"}
_BASIS_NAME = {"half_hybrid_mdf": "0.5 x hybrid MDF", "hybrid_mdf": "1 x hybrid MDF"}
FONT = 7.5                      # every text >= 7 pt


def _unit(units, j: int) -> str:
    u = units[j] if units is not None and j < len(units) else ""
    return f" [{u}]" if u else " [output units]"


def figure_sets(analysis, bounded, units=None, width: str = "double") -> Figure:
    """Left: ``R = R_z + R_g`` (18a) of the hybrid method over the bounded-only
    ``R_b``, with ``R_z`` (8) dotted.  Right: the difference sets
    ``R + (-R)`` and ``R_b + (-R_b)`` with each fault's boundary points
    ``lambda_i f_i*`` (filled) and ``lambda_i f_i,b*`` (open): the MDF is where the
    fault's shift leaves the difference set (Theorem 5.3).  2-D projections
    onto (r1, r2) when ``n_y > 2``.  ``single`` width: the panels stacked."""
    W, stacked = figure_width(width), width == "single"
    n_y = analysis.R.dim
    pair = (0, 1)
    P = projector(n_y, pair)
    # Equal scales on both axes (the sets' true shapes), the axes fitted to the data, the
    # figure as tall as the data's aspect asks (within a text block).
    boxes = [_data_box(P @ bounded.R), _data_box(P @ (bounded.R + (-bounded.R)))]
    aspect = max((hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-300) for lo, hi in boxes)
    panel = max(2.6, (1.0 if stacked else 0.5) * W * 0.8 * aspect)
    # stacked: two panels over a one-column key; side by side: one row over a two-column key
    height = min(MAX_HEIGHT - 2.0, 2 * panel + 0.3) + 2.0 if stacked else min(MAX_HEIGHT - 5.4, panel) + 1.3
    fig = Figure(figsize=(W, height), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1) if stacked else fig.subplots(1, 2)
    plot_zonotope(P @ bounded.R, ax1, color=METHOD_COLORS["bounded"], alpha=0.25, zorder=1)
    plot_zonotope(P @ analysis.R, ax1, color=METHOD_COLORS["hybrid"], alpha=0.35, zorder=2)
    plot_zonotope(P @ analysis.R_z, ax1, color="#555555", alpha=0.0, zorder=3, linestyle=":")
    plot_zonotope(P @ (bounded.R + (-bounded.R)), ax2, color=METHOD_COLORS["bounded"], alpha=0.25, zorder=1)
    plot_zonotope(P @ (analysis.R + (-analysis.R)), ax2, color=METHOD_COLORS["hybrid"], alpha=0.35, zorder=2)
    bo = {f.label: f for f in bounded.faults}
    points = {}
    for f in analysis.faults:
        if not (math.isfinite(f.mdf) and f.label in bo and math.isfinite(bo[f.label].mdf)):
            continue
        h, b = P @ (f.direction * f.mdf), P @ (bo[f.label].direction * bo[f.label].mdf)
        ax2.plot([0, b[0]], [0, b[1]], color="#555555", linewidth=0.5, zorder=3)
        ax2.plot(*h, "o", color=METHOD_COLORS["hybrid"], markersize=4, zorder=4)
        ax2.plot(*b, "o", color=METHOD_COLORS["bounded"], markerfacecolor="white", markersize=4, zorder=4)
        points[f.label] = b
    for label, (b, angle) in zip(points, zip(points.values(), label_angles(list(points.values())))):
        c, s_ = math.cos(angle), math.sin(angle)
        ax2.annotate(f"${_fault_symbol(label)}$", b, textcoords="offset points", xytext=(9 * c, 9 * s_),
                     fontsize=FONT, ha="left" if c > 0.5 else "right" if c < -0.5 else "center",
                     va="bottom" if s_ > 0.5 else "top" if s_ < -0.5 else "center")
    note = " (projection)" if n_y > 2 else ""
    for ax, what, (lo, hi) in ((ax1, "r", boxes[0]), (ax2, r"\Delta r", boxes[1])):
        pad = np.full(2, 0.1 * float(np.max(hi - lo)))         # the same in both directions (equal scales)
        ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
        ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"${what}_{pair[0] + 1}$" + _unit(units, pair[0]) + note, fontsize=FONT)
        ax.set_ylabel(f"${what}_{pair[1] + 1}$" + _unit(units, pair[1]), fontsize=FONT)
        ax.tick_params(labelsize=7)
        ax.grid(True, linewidth=0.4, alpha=0.35)
    handles = [Patch(facecolor=METHOD_COLORS["bounded"], alpha=0.4, edgecolor=METHOD_COLORS["bounded"],
                     label=(rf"bounded-only $\mathbf{{R}}_b$ ($\kappa$ = {bounded.kappa:g}) and "
                            r"$\mathbf{R}_b \oplus (-\mathbf{R}_b)$")),
               Patch(facecolor=METHOD_COLORS["hybrid"], alpha=0.5, edgecolor=METHOD_COLORS["hybrid"],
                     label=(rf"hybrid $\mathbf{{R}} = \mathbf{{R}}_z \oplus \mathbf{{R}}_g$ ($\alpha$ = "
                            rf"{analysis.alpha:g}) and $\mathbf{{R}} \oplus (-\mathbf{{R}})$")),
               Line2D([], [], color="#555555", linestyle=":", label=r"bounded part $\mathbf{R}_z$"),
               Line2D([], [], color=METHOD_COLORS["hybrid"], marker="o", linestyle="none",
                      label=r"$\lambda_i f_i^*$ (hybrid MDF)"),
               Line2D([], [], color=METHOD_COLORS["bounded"], marker="o", markerfacecolor="white", linestyle="none",
                      label=r"$\lambda_i f_{i,b}^*$ (bounded-only MDF)")]
    fig.legend(handles=handles, fontsize=7, loc="outside lower center", ncol=1 if stacked else 2)
    return fig


def _data_box(Z):
    """The bounding box ``(lower corner, upper corner)`` of a 2-D zonotope."""
    c, G = np.asarray(Z.center, dtype=float), np.asarray(Z.generators, dtype=float)
    r = np.abs(G).sum(axis=1)
    return c - r, c + r


#: The smallest angle between two labels of points in nearly the same direction.
LABEL_SPREAD = math.radians(30)


def label_angles(points) -> list[float]:
    """The direction (radians) in which to write each point's label: outward from
    the origin, with labels of points in nearly the same direction spread at
    least :data:`LABEL_SPREAD` apart around their mean (the vehicle's s1 and s2
    point 10 degrees apart)."""
    angles = [math.atan2(float(p[1]), float(p[0])) for p in points]
    order = sorted(range(len(angles)), key=angles.__getitem__)
    out = list(angles)
    j = 0
    while j < len(order):
        group = [order[j]]
        while j + len(group) < len(order) and out[order[j + len(group)]] - out[group[-1]] < LABEL_SPREAD:
            group.append(order[j + len(group)])
        if len(group) > 1:
            mid = sum(angles[i] for i in group) / len(group)
            for n, i in enumerate(group):
                out[i] = mid + (n - (len(group) - 1) / 2) * LABEL_SPREAD
        j += len(group)
    return out


def figure_mdf_delay(fair_table, faults, width: str = "double") -> Figure:
    """Fig. 8 style: each fault's MDF per set-based method (log scale) and the
    mean detection delay of each method at its own MDF (chi-square at the hybrid MDF).
    ``single`` width: the panels stacked."""
    W, stacked = figure_width(width), width == "single"
    t = fair_table[fair_table["magnitude_basis"] != "common"]
    labels = [f.label for f in faults]
    fig = Figure(figsize=(W, 5.0 if stacked else 2.8), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1) if stacked else fig.subplots(1, 2)
    x = np.arange(len(labels))
    methods = [m for m in ("hybrid", "bounded", "chi2") if m in set(t["method"])]
    w = 0.8 / max(len(methods), 1)
    for j, m in enumerate(methods):
        g = t[t["method"] == m].set_index("fault")
        off = (j - (len(methods) - 1) / 2) * w
        if m != "chi2":
            mdf = [float(g.loc[lab, "method_mdf"]) if lab in g.index else math.nan for lab in labels]
            ax1.bar(x + off, mdf, w, color=METHOD_COLORS[m], label=_NAMES[m])
        d = [float(g.loc[lab, "mean_detection_delay"]) if lab in g.index else math.nan for lab in labels]
        ax2.bar(x + off, d, w, color=METHOD_COLORS[m],
                label=_NAMES[m] + (" (no MDF: at the hybrid MDF)" if m == "chi2" else ""))
    vals = t.loc[t["method"] != "chi2", "method_mdf"].astype(float)
    vals = vals[np.isfinite(vals) & (vals > 0)]
    if len(vals) and vals.max() / vals.min() > 20:
        ax1.set_yscale("log")
        ax1.yaxis.set_minor_formatter(NullFormatter())
    ax1.set_ylabel("MDF [fault units]", fontsize=FONT)
    ax2.set_ylabel("mean delay at own MDF [steps]", fontsize=FONT)
    for ax in (ax1, ax2):
        ax.set_xticks(x)
        ax.set_xticklabels([f"${_fault_symbol(lab)}$" for lab in labels], fontsize=FONT)
        ax.set_xlabel("fault", fontsize=FONT)
        dimensionless(ax.xaxis.label)
        ax.tick_params(labelsize=7)
        ax.grid(True, axis="y", linewidth=0.4, alpha=0.35)
    handles, names = ax2.get_legend_handles_labels()
    fig.legend(handles, names, fontsize=7, loc="outside lower center", ncol=1 if stacked else len(names))
    return fig


def figure_roc(roc, faults, alpha: float, width: str = "double") -> Figure:
    """Detection rate at k = K against the steady false-alarm rate (log axis) of
    every threshold, one curve per method, one panel per fault: solid at 0.5 x
    the hybrid MDF, dashed at 1 x; the nominal threshold of each method marked.
    Points with no false alarm in the healthy runs cannot sit on a log axis and
    are left out.  ``single`` width: at most two panels a row."""
    W, single = figure_width(width), width == "single"
    labels = [f.label for f in faults if f.label in set(roc["fault"])]
    n = len(labels)
    ncols = min(2 if single else 3, n) if n not in (2, 4) else 2
    nrows = max(1, math.ceil(n / ncols))
    fig = Figure(figsize=(W, min(MAX_HEIGHT, (1.9 if single else 2.2) * nrows + (1.3 if single else 0.5))),
                 layout="constrained")
    axes = list(fig.subplots(nrows, ncols, squeeze=False).ravel())
    for ax in axes[n:]:
        fig.delaxes(ax)
    lo = 0.5 / max(int(roc["healthy_runs"].max()), 1)
    for ax, lab in zip(axes, labels):
        g = roc[roc["fault"] == lab]
        for (m, basis), c in g.groupby(["method", "magnitude_basis"], sort=False):
            if basis not in _BASIS_STYLE:
                continue
            # in the order of the threshold, from the strictest to the loosest
            c = c[c["false_alarm_rate"] > 0].sort_values("value", ascending=m != "bounded")
            ax.plot(c["false_alarm_rate"], c["detection_rate"], _BASIS_STYLE[basis], color=METHOD_COLORS[m],
                    marker=".", markersize=3, linewidth=1.0)
            nom = c[c["nominal"]]
            ax.plot(nom["false_alarm_rate"], nom["detection_rate"], "o", color=METHOD_COLORS[m], markersize=4.5,
                    markerfacecolor="white")
        ax.axvline(alpha, color="#555555", linewidth=0.6, linestyle=":")
        ax.set_xscale("log")
        ax.set_xlim(lo, 1.0)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"${_fault_symbol(lab)}$", fontsize=FONT)
        # one column: the panels are half as wide, the labels on two lines
        ax.set_xlabel(("false-alarm rate\nat $k = K$ [per step]" if single else
                       "false-alarm rate at $k = K$ [per step]"), fontsize=FONT)
        ax.set_ylabel("detection rate\nat $k = K$" if single else "detection rate at $k = K$", fontsize=FONT)
        dimensionless(ax.yaxis.label)
        ax.tick_params(labelsize=7)
        ax.grid(True, linewidth=0.4, alpha=0.35)
    handles = [Line2D([], [], color=METHOD_COLORS[m], label=_NAMES[m]) for m in ("hybrid", "bounded", "chi2")
               if m in set(roc["method"])]
    handles += [Line2D([], [], color="black", linestyle=s, label=_BASIS_NAME[b]) for b, s in _BASIS_STYLE.items()]
    handles += [Line2D([], [], color="black", marker="o", markerfacecolor="white", linestyle="none",
                       label="nominal threshold"),
                Line2D([], [], color="#555555", linestyle=":", label=rf"$\alpha$ = {alpha:g}")]
    fig.legend(handles=handles, fontsize=7, loc="outside lower center", ncol=2 if single else 4)
    return fig


def draw_comparison_figures(sc, analysis, comparison, fig_dir, save, width: str = "double") -> list:
    """Draw the three figures of the fair comparison, ``width`` wide (``single`` or
    ``double``); ``save(fig, name, caption)`` writes one (the callback of
    :func:`fdsim.report.pipeline.draw_figures`'s kind).  Returns the names drawn."""
    fair = getattr(comparison, "fair", None)
    if comparison is None or fair is None:
        return []
    units = getattr(sc, "output_units", None)
    proj = " (2-D projections)" if analysis.R.dim > 2 else ""
    done = []
    save(figure_sets(analysis, comparison.bounded, units, width), "sets_hybrid_bounded",
         f"Left: the hybrid healthy set R = R_z + R_g over the bounded-only R_b (kappa = "
         f"{comparison.bounded.kappa:g}), R_z dotted; right: R + (-R) over R_b + (-R_b) with each fault's "
         f"boundary point at the hybrid (filled) and the bounded-only (open) MDF{proj}. R_b encloses every "
         f"Gaussian input in its +-kappa sigma box, so its difference set, and each MDF, is larger.")
    done.append("sets_hybrid_bounded")
    if len(fair.table):
        save(figure_mdf_delay(fair.table, analysis.faults, width), "mdf_delay_by_method",
             "Fig. 8 style: each fault's MDF per set-based method (log scale), and the mean detection delay of "
             "each method with the fault at its own MDF (the chi-square test, which has no MDF, at the hybrid MDF).")
        done.append("mdf_delay_by_method")
    if len(fair.roc):
        save(figure_roc(fair.roc, analysis.faults, fair.alpha, width), "roc",
             f"Detection rate against false-alarm rate at k = K as each threshold is swept (hybrid alpha, "
             f"bounded-only kappa, chi-square alpha; common random numbers, `{fair.disturbance}` disturbances), "
             f"with each fault at 0.5 x (solid) and 1 x (dashed) its hybrid MDF; open circles: nominal thresholds; "
             f"points without a false alarm are not drawn.")
        done.append("roc")
    return done
