"""Figures in the style of Figs. 1-7 of the paper, coverage and power plots.

Only the report modules import matplotlib, and no numerical module imports
it.  Two layers:

* axes-level functions (``plot_*``) take ``ax=None`` (then the current pyplot
  axes) and return a small record of the artists they drew, so that a caller
  can restyle them and tests can check what was drawn against the numbers;
* figure-level functions (``figure_*``) lay out one publication figure from an
  :class:`~fdsim.analysis.Analysis` and the result tables of a study.  They
  build :class:`matplotlib.figure.Figure` objects directly (no pyplot state), and
  :func:`save_figure` (:mod:`fdsim.report.figure_files`) writes each one as PNG
  (300 dpi) and PDF, with its caption (``caption_*``) beside it as ``name.txt``.

A figure carries no title or caption sentence of its own; it is drawn at its
print size, one column (``width="single"``, 3.5 in) or the text width
(``"double"``, 7 in) wide, at most :data:`MAX_HEIGHT` tall, with no text under
:data:`MIN_FONT` points; at single width the panels are stacked, not shrunk.
Every axis label carries a unit in brackets (from the scenario's ``[units]``)
or is declared dimensionless (:func:`dimensionless`).  The scenario name that
the figure-level functions take is kept for their callers; it is not drawn.

Colours come from the Okabe-Ito palette, which stays distinguishable under the
common forms of colour blindness: the healthy set ``R`` is vermillion, the
faulty set at the MDF blue, the fault direction bluish green (the green arrow of
Figs. 1-4); time along a residual trajectory uses the ``viridis`` map.

When ``n_y > 2`` the set figures show the projection onto a pair of outputs
(by default the pair along which the fault moves the residual most, relative to
the size of ``R``) and say so in their titles.  A projected boundary point of
``<0, H~>`` may lie inside the projected set.

References
----------
.. [1] "Confidence set-based analysis of minimal detectable fault under hybrid
   Gaussian and bounded uncertainties", Section 6, Figs. 1-7.
.. [2] M. Okabe and K. Ito, "Color Universal Design (CUD): how to make figures
   and presentations that are friendly to colorblind people", 2008.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from matplotlib import colors as mcolors
from matplotlib import rc_context
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon

from fdsim._format import percent
from fdsim.sets.zonotope import Zonotope
from fdsim.errors import FdsimError
# The style and the writing of the figure files (re-exported here).
from fdsim.report.figure_files import DPI, STYLE, FigureWriter, save_figure  # noqa: F401

__all__ = [
    "OKABE_ITO", "COLORS", "METHOD_COLORS", "DISTURBANCE_COLORS", "FAULT_COLORS", "STYLE", "DPI",
    "DecisionTrace", "MDFArtists", "SeparationArtists", "FDIArtists",
    "projector", "default_pair", "fault_title",
    "plot_zonotope", "plot_mdf_geometry", "plot_set_separation", "plot_fdi",
    "plot_healthy_coverage", "plot_detection_rate", "plot_power",
    "figure_mdf", "figure_separation", "figure_fdi", "figure_coverage", "figure_power",
    "caption_mdf", "caption_separation", "caption_coverage", "caption_power",
    "WIDTHS", "MAX_HEIGHT", "MIN_FONT", "DIMENSIONLESS", "figure_width", "dimensionless", "fault_unit",
    "save_figure", "FigureWriter",
]

#: The Okabe-Ito palette.
OKABE_ITO = {
    "black": "#000000", "orange": "#E69F00", "sky_blue": "#56B4E9", "green": "#009E73",
    "yellow": "#F0E442", "blue": "#0072B2", "vermillion": "#D55E00", "purple": "#CC79A7",
}
#: The shade of the transient windows on the coverage figure (missed more often than alpha).
TRANSIENT_SHADE = "0.55"
COLORS = {
    "healthy": OKABE_ITO["vermillion"],     # R and <0, H~>
    "faulty": OKABE_ITO["blue"],            # R + lambda f*
    "direction": OKABE_ITO["green"],        # lambda, lambda f*
    "point": OKABE_ITO["black"],
    "onset": OKABE_ITO["black"],
    "alpha": OKABE_ITO["black"],
    "path": "#7F7F7F",
}
METHOD_COLORS = {"hybrid": OKABE_ITO["blue"], "bounded": OKABE_ITO["orange"], "chi2": OKABE_ITO["purple"]}
DISTURBANCE_COLORS = {"uniform": OKABE_ITO["sky_blue"], "vertex": OKABE_ITO["green"],
                      "worst": OKABE_ITO["vermillion"]}
DISTURBANCE_STYLES = {"uniform": "-", "vertex": "--", "worst": ":"}
#: Fault colours in order; yellow is last because it is faint on white.
FAULT_COLORS = tuple(OKABE_ITO[c] for c in ("blue", "orange", "green", "vermillion", "purple",
                                            "sky_blue", "black", "yellow"))
#: The sets, named as in the paper's text.
SET_NAMES = {"healthy": r"healthy set $\mathbf{R}$", "difference": r"$\mathbf{R} \oplus (-\mathbf{R})$",
             "faulty": r"faulty set $\mathbf{R} \oplus \lambda f^*$"}
METHOD_NAMES = {"hybrid": "hybrid (this method)", "bounded": "bounded-only", "chi2": r"$\chi^2$ test"}
SHORT_METHOD_NAMES = {"hybrid": "hybrid", "bounded": "bounded", "chi2": r"$\chi^2$"}
TRAJECTORY_CMAP = "viridis"
#: Text width of a two-column journal page, inches (the ``double`` width).
WIDTH = 7.0
#: Figure widths, inches: one column of a two-column page, and the text width.
WIDTHS = {"single": 3.5, "double": WIDTH}
#: The tallest figure that fits a text block, inches.
MAX_HEIGHT = 9.0
#: The smallest font at print size, points (figures are drawn at their print size).
MIN_FONT = 7.0


# ------------------------------------------------------------------ helpers
def figure_width(width="double") -> float:
    """The width in inches of a figure ``single`` (one column) or ``double``
    (the text width) wide."""
    if isinstance(width, str) and width in WIDTHS:
        return WIDTHS[width]
    raise FdsimError(f"width must be one of {', '.join(WIDTHS)}, got {width!r}")


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt  # deferred: matplotlib.pyplot picks its backend on first use

        ax = plt.gca()
    return ax


def _sym(j: int) -> str:
    """Mathtext symbol of output ``j`` (0-based)."""
    return f"$r_{{{j + 1}}}$"


def _fault_symbol(label: str) -> str:
    """``f1`` -> ``f_1``, for mathtext."""
    return f"{label[0]}_{{{label[1:]}}}"


def _faulty_set_symbol(fault) -> str:
    return rf"$\mathbf{{R}}^{{{'a' if fault.kind == 'actuator' else 's'},{fault.index}}}$"


def _unit_suffix(units, fault) -> str:
    """`` N``: the fault's unit after a value, when declared (``units`` maps fault labels)."""
    u = units.get(fault.label, "") if isinstance(units, dict) else ""
    return rf"$\,${u}" if u else ""


