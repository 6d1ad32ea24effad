"""Zonotopes in generator representation.

A zonotope :math:`\\langle c, H \\rangle \\subset \\mathbb{R}^n` with centre
:math:`c \\in \\mathbb{R}^n` and generator matrix :math:`H \\in \\mathbb{R}^{n
\\times m}` is the set

.. math::

    \\langle c, H \\rangle = \\{ c + H \\xi : \\|\\xi\\|_\\infty \\le 1 \\},

the Minkowski sum of the ``m`` segments :math:`[-h_j, h_j]` shifted by ``c``.
Linear maps and Minkowski sums are exact and cheap in this representation,
which is why bounded uncertainties are propagated with zonotopes.

This module provides the immutable :class:`Zonotope` (set operations, support
function, generator compaction and order reduction, the H-representation,
point membership, the zonotope norm and the vertices of planar zonotopes) and
:func:`nx_cross`, the n-dimensional cross product used to enumerate facets.

All tolerances are taken from :mod:`fdsim.tolerances`.

References
----------
.. [1] M. Althoff, "Reachability analysis and its application to the safety
   assessment of autonomous cars", PhD thesis, Technische Universitaet
   Muenchen, 2010.
.. [2] A. Girard, "Reachability of uncertain linear systems using zonotopes",
   in Hybrid Systems: Computation and Control (HSCC 2005), LNCS 3414,
   pp. 291-305, 2005.
.. [3] A.-K. Kopetzki, B. Schuermann and M. Althoff, "Methods for order
   reduction of zonotopes", in Proc. 56th IEEE Conference on Decision and
   Control, pp. 5626-5633, 2017.
.. [4] "Confidence set-based analysis of minimal detectable fault under hybrid
   Gaussian and bounded uncertainties", Definition 2.1 (n-dimensional cross
   product) and Lemma 2.1 (halfspace representation of a zonotope).
.. [5] A. Kulmburg and M. Althoff, "On the co-NP-completeness of the zonotope
   containment problem", European Journal of Control, vol. 62, pp. 84-91,
   2021 (zonotope norm).
"""

import itertools
import math
from numbers import Real

import numpy as np

from fdsim import tolerances
from fdsim.errors import FdsimError, ScenarioError, ShapeError, TooManyFacetsError

__all__ = ["Zonotope", "nx_cross"]

#: Number of float64 entries allowed in one temporary array of a chunked
#: product (bounds the memory of support and membership evaluations; small
#: enough to stay in cache).
_CHUNK_ENTRIES = 1 << 18
#: Number of LP variables allowed in one block-diagonal norm programme.
_LP_MAX_VARIABLES = 200_000


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def _float_array(value, name):
    """Return ``value`` as a new C-contiguous float64 array.

    Raises
    ------
    ScenarioError
        If ``value`` is not numeric.
    """
    try:
        return np.array(value, dtype=np.float64, order="C", copy=True)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{name} must be numeric") from exc


def _check_finite(array, name):
    if not np.all(np.isfinite(array)):
        raise ScenarioError(f"{name} contains NaN or infinite values")


def _as_scalar(value):
    """Return ``value`` as a float if it is a real scalar, else ``None``."""
    if isinstance(value, np.ndarray):
        if value.ndim == 0 and np.issubdtype(value.dtype, np.number) \
                and not np.iscomplexobj(value):
            return float(value)
        return None
    if isinstance(value, Real):
        return float(value)
    return None


