"""Isolability: from which magnitude on a fault cannot be taken for another.

The swept-set rule (:class:`fdsim.simulation.detectors.SetDetector`, ``isolation
= "swept"``) names fault ``j`` a candidate when the residual lies in
``S_j = R + {lambda_j g : g >= g_j*}`` (``g_j*`` its MDF, Theorem 5.3).  A fault
``i`` of magnitude ``f`` puts the steady residual in ``R + lambda_i f`` with
probability at least ``1 - alpha`` (19b).  For the pair ``(i, j)`` the *minimal
isolable magnitude* is

    m_ij = inf { m : (R + lambda_i f) ∩ S_j = ∅ for every f > m }.

**As a linear programme.**  ``R + lambda_i f`` meets ``R + lambda_j g`` iff
``lambda_i f - lambda_j g`` lies in ``R - R = <0, 2 G>`` (``R = <c, G>``).  So
the magnitudes ``f >= 0`` at which the sets meet for some ``g >= g_j*`` are the
projection on ``f`` of the convex set

    P_ij = {(f, g, xi) : lambda_i f - lambda_j g = 2 G xi, |xi|_inf <= 1, g >= g_j*},

an interval, and ``m_ij`` is its upper end: ``max f`` over ``P_ij``, one linear
programme (HiGHS) with ``m + 2`` variables and ``n_y`` equalities.  ``f = 0``,
``g = g_j*`` is feasible (``lambda_j g_j*`` is on the boundary of ``R - R``), so
``m_ij >= 0``.

**When it is infinite.**  ``R - R`` is bounded, so the programme is unbounded
iff ``P_ij`` has a recession direction ``(df, dg)`` with ``df > 0``, ``dg >= 0``
and ``lambda_i df = lambda_j dg``: iff ``lambda_i`` is a positive multiple of
``lambda_j`` (parallel, same orientation).  This is decided first, on the sine
of the angle (``tolerances.PARALLEL_SIN_ATOL``); otherwise the programme is
bounded.  Then no magnitude of ``i`` is ever told from ``j``.

**What it guarantees.**  With ``M_i = max(f_i*, max_j m_ij)`` (the fault's
*isolation magnitude*), a fault ``i`` of magnitude ``f > M_i`` at steady state is
isolated correctly (the decision is ``i`` alone) whenever ``r`` is in
``R + lambda_i f``: with probability at least ``1 - alpha`` (19b).  Below
``m_ij`` the sets overlap, so the guarantee is lost, but the isolation rate need
not fall below ``1 - alpha``: the overlap may hold little probability.  What
holds for every ``f`` above the MDF is that ``i`` is always a candidate when
``r`` is in ``R + lambda_i f``, so a wrong single fault (or ``unknown``) is
decided with probability at most ``alpha``; below ``M_i`` the right fault comes
as ``ambiguous`` instead.

References
----------
The paper, Section 5, (18b), (19b), Theorem 5.3.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

from typing import TYPE_CHECKING

import numpy as np

from fdsim import tolerances as tol

if TYPE_CHECKING:  # pandas loads on use (fdsim mdf's start-up time)
    import pandas as pd
from fdsim.analysis.core import Analysis, analyse
from fdsim.errors import FdsimError, SimulationError
from fdsim.sets import lp

__all__ = ["Isolability", "IsolablePair", "isolability", "min_isolable_magnitude", "overlap_witness",
           "NeverIsolableWarning"]


class NeverIsolableWarning(UserWarning):
    """A pair of faults that no magnitude tells apart (parallel fault directions)."""


@dataclass(frozen=True)
class IsolablePair:
    """Fault ``fault`` against the swept set of ``against``.

    ``min_isolable_magnitude`` (absolute units of ``fault``; ``inf``: never) is
    ``m_ij`` of the module docstring; ``min_isolable_mdf`` the same in units of
    ``fault``'s MDF."""

    fault: str
    against: str
    min_isolable_magnitude: float
    mdf: float

    @property
    def isolable(self) -> bool:
        """Whether some magnitude of ``fault`` is never in the swept set of ``against``."""
        return math.isfinite(self.min_isolable_magnitude)

    @property
    def min_isolable_mdf(self) -> float:
        """``min_isolable_magnitude`` in units of ``fault``'s MDF."""
        return self.min_isolable_magnitude / self.mdf

    def to_dict(self) -> dict:
        """A JSON-ready record (``None`` for an infinite magnitude)."""
        m = self.min_isolable_magnitude
        return {"fault": self.fault, "against": self.against,
                "min_isolable_magnitude": m if self.isolable else None,
                "min_isolable_mdf": self.min_isolable_mdf if self.isolable else None,
                "isolable": self.isolable}