def _dir_symbol(kind: str) -> str:
    """The paper's direction of a fault of ``kind``: ``\\bar{\\lambda}`` (actuator) or
    ``\\bar{\\sigma}`` (sensor), Section 6."""
    return r"\bar{\sigma}" if kind == "sensor" else r"\bar{\lambda}"


def _mag_symbol(kind: str) -> str:
    """``s`` for a sensor fault's magnitude, ``f`` for an actuator fault's."""
    return "s" if kind == "sensor" else "f"


def _shift_symbol(fault) -> str:
    """``\\bar{\\lambda}_1 f_1^*`` / ``\\bar{\\sigma}_2 s_2^*``: the residual shift at the MDF, mathtext."""
    i = fault.label[1:]
    return rf"{_dir_symbol(fault.kind)}_{{{i}}} {_fault_symbol(fault.label)}^*"


def fault_unit(fault_units, label: str) -> str:
    """The declared unit of fault ``label`` (``""`` when none)."""
    return fault_units.get(label, "") if isinstance(fault_units, dict) else ""


def fault_title(fault) -> str:
    """Plot title for ``fault``: its kind and its symbol in math text."""
    return f"{fault.kind} fault ${_fault_symbol(fault.label)}$"


def projector(n_y: int, pair) -> np.ndarray:
    """The 2 x n_y matrix that selects outputs ``pair`` (0-based)."""
    i, j = pair
    if not (0 <= i < n_y and 0 <= j < n_y and i != j):
        raise ValueError(f"pair must name two different outputs in 0..{n_y - 1}, got {pair}")
    M = np.zeros((2, n_y))
    M[0, i] = M[1, j] = 1.0
    return M


def default_pair(analysis, fault) -> tuple[int, int]:
    """The pair of outputs along which ``fault`` moves the residual most, relative
    to the half-widths of ``R``; ``(0, 1)`` in the plane."""
    n_y = analysis.R.dim
    if n_y == 2:
        return (0, 1)
    lo, hi = analysis.R.interval_hull()
    width = np.maximum(np.asarray(hi) - np.asarray(lo), 1e-300)
    score = np.abs(fault.direction) / width
    i, j = sorted(int(v) for v in np.argsort(-score, kind="stable")[:2])
    return (i, j)


def _project(Z: Zonotope, pair) -> Zonotope:
    if Z.dim == 2 and tuple(pair) == (0, 1):
        return Z
    return projector(Z.dim, pair) @ Z


def _pvec(v, pair) -> np.ndarray:
    return np.asarray(v, dtype=float)[list(pair)]


def _is_projection(n_y: int) -> bool:
    return n_y > 2


def _pair_note(n_y, pair) -> str:
    return f"\nprojection onto ({_sym(pair[0])}, {_sym(pair[1])})" if _is_projection(n_y) else ""


def _with_unit(text: str, units, j: int) -> str:
    u = units[j] if units is not None and j < len(units) else ""
    return f"{text} [{u}]" if u else text


def _label_axes(ax, pair, units=None) -> None:
    ax.set_xlabel(_with_unit(_sym(pair[0]), units, pair[0]))
    ax.set_ylabel(_with_unit(_sym(pair[1]), units, pair[1]))


def _fit_limits(ax, points: np.ndarray, pad: float = 0.08) -> None:
    """Limits that contain ``points`` (k, 2) with a relative margin."""
    ax.update_datalim(np.asarray(points, dtype=float))
    ax.margins(pad)
    ax.autoscale_view()


def _label_quadrant(ax, point: np.ndarray) -> tuple[int, int]:
    """Signs ``(sx, sy)`` of the quadrant around ``point`` for its label: one of
    the two quadrants that contain neither the ray from the origin through the
    point nor the arrow back to the origin, whichever faces the middle of the
    axes horizontally."""
    ux = 1 if point[0] >= 0 else -1
    uy = 1 if point[1] >= 0 else -1
    x0, x1 = ax.get_xlim()
    frac = (point[0] - x0) / (x1 - x0) if x1 > x0 else 0.5
    want = 1 if frac < 0.5 else -1
    return (ux, -uy) if ux == want else (-ux, uy)


def _panel_grid(fig: Figure, n: int, ncols: int):
    nrows = max(1, math.ceil(n / ncols))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        fig.delaxes(ax)                  # unused cells of the grid: no empty axes left in the figure
    return flat[:n]


# ------------------------------------------------------------------ records
@dataclass
class MDFArtists:
    """What :func:`plot_mdf_geometry` drew: the set ``<0, H~>`` (projected when
    ``n_y > 2``), the arrow from the origin to the boundary point ``lambda f*``,
    the ray ``lambda_bar f, f >= 0``, the marked point and its label."""

    set: Polygon
    arrow: object                    # matplotlib.text.Annotation; .xy is the tip
    ray: Line2D
    point: Line2D
    label: object
    boundary_point: np.ndarray
    pair: tuple[int, int]


@dataclass
class SeparationArtists:
    """What :func:`plot_set_separation` drew."""

    healthy_set: Polygon
    faulty_set: Polygon | None       # None when the fault is not detectable (MDF infinite)
    arrow: object | None             # Annotation from the centre of R to that of R + lambda f*
    path: Line2D | None = None
    healthy_points: object | None = None
    faulty_points: object | None = None
    mappable: object | None = None   # for a colour bar of d = k - onset
    pair: tuple[int, int] = (0, 1)
    first_alarm: Line2D | None = None


@dataclass
class FDIArtists:
    """What :func:`plot_fdi` drew on one axes."""

    traces: dict = field(default_factory=dict)       # method -> Line2D
    onset: Line2D | None = None
    diagnosis: dict = field(default_factory=dict)    # method -> Line2D (vertical) or None


@dataclass(frozen=True)
class DecisionTrace:
    """Decisions of one detector along one simulated trajectory, ``k = 1..K``.

    ``detected[k-1]``: ``r_k`` outside the healthy set; ``label[k-1]``: index
    into ``labels`` (0 healthy, then the faults, then unknown and ambiguous).
    ``detection_time``/``isolation_time``: first ``k > onset`` at which the fault
    is detected/isolated (``None``: never within the horizon).
    ``sustained_isolation_time``: first ``k > onset`` from which the decision
    names the true fault at every step up to the horizon (``None``: it does
    not settle); this is what the isolation panels mark.
    """

    method: str
    detected: np.ndarray
    label: np.ndarray
    labels: tuple[str, ...]
    true_label: str
    onset: int
    detection_time: int | None
    isolation_time: int | None
    sustained_isolation_time: int | None = None

    @property
    def steps(self) -> int:
        """Number of steps in the trace."""
        return int(self.detected.size)

    @classmethod
    def from_decisions(cls, method, detected, label, labels, true_label, onset) -> "DecisionTrace":
        """Build the trace from the per-step alarms ``detected`` and label indices
        ``label`` (step ``k`` at index ``k - 1``), deriving the detection, isolation
        and sustained-isolation times (first ``k > onset``; ``None`` when absent)."""
        detected = np.asarray(detected, dtype=bool)
        label = np.asarray(label, dtype=np.int64)
        k = np.arange(1, detected.size + 1)
        after = k > onset
        det = np.flatnonzero(after & detected)
        true_idx = labels.index(true_label) if true_label in labels else -1
        right = after & (label == true_idx)
        iso = np.flatnonzero(right)
        # The last wrong step after the onset; the decision is sustained from the step after it.
        wrong = np.flatnonzero(after & ~right)
        start = (int(k[wrong[-1]]) + 1 if wrong.size else onset + 1)
        sustained = start if start <= detected.size and right[start - 1] else None
        return cls(method, detected, label, tuple(labels), true_label, onset,
                   int(k[det[0]]) if det.size else None, int(k[iso[0]]) if iso.size else None, sustained)


