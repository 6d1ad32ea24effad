"""Minimal detectable faults, Theorem 5.3 and its sensor counterpart (Remark 5.3).

For a fault whose steady residual shift is ``lambda * f`` the MDF is the distance
from the origin to the boundary of ``<0, H~'> = R ⊕ (-R)`` along ``lambda`` (proof
of Theorem 5.3, (A.17)), computed two independent ways:

* ``facets``: enumerate the facets of Lemma 2.1 and take ``min_t d_t / |A_t lambda_bar|``;
* ``lp``: ``1 / ||lambda_bar||_Z`` with the zonotope norm
  ``min ||xi||_inf s.t. H~ xi = lambda_bar``, a linear programme.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np

from itertools import combinations

from fdsim import tolerances as tol
from fdsim.errors import FdsimError
from fdsim.sets import lp
from fdsim.sets.zonotope import Zonotope, nx_cross

from fdsim.choices import FAULT_KINDS  # noqa: E402  (re-exported)


def fault_direction(model, kind: str, index: int) -> np.ndarray:
    """Steady residual shift per unit fault.

    Actuator (15)-(17): ``lambda_i = C (I - A + L C)^{-1} G_i``.
    Sensor: ``sigma_i = (I - C (I - A + L C)^{-1} L) P_i``, since the error obeys
    ``e+ = A_cl e - L P_i s`` and ``r = C e + P_i s``.
    """
    M = np.eye(model.n_x) - model.A_cl
    col = model.fault_column(kind, index)
    if kind == "actuator":
        return model.C @ np.linalg.solve(M, col)
    return col - model.C @ np.linalg.solve(M, model.L @ col)


@dataclass(frozen=True, eq=False)
class FaultMDF:
    """The MDF of one fault, with how it was obtained.

    ``mdf`` is ``inf`` when the fault does not move the steady residual.
    ``facet_normal``/``facet_offset`` describe the facet ``a^T r = d`` of
    ``<0, H~'>`` (in units of ``lambda``, unscaled by ``||lambda||``) hit by
    ``lambda * f*``; ``None`` when the LP was used alone.
    ``faulty_set`` is ``R^{a,i}`` or ``R^{s,i}`` at the MDF, (18b).
    ``method`` is ``facets+lp``, ``facets``, ``lp``, ``none`` (lambda = 0, MDF
    infinite) or ``degenerate`` (``R`` flat, or nearly flat, across lambda: the
    MDF shift ``||lambda|| f*`` is below ``MDF_RESOLUTION_RTOL`` times the size of
    ``R``, or 0 when lambda leaves the affine hull of ``R``; no simulation at a
    multiple of it is meaningful).
    """

    kind: str
    index: int
    direction: np.ndarray
    mdf: float
    method: str
    mdf_facets: float | None
    mdf_lp: float | None
    n_facets: int
    facet_normal: np.ndarray | None
    facet_offset: float | None
    faulty_set: Zonotope | None

    @property
    def label(self) -> str:
        """Short label: ``f<index>`` for an actuator fault, ``s<index>`` for a sensor fault."""
        return f"{'f' if self.kind == 'actuator' else 's'}{self.index}"

    @property
    def simulable(self) -> bool:
        """Whether a fault at a multiple of the MDF can be simulated: finite, > 0
        and not degenerate."""
        return bool(np.isfinite(self.mdf) and self.mdf > 0 and self.method != "degenerate")

    @property
    def agreement(self) -> float | None:
        """Relative difference between the facet and LP values (when both exist)."""
        if self.mdf_facets is None or self.mdf_lp is None or not np.isfinite(self.mdf):
            return None
        return abs(self.mdf_facets - self.mdf_lp) / max(abs(self.mdf_lp), 1e-300)


def mdf_facets(direction: np.ndarray, A_h: np.ndarray, b_h: np.ndarray) -> tuple[float, int]:
    """Theorem 5.3: ``f* = min_t d_t / |A_t lambda_bar|`` over facets (A_h, b_h) of
    ``<0, H~'>`` (unit normals), ``lambda_bar`` the unit direction.  Returns
    ``(f* / ||lambda||, t)`` so that ``f*`` is in fault units."""
    nrm = float(np.linalg.norm(direction))
    lam_bar = direction / nrm
    proj = np.abs(A_h @ lam_bar)
    with np.errstate(divide="ignore"):
        ratios = np.where(proj > 0, b_h / np.where(proj > 0, proj, 1.0), np.inf)
    t = int(np.argmin(ratios))
    return float(ratios[t]) / nrm, t


def compute_mdf(
    R: Zonotope,
    direction: np.ndarray,
    kind: str,
    index: int,
    *,
    facets: tuple[np.ndarray, np.ndarray] | None,
    method: str = "auto",
    zero_atol: float = 1e-14,
) -> FaultMDF:
    """MDF of one fault against the healthy set ``R``.

    ``facets`` is the H-representation of ``<0, 2 H_R>`` (or ``None`` when it is
    too large, in which case only the LP is used).
    """
    D = Zonotope(np.zeros(R.dim), 2.0 * R.generators)        # R ⊕ (-R), proof of Thm 5.3
    nrm = float(np.linalg.norm(direction))
    scale = max(1.0, float(np.abs(R.generators).max(initial=0.0)))
    if nrm <= zero_atol * scale:
        return FaultMDF(kind, index, direction, np.inf, "none", None, None, 0, None, None, None)
    f_lp = None
    if method in ("auto", "lp", "both") or facets is None:
        f_lp = mdf_lp_certified(D, direction).mdf
    f_fac = normal = offset = None
    n_fac = 0
    if facets is not None and method in ("auto", "facets", "both"):
        A_h, b_h = facets
        n_fac = A_h.shape[0]
        f_fac, t = mdf_facets(direction, A_h, b_h)
        sign = 1.0 if A_h[t] @ direction > 0 else -1.0
        normal, offset = sign * A_h[t], float(b_h[t])
    used = "facets+lp" if (f_fac is not None and f_lp is not None) else ("facets" if f_fac is not None else "lp")
    f = f_fac if f_fac is not None else f_lp
    lo, hi = R.interval_hull()
    resolution = tol.MDF_RESOLUTION_RTOL * max(float(np.max(hi - lo)) / 2.0, 1e-300)
    if f_lp == 0.0:
        # R is flat and lambda leaves its affine hull: any fault leaves R, and the
        # facet value is only the flatness slack.  Reported as 0, flagged degenerate.
        used, f = "degenerate", 0.0
    elif f * nrm < resolution:
        # R is (nearly) flat across lambda: the MDF shift is below what a floating
        # point membership test can resolve.  The value is kept, flagged degenerate.
        used = "degenerate"
    return FaultMDF(kind, index, direction, float(f), used, f_fac, f_lp, n_fac, normal, offset,
                    R + direction * f)


def difference_facets(R: Zonotope, max_facets: int | None = None):
    """H-representation of ``<0, 2 H_R>`` or ``None`` when its facet count
    ``2 C(m, n_y - 1)`` exceeds ``max_facets`` (default ``tol.MAX_FACETS``, and
    ``tol.MAX_FACETS_3D`` in three dimensions, where the cross products are
    2x2 determinants and the enumeration stays cheap)."""
    if max_facets is None:
        max_facets = tol.MAX_FACETS_3D if R.dim == 3 else tol.MAX_FACETS
    D = Zonotope(np.zeros(R.dim), 2.0 * R.generators).compact()
    count = 2 * comb(D.n_generators, max(R.dim - 1, 0))
    if count > max_facets:
        return None, count
    return D.halfspaces(max_facets=max_facets), count


@dataclass(frozen=True, eq=False)
class CertifiedLP:
    """The LP value of the MDF with the certificate that makes it an upper bound.

    ``mdf = h_D(y) / (y^T lambda)`` for a direction ``y`` (the equality duals of
    the zonotope-norm programme, polished by a local facet search).  For every
    ``y`` with ``y^T lambda > 0`` this ratio is at least the distance from the
    origin to the boundary of ``D`` along ``lambda``, because the support
    function bounds the gauge (``f lambda in D`` implies ``f y^T lambda <=
    h_D(y)``).  So the value never falls below the MDF, whatever entries the
    solver dropped (HiGHS drops matrix entries under 1e-9) or rounded; the
    sums are rounded upward.  ``raw`` is HiGHS's primal optimum, which can be
    below; ``polish_steps``: facet searches that lowered the bound.
    """

    mdf: float
    normal: np.ndarray
    raw: float
    polish_steps: int


def _ratio(G: np.ndarray, y: np.ndarray, lam: np.ndarray) -> float:
    """``h_<0,G>(y) / (y^T lam)``, rounded upward (``inf`` when ``y^T lam <= 0``)."""
    den = float(y @ lam)
    if not den > 0:
        return np.inf
    terms = np.abs(y @ G)
    u = np.finfo(float).eps
    num = float(terms.sum()) * (1.0 + 2.0 * (terms.size + lam.size) * u)
    return num / (den * (1.0 - 2.0 * lam.size * u))


def _polish(G: np.ndarray, y: np.ndarray, lam: np.ndarray, best: float, width: int, rounds: int):
    """Local facet search around ``y``: the facet normals spanned by ``n - 1`` of the
    ``width`` generators most nearly orthogonal to ``y`` (Lemma 2.1), kept when they
    lower the bound."""
    n, m = G.shape
    steps = 0
    lengths = np.linalg.norm(G, axis=0)
    for _ in range(rounds):
        cosines = np.abs(y @ G) / (lengths * np.linalg.norm(y))
        near = np.argsort(cosines, kind="stable")[:min(width, m)]
        if n == 1:
            cands = np.ones((1, 1))
        else:
            combos = np.array(list(combinations(near, n - 1)))
            cands = nx_cross(np.moveaxis(G[:, combos], 0, 1))
        improved = False
        for c in cands:
            nc = np.linalg.norm(c)
            if not nc > 0:
                continue
            c = c / nc
            c = c if c @ lam > 0 else -c
            r = _ratio(G, c, lam)
            if r < best:
                best, y, improved = r, c, True
        if not improved:
            break
        steps += 1
    return best, y, steps


def mdf_lp_certified(D: Zonotope, direction: np.ndarray, *, width: int = 16, rounds: int = 6) -> CertifiedLP:
    """MDF along ``direction`` from the zonotope-norm LP, as a certified upper
    bound (:class:`CertifiedLP`); ``D = <0, H~'>`` (proof of Theorem 5.3).

    The LP ``max s : H xi = s lambda_bar, |xi| <= 1`` is solved by HiGHS on the
    scaled generators; its equality duals give ``y``, and ``h_D(y) / (y^T lambda)``
    is evaluated on the unscaled generators.  A flat ``D`` goes through
    :meth:`Zonotope.norm` (``lambda`` outside its span: MDF 0).
    """
    z = D.compact()
    G = z.generators
    n, m = G.shape
    lam = np.asarray(direction, float)
    if m == 0 or z._range_basis()[1] < n:
        zn = D.norm(lam)
        f = 0.0 if not np.isfinite(zn) else 1.0 / zn
        return CertifiedLP(float(f), np.full(n, np.nan), float(f), 0)
    nrm = float(np.linalg.norm(lam))
    lam_bar = lam / nrm
    scale = float(np.abs(G).sum(axis=1).max())
    A_eq = np.hstack([G / scale, -lam_bar[:, None]])
    cost = np.zeros(m + 1)
    cost[m] = -1.0
    lower = np.r_[np.full(m, -1.0), 0.0]
    upper = np.r_[np.full(m, 1.0), np.inf]
    res = lp.solve(cost, A_eq, np.zeros(n), lower, upper, feasibility_tol=tol.LP_FEASIBILITY_TOL)
    if res.status != 0:
        raise FdsimError(f"MDF linear programme failed: {res.message}")
    raw = float(res.x[m]) * scale / nrm
    y = res.eq_duals
    if not np.any(y):
        y = lam_bar.copy()
    y = y if y @ lam > 0 else -y
    best, y, steps = _polish(G, y, lam, _ratio(G, y, lam), width, rounds)
    return CertifiedLP(float(best), y / np.linalg.norm(y), raw, steps)