@dataclass(frozen=True)
class Isolability:
    """The isolability matrix of a system: every ordered pair of detectable faults.

    Examples
    --------
    >>> import fdsim
    >>> iso = fdsim.isolability(fdsim.load_scenario("vehicle"))
    >>> iso.isolable_at("f1", 2 * iso.mdf["f1"]), iso.isolable_at("s1", 2 * iso.mdf["s1"])
    (True, False)
    """

    pairs: tuple[IsolablePair, ...]
    mdf: dict

    def pair(self, fault: str, against: str) -> IsolablePair:
        """The record of ``fault`` against ``against``."""
        for p in self.pairs:
            if p.fault == fault and p.against == against:
                return p
        raise SimulationError(f"no isolability pair {fault!r} against {against!r}; faults: {', '.join(self.mdf)}")

    def isolation_magnitude(self, fault: str) -> float:
        """``M_i = max(f_i*, max_j m_ij)``: above it, fault ``fault`` is isolated whenever
        the residual is in its faulty set (probability >= 1 - alpha at steady state)."""
        if fault not in self.mdf:
            raise SimulationError(f"fault must be one of {', '.join(self.mdf)}, got {fault!r}")
        return max([self.mdf[fault], *(p.min_isolable_magnitude for p in self.pairs if p.fault == fault)])

    def isolable_at(self, fault: str, magnitude: float) -> bool:
        """Whether ``magnitude`` (absolute) is above the isolation magnitude of ``fault``."""
        return magnitude > self.isolation_magnitude(fault)

    @property
    def never_isolable(self) -> tuple[IsolablePair, ...]:
        """The pairs that no magnitude isolates."""
        return tuple(p for p in self.pairs if not p.isolable)

    def warnings(self) -> list[str]:
        """One line per pair that can never be isolated."""
        return [f"fault {p.fault} can never be isolated from {p.against}: their fault directions are parallel, so "
                f"the faulty set of {p.fault} meets the swept set of {p.against} at every magnitude"
                for p in self.never_isolable]

    def records(self) -> list[dict]:
        """One record per ordered pair: ``fault``, ``against``, ``min_isolable_magnitude``
        (``inf``: never), ``min_isolable_mdf``, ``isolable``."""
        return [{"fault": p.fault, "against": p.against, "min_isolable_magnitude": p.min_isolable_magnitude,
                 "min_isolable_mdf": p.min_isolable_mdf, "isolable": p.isolable} for p in self.pairs]

    def to_frame(self) -> "pd.DataFrame":
        """:meth:`records` as a DataFrame."""
        import pandas as pd  # deferred: fdsim mdf writes the matrix without pandas (start-up time)

        cols = ["fault", "against", "min_isolable_magnitude", "min_isolable_mdf", "isolable"]
        return pd.DataFrame(self.records(), columns=cols)


def _parallel(a: np.ndarray, b: np.ndarray) -> bool:
    """``a`` a positive multiple of ``b``, up to ``PARALLEL_SIN_ATOL`` on the sine of the angle."""
    ua, ub = a / np.linalg.norm(a), b / np.linalg.norm(b)
    sin = float(np.linalg.norm(ua - (ua @ ub) * ub))        # the part of a across b
    return float(ua @ ub) > 0 and sin <= tol.PARALLEL_SIN_ATOL