# ------------------------------------------------------------ axes-level
def plot_zonotope(Z: Zonotope, ax=None, *, pair=(0, 1), color=COLORS["healthy"], alpha=0.35,
                  label=None, zorder=1, **kwargs) -> Polygon:
    """Fill the planar zonotope ``Z`` (or its projection onto ``pair``).

    The polygon's vertices are exactly ``Z.vertices_2d()`` of the (projected)
    zonotope, in counter-clockwise order.
    """
    ax = _axes(ax)
    verts = _project(Z, pair).vertices_2d()
    fc = mcolors.to_rgba(color, alpha)
    poly = Polygon(verts, closed=True, facecolor=fc, edgecolor=color, linewidth=0.9, label=label,
                   zorder=zorder, **kwargs)
    # Not ``add_patch``: its limit update walks the path edge by edge in Python, about
    # a second for the 6000-vertex healthy set of the manipulator.  The extent of a
    # polygon is that of its vertices, so they set the data limits directly.
    ax.add_artist(poly)
    ax.update_datalim(verts)
    ax.autoscale_view()
    return poly


def plot_mdf_geometry(analysis, fault, ax=None, *, pair=None, show_title=True, units=None,
                      fault_units=None) -> MDFArtists:
    """Figs. 1, 2 and 5: the zonotope ``R ⊕ (-R)`` (``<0, H~>`` of (A.17)
    before the scaling by ``1/|lambda|``) and the direction ``lambda`` of
    ``fault``; the boundary point ``lambda f*`` is marked, and ``f*`` is written
    in the upper-left corner, away from the set's boundary (proof of
    Theorem 5.3, (A.17), Fig. A.1).  ``units``: one unit per output, for the
    axis labels; ``fault_units``: label -> unit of the fault's magnitude."""
    ax = _axes(ax)
    n_y = analysis.R.dim
    pair = default_pair(analysis, fault) if pair is None else tuple(pair)
    D = Zonotope(np.zeros(n_y), 2.0 * analysis.R.generators)            # <0, H~>
    poly = plot_zonotope(D, ax, pair=pair, color=COLORS["healthy"],
                         label=SET_NAMES["difference"] + (" (projected)" if _is_projection(n_y) else ""))
    lam = np.asarray(fault.direction, dtype=float)
    f_star = float(fault.mdf)
    sym = _fault_symbol(fault.label)
    verts = poly.get_xy()
    if not math.isfinite(f_star) or np.linalg.norm(lam) == 0:
        point2 = np.zeros(2)
        ray, = ax.plot([], [], color=COLORS["direction"])
        arrow = ax.annotate("", xy=(0, 0), xytext=(0, 0))
        pt, = ax.plot([0], [0], "o", color=COLORS["point"], ms=3)
        text = ax.text(0.5, 0.9, f"${sym}$ not detectable (${_dir_symbol(fault.kind)} = 0$)", transform=ax.transAxes,
                       ha="center")
        _fit_limits(ax, verts)
    else:
        point = lam * f_star                                            # lambda f*, on the boundary
        point2 = _pvec(point, pair)
        reach = 1.3 * point2
        ray, = ax.plot([0, reach[0]], [0, reach[1]], color=COLORS["direction"], lw=0.8, ls=(0, (4, 2)),
                       label=rf"${_dir_symbol(fault.kind)} {_mag_symbol(fault.kind)},\ {_mag_symbol(fault.kind)} \geq 0$",
                       zorder=3)
        arrow = ax.annotate("", xy=tuple(point2), xytext=(0.0, 0.0), zorder=4,
                            arrowprops=dict(arrowstyle="-|>", color=COLORS["direction"], lw=1.4,
                                            shrinkA=0, shrinkB=0, mutation_scale=9))
        ax.plot([0], [0], marker="+", color=COLORS["point"], ms=6, mew=0.9, ls="none", zorder=5)
        pt, = ax.plot([point2[0]], [point2[1]], "o", color=COLORS["point"], ms=4, zorder=6,
                      label=rf"boundary point ${_shift_symbol(fault)}$")
        _fit_limits(ax, np.vstack([verts, reach[None, :], -0.15 * point2[None, :]]))
        ax.set_aspect("equal", adjustable="datalim")
        # The value goes in a corner of the axes, on a white box, so that it
        # never sits on the set's boundary or on the ray.
        text = ax.text(0.03, 0.97, rf"${sym}^* = {f_star:.4g}$" + _unit_suffix(fault_units, fault), transform=ax.transAxes,
                       ha="left", va="top", fontsize=8, zorder=7,
                       bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.7", lw=0.5, alpha=0.9))
    _label_axes(ax, pair, units)
    ax.grid(True)
    if show_title:
        ax.set_title(fault_title(fault) + _pair_note(n_y, pair))
    return MDFArtists(poly, arrow, ray, pt, text, point2, pair)


#: At most this many faulty steps of a trajectory are marked (evenly thinned; the path is drawn whole).
MAX_MARKED_STEPS = 60


def plot_set_separation(analysis, fault, ax=None, *, trajectory=None, onset: int = 10, pair=None,
                        cmap=TRAJECTORY_CMAP, steps: int | None = None, show_title=True,
                        units=None, first_alarm: int | None = None) -> SeparationArtists:
    """Figs. 3, 4 and 6: the healthy set ``R`` (vermillion), the faulty set
    ``R + lambda f*`` at the MDF (blue, (18b)) and the arrow ``lambda f*``
    between their centres; over them, a residual trajectory ``r_k`` (rows of
    ``trajectory``, ``k = 1..K``): white circles for the healthy steps
    ``k <= onset``, and triangles coloured by ``d = k - onset`` after the fault
    (at most :data:`MAX_MARKED_STEPS` of them, evenly spaced, on the whole path).
    ``first_alarm``: the step of the first alarm after the onset, ringed."""
    ax = _axes(ax)
    n_y = analysis.R.dim
    pair = default_pair(analysis, fault) if pair is None else tuple(pair)
    R = analysis.R
    hp = plot_zonotope(R, ax, pair=pair, color=COLORS["healthy"], label=SET_NAMES["healthy"], zorder=1)
    pts = [hp.get_xy()]
    if math.isfinite(fault.mdf):
        F = fault.faulty_set if fault.faulty_set is not None else R + np.asarray(fault.direction) * fault.mdf
        fp = plot_zonotope(F, ax, pair=pair, color=COLORS["faulty"], zorder=1,
                           label=rf"faulty set {_faulty_set_symbol(fault)} at ${_fault_symbol(fault.label)}^*$")
        c0, c1 = _pvec(R.center, pair), _pvec(F.center, pair)
        arrow = ax.annotate("", xy=tuple(c1), xytext=tuple(c0), zorder=8,
                            arrowprops=dict(arrowstyle="-|>", color=COLORS["direction"], lw=1.4,
                                            shrinkA=0, shrinkB=0, mutation_scale=9))
        pts.append(fp.get_xy())
    else:                                # lambda = 0: the fault never moves the steady residual
        fp = arrow = None
        ax.text(0.5, 0.95, f"${_fault_symbol(fault.label)}$ not detectable: no faulty set", transform=ax.transAxes,
                ha="center", va="top")
    out = SeparationArtists(hp, fp, arrow, pair=pair)
    if trajectory is not None:
        r = np.asarray(trajectory, dtype=float)
        if r.ndim != 2 or r.shape[1] != n_y:
            raise ValueError(f"trajectory must have shape (K, {n_y}), got {r.shape}")
        if steps is not None:
            r = r[:steps]
        xy = r[:, list(pair)]
        k = np.arange(1, r.shape[0] + 1)
        d = k - onset                                       # steps after the fault
        norm = mcolors.Normalize(vmin=1, vmax=max(int(d[-1]), 2))
        path, = ax.plot(xy[:, 0], xy[:, 1], color=COLORS["path"], lw=0.4, alpha=0.7, zorder=2)
        h = k <= onset
        hs = ax.scatter(xy[h, 0], xy[h, 1], color="white", marker="o", s=14,
                        edgecolors="black", linewidths=0.5, zorder=6, label=rf"$r_k$, healthy ($k \leq {onset}$)")
        faulty = np.flatnonzero(~h)
        stride = max(1, math.ceil(faulty.size / MAX_MARKED_STEPS))
        shown = faulty[::stride]
        # A dark edge keeps the light end of the colour map visible in print.
        fs = ax.scatter(xy[shown, 0], xy[shown, 1], c=d[shown], cmap=cmap, norm=norm, marker="^", s=16,
                        edgecolors="0.15", linewidths=0.3, zorder=5,
                        label=rf"$r_k$, faulty ($k > {onset}$)" + (f", every {stride}th" if stride > 1 else ""))
        out.path, out.healthy_points, out.faulty_points, out.mappable = path, hs, fs, fs
        if first_alarm is not None and 1 <= first_alarm <= r.shape[0]:
            p0 = xy[first_alarm - 1]
            out.first_alarm, = ax.plot([p0[0]], [p0[1]], "o", ms=8, mfc="none", mec="black", mew=1.0, zorder=9,
                                       label="first alarm")
            ax.annotate(f"$k = {first_alarm}$", tuple(p0), xytext=(7, 5), textcoords="offset points",
                        fontsize=7, zorder=9, bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))
        pts.append(xy)
    # The axes keep to the data (no equal aspect: it would widen one axis far
    # beyond the sets and the trajectory, and the outputs may differ in unit).
    _fit_limits(ax, np.vstack(pts), pad=0.04)
    _label_axes(ax, pair, units)
    ax.grid(True)
    if show_title:
        ax.set_title(fault_title(fault) + _pair_note(n_y, pair))
    return out


