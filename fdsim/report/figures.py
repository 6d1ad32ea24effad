"""Figures in the style of Figs. 1-7 of the paper, coverage and power plots.

This is the only module that imports matplotlib, and no numerical module
imports it.  Two layers:

* axes-level functions (``plot_*``) take ``ax=None`` (then the current pyplot
  axes) and return a small record of the artists they drew, so that a caller
  can restyle them and tests can check what was drawn against the numbers;
* figure-level functions (``figure_*``) lay out one publication figure from an
  :class:`~fdsim.analysis.Analysis` and the result tables of a study.  They
  build :class:`matplotlib.figure.Figure` objects directly (no pyplot state), and
  :func:`save_figure` writes each one as PNG (300 dpi) and PDF.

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

import io
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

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
from fdsim.study.io import atomic_write_bytes

__all__ = [
    "OKABE_ITO", "COLORS", "METHOD_COLORS", "DISTURBANCE_COLORS", "FAULT_COLORS", "STYLE", "DPI",
    "DecisionTrace", "MDFArtists", "SeparationArtists", "FDIArtists",
    "projector", "default_pair", "fault_title",
    "plot_zonotope", "plot_mdf_geometry", "plot_set_separation", "plot_fdi",
    "plot_healthy_coverage", "plot_detection_rate", "plot_power",
    "figure_mdf", "figure_separation", "figure_fdi", "figure_coverage", "figure_power",
    "save_figure",
]

#: The Okabe-Ito palette.
OKABE_ITO = {
    "black": "#000000", "orange": "#E69F00", "sky_blue": "#56B4E9", "green": "#009E73",
    "yellow": "#F0E442", "blue": "#0072B2", "vermillion": "#D55E00", "purple": "#CC79A7",
}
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
DPI = 300
#: Column width of a two-column journal page, inches.
WIDTH = 7.0
STYLE = {
    "font.size": 8, "axes.titlesize": 8.5, "axes.labelsize": 8, "legend.fontsize": 7.5,
    "xtick.labelsize": 7, "ytick.labelsize": 7, "figure.titlesize": 9.5,
    "axes.linewidth": 0.6, "lines.linewidth": 1.2, "grid.linewidth": 0.4, "grid.alpha": 0.35,
    "savefig.dpi": DPI, "pdf.fonttype": 42, "ps.fonttype": 42, "mathtext.fontset": "dejavusans",
    "legend.frameon": False,
}


# ------------------------------------------------------------------ helpers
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
    """`` [N]``: the fault's unit when declared (``units`` may map fault labels)."""
    u = units.get(fault.label, "") if isinstance(units, dict) else ""
    return f" [{u}]" if u else ""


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
    mappable: object | None = None   # for a colour bar of k
    pair: tuple[int, int] = (0, 1)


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
    ax.add_patch(poly)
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
        text = ax.text(0.5, 0.9, f"${sym}$ not detectable ($\\lambda = 0$)", transform=ax.transAxes,
                       ha="center")
        _fit_limits(ax, verts)
    else:
        point = lam * f_star                                            # lambda f*, on the boundary
        point2 = _pvec(point, pair)
        reach = 1.3 * point2
        ray, = ax.plot([0, reach[0]], [0, reach[1]], color=COLORS["direction"], lw=0.8, ls=(0, (4, 2)),
                       label=r"$\bar{\lambda} f,\ f \geq 0$", zorder=3)
        arrow = ax.annotate("", xy=tuple(point2), xytext=(0.0, 0.0), zorder=4,
                            arrowprops=dict(arrowstyle="-|>", color=COLORS["direction"], lw=1.4,
                                            shrinkA=0, shrinkB=0, mutation_scale=9))
        ax.plot([0], [0], marker="+", color=COLORS["point"], ms=6, mew=0.9, ls="none", zorder=5)
        pt, = ax.plot([point2[0]], [point2[1]], "o", color=COLORS["point"], ms=4, zorder=6,
                      label=rf"boundary point $\lambda {sym}^*$")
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


