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

from fdsim.report.figures import FAULT_COLORS, STYLE, dimensionless, figure_width

__all__ = ["DelayArtists", "plot_delay_mdf", "figure_delay_mdf", "caption_delay_mdf", "plot_tradeoff", "figure_tradeoff"]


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


#: Markers and line styles of the faults, so that curves differ without colour.
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (3, 1)))
#: A log axis only when the values span more than this ratio.
LOG_RANGE = 20.0


def _fault_math(label: str) -> str:
    return f"${label[0]}_{{{label[1:]}}}$" if label[1:].isdigit() else label


def _scale_for(ax, values) -> None:
    v = np.asarray([x for x in values if np.isfinite(x) and x > 0])
    if v.size and v.max() / v.min() > LOG_RANGE:
        ax.set_yscale("log")


def plot_delay_mdf(frame: pd.DataFrame, ax=None, faults=None, relative: bool = False,
                   legend: bool = True, unit: str = "") -> DelayArtists:
    """MDF_d against d for each fault (``relative``: divided by the steady MDF),
    one colour, marker and line style per fault; a log axis only when the
    values span more than :data:`LOG_RANGE`.  Infinite values (the fault not yet
    in the residual) are left out.  ``unit``: the faults' unit, for the y label."""
    ax = _axes(ax)
    out = DelayArtists()
    labels = list(dict.fromkeys(frame["fault"])) if faults is None else list(faults)
    shown = []
    for j, lab in enumerate(labels):
        sub = frame[frame["fault"] == lab].sort_values("d")
        y = sub["mdf_d"].to_numpy(float)
        steady = float(sub["steady_mdf"].iloc[0])
        if relative:
            y = y / steady
        keep = np.isfinite(y)
        colour = FAULT_COLORS[j % len(FAULT_COLORS)]
        x = sub["d"].to_numpy()[keep]
        every = max(1, len(x) // 10)
        (line,) = ax.plot(x, y[keep], color=colour, ls=LINESTYLES[j % len(LINESTYLES)], lw=1.1,
                          marker=MARKERS[j % len(MARKERS)], ms=3.5, markevery=(j % every, every),
                          label=_fault_math(lab))
        out.curves[lab] = line
        out.steady[lab] = ax.axhline(1.0 if relative else steady, color=colour, ls=(0, (1, 2)), lw=0.8)
        shown += list(y[keep]) + [1.0 if relative else steady]
    _scale_for(ax, shown)
    ax.set_xlabel(r"$d = k - k_0$ [steps after the onset $k_0$]")
    if relative:
        ax.set_ylabel(r"$\mathrm{MDF}_d\,/\,\mathrm{MDF}$")
        dimensionless(ax.yaxis.label)
    else:
        ax.set_ylabel(r"$\mathrm{MDF}_d$" + (f" [{unit}]" if unit else ""))
        if not unit:
            dimensionless(ax.yaxis.label)
    ax.grid(True, which="both")
    if legend:
        ax.legend(ncols=2)
    return out


def _common_unit(fault_units, labels) -> str:
    units = {fault_units.get(lab, "") for lab in labels} if fault_units else {""}
    return units.pop() if len(units) == 1 else ""


def _two_panels(width: str):
    """A figure of two panels: side by side at double width, stacked at single width."""
    w = figure_width(width)
    if width == "single":
        fig = Figure(figsize=(w, 5.2), layout="constrained")
        return (fig, *fig.subplots(2, 1))
    fig = Figure(figsize=(w, 2.8), layout="constrained")
    return (fig, *fig.subplots(1, 2))


def figure_delay_mdf(frame: pd.DataFrame, title: str = "", *, fault_units=None, width: str = "double") -> Figure:
    """Absolute and relative MDF_d curves side by side (stacked at single width);
    ``title`` is not drawn (it belongs in the caption, :func:`caption_delay_mdf`)."""
    unit = _common_unit(fault_units, dict.fromkeys(frame["fault"])) if len(frame) else ""
    with rc_context(STYLE):
        fig, a, b = _two_panels(width)
        plot_delay_mdf(frame, ax=a, unit=unit)
        plot_delay_mdf(frame, ax=b, relative=True, legend=False)
        sets = frame["sets"].iloc[0] if len(frame) else ""
        a.set_title(r"$\mathrm{MDF}_d$ (dotted: steady MDF)", loc="left")
        b.set_title(f"relative to the steady MDF ({sets} sets)", loc="left")
    return fig


def caption_delay_mdf(frame: pd.DataFrame, scenario: str = "") -> str:
    """The caption of :func:`figure_delay_mdf`."""
    sets = frame["sets"].iloc[0] if len(frame) else ""
    return ((f"{scenario}: " if scenario else "") + "the MDF within d steps of the onset, MDF_d with d = k - onset, "
            f"per fault ({sets} sets): left its value, right relative to the steady MDF (dotted); values not yet "
            "finite (the fault not yet in the residual) are left out.")


def plot_tradeoff(frame: pd.DataFrame, ax=None, delay: int | None = None) -> dict:
    """Per fault: the steady MDF ratio (``delay=None``) or the MDF_d ratio at
    ``delay`` against the bound on rho; returns the lines by fault label."""
    ax = _axes(ax)
    col = "mdf_ratio" if delay is None else f"mdf_d{delay}_ratio"
    lines = {}
    vals = []
    for j, lab in enumerate(dict.fromkeys(frame["fault"])):
        sub = frame[frame["fault"] == lab].sort_values("rho_max")
        (lines[lab],) = ax.plot(sub["rho_max"], sub[col], marker=MARKERS[j % len(MARKERS)],
                                ls=LINESTYLES[j % len(LINESTYLES)], ms=3.5, color=FAULT_COLORS[j % len(FAULT_COLORS)],
                                label=_fault_math(lab))
        vals += list(sub[col].to_numpy(float))
    ax.axhline(1.0, color="0.4", lw=0.8, ls=":")
    ax.set_xlabel(r"bound on $\rho(A - LC)$")
    dimensionless(ax.xaxis.label)
    ax.set_ylabel(r"$\mathrm{MDF}\,/\,\mathrm{MDF}(L_0)$" if delay is None
                  else rf"$\mathrm{{MDF}}_{{{delay}}}\,/\,\mathrm{{MDF}}_{{{delay}}}(L_0)$")
    dimensionless(ax.yaxis.label)
    _scale_for(ax, vals + [1.0])
    ax.grid(True, which="both")
    ax.legend(ncols=2)
    return lines


def figure_tradeoff(frame: pd.DataFrame, delay: int = 5, title: str = "", *, width: str = "double") -> Figure:
    """Two panels of the design trade-off: the steady MDF and the MDF within ``delay``
    steps of the designed gain (``title`` is not drawn: it is the caption's)."""
    with rc_context(STYLE):
        fig, a, b = _two_panels(width)
        plot_tradeoff(frame, ax=a)
        plot_tradeoff(frame, ax=b, delay=delay)
        a.set_title("steady MDF of the designed gain", loc="left")
        b.set_title(f"MDF within {delay} steps of the designed gain", loc="left")
    return fig