def _method_label(method: str) -> str:
    return METHOD_NAMES.get(method, method)


def _alarm_symbol(method: str, k: str) -> str:
    """``P(r_k not in R)`` for the set-based methods, ``P(alarm at k)`` otherwise."""
    if method == "hybrid":
        return rf"$P(r_{k} \notin \mathbf{{R}})$"
    if method == "bounded":
        return rf"$P(r_{k} \notin \mathbf{{R}}_b)$"
    return f"$P$(alarm at ${k}$)"


def plot_fdi(traces, ax=None, *, what: str = "detection", offsets=None) -> FDIArtists:
    """Fig. 7: the decision of each detector against ``k`` on one trajectory.

    ``what="detection"``: 1 when ``r_k`` is outside the healthy set.
    ``what="isolation"``: the isolation label (healthy, a fault, unknown,
    ambiguous); the mark is the sustained isolation time (the decision names
    the true fault from there to the horizon), shaded to the end.  Traces of different methods are drawn with small vertical
    offsets so that equal decisions stay visible.  The injection instant
    (``k = onset``, the last healthy step) is a dashed vertical line, and each
    method's diagnosis time a dotted line in its colour.
    """
    if what not in ("detection", "isolation"):
        raise ValueError(f"what must be 'detection' or 'isolation', got {what!r}")
    ax = _axes(ax)
    traces = list(traces)
    if not traces:
        raise ValueError("no decision traces to draw")
    n = len(traces)
    if offsets is None:
        offsets = np.linspace(0.07, -0.07, n) if n > 1 else [0.0]
    onset = traces[0].onset
    out = FDIArtists()
    styles = ["-", (0, (4, 1.5)), (0, (1.5, 1)), "-."]
    for tr, off, ls in zip(traces, offsets, itertools.cycle(styles)):
        k = np.arange(1, tr.steps + 1)
        y = tr.detected.astype(float) if what == "detection" else tr.label.astype(float)
        color = METHOD_COLORS.get(tr.method, OKABE_ITO["black"])
        line, = ax.step(k, y + off, where="post", color=color, ls=ls, lw=1.2, label=_method_label(tr.method))
        out.traces[tr.method] = line
        t = tr.detection_time if what == "detection" else tr.sustained_isolation_time
        if t is not None:
            if what == "isolation":          # the sustained decision: shaded from t to the horizon
                ax.axvspan(t, tr.steps + 0.5, color=color, alpha=0.08, lw=0, zorder=0)
            vl = ax.axvline(t, color=color, ls=":", lw=1.0, zorder=1)
            ax.plot([t], [y[t - 1] + off], marker="o", ms=3.5, color=color, zorder=5)
            out.diagnosis[tr.method] = vl
        else:
            out.diagnosis[tr.method] = None
    out.onset = ax.axvline(onset, color=COLORS["onset"], ls="--", lw=0.9, zorder=2)
    if what == "detection":
        ax.set_yticks([0, 1], ["no alarm", "alarm"])
        ax.set_ylim(-0.3, 1.3)
        ax.set_ylabel("detection")
        dimensionless(ax.yaxis.label)
    else:
        labels = traces[0].labels
        ax.set_yticks(range(len(labels)), [f"${_fault_symbol(x)}$" if x[:1] in "fs" and x[1:].isdigit() else x
                                           for x in labels])
        ax.set_ylim(-0.5, len(labels) - 0.5)
        ax.set_ylabel("isolation")
        dimensionless(ax.yaxis.label)
    ax.set_xlim(0, traces[0].steps + 1)
    _step_label(ax)
    ax.grid(True, axis="x")
    return out


def diagnosis_summary(traces, what: str) -> str:
    """``"hybrid k = 13, bounded never"``: the detection time of each trace
    (``never``: not within the horizon), or for isolation the step from which
    the decision is sustained (``"hybrid k >= 14"``, ``none``), for titles."""
    parts = []
    for tr in traces:
        name = SHORT_METHOD_NAMES.get(tr.method, tr.method)
        if what == "detection":
            t = tr.detection_time
            parts.append(f"{name} $k = {t}$" if t is not None else f"{name} never")
        else:
            t = tr.sustained_isolation_time
            parts.append(f"{name} $k \\geq {t}$" if t is not None else f"{name} none")
    return ", ".join(parts)


def _step_label(ax) -> None:
    """The x axis of a quantity against the step index ``k`` (dimensionless)."""
    ax.set_xlabel("step $k$")
    dimensionless(ax.xaxis.label)