def plot_set_separation(analysis, fault, ax=None, *, trajectory=None, onset: int = 10, pair=None,
                        cmap=TRAJECTORY_CMAP, steps: int | None = None, show_title=True,
                        units=None) -> SeparationArtists:
    """Figs. 3, 4 and 6: the healthy set ``R`` (vermillion), the faulty set
    ``R + lambda f*`` at the MDF (blue, (18b)) and the arrow ``lambda f*``
    between their centres; over them, a residual trajectory ``r_k`` (rows of
    ``trajectory``, ``k = 1..K``): white circles for the healthy steps
    ``k <= onset``, and triangles coloured by ``k`` after the fault (the colour
    scale covers the faulty steps only)."""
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
        norm = mcolors.Normalize(vmin=onset + 1, vmax=max(int(k[-1]), onset + 2))
        path, = ax.plot(xy[:, 0], xy[:, 1], color=COLORS["path"], lw=0.45, alpha=0.8, zorder=2)
        h = k <= onset
        hs = ax.scatter(xy[h, 0], xy[h, 1], color="white", marker="o", s=16,
                        edgecolors="black", linewidths=0.6, zorder=6, label=rf"$r_k$, healthy ($k \leq {onset}$)")
        fs = ax.scatter(xy[~h, 0], xy[~h, 1], c=k[~h], cmap=cmap, norm=norm, marker="^", s=9,
                        edgecolors="none", zorder=5, label=rf"$r_k$, faulty ($k > {onset}$)")
        out.path, out.healthy_points, out.faulty_points, out.mappable = path, hs, fs, fs
        pts.append(xy)
    _fit_limits(ax, np.vstack(pts), pad=0.05)
    ax.set_aspect("equal", adjustable="datalim")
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
    else:
        labels = traces[0].labels
        ax.set_yticks(range(len(labels)), [f"${_fault_symbol(x)}$" if x[:1] in "fs" and x[1:].isdigit() else x
                                           for x in labels])
        ax.set_ylim(-0.5, len(labels) - 0.5)
        ax.set_ylabel("isolation")
    ax.set_xlim(0, traces[0].steps + 1)
    ax.set_xlabel("$k$")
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
                          level: float | None = None) -> dict:
    """Per-step false-alarm rate ``P(r_k not in R)`` of healthy runs with its
    Clopper-Pearson band, one line per disturbance model, against ``alpha``
    (Theorem 5.2 is a per-step bound).  Returns ``{disturbance: Line2D, "alpha": Line2D}``."""
    ax = _axes(ax)
    d = per_step[(per_step["method"] == method) & (per_step["fault"] == "none")]
    out = {}
    for dist, g in d.groupby("disturbance", sort=False):
        g = g.sort_values("k")
        out[dist] = _band(ax, g["k"].to_numpy(), g["rate"].to_numpy(), _lo(g), _hi(g),
                          DISTURBANCE_COLORS.get(dist, OKABE_ITO["black"]), DISTURBANCE_STYLES.get(dist, "-"),
                          f"{dist}")
    out["alpha"] = ax.axhline(alpha, color=COLORS["alpha"], ls="--", lw=0.9, label=rf"$\alpha = {alpha:g}$")
    ax.set_xlabel("$k$")
    ax.set_ylabel(r"false-alarm rate " + _alarm_symbol(method, "k"))
    top = max(2.2 * alpha, float(_hi(d).max()) * 1.1 if len(d) else 0.0)
    ax.set_ylim(0, top)
    if len(d):
        ax.set_xlim(0, int(d["k"].max()) + 1)
    ax.grid(True)
    if level is None and "level" in d and len(d):
        level = float(d["level"].iloc[0])          # the level the band was computed at
    band = f"{percent(level)} " if level is not None else ""
    ax.set_title(f"healthy runs ({band}Clopper-Pearson band)")
    return out


def plot_detection_rate(per_step: pd.DataFrame, alpha: float, ax=None, *, method: str = "hybrid",
                        onset: int = 10, disturbances=None, faults=None) -> dict:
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
    out["one_minus_alpha"] = ax.axhline(1 - alpha, color=COLORS["alpha"], ls="--", lw=0.9)
    out["onset"] = ax.axvline(onset, color=COLORS["onset"], ls="-.", lw=0.8)
    ax.set_xlabel("$k$")
    ax.set_ylabel(r"detection rate " + _alarm_symbol(method, "k"))
    ax.set_ylim(-0.02, 1.05)
    if len(d):
        ax.set_xlim(0, int(d["k"].max()) + 1)
    ax.grid(True)
    ax.set_title("faulty runs, fault after $k = %d$" % onset)
    handles = [Line2D([], [], color=FAULT_COLORS[i % len(FAULT_COLORS)], label=f"${_fault_symbol(f)}$")
               for i, f in enumerate(names)] if not single else []
    dists = list(dict.fromkeys(d["disturbance"]))
    handles += [Line2D([], [], color="0.3", ls=DISTURBANCE_STYLES.get(x, "-"), label=x) for x in dists]
    handles += [Line2D([], [], color=COLORS["alpha"], ls="--", lw=0.9, label=r"$1 - \alpha$; onset")]
    out["legend_handles"] = handles
    return out