def _abs_row_sums(D, H):
    """Row sums of ``|D @ H|`` evaluated in row chunks of bounded size.

    Parameters
    ----------
    D : ndarray, shape (k, n)
    H : ndarray, shape (n, m)

    Returns
    -------
    ndarray, shape (k,)
    """
    k, m = D.shape[0], H.shape[1]
    if m == 0:
        return np.zeros(k)
    step = max(1, _CHUNK_ENTRIES // m)
    out = np.empty(k)
    for start in range(0, k, step):
        block = D[start:start + step] @ H
        out[start:start + step] = np.abs(block, out=block).sum(axis=1)
    return out


def _canonical_signs(U):
    """Signs that make parallel unit vectors point the same way.

    The sign of each row is that of its first component whose magnitude is at
    least ``0.5 / sqrt(n)``; such a component exists because a unit vector has
    one of magnitude at least ``1 / sqrt(n)``.  Rows that are parallel up to a
    tiny angle pick the same component, hence consistent signs.

    Parameters
    ----------
    U : ndarray, shape (m, n)
        Unit vectors as rows.

    Returns
    -------
    ndarray, shape (m,)
        Entries +1 or -1.
    """
    m, n = U.shape
    first = np.argmax(np.abs(U) >= 0.5 / math.sqrt(n), axis=1)
    signs = np.sign(U[np.arange(m), first])
    signs[signs == 0] = 1.0
    return signs


def _group_parallel(U, atol):
    """Group unit vectors that are parallel or anti-parallel.

    The vectors are given a canonical sign, sorted by their projection on a
    fixed generic direction, and cut into runs whose consecutive projections
    differ by at most ``atol``.  Each run's first member leads a group that
    takes every run member within Euclidean distance ``atol`` of it; the
    remaining members are regrouped the same way until none is left.
    Typically one pass suffices, so the cost is dominated by the sort.

    Parameters
    ----------
    U : ndarray, shape (m, n)
        Unit vectors as rows.
    atol : float
        Two canonical vectors closer than this belong to the same group
        (for unit vectors this is about the sine of the angle between them).

    Returns
    -------
    labels : ndarray of int, shape (m,)
        Group index of each row; groups are numbered in order of their first
        member.
    signs : ndarray, shape (m,)
        ``signs[i] * U[i]`` points like the other members of its group.
    n_groups : int
    """
    m, n = U.shape
    signs = _canonical_signs(U)
    V = U * signs[:, None]
    probe = np.sqrt(np.arange(2.0, n + 2.0))
    probe /= np.linalg.norm(probe)
    order = np.argsort(V @ probe, kind="stable")
    Vs = V[order]
    ps = Vs @ probe
    leader = np.empty(m, dtype=np.intp)   # sorted position of the leader
    active = np.arange(m)
    while active.size:
        starts = np.ones(active.size, dtype=bool)
        starts[1:] = np.diff(ps[active]) > atol
        run_start = np.maximum.accumulate(
            np.where(starts, np.arange(active.size), 0))
        lead = active[run_start]
        close = np.linalg.norm(Vs[active] - Vs[lead], axis=1) <= atol
        close[starts] = True            # leaders always settle: termination
        leader[active[close]] = lead[close]
        active = active[~close]
    representative = np.empty(m, dtype=np.intp)
    representative[order] = order[leader]
    _, inverse = np.unique(representative, return_inverse=True)
    inverse = inverse.ravel()
    n_groups = int(inverse.max()) + 1 if m else 0
    first = np.full(n_groups, m, dtype=np.intp)
    np.minimum.at(first, inverse, np.arange(m))
    rank = np.empty(n_groups, dtype=np.intp)
    rank[np.argsort(first, kind="stable")] = np.arange(n_groups)
    return rank[inverse], signs, n_groups


def _dedup_normals(N, spread=None, atol=tolerances.DUPLICATE_NORMAL_ATOL):
    """Keep one unit normal per group of (anti-)parallel normals.

    Parameters
    ----------
    N : ndarray, shape (f, d)
        Unit normals as rows.
    spread : ndarray, shape (f,), optional
        Value attached to each normal; a group keeps the largest one, which
        keeps the resulting halfspaces outer (valid) ones.
    atol : float
        Grouping tolerance, see :func:`_group_parallel`.

    Returns
    -------
    N : ndarray, shape (g, d)
    spread : ndarray, shape (g,) or None
    """
    if N.shape[0] <= 1:
        return N, spread
    labels, _, n_groups = _group_parallel(N, atol)
    if n_groups == N.shape[0]:
        return N, spread
    _, first = np.unique(labels, return_index=True)
    if spread is None:
        return N[first], None
    kept = np.full(n_groups, -np.inf)
    np.maximum.at(kept, labels, spread)
    return N[first], kept


def nx_cross(H):
    """n-dimensional cross product of ``n - 1`` vectors in R^n.

    For :math:`H \\in \\mathbb{R}^{n \\times (n-1)}` ([4]_, Definition 2.1)

    .. math::

        nX(H) = \\left[\\det H^{(1)}, \\dots, (-1)^{i+1} \\det H^{(i)}, \\dots,
        (-1)^{n+1} \\det H^{(n)}\\right]^T,

    where :math:`H^{(i)}` is ``H`` without its ``i``-th row.  The result is
    orthogonal to every column of ``H`` and, by Laplace expansion,
    :math:`v^T nX(H) = \\det[v, H]` for every ``v``.  It vanishes exactly when
    the columns are linearly dependent.  For ``n = 1`` the product of no
    vectors is ``[1]``.

    Parameters
    ----------
    H : array_like, shape (..., n, n-1)
        One matrix or a stack of matrices; stacks are processed at once.

    Returns
    -------
    ndarray, shape (..., n)

    Raises
    ------
    ShapeError
        If the last two dimensions are not ``(n, n - 1)`` with ``n >= 1``.

    References
    ----------
    .. [4] "Confidence set-based analysis of minimal detectable fault under
       hybrid Gaussian and bounded uncertainties", Definition 2.1.

    Examples
    --------
    >>> nx_cross([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    array([0., 0., 1.])
    """
    H = np.asarray(H, dtype=np.float64)
    if H.ndim < 2 or H.shape[-2] < 1 or H.shape[-1] != H.shape[-2] - 1:
        raise ShapeError(
            f"nx_cross needs an array of shape (..., n, n-1), got {H.shape}")
    n = H.shape[-2]
    out = np.empty(H.shape[:-2] + (n,))
    for i in range(n):
        minor = np.delete(H, i, axis=-2)
        out[..., i] = (-1.0) ** i * np.linalg.det(minor)
    return out + 0.0                    # + 0.0 turns -0.0 into 0.0


def _facets_2d(G):
    """Facet normals of a full-dimensional planar zonotope.

    The normal of the facet pair spanned by ``g_j`` is ``g_j`` rotated by 90
    degrees (the 2-D cross product).  With the generators flipped to the upper
    half-plane and sorted by angle, ``g_j x g_k`` is non-negative exactly for
    ``k`` after ``j``, so all sums ``sum_k |n_j . g_k|`` follow from one
    cumulative sum in O(m log m).

    Parameters
    ----------
    G : ndarray, shape (2, m)
        Non-zero, pairwise non-parallel generators.

    Returns
    -------
    N : ndarray, shape (m, 2)
        Unit normals.
    spread : ndarray, shape (m,)
        ``sum_k |N[j] . g_k|``.
    """
    flip = (G[1] < 0) | ((G[1] == 0) & (G[0] < 0))
    Gu = np.where(flip, -G, G)
    Gs = Gu[:, np.argsort(np.arctan2(Gu[1], Gu[0]), kind="stable")]
    before = np.cumsum(Gs, axis=1) - Gs
    after_minus_before = Gs.sum(axis=1)[:, None] - 2.0 * before - Gs
    cross = Gs[0] * after_minus_before[1] - Gs[1] * after_minus_before[0]
    lengths = np.hypot(Gs[0], Gs[1])
    N = np.stack([-Gs[1], Gs[0]], axis=1) / lengths[:, None]
    spread = np.maximum(cross / lengths, 0.0)
    return N, spread


def _facets_nd(G):
    """Facet normals of a full-dimensional zonotope in R^d, d >= 3.

    Every choice of ``d - 1`` generators with a non-degenerate cross product
    spans a facet pair ([4]_, Lemma 2.1).  The cross products are computed on
    stacked minors in chunks; degenerate choices are skipped and duplicate
    normals removed.

    Parameters
    ----------
    G : ndarray, shape (d, m)
        Generators of rank ``d``.

    Returns
    -------
    N : ndarray, shape (f, d)
        Unit normals, one per facet pair.
    spread : ndarray, shape (f,)
        ``sum_k |N[j] . g_k|``.
    """
    d, m = G.shape
    if m == d:
        # A parallelotope {x : |G^-1 x|_inf <= 1}: its facet normals are the rows of
        # G^-1, exactly and at the cost of one inverse (the choices of d - 1
        # generators below would cost d determinants of order d - 1 each).
        Ginv = np.linalg.inv(G)
        N = Ginv / np.linalg.norm(Ginv, axis=1)[:, None]
        if np.all(np.isfinite(N)):
            return N, _abs_row_sums(N, G)
    k = d - 1
    count = math.comb(m, k)
    index = np.fromiter(
        itertools.chain.from_iterable(itertools.combinations(range(m), k)),
        dtype=np.intp, count=count * k).reshape(count, k)
    # Each generator scaled by a power of two close to 1 / its length: exact in
    # floating point (the normals are bit-for-bit those of G), and the minors stay
    # far from overflow and underflow in any dimension.
    lengths = np.linalg.norm(G, axis=0)
    Gs = G * np.exp2(-np.round(np.log2(lengths)))
    step = max(1, _CHUNK_ENTRIES // (d * d))
    pieces = []
    for start in range(0, count, step):
        chosen = index[start:start + step]
        M = np.moveaxis(Gs[:, chosen], 0, 1)
        X = nx_cross(M)
        size = np.linalg.norm(X, axis=1)
        # Scale-free degeneracy test: the chosen (nearly unit) generators are
        # independent when their singular values are not too spread.  (Their
        # volume |X| shrinks geometrically with d even for independent random
        # generators, so a test on |X| rejects every choice near d = 50.)
        sv = np.linalg.svd(M, compute_uv=False)
        ok = (sv[:, -1] > tolerances.DEGENERATE_NORMAL_RTOL * sv[:, 0]) & (size > 0) & np.isfinite(size)
        pieces.append(X[ok] / size[ok, None])
    N = np.concatenate(pieces, axis=0)
    N, _ = _dedup_normals(N)
    return N, _abs_row_sums(N, G)


# ---------------------------------------------------------------------------
# the zonotope
# ---------------------------------------------------------------------------
class Zonotope:
    """Immutable zonotope <c, H> = {c + H xi : ||xi||_inf <= 1} in R^n.

    Parameters
    ----------
    center : array_like, shape (n,)
        Centre ``c``; a scalar is a centre in R^1.
    generators : array_like, shape (n, m), optional
        Generator matrix ``H``, one generator per column; ``m`` may be 0.
        ``None`` (the default) means no generators, i.e. the point ``c``.

    Raises
    ------
    ShapeError
        If the shapes are inconsistent.
    ScenarioError
        If an entry is not a finite number.

    Notes
    -----
    Centre and generators are stored as float64 copies marked read-only, and
    attributes cannot be rebound, so a zonotope never changes after
    construction.  Derived quantities (compacted form, range basis,
    H-representation) are therefore computed once and cached.

    Operators (``Z``, ``W`` zonotopes of equal dimension, ``v`` a vector,
    ``s`` a real scalar, ``M`` a ``(p, n)`` matrix):

    ========================  ===============================================
    ``Z + W``                 Minkowski sum ``<c_Z + c_W, [H_Z, H_W]>``
    ``Z + v``, ``v + Z``      translation
    ``Z - v``, ``v - Z``      translation (of ``Z``, resp. ``-Z``)
    ``-Z``                    ``<-c, -H>``
    ``M @ Z``                 linear map ``<M c, M H>``
    ``s * Z``, ``Z * s``      scaling about the origin ``<s c, s H>``
    ========================  ===============================================

    ``Z - W`` raises :class:`TypeError`: the Minkowski difference is not a
    zonotope in general.  ``__array_ufunc__ = None`` makes NumPy defer to
    these methods, so ``M @ Z`` with an ndarray ``M`` works.

    References
    ----------
    .. [1] M. Althoff, "Reachability analysis and its application to the
       safety assessment of autonomous cars", PhD thesis, TU Muenchen, 2010.
    .. [2] A. Girard, "Reachability of uncertain linear systems using
       zonotopes", HSCC 2005, LNCS 3414, pp. 291-305.

    Examples
    --------
    >>> import numpy as np
    >>> Z = Zonotope([0.0, 0.0], [[1.0, 0.5], [0.0, 0.5]])
    >>> [v.tolist() for v in Z.interval_hull()]
    [[-1.5, -0.5], [1.5, 0.5]]
    >>> (np.eye(2) @ Z + [1.0, 0.0]).center.tolist()
    [1.0, 0.0]
    """

    __slots__ = ("_c", "_H", "_cache")
    __array_ufunc__ = None

    def __init__(self, center, generators=None):
        c = _float_array(center, "center")
        if c.ndim == 0:
            c = c.reshape(1)
        if c.ndim != 1 or c.size == 0:
            raise ShapeError(
                f"center must be a non-empty vector, got shape {c.shape}")
        n = c.size
        if generators is None:
            H = np.zeros((n, 0))
        else:
            H = _float_array(generators, "generators")
            if H.ndim == 1 and H.size == 0:
                H = np.zeros((n, 0))
            if H.ndim != 2 or H.shape[0] != n:
                raise ShapeError(
                    f"generators must have shape ({n}, m), got {H.shape}")
        _check_finite(c, "center")
        _check_finite(H, "generators")
        self._hold(c, H)

    def _hold(self, c, H):
        """Keep the checked centre and generators, read-only, with an empty cache."""
        c.setflags(write=False)
        H.setflags(write=False)
        object.__setattr__(self, "_c", c)
        object.__setattr__(self, "_H", H)
        object.__setattr__(self, "_cache", {})

    def __setattr__(self, name, value):
        raise AttributeError("Zonotope objects are immutable")

    def __delattr__(self, name):
        raise AttributeError("Zonotope objects are immutable")

    def __reduce__(self):
        return (type(self), (np.array(self._c), np.array(self._H)))

    # -- constructors -------------------------------------------------------
    @classmethod
    def box(cls, radius, center=None):
        """Axis-aligned box ``{x : |x_i - c_i| <= r_i}``.

        Parameters
        ----------
        radius : float or array_like, shape (n,)
            Half-widths, non-negative.  A scalar is used in every direction
            and then needs ``center`` to fix the dimension.
        center : array_like, shape (n,), optional
            Centre; the origin by default (vector ``radius`` only).

        Returns
        -------
        Zonotope
            ``<c, diag(r)>`` without the columns of zero radii.

        Raises
        ------
        ScenarioError
            If a radius is negative or not finite, or ``radius`` is a scalar
            and ``center`` is missing.
        ShapeError
            If the shapes of ``radius`` and ``center`` disagree.
        """
        r = _float_array(radius, "radius")
        if center is not None:
            c = _float_array(center, "center")
            if c.ndim != 1 or c.size == 0:
                raise ShapeError(
                    f"center must be a non-empty vector, got shape {c.shape}")
        if r.ndim == 0:
            if center is None:
                raise ScenarioError(
                    "a scalar box radius needs a center to fix the dimension")
            r = np.full(c.shape, float(r))
        elif r.ndim != 1 or r.size == 0:
            raise ShapeError(
                f"radius must be a scalar or a vector, got shape {r.shape}")
        elif center is None:
            c = np.zeros_like(r)
        elif c.shape != r.shape:
            raise ShapeError(
                f"radius has shape {r.shape} but center has shape {c.shape}")
        _check_finite(r, "radius")
        if np.any(r < 0):
            raise ScenarioError("box radii must be non-negative")
        return cls(c, np.diag(r)[:, r > 0])

    @classmethod
    def from_bounds(cls, lo, hi):
        """Axis-aligned box ``{x : lo <= x <= hi}``.

        Parameters
        ----------
        lo, hi : array_like, shape (n,)
            Lower and upper bounds, ``lo <= hi``.

        Returns
        -------
        Zonotope

        Raises
        ------
        ShapeError
            If ``lo`` and ``hi`` are not vectors of equal length.
        ScenarioError
            If a bound is not finite or ``lo > hi`` somewhere.
        """
        lo = _float_array(lo, "lo")
        hi = _float_array(hi, "hi")
        if lo.ndim != 1 or lo.shape != hi.shape or lo.size == 0:
            raise ShapeError(
                f"lo and hi must be vectors of equal length, got {lo.shape} "
                f"and {hi.shape}")
        _check_finite(lo, "lo")
        _check_finite(hi, "hi")
        if np.any(lo > hi):
            raise ScenarioError("lower bounds must not exceed upper bounds")
        return cls.box((hi - lo) / 2.0, center=(lo + hi) / 2.0)

    @classmethod
    def point(cls, c):
        """The single point ``c`` as a zonotope without generators.

        Parameters
        ----------
        c : array_like, shape (n,)

        Returns
        -------
        Zonotope
            ``<c, H>`` with ``H`` of shape ``(n, 0)``.
        """
        return cls(c, None)

    # -- basic properties ---------------------------------------------------
    @property
    def center(self):
        """ndarray, shape (n,): the centre (read-only)."""
        return self._c

    @property
    def generators(self):
        """ndarray, shape (n, m): the generators as columns (read-only)."""
        return self._H

    @property
    def dim(self):
        """int: dimension ``n`` of the ambient space."""
        return self._c.size

    @property
    def n_generators(self):
        """int: number ``m`` of generators (zero ones included)."""
        return self._H.shape[1]

    def __repr__(self):
        return f"Zonotope(dim={self.dim}, n_generators={self.n_generators})"

    # -- arithmetic ---------------------------------------------------------
    def _vector(self, value):
        """``value`` as a translation vector of this dimension, or ``None``."""
        if isinstance(value, (str, bytes)):
            return None
        try:
            v = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if v.ndim == 0 and self.dim == 1:
            v = v.reshape(1)
        if v.shape != (self.dim,):
            raise ShapeError(
                f"translation vector must have shape ({self.dim},), "
                f"got {v.shape}")
        return v

    def _same_dim(self, other):
        if other.dim != self.dim:
            raise ShapeError(
                f"zonotopes live in R^{self.dim} and R^{other.dim}")

    def __add__(self, other):
        if isinstance(other, Zonotope):
            self._same_dim(other)
            return Zonotope(self._c + other._c,
                            np.concatenate([self._H, other._H], axis=1))
        v = self._vector(other)
        if v is None:
            return NotImplemented
        return self._translated(v)

    __radd__ = __add__

    def _translated(self, v):
        """``self + v``, sharing this zonotope's read-only generator matrix.

        A translate keeps the generators, so it holds the same array instead of
        a copy: the MDF sets ``R + f lambda`` of a long MDF-within-d table would
        otherwise copy every ``H_R``.  Only the new centre is checked.
        """
        c = self._c + v                               # a new float64 vector (v is one)
        _check_finite(c, "center")
        Z = object.__new__(Zonotope)
        Z._hold(c, self._H)
        return Z

    def __sub__(self, other):
        if isinstance(other, Zonotope):
            raise TypeError(
                "Minkowski difference of zonotopes is not supported; use "
                "Z + (-W) for the Minkowski sum Z ⊕ (-W)")
        v = self._vector(other)
        if v is None:
            return NotImplemented
        return self._translated(-v)

    def __rsub__(self, other):
        v = self._vector(other)
        if v is None:
            return NotImplemented
        return Zonotope(v - self._c, -self._H)

    def __neg__(self):
        return Zonotope(-self._c, -self._H)

    def __rmatmul__(self, matrix):
        M = np.asarray(matrix, dtype=np.float64)
        if M.ndim != 2 or M.shape[1] != self.dim:
            raise ShapeError(
                f"cannot map a zonotope in R^{self.dim} by a matrix of shape "
                f"{M.shape}")
        return Zonotope(M @ self._c, M @ self._H)

    def __mul__(self, scalar):
        s = _as_scalar(scalar)
        if s is None:
            return NotImplemented
        return Zonotope(s * self._c, s * self._H)

    __rmul__ = __mul__

    # -- support function ---------------------------------------------------
    def _directions(self, directions, name="directions"):
        D = np.asarray(directions, dtype=np.float64)
        if D.ndim not in (1, 2) or D.shape[-1] != self.dim:
            raise ShapeError(
                f"{name} must have shape ({self.dim},) or (k, {self.dim}), "
                f"got {D.shape}")
        return D

    def support(self, directions):
        """Support function ``h(d) = max_{x in Z} d . x``.

        For a zonotope ``h(d) = d . c + sum_j |d . h_j|`` ([1]_, [2]_).

        Parameters
        ----------
        directions : array_like, shape (n,) or (k, n)
            Directions (need not be unit vectors).

        Returns
        -------
        float or ndarray, shape (k,)

        References
        ----------
        .. [1] M. Althoff, PhD thesis, TU Muenchen, 2010.
        .. [2] A. Girard, HSCC 2005, LNCS 3414, pp. 291-305.
        """
        D = self._directions(directions)
        if D.ndim == 1:
            return float(D @ self._c + np.abs(D @ self._H).sum())
        return D @ self._c + _abs_row_sums(D, self._H)

    def support_point(self, direction):
        """A point of Z maximising ``d . x``: ``c + H sign(H^T d)``.

        Parameters
        ----------
        direction : array_like, shape (n,) or (k, n)

        Returns
        -------
        ndarray, shape (n,) or (k, n)
            Where ``d . h_j = 0`` the coefficient is 0, which still gives a
            maximiser (the midpoint of the maximising face along ``h_j``).
        """
        D = self._directions(direction, "direction")
        return self._c + np.sign(D @ self._H) @ self._H.T

    def interval_hull(self):
        """Smallest axis-aligned box containing Z.

        Returns
        -------
        lo, hi : ndarray, shape (n,)
            ``c -/+ sum_j |h_j|`` (row sums of ``|H|``).
        """
        r = np.abs(self._H).sum(axis=1)
        return self._c - r, self._c + r

    def _size(self):
        """Largest half-width of the interval hull (0 for a point)."""
        return float(np.abs(self._H).sum(axis=1).max()) if self.n_generators \
            else 0.0

    def _roundoff(self):
        """Absolute slack for round-off in arithmetic involving the centre."""
        return tolerances.CENTER_ROUNDOFF_RTOL * float(np.abs(self._c).max())

    # -- simplification -----------------------------------------------------
    def compact(self, rtol=tolerances.ZERO_GENERATOR_RTOL,
                parallel_atol=tolerances.PARALLEL_ATOL):
        """Equivalent zonotope without zero and without parallel generators.

        Generators whose Euclidean norm is at most ``rtol`` times the largest
        one are dropped.  Parallel generators (``a`` and ``-a`` count as
        parallel) are merged into their sum with aligned signs, because
        ``[-a, a] + [-b, b] = [-(a + b), a + b]`` when ``a`` and ``b`` point
        the same way.  The set is unchanged (up to the tolerances).

        Parameters
        ----------
        rtol : float
            Relative threshold for zero generators.
        parallel_atol : float
            Generators whose unit vectors (with aligned signs) are closer than
            this, i.e. whose angle has a sine below about this value, are
            parallel.

        Returns
        -------
        Zonotope
            Merged generators appear in order of their first member.  The
            result for the default tolerances is cached.
        """
        default = (rtol == tolerances.ZERO_GENERATOR_RTOL
                   and parallel_atol == tolerances.PARALLEL_ATOL)
        if default and "compact" in self._cache:
            return self._cache["compact"]
        result = self._compact(rtol, parallel_atol)
        if default:
            self._cache["compact"] = result
        return result

    def _compact(self, rtol, parallel_atol):
        H = self._H
        n, m = H.shape
        if m == 0:
            return self
        lengths = np.linalg.norm(H, axis=0)
        keep = lengths > rtol * lengths.max()
        G, lengths = H[:, keep], lengths[keep]
        if G.shape[1] == 0:
            return Zonotope(self._c, np.zeros((n, 0)))
        labels, signs, n_groups = _group_parallel((G / lengths).T,
                                                  parallel_atol)
        aligned = G * signs
        merged = np.stack([np.bincount(labels, weights=row, minlength=n_groups)
                           for row in aligned])
        return Zonotope(self._c, merged)

    def reduce(self, order):
        """Outer approximation with at most ``order * n`` generators (Girard).

        Girard's method [2]_: the generators are ranked by
        ``||h||_1 - ||h||_inf`` (how much is lost by replacing ``h`` with its
        bounding box); the smallest ones are replaced by the interval hull of
        the zonotope they generate, the axis-aligned box ``diag(sum |h_j|)``,
        and the others are kept unchanged.  Since every segment ``[-h, h]``
        lies in the box ``diag(|h|)``, the result contains Z.  See [3]_ for a
        comparison of reduction methods.

        Parameters
        ----------
        order : float
            Desired order ``m / n``, at least 1.  The result has at most
            ``floor(order * n)`` generators: ``floor(order * n) - n`` kept
            ones plus ``n`` box generators (box directions of zero width are
            dropped).

        Returns
        -------
        Zonotope
            ``self`` when it already has few enough generators.  Calling
            :meth:`compact` first may avoid needless over-approximation.

        Raises
        ------
        ScenarioError
            If ``order < 1``.

        References
        ----------
        .. [2] A. Girard, "Reachability of uncertain linear systems using
           zonotopes", HSCC 2005, LNCS 3414, pp. 291-305.
        .. [3] A.-K. Kopetzki, B. Schuermann and M. Althoff, "Methods for
           order reduction of zonotopes", IEEE CDC 2017, pp. 5626-5633.
        """
        order_value = _as_scalar(order)
        if order_value is None or not order_value >= 1:
            raise ScenarioError(f"reduction order must be >= 1, got {order!r}")
        n, m = self._H.shape
        limit = int(math.floor(order_value * n))
        if m <= limit:
            return self
        H = self._H
        A = np.abs(H)
        criterion = A.sum(axis=0) - A.max(axis=0)
        ranked = np.argsort(criterion, kind="stable")
        n_boxed = m - (limit - n)
        boxed, kept = ranked[:n_boxed], np.sort(ranked[n_boxed:])
        radii = A[:, boxed].sum(axis=1)
        box = np.diag(radii)[:, radii > 0]
        return Zonotope(self._c, np.concatenate([H[:, kept], box], axis=1))

    # -- H-representation ---------------------------------------------------
    def _range_basis(self):
        """Orthonormal basis of R^n split at the rank of the generators.

        Returns
        -------
        U : ndarray, shape (n, n)
            Orthogonal; the first ``rank`` columns span ``range(H)``.
        rank : int
        """
        if "range" in self._cache:
            return self._cache["range"]
        n, m = self._H.shape
        if m == 0:
            result = (np.eye(n), 0)
        else:
            H = self._H if m >= n else np.concatenate(
                [self._H, np.zeros((n, n - m))], axis=1)
            U, s, _ = np.linalg.svd(H, full_matrices=False)
            rank = int(np.count_nonzero(s > tolerances.RANK_RTOL * s[0])) \
                if s[0] > 0 else 0
            result = (U, rank)
        self._cache["range"] = result
        return result

    def _combination_count(self):
        """Number ``C(m, r - 1)`` of generator choices the facet enumeration
        visits, for the compacted generators (``m`` of them, rank ``r``)."""
        z = self.compact()
        _, rank = z._range_basis()
        return math.comb(z.n_generators, rank - 1) if rank > 0 else 0

    def _hrep(self, max_facets):
        """Cached, read-only halfspace pairs ``(N, s)``.

        The H-representation is ``|N (x - c)| <= s`` row by row, i.e. the
        rows ``N`` and ``-N`` of :meth:`halfspaces`.
        """
        z = self.compact()
        _, rank = z._range_basis()
        count = self._combination_count()
        if count > max_facets:
            raise TooManyFacetsError(
                f"the H-representation needs C({z.n_generators}, {rank - 1}) "
                f"= {count} generator combinations, more than max_facets = "
                f"{max_facets}; use the zonotope norm (a linear programme: "
                f"Zonotope.norm or contains(..., method='lp')) instead")
        if "hrep" not in z._cache:
            z._cache["hrep"] = z._compute_hrep()
        return z._cache["hrep"]

    def _compute_hrep(self):
        """Halfspace pairs ``(N, s)`` of this (already compacted) zonotope."""
        G = self._H
        n = self.dim
        U, rank = self._range_basis()
        normals, spreads = [], []
        if rank > 0:
            Q = U[:, :rank]
            Gr = G if rank == n else Q.T @ G
            if rank == 1:
                Nr = np.ones((1, 1))
                spread = np.abs(Gr).sum(axis=1)
            elif rank == 2:
                Nr, spread = _facets_2d(Gr)
                Nr, spread = _dedup_normals(Nr, spread)
            else:
                Nr, spread = _facets_nd(Gr)
            normals.append(Nr if rank == n else Nr @ Q.T)
            spreads.append(spread)
        if rank < n:
            W = U[:, rank:].T
            slack = (tolerances.FLAT_SLACK_RTOL * self._size()
                     + self._roundoff())
            normals.append(W)
            spreads.append(np.abs(W @ G).sum(axis=1) + slack)
        N = np.concatenate(normals, axis=0) + 0.0   # + 0.0 turns -0.0 into 0.0
        s = np.concatenate(spreads)
        N.setflags(write=False)
        s.setflags(write=False)
        return N, s

    def halfspaces(self, max_facets=tolerances.MAX_FACETS):
        """H-representation ``Z = {x : A x <= b}`` with unit-norm rows.

        By [4]_ (Lemma 2.1), a full-dimensional zonotope with ``m``
        generators (after :meth:`compact`) in R^n has one facet pair
        ``+-n_j^T x <= +-n_j^T c + sum_k |n_j^T h_k|`` for every choice of
        ``n - 1`` linearly independent generators, with ``n_j`` their
        n-dimensional cross product (:func:`nx_cross`) normalised to unit
        length [1]_.  Choices of dependent generators (smallest singular value
        of the length-normalised choice below ``DEGENERATE_NORMAL_RTOL`` times
        the largest, a test free of scale and dimension) are skipped and
        duplicate normals are removed, so every row describes a distinct facet.  In R^1 the
        normals are ``+-1``; in R^2 they are the rotated generators and the
        offsets follow from a sort by angle in O(m log m).

        A flat zonotope (generators of rank ``r < n``) is described inside its
        affine hull: the facets of its image in an orthonormal basis ``Q`` of
        ``range(H)`` are lifted back with ``Q``, and the equality
        ``u^T x = u^T c`` for each vector ``u`` of an orthonormal basis of the
        orthogonal complement becomes the two rows ``+-u^T x <= +-u^T c +
        slack`` with a tiny slack (``tolerances.FLAT_SLACK_RTOL`` times the
        set's size) so that points of the set pass.  A point (no generators)
        gives ``+-e_i^T x <= +-c_i``.

        Every offset is the exact support value ``h_Z(a)`` of its row ``a``
        (plus the slack for equality rows), so the description is valid
        even where tolerances decide a degenerate case.

        Parameters
        ----------
        max_facets : int
            Largest number ``C(m, r - 1)`` of generator combinations to visit.

        Returns
        -------
        A : ndarray, shape (f, n)
        b : ndarray, shape (f,)
            Fresh (writeable) arrays built from the cached representation.
            Rows come in pairs: the first ``f / 2`` rows are ``N``, the last
            ``f / 2`` are ``-N``.

        Raises
        ------
        TooManyFacetsError
            If ``C(m, r - 1) > max_facets``; use :meth:`norm` (a linear
            programme) or ``contains(..., method="lp")`` instead.

        References
        ----------
        .. [1] M. Althoff, PhD thesis, TU Muenchen, 2010.
        .. [4] "Confidence set-based analysis of minimal detectable fault
           under hybrid Gaussian and bounded uncertainties", Definition 2.1
           and Lemma 2.1.
        """
        N, s = self._hrep(max_facets)
        Nc = N @ self._c
        return np.concatenate([N, -N]) + 0.0, np.concatenate([Nc + s, s - Nc])

    # -- membership and norm ------------------------------------------------
    def _points(self, points):
        P = np.asarray(points, dtype=np.float64)
        if P.ndim == 0 and self.dim == 1:
            P = P.reshape(1)
        if P.ndim not in (1, 2) or P.shape[-1] != self.dim:
            raise ShapeError(
                f"points must have shape ({self.dim},) or (k, {self.dim}), "
                f"got {P.shape}")
        return np.atleast_2d(P), P.ndim == 1

    def contains(self, points, rtol=tolerances.MEMBERSHIP_RTOL, method="auto"):
        """Whether points lie in Z.

        Parameters
        ----------
        points : array_like, shape (n,) or (k, n)
        rtol : float
            Relative slack.  ``"halfspace"``: a point passes when
            ``max_i (A x - b)_i <= rtol * size + round-off``, with ``size``
            the largest half-width of the interval hull and the round-off
            term ``tolerances.CENTER_ROUNDOFF_RTOL * ||c||_inf``.  ``"lp"``:
            a point passes when ``norm(x) <= 1 + rtol``.
        method : {"auto", "halfspace", "lp"}
            ``"halfspace"`` evaluates the cached H-representation for all
            points at once, in the equivalent centred form
            ``max_i (|N (x - c)|_i - s_i)`` over the pairs of opposite rows
            ``A = [N; -N]``, ``b = [N c + s; s - N c]`` (half the work, and
            no cancellation against ``N c``); ``"lp"`` uses :meth:`norm`;
            ``"auto"`` picks
            ``"halfspace"`` when the facet enumeration visits at most
            ``tolerances.MAX_FACETS`` generator combinations, else ``"lp"``.

        Returns
        -------
        bool or ndarray of bool, shape (k,)
            A bool for a single point of shape ``(n,)``.

        Raises
        ------
        ValueError
            For an unknown ``method``.
        TooManyFacetsError
            For ``method="halfspace"`` when the enumeration is too large.
        """
        P, single = self._points(points)
        if method == "auto":
            method = ("halfspace"
                      if self._combination_count() <= tolerances.MAX_FACETS
                      else "lp")
        if method == "halfspace":
            N, s = self._hrep(tolerances.MAX_FACETS)
            tol = rtol * self._size() + self._roundoff()
            offsets = P - self._c
            step = max(1, _CHUNK_ENTRIES // N.shape[0])
            inside = np.empty(P.shape[0], dtype=bool)
            for start in range(0, P.shape[0], step):
                block = offsets[start:start + step] @ N.T
                np.abs(block, out=block)
                inside[start:start + step] = (block - s).max(axis=1) <= tol
        elif method == "lp":
            inside = self.norm(P) <= 1.0 + rtol
        else:
            raise ValueError(
                f"method must be 'auto', 'halfspace' or 'lp', got {method!r}")
        return bool(inside[0]) if single else inside

    def norm(self, x, range_rtol=tolerances.MEMBERSHIP_RTOL):
        """Zonotope norm of ``x - c`` with respect to the generators.

        .. math::

            \\|x - c\\|_Z = \\min \\{ \\|\\xi\\|_\\infty : H \\xi = x - c \\},

        the gauge (Minkowski functional) of the zero-centred set
        ``<0, H>`` [5]_; ``x`` is in Z if and only if the norm is at most 1.
        For a zero-centred Z the distance from the origin to the boundary
        along a unit direction ``d`` is ``1 / norm(d)``.

        It is computed through that distance: for ``v = x - c`` and
        ``d = v / ||v||``, the linear programme ``max s`` subject to
        ``H xi = s d``, ``-1 <= xi <= 1``, ``s >= 0`` gives the distance
        ``s*`` from ``c`` to the boundary along ``d``, and the norm is
        ``||v|| / s*``.  It is solved by HiGHS (:func:`fdsim.sets.lp.solve`)
        on the compacted, scaled generators; several
        points are solved together as one block-diagonal programme.

        Parameters
        ----------
        x : array_like, shape (n,) or (k, n)
        range_rtol : float
            When the generators do not span R^n, a point whose offset
            ``x - c`` leaves ``range(H)`` by more than ``range_rtol`` times
            the set's size (plus round-off) has norm ``inf``; smaller
            deviations are projected away.

        Returns
        -------
        float or ndarray, shape (k,)
            ``0`` at the centre, ``inf`` if ``x - c`` is not in ``range(H)``.

        Raises
        ------
        FdsimError
            If the solver fails.

        References
        ----------
        .. [5] A. Kulmburg and M. Althoff, "On the co-NP-completeness of the
           zonotope containment problem", European Journal of Control,
           vol. 62, pp. 84-91, 2021.
        """
        P, single = self._points(x)
        z = self.compact()
        U, rank = z._range_basis()
        n = self.dim
        V = P - self._c
        out = np.full(P.shape[0], np.inf)
        if rank == n:
            coords, in_range, G = V, np.ones(P.shape[0], dtype=bool), z._H
        else:
            Q = U[:, :rank]
            coords = V @ Q
            residual = np.abs(V - coords @ Q.T).max(axis=1)
            in_range = residual <= range_rtol * self._size() + self._roundoff()
            G = Q.T @ z._H
        lengths = np.linalg.norm(coords, axis=1)
        out[in_range & (lengths == 0)] = 0.0
        todo = in_range & (lengths > 0)
        if rank > 0 and np.any(todo):
            scale = z._size()
            reach = _boundary_distance(G / scale,
                                       coords[todo] / lengths[todo, None])
            with np.errstate(divide="ignore"):
                out[todo] = lengths[todo] / (reach * scale)
        return float(out[0]) if single else out

    # -- planar vertices ----------------------------------------------------
    def vertices_2d(self):
        """Vertices of a planar zonotope in counter-clockwise order.

        The generators are compacted and flipped into the upper half-plane
        and sorted by angle; starting from the lowest vertex ``c - sum_j g_j``
        the boundary is walked along the edges ``2 g_(1), ..., 2 g_(m)``
        followed by their negatives, O(m log m) in total.

        Returns
        -------
        ndarray, shape (V, 2)
            ``2 m`` vertices for ``m >= 1`` compacted generators (a segment
            gives its two end points), one vertex for a point.

        Raises
        ------
        ShapeError
            If the zonotope is not in R^2 (``ShapeError`` is a
            ``ValueError``).

        References
        ----------
        .. [1] M. Althoff, PhD thesis, TU Muenchen, 2010.
        """
        if self.dim != 2:
            raise ShapeError(
                f"vertices_2d needs a zonotope in R^2, this one is in "
                f"R^{self.dim}")
        z = self.compact()
        G = z._H
        if G.shape[1] == 0:
            return self._c[None, :].copy()
        flip = (G[1] < 0) | ((G[1] == 0) & (G[0] < 0))
        Gu = np.where(flip, -G, G)
        Gs = Gu[:, np.argsort(np.arctan2(Gu[1], Gu[0]), kind="stable")].T
        edges = np.concatenate([2.0 * Gs, -2.0 * Gs], axis=0)
        start = self._c - Gs.sum(axis=0)
        steps = np.concatenate([np.zeros((1, 2)),
                                np.cumsum(edges[:-1], axis=0)])
        return start + steps


def _boundary_distance(G, D):
    """Largest ``s`` with ``s d`` in ``<0, G>`` for each unit row ``d`` of D.

    Solves, for all directions at once (in chunks), the block-diagonal linear
    programme ``max sum_i s_i`` subject to ``G xi_i - s_i d_i = 0``,
    ``-1 <= xi_i <= 1``, ``s_i >= 0``; the blocks are independent, so the sum
    is maximal exactly when every ``s_i`` is.

    Parameters
    ----------
    G : ndarray, shape (r, m)
        Generators spanning R^r, scaled to order one.
    D : ndarray, shape (k, r)
        Unit directions.

    Returns
    -------
    ndarray, shape (k,)

    Raises
    ------
    FdsimError
        If HiGHS does not report an optimal solution.
    """
    from scipy import sparse  # deferred: loading a scenario needs no LP solver (fdsim's start-up time)

    from fdsim.sets import lp  # deferred: as above

    r, m = G.shape
    k = D.shape[0]
    width = m + 1
    per_chunk = max(1, _LP_MAX_VARIABLES // width)
    out = np.empty(k)
    for start in range(0, k, per_chunk):
        Dc = D[start:start + per_chunk]
        kc = Dc.shape[0]
        blocks = np.concatenate(
            [np.broadcast_to(G, (kc, r, m)), -Dc[:, :, None]], axis=2)
        block = np.arange(kc)[:, None, None]
        row = block * r + np.arange(r)[None, :, None]
        col = block * width + np.arange(width)[None, None, :]
        row, col = np.broadcast_arrays(row, col)
        nonzero = blocks != 0
        A_eq = sparse.csr_array(
            (blocks[nonzero], (row[nonzero], col[nonzero])),
            shape=(kc * r, kc * width))
        cost = np.zeros(kc * width)
        cost[m::width] = -1.0
        lower, upper = np.full(kc * width, -1.0), np.full(kc * width, 1.0)
        lower[m::width], upper[m::width] = 0.0, np.inf
        result = lp.solve(cost, A_eq, np.zeros(kc * r), lower, upper,
                          feasibility_tol=tolerances.LP_FEASIBILITY_TOL)
        if result.status != 0:
            raise FdsimError(
                f"zonotope norm linear programme failed: {result.message}")
        out[start:start + kc] = result.x[m::width]
    return out