def _lo(g: pd.DataFrame) -> np.ndarray:
    """Lower ends of the intervals (``ci_low``, or the older ``lo``)."""
    return (g["ci_low"] if "ci_low" in g else g["lo"]).to_numpy()


def _hi(g: pd.DataFrame) -> np.ndarray:
    """Upper ends of the intervals (``ci_high``, or the older ``hi``/``upper``)."""
    return (g["ci_high"] if "ci_high" in g else (g["hi"] if "hi" in g else g["upper"])).to_numpy()


def _band(ax, k, rate, lo, hi, color, ls, label):
    ax.fill_between(k, lo, hi, color=color, alpha=0.2, lw=0, step=None)
    line, = ax.plot(k, rate, color=color, ls=ls, lw=1.0, label=label)
    return line


def plot_healthy_coverage(per_step: pd.DataFrame, alpha: float, ax=None, *, method: str = "hybrid",
                          level: float | None = None, show_alpha: bool = True) -> dict:
    """Per-step false-alarm rate ``P(r_k not in R)`` of healthy runs with its
    Clopper-Pearson band, one line per disturbance model, against ``alpha``
    (Theorem 5.2 is a per-step bound; ``show_alpha=False`` for a detector
    without one).  The axis is zoomed on the rates before the last step: a
    value above it (the adversary's jump at ``k = K``) is marked at the top
    edge with its value.  Returns ``{disturbance: Line2D, "alpha": Line2D or None,
    "off_scale": [Text]}``."""
    ax = _axes(ax)
    d = per_step[(per_step["method"] == method) & (per_step["fault"] == "none")]
    out = {}
    for dist, g in d.groupby("disturbance", sort=False):
        g = g.sort_values("k")
        out[dist] = _band(ax, g["k"].to_numpy(), g["rate"].to_numpy(), _lo(g), _hi(g),
                          DISTURBANCE_COLORS.get(dist, OKABE_ITO["black"]), DISTURBANCE_STYLES.get(dist, "-"),
                          f"{dist}")
    out["alpha"] = ax.axhline(alpha, color=COLORS["alpha"], ls="--", lw=0.9, label=rf"$\alpha = {alpha:g}$") \
        if show_alpha else None
    _step_label(ax)
    ax.set_ylabel("false-alarm rate")
    dimensionless(ax.yaxis.label)
    out["off_scale"] = []
    if len(d):
        K = int(d["k"].max())
        body = d[d["k"] < K] if (d["k"] < K).any() else d
        top = max(2.0 * alpha if show_alpha else 0.0, float(_hi(body).max()) * 1.15, 1e-3)
        ax.set_ylim(0, top)
        ax.set_xlim(0, K + 1)
        for dist, g in d.groupby("disturbance", sort=False):
            over = g[g["rate"] > top]
            for _, row in over.iterrows():
                color = DISTURBANCE_COLORS.get(dist, OKABE_ITO["black"])
                ax.plot([row["k"]], [top], marker="^", ms=5, color=color, clip_on=False, zorder=7)
                out["off_scale"].append(ax.annotate(
                    f"{dist}: {row['rate']:.2g} at $k = {int(row['k'])}$", xy=(row["k"], top),
                    xytext=(-6, -4 - 9 * len(out["off_scale"])), textcoords="offset points", ha="right",
                    va="top", fontsize=7, color=color))
    ax.grid(True)
    if level is None and "level" in d and len(d):
        level = float(d["level"].iloc[0])          # the level the band was computed at
    band = f"{percent(level)} " if level is not None else ""
    ax.set_title(f"healthy runs ({band}Clopper-Pearson band)", loc="left")
    return out


def plot_detection_rate(per_step: pd.DataFrame, alpha: float, ax=None, *, method: str = "hybrid",
                        onset: int = 10, disturbances=None, faults=None, show_alpha: bool = True) -> dict:
    """Per-step detection rate ``P(r_k not in R)`` of faulty runs (each fault at
    its simulated magnitude): one line per fault and disturbance model (with
    several faults, one colour per fault; with one, the colours of the
    disturbance models), with the injection instant and ``1 - alpha`` marked."""
    ax = _axes(ax)
    d = per_step[(per_step["method"] == method) & (per_step["fault"] != "none")]
    if disturbances is not None:
        d = d[d["disturbance"].isin(disturbances)]
    if faults is not None:
        d = d[d["fault"].isin(faults)]
    out = {}
    names = list(dict.fromkeys(d["fault"]))
    single = len(names) == 1
    for (fault, dist), g in d.groupby(["fault", "disturbance"], sort=False):
        g = g.sort_values("k")
        color = DISTURBANCE_COLORS.get(dist, OKABE_ITO["black"]) if single else \
            FAULT_COLORS[names.index(fault) % len(FAULT_COLORS)]
        out[(fault, dist)] = _band(ax, g["k"].to_numpy(), g["rate"].to_numpy(), _lo(g),
                                   _hi(g), color, DISTURBANCE_STYLES.get(dist, "-"), dist if single else None)
    out["one_minus_alpha"] = ax.axhline(1 - alpha, color=COLORS["alpha"], ls="--", lw=0.9) if show_alpha else None
    out["onset"] = ax.axvline(onset, color=COLORS["onset"], ls="-.", lw=0.8)
    _step_label(ax)
    ax.set_ylabel(r"detection rate " + _alarm_symbol(method, "k"))
    dimensionless(ax.yaxis.label)
    ax.set_ylim(-0.02, 1.05)
    if len(d):
        ax.set_xlim(0, int(d["k"].max()) + 1)
    ax.grid(True)
    ax.set_title("faulty runs, fault after $k = %d$" % onset)
    handles = [Line2D([], [], color=FAULT_COLORS[i % len(FAULT_COLORS)], label=f"${_fault_symbol(f)}$")
               for i, f in enumerate(names)] if not single else []
    dists = list(dict.fromkeys(d["disturbance"]))
    handles += [Line2D([], [], color="0.3", ls=DISTURBANCE_STYLES.get(x, "-"), label=x) for x in dists]
    if show_alpha:
        handles += [Line2D([], [], color=COLORS["alpha"], ls="--", lw=0.9, label=r"$1 - \alpha$; onset")]
    out["legend_handles"] = handles
    return out