def plot_power(power: pd.DataFrame, alpha: float, ax=None, *, method: str = "hybrid") -> dict:
    """Steady detection rate at ``k = K`` against the fault magnitude in units
    of the (hybrid) MDF, one line per fault with Clopper-Pearson error bars;
    the MDF (magnitude 1) and ``1 - alpha`` are marked."""
    ax = _axes(ax)
    d = power[power["method"] == method]
    out = {}
    faults = list(dict.fromkeys(power["fault"]))
    for fault, g in d.groupby("fault", sort=False):
        g = g.sort_values("magnitude_mdf")
        color = FAULT_COLORS[faults.index(fault) % len(FAULT_COLORS)]
        x = g["magnitude_mdf"].to_numpy()
        y = (g["rate"] if "rate" in g else g["detection_rate"]).to_numpy()
        err = np.vstack([y - _lo(g), _hi(g) - y])
        out[fault] = ax.errorbar(x, y, yerr=np.clip(err, 0, None), color=color, marker="o", ms=3, lw=1.0,
                                 capsize=2, elinewidth=0.7, label=f"${_fault_symbol(fault)}$")
    out["mdf"] = ax.axvline(1.0, color=COLORS["direction"], ls=":", lw=1.1, label="hybrid MDF $f^*$")
    out["one_minus_alpha"] = ax.axhline(1 - alpha, color=COLORS["alpha"], ls="--", lw=0.9,
                                        label=rf"$1 - \alpha = {1 - alpha:g}$")
    ax.set_xlabel(r"fault magnitude $f / f^*$ (hybrid MDF units)")
    ax.set_ylabel(r"steady detection rate " + _alarm_symbol(method, "K"))
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlim(left=0)
    ax.grid(True)
    ax.set_title(_method_label(method))
    return out


# ----------------------------------------------------------- figure-level
def _figure(width=WIDTH, height=3.0) -> Figure:
    return Figure(figsize=(width, height), layout="constrained")


def _faults_of(analysis, kind):
    return [f for f in analysis.faults if kind is None or f.kind == kind]


def _ncols(n: int) -> int:
    return 1 if n == 1 else (2 if n in (2, 4) else 3)


def figure_mdf(scenario: str, analysis, kind: str | None = None, *, pairs=None, units=None,
               fault_units=None) -> tuple[Figure, list[MDFArtists]]:
    """Figs. 1, 2 and 5: one panel per fault (of ``kind``, or all)."""
    faults = _faults_of(analysis, kind)
    if not faults:
        raise ValueError(f"no {kind} faults")
    ncols = _ncols(len(faults))
    with rc_context(STYLE):
        fig = _figure(WIDTH, 2.6 * math.ceil(len(faults) / ncols) + 0.6)
        arts = []
        for ax, f in zip(_panel_grid(fig, len(faults), ncols), faults):
            arts.append(plot_mdf_geometry(analysis, f, ax, pair=None if pairs is None else pairs.get(f.label),
                                          units=units, fault_units=fault_units))
        what = "actuator and sensor faults" if kind is None else f"{kind} faults"
        proj = ("\n2-D projections of sets in $\\mathbb{R}^{%d}$: a projected boundary point may lie inside the projected set"
                % analysis.R.dim) if _is_projection(analysis.R.dim) else ""
        fig.suptitle(f"{scenario}: computation of the MDF of {what}{proj}")
        h = [arts[0].set, arts[0].ray, arts[0].point]
        names = [h[0].get_label(), r"ray $\bar{\lambda} f,\ f \geq 0$ (arrow: $\lambda f^*$)",
                 r"boundary point $\lambda f^*$"]
        fig.legend(h, names, loc="outside lower center", ncols=3)
    return fig, arts


