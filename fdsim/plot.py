"""Figures of a system and of its validation, for scripts and notebooks.

Each function returns a :class:`matplotlib.figure.Figure`.  Given ``ax``, it
draws on those axes (a single panel) and returns their figure; without it, it
lays out a new figure (no pyplot state is touched).  :func:`save` writes a
figure as PNG (300 dpi) and PDF.  The drawing itself is in
:mod:`fdsim.report.figures`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from fdsim.errors import SimulationError
from fdsim.report import figures as _fig

__all__ = ["coverage", "power", "mdf", "separation", "save"]


def _study(res: Any):
    """(name, alpha, per_step, power, options) of a Validation or a StudyResult."""
    study = getattr(res, "study", res)
    if not hasattr(study, "per_step"):
        raise SimulationError(f"res must be the result of fdsim.validate (a Monte Carlo study), got "
                              f"{type(res).__name__}")
    name = getattr(getattr(res, "scenario", None), "name", getattr(study, "scenario", ""))
    return name, study.alpha, study.per_step, study.power, study.options


def _analysis(obj: Any):
    an = getattr(obj, "analysis", obj)
    if not hasattr(an, "R") or not hasattr(an, "faults"):
        raise SimulationError(f"analysis must be the result of fdsim.analyse or fdsim.validate, got "
                              f"{type(obj).__name__}")
    return an


def _units(obj: Any):
    sc = getattr(obj, "scenario", None)
    model = getattr(sc, "model", None) if sc is not None else getattr(_analysis(obj), "model", None)
    return getattr(model, "output_units", None), getattr(model, "fault_units", {}) or {}


def _fault_units(res: Any) -> dict:
    """The fault units of a validation's system (none for a bare study result)."""
    try:
        return _units(res)[1]
    except SimulationError:
        return {}


def coverage(res: Any, ax: Any = None, *, method: str = "hybrid", width: str = "double") -> Figure:
    """Per-step false-alarm rate of healthy runs against ``alpha`` and, one
    small panel per fault, the detection rate after the fault.

    Parameters
    ----------
    res : Validation or StudyResult
        The result of :func:`fdsim.validate`.
    ax : matplotlib Axes, optional
        Draw only the healthy panel on these axes.
    method : str
        The detector (``hybrid`` by default).
    width : str
        ``single`` (3.5 in, one column) or ``double`` (7 in, the text width).

    Returns
    -------
    Figure

    Examples
    --------
    >>> import fdsim
    >>> res = fdsim.validate(fdsim.load_scenario("vehicle").system, runs=200, steps=30, seed=1,
    ...                      disturbances=("uniform",), progress=False)
    >>> fig = fdsim.plot.coverage(res)
    >>> len(fig.axes)                        # healthy runs, then one panel per fault
    5
    """
    name, alpha, per_step, _, opts = _study(res)
    if ax is not None:
        _fig.plot_healthy_coverage(per_step, alpha, ax, method=method, level=opts.level)
        ax.legend(loc="upper right")
        return ax.figure
    fig, _ = _fig.figure_coverage(name, per_step, alpha, method=method, onset=opts.onset, level=opts.level,
                                  runs=opts.runs, fault_units=_fault_units(res), width=width)
    return fig


def power(res: Any, ax: Any = None, *, method: str = "hybrid", width: str = "double") -> Figure:
    """Steady detection rate at ``k = K`` against the fault magnitude (the power
    curve; needs ``fdsim.validate(..., power=True)``), ``width`` ``single`` or ``double``.

    Examples
    --------
    >>> import fdsim
    >>> res = fdsim.validate(fdsim.load_scenario("vehicle").system, runs=200, steps=30, seed=1, power=True,
    ...                      disturbances=("uniform",), progress=False)
    >>> "hybrid" in fdsim.plot.power(res).axes[0].get_xlabel()     # in units of the hybrid MDF
    True
    """
    name, alpha, _, pw, opts = _study(res)
    if pw is None or not len(pw):
        raise SimulationError("the result has no power curve: validate with power=True")
    if ax is not None:
        _fig.plot_power(pw, alpha, ax, method=method)
        return ax.figure
    fig, _ = _fig.figure_power(name, pw, alpha, runs=int(pw["runs"].iloc[0]),
                               disturbance=str(pw["disturbance"].iloc[0]), width=width)
    return fig


def mdf(analysis: Any, ax: Any = None, *, kind: str | None = None, fault: str | None = None,
        width: str = "double") -> Figure:
    """The MDF geometry (Figs. 1, 2, 5): the set ``R ⊕ (-R)``, each fault's
    direction and the boundary point at its MDF.

    Parameters
    ----------
    analysis : Analysis or Validation
        The analysis (or a validation, whose analysis is used).
    ax : Axes, optional
        Draw one fault (``fault``, or the first) on these axes.
    kind : str, optional
        ``actuator`` or ``sensor``: only those faults.
    fault : str, optional
        The label of the fault drawn on ``ax``.
    width : str
        ``single`` (3.5 in, one column) or ``double`` (7 in, the text width).

    Examples
    --------
    >>> import fdsim
    >>> an = fdsim.analyse(fdsim.load_scenario("vehicle"))
    >>> len(fdsim.plot.mdf(an, kind="sensor").axes)
    2
    """
    an = _analysis(analysis)
    out_units, fault_units = _units(analysis)
    if ax is not None:
        f = next((x for x in an.faults if fault in (None, x.label)), None)
        if f is None:
            raise KeyError(f"no fault {fault!r}")
        _fig.plot_mdf_geometry(an, f, ax, units=out_units, fault_units=fault_units)
        return ax.figure
    fig, _ = _fig.figure_mdf(getattr(an.model, "name", ""), an, kind, units=out_units, fault_units=fault_units,
                             width=width)
    return fig


def separation(analysis: Any, ax: Any = None, *, kind: str | None = None, fault: str | None = None,
               trajectories: dict | None = None, onset: int = 10, width: str = "double") -> Figure:
    """Healthy set ``R`` and the faulty set at the MDF (Figs. 3, 4, 6), with a
    residual trajectory per fault when ``trajectories`` (label -> (K, n_y)) is given,
    ``width`` ``single`` or ``double``.

    Examples
    --------
    >>> import fdsim
    >>> an = fdsim.analyse(fdsim.load_scenario("vehicle"))
    >>> len(fdsim.plot.separation(an, kind="actuator").axes)
    2
    """
    an = _analysis(analysis)
    out_units, _ = _units(analysis)
    trajectories = trajectories or {}
    if ax is not None:
        f = next((x for x in an.faults if fault in (None, x.label)), None)
        if f is None:
            raise KeyError(f"no fault {fault!r}")
        _fig.plot_set_separation(an, f, ax, trajectory=trajectories.get(f.label), onset=onset, units=out_units)
        return ax.figure
    fig, _ = _fig.figure_separation(getattr(an.model, "name", ""), an, kind, trajectories, onset=onset,
                                    units=out_units, width=width)
    return fig


def save(fig: Figure, folder: str | Path, name: str, caption: str | None = None) -> list[Path]:
    """Write ``fig`` as ``folder/name.png`` (300 dpi) and ``.pdf`` (and, given
    ``caption``, that as ``name.txt``); returns the paths.

    Examples
    --------
    >>> import fdsim, tempfile
    >>> an = fdsim.analyse(fdsim.load_scenario("vehicle"))
    >>> [p.suffix for p in fdsim.plot.save(fdsim.plot.mdf(an, kind="sensor"), tempfile.mkdtemp(), "mdf")]
    ['.png', '.pdf']
    """
    return _fig.save_figure(fig, folder, name, caption=caption)