def plot_power(power: pd.DataFrame, alpha: float, ax=None, *, method: str = "hybrid",
               mdf_label: str = "hybrid MDF") -> dict:
    """Steady detection rate at ``k = K`` against the fault magnitude in units
    of the (hybrid) MDF, one line per fault (its own marker and line style)
    with Clopper-Pearson error bars, the faults' points set slightly apart so
    that the bars stay visible; the MDF (magnitude 1, labelled ``mdf_label``)
    and ``1 - alpha`` are marked."""
    ax = _axes(ax)
    d = power[power["method"] == method]
    out = {}
    faults = list(dict.fromkeys(power["fault"]))
    mags = np.unique(d["magnitude_mdf"].to_numpy(float)) if len(d) else np.array([1.0])
    step = float(np.min(np.diff(mags))) if mags.size > 1 else 0.25
    dodge = 0.12 * step
    for fault, g in d.groupby("fault", sort=False):
        g = g.sort_values("magnitude_mdf")
        i = faults.index(fault)
        color = FAULT_COLORS[i % len(FAULT_COLORS)]
        x = g["magnitude_mdf"].to_numpy(float) + dodge * (i - (len(faults) - 1) / 2) / max(1, len(faults) - 1) * 2
        y = (g["rate"] if "rate" in g else g["detection_rate"]).to_numpy()
        err = np.vstack([y - _lo(g), _hi(g) - y])
        out[fault] = ax.errorbar(x, y, yerr=np.clip(err, 0, None), color=color,
                                 marker=POWER_MARKERS[i % len(POWER_MARKERS)], ms=3.5,
                                 ls=POWER_STYLES[i % len(POWER_STYLES)], lw=1.0, capsize=2.5, elinewidth=0.9,
                                 capthick=0.9, label=f"${_fault_symbol(fault)}$")
    out["mdf"] = ax.axvline(1.0, color=COLORS["direction"], ls=":", lw=1.1, label=mdf_label)
    ax.annotate(mdf_label, xy=(1.0, 0.03), xycoords=("data", "axes fraction"), xytext=(3, 0),
                textcoords="offset points", rotation=90, ha="left", va="bottom", fontsize=7,
                color=COLORS["direction"])
    out["one_minus_alpha"] = ax.axhline(1 - alpha, color=COLORS["alpha"], ls="--", lw=0.9,
                                        label=rf"$1 - \alpha = {1 - alpha:g}$") if _has_alpha(method) else None
    ax.set_xlabel(r"fault magnitude $f / f^*$ (hybrid MDF units)")
    dimensionless(ax.xaxis.label)
    ax.set_ylabel(r"steady detection rate " + _alarm_symbol(method, "K"))
    dimensionless(ax.yaxis.label)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlim(left=0)
    ax.grid(True)
    ax.set_title(_method_label(method))
    return out


POWER_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
POWER_STYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (3, 1)))


# ----------------------------------------------------------- figure-level
def _figure(width="double", height=3.0) -> Figure:
    """A constrained-layout figure ``width`` (``single``/``double``) wide and at
    most :data:`MAX_HEIGHT` tall."""
    return Figure(figsize=(figure_width(width), min(float(height), MAX_HEIGHT)), layout="constrained")


def _faults_of(analysis, kind):
    return [f for f in analysis.faults if kind is None or f.kind == kind]


def _ncols(n: int, width: str = "double") -> int:
    """Columns of a grid of ``n`` panels: at single width the panels are
    stacked (two columns from five panels on), at double width side by side."""
    if width == "single":
        return 1 if n <= 4 else 2
    return 1 if n == 1 else (2 if n in (2, 4) else 3)


def _panel_height(width: str, nrows: int, extra: float, double: float, single: float) -> float:
    """Figure height for ``nrows`` rows of panels and ``extra`` inches of legend,
    capped at :data:`MAX_HEIGHT`."""
    per = single if width == "single" else double
    return min(MAX_HEIGHT, per * nrows + extra)


def dimensionless(label) -> None:
    """Declare an axis label (a :class:`matplotlib.text.Text`) dimensionless:
    a ratio, a probability or a step index, so that it carries no unit."""
    label.set_gid(DIMENSIONLESS)


#: The ``gid`` of an axis label declared dimensionless.
DIMENSIONLESS = "dimensionless"


def _legend_cols(width: str, n: int, double: int) -> int:
    return min(n, 1 if width == "single" else double) if n else 1


def figure_mdf(scenario: str, analysis, kind: str | None = None, *, pairs=None, units=None,
               fault_units=None, width: str = "double") -> tuple[Figure, list[MDFArtists]]:
    """Figs. 1, 2 and 5: one panel per fault (of ``kind``, or all); no title
    (the caption goes beside the figure, :func:`caption_mdf`)."""
    faults = _faults_of(analysis, kind)
    if not faults:
        raise ValueError(f"no {kind} faults")
    ncols = _ncols(len(faults), width)
    nrows = math.ceil(len(faults) / ncols)
    with rc_context(STYLE):
        fig = _figure(width, _panel_height(width, nrows, 0.7 if width == "double" else 0.9, 2.6, 2.2))
        arts = []
        for ax, f in zip(_panel_grid(fig, len(faults), ncols), faults):
            arts.append(plot_mdf_geometry(analysis, f, ax, pair=None if pairs is None else pairs.get(f.label),
                                          units=units, fault_units=fault_units))
        h = [arts[0].set, arts[0].ray, arts[0].point]
        k0 = faults[0].kind
        lam, m = _dir_symbol(k0), _mag_symbol(k0)
        names = [h[0].get_label(), rf"ray ${lam} {m},\ {m} \geq 0$ (arrow: ${lam} {m}^*$)",
                 rf"boundary point ${lam} {m}^*$"]
        fig.legend(h, names, loc="outside lower center", ncols=_legend_cols(width, 3, 3))
    return fig, arts


def caption_mdf(analysis, kind: str) -> str:
    """The caption of :func:`figure_mdf` for ``kind`` faults."""
    lam, m = _dir_symbol(kind), _mag_symbol(kind)
    sym = {r"\bar{\lambda}": "lambda", r"\bar{\sigma}": "sigma"}[lam]
    proj = (f" The sets live in R^{analysis.R.dim}; each panel shows the 2-D projection onto the pair of outputs "
            f"its title names, where a projected boundary point may lie inside the projected set."
            if _is_projection(analysis.R.dim) else "")
    return (f"MDF geometry of the {kind} faults (Figs. 1, 2, 5 style): the zonotope R ⊕ (−R), the ray "
            f"{sym}_i {m}, {m} >= 0 along each fault's direction and the boundary point {sym}_i {m}_i* at the "
            f"MDF {m}_i*, whose value is written in each panel.{proj}")


def figure_separation(scenario: str, analysis, kind: str | None, trajectories: dict, *, onset: int = 10,
                      pairs=None, magnitude_note: str = "", units=None, first_alarms=None,
                      width: str = "double") -> tuple[Figure, list[SeparationArtists]]:
    """Figs. 3, 4 and 6: one panel per fault, each with its own trajectory
    (``trajectories[label]``, shape (K, n_y)) and its first alarm
    (``first_alarms[label]``, a step ``k``) ringed.  ``magnitude_note`` is
    kept for the caption (:func:`caption_separation`); the figure has no title."""
    faults = _faults_of(analysis, kind)
    if not faults:
        raise ValueError(f"no {kind} faults")
    first_alarms = first_alarms or {}
    ncols = _ncols(len(faults), width)
    nrows = math.ceil(len(faults) / ncols)
    with rc_context(STYLE):
        fig = _figure(width, _panel_height(width, nrows, 0.8 if width == "double" else 1.4, 2.7, 2.2))
        arts = []
        for ax, f in zip(_panel_grid(fig, len(faults), ncols), faults):
            arts.append(plot_set_separation(analysis, f, ax, trajectory=trajectories.get(f.label), onset=onset,
                                            pair=None if pairs is None else pairs.get(f.label), units=units,
                                            first_alarm=first_alarms.get(f.label)))
        mappable = next((a.mappable for a in arts if a.mappable is not None), None)
        if mappable is not None:
            cb = fig.colorbar(mappable, ax=fig.axes, shrink=0.8, aspect=30, pad=0.01,
                              location="right" if width == "double" else "bottom")
            cb.set_label(rf"$d = k - {onset}$ [steps after the fault]")
        a = arts[0]
        lam = _dir_symbol(faults[0].kind)
        m = _mag_symbol(faults[0].kind)
        handles = [a.healthy_set,
                   Patch(facecolor=mcolors.to_rgba(COLORS["faulty"], 0.35), edgecolor=COLORS["faulty"],
                         label=rf"faulty set $\mathbf{{R}} \oplus {lam} {m}^*$ at the MDF"),
                   Line2D([], [], color=COLORS["direction"], lw=1.4, label=rf"${lam} {m}^*$ (between centres)")]
        if a.healthy_points is not None:
            handles += [a.healthy_points,
                        Line2D([], [], marker="^", ls="none", color=mcolors.to_hex(mappable.cmap(0.6)),
                               mec="0.15", mew=0.3, ms=5, label=rf"$r_k$, faulty ($k > {onset}$)")]
        alarm = next((x.first_alarm for x in arts if x.first_alarm is not None), None)
        if alarm is not None:
            handles.append(alarm)
        labels = [hh.get_label() for hh in handles]
        labels[0] = SET_NAMES["healthy"]
        fig.legend(handles, labels, loc="outside lower center", ncols=_legend_cols(width, len(handles), 3))
    return fig, arts