def _programme(G: np.ndarray, lam_i: np.ndarray, lam_j: np.ndarray, g_min: float, f_fixed: float | None = None):
    """The linear programme of the module docstring: ``max f`` (or, with ``f_fixed``,
    feasibility at that ``f``) over ``lambda_i f - lambda_j g = 2 G xi``, ``|xi| <= 1``,
    ``g >= g_min``.  Variables ``[f, g, xi]``."""
    n, m = G.shape
    A_eq = np.hstack([lam_i[:, None], -lam_j[:, None], -2.0 * G])
    c = np.zeros(m + 2)
    c[0] = -1.0
    f_lo, f_hi = (-np.inf, np.inf) if f_fixed is None else (f_fixed, f_fixed)
    lower = np.r_[f_lo, g_min, np.full(m, -1.0)]
    upper = np.r_[f_hi, np.inf, np.full(m, 1.0)]
    return lp.solve(c if f_fixed is None else np.zeros(m + 2), A_eq, np.zeros(n), lower, upper)


def min_isolable_magnitude(R, lam_i, lam_j, g_min: float) -> float:
    """``m_ij`` for the healthy set ``R``, fault directions ``lam_i`` and ``lam_j``, and
    the MDF ``g_min`` of ``j``: ``inf`` when ``lam_i`` is a positive multiple of
    ``lam_j``, else ``max f`` of the linear programme (at least 0)."""
    lam_i = np.asarray(lam_i, dtype=float)
    lam_j = np.asarray(lam_j, dtype=float)
    if _parallel(lam_i, lam_j):
        return math.inf
    G = R.compact().generators
    res = _programme(G, lam_i, lam_j, g_min)
    if res.status == 3:          # unbounded: parallel beyond the tolerance (cannot happen otherwise)
        return math.inf
    if res.status == 2:          # infeasible: the line lambda_i R meets no swept set of j (n_y >= 3), never overlapping
        return 0.0
    if res.status != 0:
        raise FdsimError(f"isolability: the linear programme failed ({res.message})")
    return max(0.0, float(res.x[0]))


def overlap_witness(R, lam_i, lam_j, g_min: float, f: float) -> np.ndarray | None:
    """A point of ``(R + lambda_i f) ∩ (R + {lambda_j g : g >= g_min})``, or ``None`` when
    they are disjoint: ``r = c + lambda_i f - G xi`` from a feasible ``xi`` of the
    programme at that ``f`` (then ``r = c + lambda_j g + G xi`` as well)."""
    lam_i = np.asarray(lam_i, dtype=float)
    lam_j = np.asarray(lam_j, dtype=float)
    G = R.compact().generators
    res = _programme(G, lam_i, lam_j, g_min, f_fixed=float(f))
    if res.status != 0:
        return None
    xi = res.x[2:]
    return R.center + lam_i * f - G @ xi


def isolability(system, alpha: float | None = None, *, confidence_set: str | None = None,
                analysis: Analysis | None = None, warn: bool = True) -> Isolability:
    """The isolability matrix of ``system`` (a System, Model or Scenario): for every
    ordered pair of faults with a finite MDF, the minimal isolable magnitude.

    Parameters
    ----------
    system : System, Model or Scenario
        The system (a scenario supplies ``alpha`` and the confidence set).
    alpha, confidence_set
        As in :func:`fdsim.analyse`.
    analysis : Analysis, optional
        A finished analysis to reuse (then ``system`` may be ``None``).
    warn : bool
        Issue a :class:`NeverIsolableWarning` for every pair that can never be isolated.

    Returns
    -------
    Isolability

    Examples
    --------
    >>> import fdsim
    >>> iso = fdsim.isolability(fdsim.load_scenario("vehicle"))
    >>> round(iso.isolation_magnitude("s1") / iso.mdf["s1"], 2)        # s1 and s2 are 10 degrees apart
    14.18
    >>> iso.pair("s1", "s2").to_dict()["isolable"], iso.isolable_at("s1", 2 * iso.mdf["s1"])
    (True, False)
    """
    an = analysis if analysis is not None else analyse(system, alpha, confidence_set)
    faults = [f for f in an.faults if f.simulable]
    pairs = []
    for fi in faults:
        for fj in faults:
            if fi is fj:
                continue
            m = min_isolable_magnitude(an.R, fi.direction, fj.direction, fj.mdf)
            pairs.append(IsolablePair(fi.label, fj.label, m, fi.mdf))
    out = Isolability(tuple(pairs), {f.label: f.mdf for f in faults})
    if warn:
        for line in out.warnings():
            warnings.warn(line, NeverIsolableWarning, stacklevel=2)
    return out
