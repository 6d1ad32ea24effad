"""Exact, vectorised membership in a swept set ``R + {lambda f : f >= f*}``.

The faulty set of (18b) at one magnitude, ``R + lambda f``, holds the steady
residual of a fault of exactly that magnitude.  A fault of an unknown magnitude
``f >= f*`` moves the residual somewhere in the union of these sets, the swept
set

    S = R + {lambda f : f >= f*} = {r : r - lambda f in R for some f >= f*}.

It is convex (the Minkowski sum of ``R`` and a ray) but unbounded.  Faults are
non-negative in fdsim, as in the paper's Section 4.2 ("we mainly consider the
case of f_i > 0"): the ray is one-sided.

**Membership by a segment.**  Write ``R = <c, G>``, ``h = sum_k |lambda^T g_k|``
(the support of ``R - c`` in the direction ``lambda``), ``w = h / |lambda|^2`` and
``tau(r) = lambda^T (r - c) / |lambda|^2``.  Every ``f`` with ``r - lambda f``
in ``R`` has ``|lambda^T (r - lambda f - c)| <= h``, that is
``f in [tau - w, tau + w]``.  With ``s = max(f*, tau - w)``,

    r in S   iff   r - lambda s  in  Z = R + lambda [0, 2 w],

because the feasible ``f >= f*`` all lie in ``[s, tau + w]``, an interval of
length at most ``2 w``.  ``Z`` is the zonotope ``<c + lambda w, [G, lambda w]>``:
one generator more than ``R``, of the size of ``R``.  So one fixed
:class:`~fdsim.sets.membership.MembershipOracle` of ``Z`` answers for every
point and every magnitude, exactly up to the oracle's slack, in any dimension,
at the oracle's cost per point (``O(1)`` in the plane) plus one dot product.

The module also gives the interval of feasible ``f`` from an H-representation
(:func:`feasible_interval`): each facet ``a^T x <= b`` of ``R`` is one linear
inequality ``f (a^T lambda) >= a^T r - b`` in ``f``.  It is the independent
reference of the tests and needs the facets (cheap in the plane).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fdsim.errors import ShapeError
from fdsim.sets.membership import MembershipOracle
from fdsim.sets.zonotope import Zonotope

__all__ = ["SweptSetOracle", "feasible_interval"]


@dataclass(frozen=True, eq=False)
class SweptSetOracle:
    """Membership of many points in ``R + {lambda f : f >= f_min}`` (one-sided ray).

    Build it with :meth:`of`.  ``contains(points)`` takes the points as the
    columns of an ``(n, N)`` array, like :class:`MembershipOracle`.

    Examples
    --------
    >>> import numpy as np
    >>> R = Zonotope(np.zeros(2), np.eye(2))                      # the square [-1, 1]^2
    >>> S = SweptSetOracle.of(R, np.array([1.0, 0.0]), 3.0)      # swept to the right from x = 3
    >>> S.contains(np.array([[2.5, 3.0, 40.0, 1.5, 4.0], [0.0, 1.0, -0.5, 0.0, 1.5]]))
    array([ True,  True,  True, False, False])
    """

    oracle: MembershipOracle       # of Z = R + lambda [0, 2 w]
    direction: np.ndarray          # lambda
    f_min: float                   # f*
    center: np.ndarray             # c, the centre of R
    width: float                   # w = h_{R - c}(lambda) / |lambda|^2

    @classmethod
    def of(cls, R: Zonotope, direction, f_min: float) -> "SweptSetOracle":
        """The swept set of ``R`` along ``direction`` (``lambda``, non-zero) from ``f_min``."""
        lam = np.asarray(direction, dtype=float).reshape(-1)
        if lam.shape != (R.dim,):
            raise ShapeError(f"direction must be a vector of length {R.dim}, got shape {np.shape(direction)}")
        nn = float(lam @ lam)
        if not nn > 0 or not np.isfinite(nn):
            raise ShapeError(f"direction must be a finite non-zero vector, got {lam}")
        h = float(np.abs(lam @ R.generators).sum())
        w = h / nn
        Z = Zonotope(R.center + lam * w, np.concatenate([R.generators, (lam * w)[:, None]], axis=1))
        return cls(MembershipOracle(Z), lam, float(f_min), np.array(R.center, dtype=float), w)

    def tau(self, points: np.ndarray) -> np.ndarray:
        """``lambda^T (r - c) / |lambda|^2`` of every column: the magnitude whose
        shift best explains ``r`` along ``lambda``.  The dot product is summed over
        the coordinates in order, element by element (the operations of
        :func:`fdsim._jit.swept_labels`)."""
        lam, c = self.direction, self.center
        with np.errstate(over="ignore", invalid="ignore"):          # non-finite points are outside
            t = lam[0] * (points[0] - c[0])
            for i in range(1, lam.size):
                t = t + lam[i] * (points[i] - c[i])
            return t / float(lam @ lam)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each column of ``points`` (n, N) lies in the swept set; bool (N,).

        Non-finite points are outside."""
        P = np.asarray(points, dtype=float)
        if P.ndim == 1 and self.direction.size == 1:
            P = P[None, :]
        if P.ndim != 2 or P.shape[0] != self.direction.size:
            raise ShapeError(f"points must have shape ({self.direction.size}, N), got {P.shape}")
        s = np.maximum(self.tau(P) - self.width, self.f_min)
        with np.errstate(invalid="ignore"):
            Q = P - self.direction[:, None] * s
        return self.oracle.contains(Q)


def feasible_interval(A: np.ndarray, b: np.ndarray, direction, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: per column ``r`` of ``points`` (n, N), the interval of ``f`` with
    ``A (r - lambda f) <= b`` (``lo > hi`` when there is none).

    Each row ``a^T x <= b_i`` gives ``f (a^T lambda) >= a^T r - b_i``: a lower bound
    of ``f`` where ``a^T lambda > 0``, an upper bound where it is negative, and a
    condition on ``r`` alone where it is zero.  ``r`` lies in
    ``R + {lambda f : f >= f*}`` iff ``max(lo, f*) <= hi``."""
    lam = np.asarray(direction, dtype=float).reshape(-1)
    g = A @ lam                                        # (F,)
    e = A @ points - b[:, None]                        # (F, N): a^T r - b
    pos, neg, zero = g > 0, g < 0, g == 0
    lo = np.max(e[pos] / g[pos, None], axis=0, initial=-np.inf)
    hi = np.min(e[neg] / g[neg, None], axis=0, initial=np.inf)
    if zero.any():
        bad = (e[zero] > 0).any(axis=0)
        lo = np.where(bad, np.inf, lo)
        hi = np.where(bad, -np.inf, hi)
    return lo, hi