def figure_separation(scenario: str, analysis, kind: str | None, trajectories: dict, *, onset: int = 10,
                      pairs=None, magnitude_note: str = "", units=None) -> tuple[Figure, list[SeparationArtists]]:
    """Figs. 3, 4 and 6: one panel per fault, each with its own trajectory
    (``trajectories[label]``, shape (K, n_y))."""
    faults = _faults_of(analysis, kind)
    if not faults:
        raise ValueError(f"no {kind} faults")
    ncols = _ncols(len(faults))
    with rc_context(STYLE):
        fig = _figure(WIDTH, 2.7 * math.ceil(len(faults) / ncols) + 0.8)
        arts = []
        for ax, f in zip(_panel_grid(fig, len(faults), ncols), faults):
            arts.append(plot_set_separation(analysis, f, ax, trajectory=trajectories.get(f.label), onset=onset,
                                            pair=None if pairs is None else pairs.get(f.label), units=units))
        what = "actuator and sensor faults" if kind is None else f"{kind} faults"
        proj = ("\n2-D projections of sets in $\\mathbb{R}^{%d}$: projected sets may overlap although the sets do not"
                % analysis.R.dim) if _is_projection(analysis.R.dim) else ""
        fig.suptitle(f"{scenario}: separation of residual sets and detection, {what}{proj}"
                     + (f"\n{magnitude_note}" if magnitude_note else ""))
        mappable = next((a.mappable for a in arts if a.mappable is not None), None)
        if mappable is not None:
            fig.colorbar(mappable, ax=fig.axes, label=f"$k$ after the fault ($k > {onset}$)", shrink=0.8, aspect=30,
                         pad=0.01)
        a = arts[0]
        handles = [a.healthy_set,
                   Patch(facecolor=mcolors.to_rgba(COLORS["faulty"], 0.35), edgecolor=COLORS["faulty"],
                         label=SET_NAMES["faulty"] + " at the MDF"),
                   Line2D([], [], color=COLORS["direction"], lw=1.4, label=r"$\lambda f^*$ (between centres)")]
        if a.healthy_points is not None:
            handles += [a.healthy_points, a.faulty_points]
        labels = [h.get_label() for h in handles]
        labels[0] = SET_NAMES["healthy"]
        fig.legend(handles, labels, loc="outside lower center", ncols=3)
    return fig, arts


def figure_fdi(scenario: str, traces: dict, *, note: str = "") -> tuple[Figure, list[list[FDIArtists]]]:
    """Fig. 7: for each fault (rows), detection and isolation (columns) against
    ``k`` for every method in ``traces[label]`` (a list of :class:`DecisionTrace`)."""
    labels = list(traces)
    if not labels:
        raise ValueError("no decision traces to draw")
    with rc_context(STYLE):
        fig = _figure(WIDTH, 1.45 * len(labels) + 1.0)
        axes = fig.subplots(len(labels), 2, squeeze=False, sharex=True)
        arts = []
        for row, lab in zip(axes, labels):
            a = plot_fdi(traces[lab], row[0], what="detection")
            b = plot_fdi(traces[lab], row[1], what="isolation")
            sym = f"${_fault_symbol(lab)}$"
            row[0].set_title(f"{sym} detection: " + diagnosis_summary(traces[lab], "detection"), loc="left")
            row[1].set_title(f"{sym} isolated: " + diagnosis_summary(traces[lab], "isolation"), loc="left")
            arts.append([a, b])
        for ax in axes[:-1].ravel():
            ax.set_xlabel("")
        methods = [t.method for t in traces[labels[0]]]
        fig.suptitle(f"{scenario}: fault detection and isolation on one trajectory per fault"
                     + (f"\n{note}" if note else ""))
        first = arts[0][0]
        handles = [first.traces[m] for m in methods]
        handles += [Line2D([], [], color=COLORS["onset"], ls="--", lw=0.9, label="fault injected after $k = %d$"
                           % traces[labels[0]][0].onset),
                    Line2D([], [], color="0.4", ls=":", lw=1.0, marker="o", ms=3,
                           label="detection; isolation sustained from there on (shaded)")]
        fig.legend(handles, [h.get_label() for h in handles], loc="outside lower center", ncols=3)
    return fig, arts