def caption_separation(analysis, kind: str, note: str = "", transient: str = "") -> str:
    """The caption of :func:`figure_separation`: ``note`` says how the
    trajectories were simulated, ``transient`` explains their path."""
    proj = (f" Each panel is the 2-D projection onto the outputs its title names: projected sets may overlap "
            f"although the sets in R^{analysis.R.dim} do not." if _is_projection(analysis.R.dim) else "")
    return (f"Separation of the healthy set R and the faulty set at the MDF, {kind} faults (Figs. 3, 4, 6 style), "
            f"with one residual trajectory per fault: circles before the fault, triangles after it coloured by the "
            f"steps d since the fault, the first alarm ringed.{proj} {note} {transient}").strip()


def figure_fdi(scenario: str, traces: dict, *, note: str = "", window: int = 50,
               width: str = "double") -> tuple[Figure, list[list[FDIArtists]]]:
    """Fig. 7: for each fault (rows), detection and isolation (columns) against
    ``k`` for every method in ``traces[label]`` (a list of :class:`DecisionTrace`),
    over the ``window`` steps after the onset (and a few before).  ``note`` is
    kept for callers; it belongs in the caption and is not drawn."""
    labels = list(traces)
    if not labels:
        raise ValueError("no decision traces to draw")
    first = traces[labels[0]][0]
    onset = first.onset
    lo_k, hi_k = max(0, onset - 5), min(first.steps, onset + window)
    with rc_context(STYLE):
        fig = _figure(width, min(MAX_HEIGHT, (1.35 if width == "double" else 1.3) * len(labels)
                                 + (1.0 if width == "double" else 1.6)))
        axes = fig.subplots(len(labels), 2, squeeze=False, sharex=True)
        arts = []
        for row, lab in zip(axes, labels):
            a = plot_fdi(traces[lab], row[0], what="detection")
            b = plot_fdi(traces[lab], row[1], what="isolation")
            sym = f"${_fault_symbol(lab)}$"
            if width == "double":
                row[0].set_title(f"{sym} detection: " + diagnosis_summary(traces[lab], "detection"), loc="left")
                row[1].set_title(f"{sym} isolated: " + diagnosis_summary(traces[lab], "isolation"), loc="left")
            else:
                row[0].set_title(f"{sym} detection", loc="left")
                row[1].set_title(f"{sym} isolation", loc="left")
            for ax in row:
                ax.set_xlim(lo_k + 0.5, hi_k + 0.5)
            arts.append([a, b])
        for ax in axes[:-1].ravel():
            ax.set_xlabel("")
        methods = [t.method for t in traces[labels[0]]]
        f0 = arts[0][0]
        handles = [f0.traces[m] for m in methods]
        handles += [Line2D([], [], color=COLORS["onset"], ls="--", lw=0.9, label="fault injected after $k = %d$"
                           % onset),
                    Line2D([], [], color="0.4", ls=":", lw=1.0, marker="o", ms=3,
                           label="detection; isolation sustained from there on (shaded)"),
                    Line2D([], [], ls="none", label=r"unknown: alarm, $r_k$ in no faulty set"),
                    Line2D([], [], ls="none", label=r"ambiguous: $r_k$ in several faulty sets")]
        fig.legend(handles, [h.get_label() for h in handles], loc="outside lower center",
                   ncols=_legend_cols(width, len(handles), 2), handlelength=2.0)
    return fig, arts


def _has_alpha(method: str) -> bool:
    """Whether the detector is set by a false-alarm rate alpha (the bounded-only
    one, a +-kappa sigma enclosure, is not)."""
    return method != "bounded"


def _magnitude_label(d: pd.DataFrame, fault: str, fault_units=None) -> str:
    """``1 x MDF = 0.23 N``: the simulated magnitude of ``fault``."""
    g = d[d["fault"] == fault]
    if "magnitude" not in g or not len(g):
        return ""
    m = float(g["magnitude"].iloc[0])
    mm = float(g["magnitude_mdf"].iloc[0]) if "magnitude_mdf" in g else 1.0
    u = fault_unit(fault_units, fault)
    return rf"${mm:g} \times \mathrm{{MDF}} = {m:.3g}$" + (rf"$\,${u}" if u else "")


