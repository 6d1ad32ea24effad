"""The figure of ``fdsim detect``: the logged residuals against the healthy set R,
in the style of the paper's Figs. 3 and 6 (the plane for two outputs; otherwise
one panel per output with the bounds of R's interval hull), alarms marked and
the first alarm annotated."""
from __future__ import annotations

import numpy as np
from matplotlib import rc_context
from matplotlib.figure import Figure

from fdsim.report.figures import MAX_HEIGHT, OKABE_ITO, STYLE, dimensionless, figure_width

__all__ = ["figure_detection", "caption_detection"]

#: At most this many residuals are drawn (evenly thinned, every alarm kept).
MAX_POINTS = 20_000


def _shown(detections):
    n = len(detections)
    keep = np.zeros(n, dtype=bool)
    keep[:: max(1, n // MAX_POINTS)] = True
    keep |= detections["alarm"].to_numpy(bool)
    return detections[keep]


def _label(i: int, units) -> str:
    u = units[i] if units is not None and i < len(units) and units[i] else ""
    return f"$r_{i + 1}$" + (f" [{u}]" if u else "")


def figure_detection(detections, R, title: str = "", burn_in: int = 0, *, units=None,
                     width: str | None = None) -> Figure:
    """Residuals of a log against ``R`` (a :class:`~fdsim.sets.zonotope.Zonotope`).

    ``title`` is not drawn: with :func:`caption_detection` it goes in the
    caption beside the figure.  ``units``: one per output, for the axis labels.
    ``width``: ``single`` or ``double`` (default: single for the plane of two
    outputs, double for the bands of more)."""
    d = _shown(detections)
    n_y = R.dim
    alarm = d["alarm"].to_numpy(bool)
    first = detections.loc[detections["alarm"], "k"]
    healthy, red = OKABE_ITO["blue"], OKABE_ITO["vermillion"]
    with rc_context(STYLE):
        if n_y == 2:
            fig = Figure(figsize=(figure_width(width or "single"), 3.3), layout="constrained")
            ax = fig.subplots()
            V = np.asarray(R.vertices_2d())
            V = np.vstack([V, V[:1]])
            ax.fill(V[:, 0], V[:, 1], color=healthy, alpha=0.15, lw=0)
            ax.plot(V[:, 0], V[:, 1], color=healthy, lw=1.0, label="healthy set R")
            ax.plot(d.loc[~alarm, "r1"], d.loc[~alarm, "r2"], ".", ms=2, color="0.35", label="residual")
            ax.plot(d.loc[alarm, "r1"], d.loc[alarm, "r2"], "x", ms=4, color=red, label="alarm")
            if len(first):
                k0 = int(first.iloc[0])
                row = detections[detections["k"] == k0].iloc[0]
                ax.plot(row["r1"], row["r2"], "o", ms=7, mfc="none", mec="black", mew=0.9)
                ax.annotate(f"first alarm, k = {k0}", (row["r1"], row["r2"]), xytext=(0.98, 0.04),
                            textcoords="axes fraction", ha="right", fontsize=7.5,
                            bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.6", "lw": 0.5},
                            arrowprops={"arrowstyle": "-", "color": "black", "lw": 0.6})
            ax.set_xlabel(_label(0, units))
            ax.set_ylabel(_label(1, units))
            ax.legend(loc="best", fontsize=7)
        else:
            fig = Figure(figsize=(figure_width(width or "double"), min(MAX_HEIGHT, 1.6 * n_y + 0.8)),
                         layout="constrained")
            axes = np.atleast_1d(fig.subplots(n_y, 1, sharex=True))
            lo, hi = R.interval_hull()
            k = d["k"].to_numpy()
            k0 = int(detections["k"].iloc[0])
            for i, ax in enumerate(axes):
                r = d[f"r{i + 1}"].to_numpy()
                ax.axhspan(lo[i], hi[i], color=healthy, alpha=0.12, lw=0, label="interval hull of R")
                ax.axhline(lo[i], color=healthy, lw=0.8)
                ax.axhline(hi[i], color=healthy, lw=0.8)
                if burn_in:
                    ax.axvspan(k0 - 0.5, k0 + burn_in - 0.5, color="0.85", lw=0, label="burn-in (no alarm)")
                ax.plot(k[~alarm], r[~alarm], ".", ms=1.5, color="0.35", label="residual")
                ax.plot(k[alarm], r[alarm], "x", ms=3, color=red, label="alarm")
                ax.set_ylabel(_label(i, units))
            if len(first):
                for ax in axes:
                    ax.axvline(int(first.iloc[0]), color=red, lw=0.8, ls="--")
            axes[0].set_title((f"first alarm at k = {int(first.iloc[0])} (dashed); " if len(first) else "")
                              + "R is not a box: an alarm can lie inside every band", fontsize=8)
            handles, labels = axes[0].get_legend_handles_labels()
            fig.legend(handles, labels, loc="outside lower center", fontsize=7, ncol=4, frameon=False)
            axes[-1].set_xlabel("step $k$")
            dimensionless(axes[-1].xaxis.label)
    return fig


def caption_detection(title: str = "", burn_in: int = 0) -> str:
    """The caption of :func:`figure_detection`."""
    text = (title.rstrip(".") + ". " if title else "") + ("Residuals of the log against the healthy set R, alarms "
                                                         "marked (x), the first alarm annotated.")
    return text + (f" No alarm in the burn-in, k <= {burn_in}." if burn_in else "")