def figure_coverage(scenario: str, per_step: pd.DataFrame, alpha: float, *, method: str = "hybrid",
                    onset: int = 10, level: float | None = None, runs: int | None = None) -> tuple[Figure, dict]:
    """Small multiples for one method: the healthy per-step alarm rate against
    ``alpha`` (first panel, one line per disturbance model, the adversary's
    target step ``k = K`` marked), then one panel per fault with its detection
    rate per disturbance model after the onset (same colours and styles)."""
    d = per_step[per_step["method"] == method]
    faults = [f for f in dict.fromkeys(d["fault"]) if f != "none"]
    n = 1 + len(faults)
    ncols = min(n, 3)
    nrows = math.ceil(n / ncols)
    with rc_context(STYLE):
        fig = _figure(WIDTH, 2.1 * nrows + 0.9)
        axes = _panel_grid(fig, n, ncols)
        left = axes[0]
        a = plot_healthy_coverage(per_step, alpha, left, method=method, level=level)
        dets = {}
        for ax, f in zip(axes[1:], faults):
            dets[f] = plot_detection_rate(per_step, alpha, ax, method=method, onset=onset, faults=(f,))
            ax.set_title(f"fault ${_fault_symbol(f)}$" + _magnitude_note(d, f))
            ax.set_ylabel("detection rate" if ax is axes[min(ncols, n - 1)] else "")
        K = int(d["k"].max()) if len(d) else None
        target = None
        w = d[(d["disturbance"] == "worst") & (d["fault"] == "none")]
        if K is not None and len(w):
            # The adversary drives the bounded residual to a vertex of R_z at k = K: the jump there.
            rate_K = float(w[w["k"] == K]["rate"].iloc[0]) if (w["k"] == K).any() else math.nan
            lo_, hi_ = left.get_ylim()
            if math.isfinite(rate_K) and rate_K > 0.9 * hi_:
                left.set_ylim(lo_, 1.15 * rate_K)
            target = left.axvline(K, color=DISTURBANCE_COLORS["worst"], ls=(0, (1, 1.5)), lw=0.9)
            if math.isfinite(rate_K):
                left.plot([K], [rate_K], marker="D", ms=3.5, color=DISTURBANCE_COLORS["worst"], zorder=6)
            left.annotate(f"adversary's target $k = K$\nrate {rate_K:.3g} at $k = {K}$",
                          xy=(K, left.get_ylim()[1] * 0.95), xytext=(-4, 0), textcoords="offset points",
                          ha="right", va="top", fontsize=6.5, color=DISTURBANCE_COLORS["worst"])
        dists = list(dict.fromkeys(d["disturbance"]))
        handles = [Line2D([], [], color=DISTURBANCE_COLORS.get(x, "0.3"), ls=DISTURBANCE_STYLES.get(x, "-"),
                          label=x) for x in dists]
        handles += [Line2D([], [], color=COLORS["alpha"], ls="--", lw=0.9, label=r"$\alpha$ (healthy), "
                           r"$1 - \alpha$ (faulty)"),
                    Line2D([], [], color=COLORS["onset"], ls="-.", lw=0.8, label=f"fault after $k = {onset}$")]
        fig.legend(handles=handles, loc="outside lower center", ncols=len(handles))
        runs_note = f", {runs} runs per configuration" if runs else ""
        fig.suptitle(f"{scenario}: coverage and detection, {_method_label(method)}{runs_note}")
    return fig, {"healthy": a, "detection": dets, "axes": tuple(axes), "target": target}


def _magnitude_note(d: pd.DataFrame, fault: str) -> str:
    g = d[d["fault"] == fault]
    if "magnitude" not in g or not len(g):
        return ""
    m = float(g["magnitude"].iloc[0])
    return f", magnitude {m:.3g}"


def figure_power(scenario: str, power: pd.DataFrame, alpha: float, *, runs: int | None = None,
                 disturbance: str | None = None, own_mdf: pd.DataFrame | None = None) -> tuple[Figure, dict]:
    """Power curves, one panel per method.  The hybrid and chi-square panels are
    in units of the hybrid MDF; a method with rows in ``own_mdf`` (the
    bounded-only one) is drawn on its own MDF scale instead, where its curve is
    not flat at zero."""
    methods = list(dict.fromkeys(power["method"]))
    if not methods:
        raise ValueError("the power table is empty")
    own_methods = set(own_mdf["method"]) if own_mdf is not None and len(own_mdf) else set()
    with rc_context(STYLE):
        fig = _figure(WIDTH if len(methods) > 1 else 3.6, 3.1)
        axes = fig.subplots(1, len(methods), squeeze=False, sharey=True)[0]
        arts = {}
        for ax, m in zip(axes, methods):
            if m in own_methods:
                arts[m] = plot_power(own_mdf, alpha, ax, method=m)
                arts[m]["mdf"].set_label(f"own MDF $f^*$ ({SHORT_METHOD_NAMES.get(m, m)})")
                ax.set_xlabel(rf"$f\,/\,f^*_{{\mathrm{{{m}}}}}$ (its own MDF)")
            else:
                arts[m] = plot_power(power, alpha, ax, method=m)
                ax.set_xlabel(r"$f\,/\,f^*_{\mathrm{hybrid}}$")
        for ax in axes[1:]:
            ax.set_ylabel("")
        if len(methods) > 1:
            axes[0].set_ylabel("steady detection rate at $k = K$")
        h, lab = axes[0].get_legend_handles_labels()
        fig.legend(h, lab, loc="outside right center")
        extra = ", ".join(x for x in [f"{runs} runs per point" if runs else "",
                                      f"{disturbance} disturbances" if disturbance else ""] if x)
        fig.suptitle(f"{scenario}: power curves" + (f" ({extra})" if extra else ""))
    return fig, arts