def figure_coverage(scenario: str, per_step: pd.DataFrame, alpha: float, *, method: str = "hybrid",
                    onset: int = 10, level: float | None = None, runs: int | None = None, fault_units=None,
                    width: str = "double", transient=None) -> tuple[Figure, dict]:
    """Small multiples for one method: the healthy per-step alarm rate against
    ``alpha`` (the top panel, across the figure, one line per disturbance model,
    zoomed on the rates: a value off the scale is written at the top edge; the
    adversary's target step ``k = K`` is a dotted vertical line), then one panel
    per fault with its detection rate per disturbance model after the onset.

    ``transient``: the windows of ``summary.json``'s ``transient_misses``
    (:func:`fdsim.stats.miss_windows`); each window of this method is shaded on
    its fault's panel, from ``k_first - 1/2`` to ``k_last + 1/2`` (the returned
    ``"transient"``: fault -> its shaded spans)."""
    d = per_step[per_step["method"] == method]
    faults = [f for f in dict.fromkeys(d["fault"]) if f != "none"]
    nf = len(faults)
    ncols = (1 if nf <= 1 else 2) if width == "single" else (1 if nf <= 1 else (2 if nf in (2, 4) else 3))
    nrows = math.ceil(nf / ncols) if nf else 0
    show_alpha = _has_alpha(method)
    with rc_context(STYLE):
        fig = _figure(width, _panel_height(width, 1 + nrows, 0.8 if width == "double" else 1.2, 2.0, 1.75))
        gs = fig.add_gridspec(1 + nrows, ncols)
        left = fig.add_subplot(gs[0, :])
        axes = [left] + [fig.add_subplot(gs[1 + i // ncols, i % ncols]) for i in range(nf)]
        a = plot_healthy_coverage(per_step, alpha, left, method=method, level=level, show_alpha=show_alpha)
        dets, spans = {}, {}
        windows = [w for w in transient or () if w.get("method", method) == method]
        for ax, f in zip(axes[1:], faults):
            dets[f] = plot_detection_rate(per_step, alpha, ax, method=method, onset=onset, faults=(f,),
                                          show_alpha=show_alpha)
            spans[f] = [ax.axvspan(w["k_first"] - 0.5, w["k_last"] + 0.5, color=TRANSIENT_SHADE, alpha=0.35, lw=0,
                                   zorder=0) for w in windows if w["fault"] == f]
            ax.set_title("")
            sep = "\n" if width == "single" else ", "
            ax.set_title(f"fault ${_fault_symbol(f)}${sep}" + _magnitude_label(d, f, fault_units), loc="left")
            ax.set_ylabel("detection rate")
            dimensionless(ax.yaxis.label)
        K = int(d["k"].max()) if len(d) else None
        target = None
        w = d[(d["disturbance"] == "worst") & (d["fault"] == "none")]
        if K is not None and len(w):
            # The adversary drives the bounded residual to a vertex of R_z at k = K.
            target = left.axvline(K, color="0.3", ls=(0, (1, 1.5)), lw=0.9)
            left.annotate("adversary's target step", xy=(K, 1.0), xycoords=("data", "axes fraction"),
                          xytext=(-3, -2), textcoords="offset points", ha="right", va="top", fontsize=7,
                          color="0.3")
        dists = list(dict.fromkeys(d["disturbance"]))
        handles = [Line2D([], [], color=DISTURBANCE_COLORS.get(x, "0.3"), ls=DISTURBANCE_STYLES.get(x, "-"),
                          label=f"{x} disturbances") for x in dists]
        if show_alpha:
            handles.append(Line2D([], [], color=COLORS["alpha"], ls="--", lw=0.9,
                                  label=rf"$\alpha = {alpha:g}$ (healthy), $1 - \alpha$ (faulty)"))
        handles.append(Line2D([], [], color=COLORS["onset"], ls="-.", lw=0.8, label=f"fault after $k = {onset}$"))
        if any(spans.values()):
            handles.append(Patch(color=TRANSIENT_SHADE, alpha=0.35, lw=0,
                                 label=r"missed more often than $\alpha$ (transient)"))
        fig.legend(handles=handles, loc="outside lower center", ncols=_legend_cols(width, len(handles), 3))
    return fig, {"healthy": a, "detection": dets, "axes": tuple(axes), "target": target, "transient": spans}


def caption_coverage(method: str, runs: int | None = None, level: float | None = None, transient=None) -> str:
    """The caption of :func:`figure_coverage`; ``transient``: the windows shaded in it."""
    band = f"{percent(level)} " if level is not None else ""
    alpha = ("against alpha " if _has_alpha(method) else "")
    return (f"Coverage and detection, {_method_label(method).replace('$', '').replace(chr(92), '')} detector"
            + (f", {runs} runs per configuration" if runs else "") + f". Top: the per-step false-alarm rate of "
            f"healthy runs {alpha}per disturbance model, with {band}Clopper-Pearson bands, on a scale zoomed on the "
            f"rates (a value above it is written at the top edge); the dotted line is the step k = K the worst-case "
            f"adversary aims at. Below: one panel per fault, the detection rate after the fault at the simulated "
            f"magnitude given in its title, in units of the hybrid MDF"
            + ("" if method == "hybrid" else " (not of this detector's own MDF, which can be much larger, so that "
               "it may not detect there at all)") + "." + _transient_caption(method, transient))


def _transient_caption(method: str, transient) -> str:
    """The caption's sentence on the shaded transient windows of ``method``, or ''."""
    windows = [w for w in transient or () if w.get("method", method) == method]
    if not windows:
        return ""
    faults = ", ".join(dict.fromkeys(w["fault"] for w in windows))
    return (f" Shaded ({len(windows)} windows; {faults}): steps after the onset where the fault, at >= 1 x its steady "
            f"MDF, is missed more often than alpha, decisively (summary.json, transient_misses); the steady MDF of "
            f"Theorem 5.3 does not apply yet there, the MDF within d steps does (see the MDF-within-d figure, "
            f"mdf_delay).")


def figure_power(scenario: str, power: pd.DataFrame, alpha: float, *, runs: int | None = None,
                 disturbance: str | None = None, own_mdf: pd.DataFrame | None = None,
                 width: str = "double") -> tuple[Figure, dict]:
    """Power curves, one panel per method.  The hybrid and chi-square panels are
    in units of the hybrid MDF; a method with rows in ``own_mdf`` (the
    bounded-only one) is drawn on its own MDF scale instead, where its curve is
    not flat at zero.  Each panel's dotted line is the MDF of its own scale."""
    methods = list(dict.fromkeys(power["method"]))
    if not methods:
        raise ValueError("the power table is empty")
    own_methods = set(own_mdf["method"]) if own_mdf is not None and len(own_mdf) else set()
    n = len(methods)
    with rc_context(STYLE):
        if width == "single":
            fig = _figure(width, min(MAX_HEIGHT, 2.0 * n + 0.9))
            axes = fig.subplots(n, 1, squeeze=False, sharey=True)[:, 0]
        else:
            fig = _figure(width, 3.0)
            axes = fig.subplots(1, n, squeeze=False, sharey=True)[0]
        arts = {}
        for ax, m in zip(axes, methods):
            short = SHORT_METHOD_NAMES.get(m, m)
            if m in own_methods:
                arts[m] = plot_power(own_mdf, alpha, ax, method=m, mdf_label=f"{short} MDF")
                ax.set_xlabel(rf"$f\,/\,f^*_{{\mathrm{{{m}}}}}$ (its own MDF)")
            else:
                arts[m] = plot_power(power, alpha, ax, method=m, mdf_label="hybrid MDF")
                ax.set_xlabel(r"$f\,/\,f^*_{\mathrm{hybrid}}$")
            dimensionless(ax.xaxis.label)
            ax.set_ylabel("detection rate at $k = K$")
            dimensionless(ax.yaxis.label)
        h, lab = axes[0].get_legend_handles_labels()
        keep = [i for i, x in enumerate(lab) if "MDF" not in x]
        fig.legend([h[i] for i in keep], [lab[i] for i in keep], loc="outside lower center",
                   ncols=_legend_cols(width, len(keep), 8) if width == "double" else min(4, len(keep)))
    return fig, arts


def caption_power(disturbance: str | None = None, runs: int | None = None) -> str:
    """The caption of :func:`figure_power`."""
    extra = ", ".join(x for x in [f"{disturbance} disturbances" if disturbance else "",
                                  f"{runs} runs per point" if runs else ""] if x)
    return ("Power curves: the steady detection rate at k = K against the fault magnitude, one panel per method, "
            "with Clopper-Pearson error bars; the magnitude is in units of the hybrid MDF, and for the bounded-only "
            "method in units of its own MDF; the dotted line in each panel marks the MDF of its scale, the dashed one "
            "1 - alpha (not for the bounded-only method, which has no alpha)"
            + (f" ({extra})" if extra else "") + ".")
