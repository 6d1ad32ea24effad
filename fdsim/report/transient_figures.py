"""Figures of the transient stage and of the gain design, from their tables.

* :func:`plot_delay_mdf` / :func:`figure_delay_mdf`: ``MDF_d`` against ``d``
  (the ``mdf_delay.csv`` frame of :meth:`fdsim.analysis.transient.DelayMDFTable.to_frame`),
  one line per fault, with its steady MDF as a dashed line of the same colour.
* :func:`plot_tradeoff` / :func:`figure_tradeoff`: the gain-design trade-off
  (the frame of :func:`fdsim.analysis.design.tradeoff`): steady MDF ratio and
  delay-MDF ratio against the bound on ``rho(A - L C)``.

Axes-level functions take ``ax=None`` and return what they drew; the colours and
style are those of :mod:`fdsim.report.figures`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from matplotlib import rc_context
from matplotlib.figure import Figure

from fdsim.report.figures import FAULT_COLORS, STYLE, WIDTH

__all__ = ["DelayArtists", "plot_delay_mdf", "figure_delay_mdf", "plot_tradeoff", "figure_tradeoff"]


@dataclass
class DelayArtists:
    """Lines drawn per fault label: the MDF_d curve and the steady level."""

    curves: dict = field(default_factory=dict)
    steady: dict = field(default_factory=dict)


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt  # deferred: matplotlib.pyplot picks its backend on first use

        ax = plt.gca()
    return ax


def plot_delay_mdf(frame: pd.DataFrame, ax=None, faults=None, relative: bool = False,
                   legend: bool = True) -> DelayArtists:
    """MDF_d against d for each fault (``relative``: divided by the steady MDF).
    Infinite values (the fault not yet in the residual) are left out."""
    ax = _axes(ax)
    out = DelayArtists()
    labels = list(dict.fromkeys(frame["fault"])) if faults is None else list(faults)
    for j, lab in enumerate(labels):
        sub = frame[frame["fault"] == lab].sort_values("d")
        y = sub["mdf_d"].to_numpy(float)
        steady = float(sub["steady_mdf"].iloc[0])
        if relative:
            y = y / steady
        keep = np.isfinite(y)
        colour = FAULT_COLORS[j % len(FAULT_COLORS)]
        marker = "o-" if len(sub) <= 40 else "-"
        (line,) = ax.plot(sub["d"].to_numpy()[keep], y[keep], marker, ms=2.5, color=colour, label=lab)
        out.curves[lab] = line
        out.steady[lab] = ax.axhline(1.0 if relative else steady, color=colour, ls="--", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("steps since the onset, d = k - onset")
    ax.set_ylabel("MDF_d / steady MDF" if relative else "MDF_d")
    ax.grid(True, which="both")
    if legend:
        ax.legend(ncol=2)
    return out


def figure_delay_mdf(frame: pd.DataFrame, title: str = "") -> Figure:
    """Absolute and relative MDF_d curves side by side."""
    with rc_context(STYLE):
        fig = Figure(figsize=(WIDTH, 2.8), layout="constrained")
        a, b = fig.subplots(1, 2)
        plot_delay_mdf(frame, ax=a)
        plot_delay_mdf(frame, ax=b, relative=True, legend=False)
        sets = frame["sets"].iloc[0] if len(frame) else ""
        a.set_title("MDF within d steps (dashed: steady MDF)")
        b.set_title(f"relative to the steady MDF ({sets} sets)")
        if title:
            fig.suptitle(title)
    return fig


def plot_tradeoff(frame: pd.DataFrame, ax=None, delay: int | None = None) -> dict:
    """Per fault: the steady MDF ratio (``delay=None``) or the MDF_d ratio at
    ``delay`` against the bound on rho; returns the lines by fault label."""
    ax = _axes(ax)
    col = "mdf_ratio" if delay is None else f"mdf_d{delay}_ratio"
    lines = {}
    for j, lab in enumerate(dict.fromkeys(frame["fault"])):
        sub = frame[frame["fault"] == lab].sort_values("rho_max")
        (lines[lab],) = ax.plot(sub["rho_max"], sub[col], "o-", ms=3, color=FAULT_COLORS[j % len(FAULT_COLORS)],
                                label=lab)
    ax.axhline(1.0, color="0.4", lw=0.8, ls=":")
    ax.set_xlabel("bound on rho(A - LC)")
    ax.set_ylabel("steady MDF / MDF(L0)" if delay is None else f"MDF_d / MDF_d(L0), d = {delay}")
    ax.set_yscale("log")
    ax.grid(True, which="both")
    ax.legend(ncol=2)
    return lines


def figure_tradeoff(frame: pd.DataFrame, delay: int = 5, title: str = "") -> Figure:
    """Two panels of the design trade-off: the steady MDF and the MDF within ``delay``
    steps of the designed gain."""
    with rc_context(STYLE):
        fig = Figure(figsize=(WIDTH, 2.8), layout="constrained")
        a, b = fig.subplots(1, 2)
        plot_tradeoff(frame, ax=a)
        plot_tradeoff(frame, ax=b, delay=delay)
        a.set_title("steady MDF of the designed gain")
        b.set_title(f"MDF within {delay} steps of the designed gain")
        if title:
            fig.suptitle(title)
    return fig