#: Undated files, so that the same results give the same bytes.
_METADATA = {"png": {"Software": None}, "pdf": {"CreationDate": None, "Producer": None}}


def _figure_paths(out_dir, name: str, formats) -> list[Path]:
    out_dir = Path(out_dir)
    if not isinstance(name, str) or not name or name in (".", "..") or Path(name).name != name or "\\" in name:
        raise FdsimError(f"name must be a plain file name inside {out_dir}, got {name!r}")
    return [out_dir / f"{name}.{fmt}" for fmt in formats]


def save_figure(fig: Figure, out_dir, name: str, formats=("png", "pdf")) -> list[Path]:
    """Write ``fig`` as ``out_dir/name.png`` (300 dpi) and ``.pdf``, each atomically;
    ``name`` is a plain file name (one that would leave ``out_dir`` is refused)."""
    out_dir = Path(out_dir)
    _figure_paths(out_dir, name, formats)
    paths = []
    with rc_context(STYLE):
        # Lay the figure out once, at the output resolution, and keep that layout
        # for every format (constrained layout would otherwise run per format).
        fig.set_dpi(DPI)
        fig.draw_without_rendering()
        fig.set_layout_engine("none")
        for fmt in formats:
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=DPI, metadata=_METADATA.get(fmt))
            path = out_dir / f"{name}.{fmt}"
            atomic_write_bytes(path, buf.getvalue())
            paths.append(path)
    return paths


def _render_pickled(data: bytes, out_dir: str, name: str, formats) -> list[str]:
    """In a worker process: unpickle a figure and write it by :func:`save_figure`."""
    import pickle  # deferred: only the figure workers unpickle

    return [str(p) for p in save_figure(pickle.loads(data), out_dir, name, formats)]


def _ignore_interrupts() -> None:
    # A Ctrl-C reaches the whole process group: the parent alone handles it (it
    # cancels the figures not started and discards its staged results).
    import signal  # deferred: the figure workers' initialiser

    signal.signal(signal.SIGINT, signal.SIG_IGN)


class FigureWriter:
    """Writes figures by :func:`save_figure`: in this process (``jobs = 1``), or
    on ``jobs`` worker processes, which lay out and render while the caller goes
    on (the next figure, the next scenario's simulation).

    A figure travels to its worker pickled, so the bytes written are those
    :func:`save_figure` writes here (a test holds them equal).  Use it as a
    context manager: leaving it waits for every figure and raises the first
    error; leaving it on an exception cancels the figures not yet started.
    """

    def __init__(self, jobs: int = 1):
        self.jobs = max(1, int(jobs))
        self._pool = None
        self._pending: list = []

    def save(self, fig: Figure, out_dir, name: str, formats=("png", "pdf")) -> list[Path]:
        """Write ``fig`` (now, or on a worker); returns the paths it will have written."""
        paths = _figure_paths(out_dir, name, formats)
        if self.jobs == 1:
            return save_figure(fig, out_dir, name, formats)
        import pickle  # deferred: figures go to their workers pickled

        if self._pool is None:
            import multiprocessing  # deferred: worker processes only with jobs > 1
            from concurrent.futures import ProcessPoolExecutor  # deferred: as above

            self._pool = ProcessPoolExecutor(self.jobs, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_ignore_interrupts)
        data = pickle.dumps(fig, protocol=pickle.HIGHEST_PROTOCOL)
        self._pending.append(self._pool.submit(_render_pickled, data, str(out_dir), name, tuple(formats)))
        return paths

    def wait(self) -> None:
        """Block until every figure submitted is written; raises the first worker's error."""
        pending, self._pending = self._pending, []
        for fut in pending:
            fut.result()

    def close(self, cancel: bool = False) -> None:
        """Wait for the figures (or, with ``cancel``, drop those not started) and stop the workers."""
        try:
            if not cancel:
                self.wait()
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None
            self._pending = []

    def __enter__(self) -> "FigureWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(cancel=exc_type is not None)
