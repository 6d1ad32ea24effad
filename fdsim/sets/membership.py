"""Exact membership of many points in one fixed zonotope.

The Monte Carlo simulation asks, at every time step, whether each residual of a
batch of runs lies in the healthy residual set ``R`` (the monitoring criterion
``r_k in R`` stated after Theorem 5.2).  ``R`` is fixed for the whole
simulation but may have thousands of generators, so :class:`MembershipOracle`
prepares it once and then answers for a whole batch with a cost per point that
does not grow with the number of generators.  Points arrive as the columns of
an ``(n, N)`` array ("runs along the last axis"), the layout of the
simulator's state.

The answer is exact for ``R`` up to the slack of
:meth:`Zonotope.contains <fdsim.sets.zonotope.Zonotope.contains>`,
``tol = rtol * size + CENTER_ROUNDOFF_RTOL * ||c||_inf`` (``size`` the largest
half-width of the interval hull).  Let ``T = {x : A x <= b + tol}`` be the set
that ``Zonotope.contains(method="halfspace")`` accepts (``A x <= b`` the
H-representation of ``R``).  Methods ``"point"``, ``"interval"``,
``"angular"`` and ``"halfspace"`` accept exactly ``T`` (up to round-off);
``"bracket"`` and ``"lookup"`` accept every point within ``tol`` of ``R`` and nothing outside
``T``, or, when its exact fallback is the zonotope norm, every point of ``R``
and nothing outside ``c + (1 + rtol)(R - c)``.  Non-finite points are outside.

Methods (chosen by :attr:`MembershipOracle.method`):

``"point"``
    ``R`` has no (non-zero) generators: ``|x - c|_inf`` against the slack.
``"interval"``
    ``n = 1``: ``|x - c| <= sum_j |h_j| + tol``.
``"angular"``
    ``n = 2``, full-dimensional: the polygon ``T``, by the angular search of a
    point in a star-shaped polygon [1]_.  ``R`` is centrally symmetric, so a
    point is first folded to the upper half-plane (``p -> -p`` when
    ``y < 0``); a cheap monotone pseudo-angle ``x / (|x| + |y|)`` then
    selects, through a uniform bucket table (and a binary search in the few
    buckets that hold a vertex), the one edge of ``T`` hit by the ray from the
    centre through the point, and a single scaled dot product with that edge's
    normal decides.  ``O(1)`` per point, ``O(m log m)`` set-up.
``"halfspace"``
    The H-representation is small (at most :data:`DIRECT_MAX_PAIRS` facet
    pairs, or no more rows than a bracket; e.g. a segment in the plane, or
    ``n >= 3`` with few generators): ``max_i |a_i^T (x - c)| / (d_i + tol) <=
    1`` directly, with ``d_i`` the offsets relative to the centre.
``"lookup"``
    ``n = 3`` or ``4``, full-dimensional, too many facets for ``"halfspace"``:
    a direction lookup on the sphere that generalises the angular search.
    In coordinates where ``R`` is round, a point's direction falls in one
    cell of a grid on a face of the octahedron (its orthant, and
    ``|x_j| / |x|_1``); per cell a table holds an upper bound of the gauge of
    the bracket's inner hull and a lower bound of the gauge of its outer
    polytope, so one gather decides a point inside or outside.  The few
    points in between (well under 1 % of residual-like points) go through
    ``"bracket"`` below; the answers are exactly the bracket's.  ``O(1)``
    per point, set-up about a second.
``"bracket"``
    ``n >= 3`` (or a flat ``R``): an outer polytope from support halfspaces
    ``|d^T (x - c)| <= h_{R - c}(d) + tol`` for a fixed set of unit directions
    ``d`` [2]_, and inner sets: a least-norm certificate ``|T^+ (x - c)|_inf
    <= 1`` of the sub-zonotope spanned by the ``16 n`` longest generators
    ``T``, then the convex hull of the support points of ``R`` in the
    directions ``+-d`` (up to ``n = 6``).  Points outside the outer polytope
    fail, points in an inner set pass, and only those in between are decided
    exactly: by the H-representation of ``R`` when it has at most
    ``max_facets`` facets (in R^3 at least ``MAX_FACETS_3D``, two million:
    enumerated once, on the first point that needs it), else by the zonotope
    norm [3]_ (a linear programme per point, ``norm <= 1 + rtol``).  When that
    exact test is dear, a second, finer bracket sits in front of it.  :attr:`MembershipOracle.stats` counts
    the points that reach the exact test.

References
----------
.. [1] F. P. Preparata and M. I. Shamos, *Computational Geometry: An
   Introduction*, Springer, 1985, Section 2.2.1 (point inclusion in a convex
   polygon by binary search on the angle about an interior point).
.. [2] C. Le Guernic and A. Girard, "Reachability analysis of linear systems
   using support functions", Nonlinear Analysis: Hybrid Systems 4(2),
   pp. 250-262, 2010 (outer polyhedra from support functions).
.. [3] A. Kulmburg and M. Althoff, "On the co-NP-completeness of the zonotope
   containment problem", European Journal of Control 62, pp. 84-91, 2021.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.special import ndtri

from fdsim import _jit, tolerances
from fdsim.errors import ScenarioError, ShapeError, TooManyFacetsError
from fdsim.sets.zonotope import Zonotope

__all__ = ["MembershipOracle", "MembershipStats", "DIRECT_MAX_PAIRS", "METHODS"]

#: Largest number of facet pairs (``C(m, r - 1)`` generator combinations) for
#: which ``"auto"`` tests the H-representation directly instead of bracketing.
DIRECT_MAX_PAIRS = 512
#: Default number of bracket directions (pairs ``+-d``) by dimension; the
#: inner hull's facet count grows quickly with the dimension.
_DEFAULT_DIRECTIONS = {2: 32, 3: 128, 4: 96, 5: 64, 6: 48}   # 4 n beyond
#: Direction pairs of the finer second bracket, by dimension, and the facet
#: pair count above which it is built (it always is when the LP decides).
_REFINE_DIRECTIONS = {3: 2048, 4: 768, 5: 256, 6: 128}
_REFINE_MIN_PAIRS = 4096
#: Above this dimension the bracket has no convex hull (its facet count
#: explodes), only the least-norm certificate of a sub-zonotope, which needs
#: generators with a condition number below the second bound.
_MAX_HULL_DIM = 6
_MAX_INNER_COND = 1e6
#: ``"lookup"`` (n = 3, 4): cells per axis of the direction table on each
#: face of the octahedron, and the direction pairs of its bracket.
_LOOKUP_CELLS = {3: 32, 4: 12}
_LOOKUP_DIRECTIONS = {3: 512, 4: 384}
#: Direction pairs of a last, finest bracket behind the lookup: only the
#: few points between the lookup's bounds reach it, so it may be large.
_LOOKUP_LAST_DIRECTIONS = {3: 8192, 4: 1024}
#: Relative margin of the lookup's decisions (far above the round-off of the
#: gauge bounds, far below any test tolerance); points within it are bracketed.
_LOOKUP_MARGIN = 1e-12
#: Widening of each lookup cell (in face coordinates, whose range is [0, 1]);
#: covers the rounding of a point's face coordinates.
_LOOKUP_CELL_PAD = 1e-9
#: Entries of one temporary ``(rows, points)`` product in the chunked tests.
_CHUNK_ENTRIES = 1 << 18
#: The angular bucket table has ``2**k`` buckets, about this many per vertex.
_BUCKETS_PER_VERTEX = 16
_MIN_BUCKET_BITS, _MAX_BUCKET_BITS = 10, 20


@dataclass(frozen=True)
class MembershipStats:
    """How an oracle's answers were obtained so far.

    Attributes
    ----------
    method : str
        The oracle's method.
    points : int
        Points tested since creation (or :meth:`MembershipOracle.reset_stats`).
    exact : int
        Of those, points that fell between the inner and the outer polytope of
        ``"bracket"`` and needed the exact fallback (always 0 otherwise).
    exact_method : str
        ``"halfspace"``, ``"lp"``, or ``"none"`` while no point needed it.
    """

    method: str
    points: int
    exact: int
    exact_method: str

    @property
    def exact_fraction(self) -> float:
        """``exact / points`` (0 before any point was tested)."""
        return self.exact / self.points if self.points else 0.0


class _Declined(ScenarioError):
    """A method that does not apply to this zonotope (``"auto"`` tries another)."""


class _Rows:
    """A polytope as scaled rows: ``x`` passes when ``max_i (H x)_i <= 1``,
    or ``max_i |H x|_i <= 1`` for a centrally symmetric one."""

    __slots__ = ("H", "symmetric")

    def __init__(self, H: np.ndarray, symmetric: bool):
        self.H = np.ascontiguousarray(H, dtype=np.float64)
        self.symmetric = symmetric

    @property
    def n_rows(self) -> int:
        """Number of rows (symmetric pairs count once)."""
        return self.H.shape[0]

    def passes(self, Pc: np.ndarray) -> np.ndarray:
        """``Pc`` (n, w), points relative to the centre -> bool (w,)."""
        M = self.H @ Pc
        if self.symmetric:
            np.abs(M, out=M)
        return M.max(axis=0) <= 1.0


class _Bracket:
    """One bracketing stage: ``inner`` inside ``R``, ``outer`` around it (either
    may be ``None``)."""

    __slots__ = ("inner", "outer", "directions")

    def __init__(self, inner: _Rows | None, outer: _Rows | None, directions: np.ndarray):
        self.inner, self.outer, self.directions = inner, outer, directions

    @property
    def n_rows(self) -> int:
        """Total number of rows of the inner and outer stages."""
        return sum(rows.n_rows for rows in (self.inner, self.outer) if rows is not None)


def _symmetric_rows(A: np.ndarray, threshold: np.ndarray) -> _Rows:
    """Rows ``A x <= threshold`` (thresholds > 0) as a :class:`_Rows`, folding
    ``[N; -N]`` pairs into one symmetric row each."""
    f = A.shape[0]
    half = f // 2
    if f % 2 == 0 and half and np.array_equal(A[half:], -A[:half]):
        th = np.minimum(threshold[:half], threshold[half:])
        return _Rows(A[:half] / th[:, None], symmetric=True)
    return _Rows(A / threshold[:, None], symmetric=False)


def _unique_up_to_sign(U: np.ndarray, rtol: float = tolerances.MEMBERSHIP_ROW_DEDUP_RTOL) -> np.ndarray:
    """Rows of ``U`` with one representative per group of rows equal up to sign
    (within ``rtol`` of the largest entry); first occurrences are kept, in order."""
    if U.shape[0] <= 1:
        return U
    big = np.abs(U).argmax(axis=1)
    signs = np.sign(U[np.arange(U.shape[0]), big])
    signs[signs == 0] = 1.0
    scale = float(np.abs(U).max())
    if scale == 0.0:
        return U[:1]
    key = np.round(U * signs[:, None] / (scale * rtol))
    _, first = np.unique(key, axis=0, return_index=True)
    return U[np.sort(first)]


def _sobol_directions(n: int, count: int) -> np.ndarray:
    """``count`` deterministic quasi-random unit vectors in R^n (unscrambled
    Sobol' points mapped through the normal quantile function)."""
    if count <= 0:
        return np.zeros((0, n))
    from scipy.stats import qmc  # deferred: scipy.stats is slow to import and heavy; only Sobol' directions need it

    pts = qmc.Sobol(d=n, scramble=False).random_base2(max(1, math.ceil(math.log2(count + 1))))
    D = ndtri(pts[1:count + 1])          # the first Sobol' point is the origin
    nrm = np.linalg.norm(D, axis=1)
    D = D[nrm > 0] / nrm[nrm > 0, None]
    return D


def _largest_with_comb(k: int, budget: int, lo: int, hi: int) -> int:
    """Largest ``t`` in ``[lo, hi]`` with ``C(t, k) <= budget`` (``lo - 1`` if none)."""
    t = lo - 1
    while t + 1 <= hi and math.comb(t + 1, k) <= budget:
        t += 1
    return t


def _gauge_bound_table(H: np.ndarray, n: int, k: int, upper: bool) -> np.ndarray:
    """Bounds of the gauge ``g(u) = max_i |H_i u|`` over the cells of the
    octahedral direction table (see :meth:`MembershipOracle._build_lookup`).

    On the face of orthant ``eps`` a direction is ``u(a) = eps * (a, 1 - sum a)``,
    so ``H_i u(a) = w0_i + w_i . a`` is affine in ``a`` and its extremes over a
    box are sums of per-axis extremes.  Returns, for every cell (orthant-major,
    then row-major over the ``k^(n-1)`` grid, each cell widened by
    ``_LOOKUP_CELL_PAD``), ``max_i max(max v_i, -min v_i)`` (an upper bound of
    ``g``) or ``max_i max(min v_i, -max v_i)`` (a lower bound), the extremes
    over the cell.  Cells outside the face's simplex are never hit and get 0
    (no decision)."""
    d = n - 1
    lo = np.arange(k) / k - _LOOKUP_CELL_PAD
    hi = (np.arange(k) + 1) / k + _LOOKUP_CELL_PAD
    grid = np.indices((k,) * d).reshape(d, -1)                  # row-major cell multi-indices
    used = grid.sum(axis=0) / k <= 1.0 + _LOOKUP_CELL_PAD       # cells that meet the simplex
    out = np.zeros((1 << n, k ** d))
    rows_per_chunk = max(1, _CHUNK_ENTRIES // max(int(used.sum()), 1))
    full = (1 << n) - 1
    for o in range(1 << (n - 1)):          # g(-u) = g(u): orthant o ^ full has the same table
        eps = np.where((o >> np.arange(n)) & 1, -1.0, 1.0)
        w0 = H[:, d] * eps[d]
        W = H[:, :d] * eps[:d] - w0[:, None]                     # (F, d)
        best = np.full(int(used.sum()), -np.inf)
        for r0 in range(0, H.shape[0], rows_per_chunk):
            Wc, vmin = W[r0:r0 + rows_per_chunk], w0[r0:r0 + rows_per_chunk, None]
            vmax = vmin.copy()
            for j in range(d):
                a, b = Wc[:, j:j + 1] * lo, Wc[:, j:j + 1] * hi    # (F, k)
                vmin = vmin + np.minimum(a, b)[:, grid[j, used]]
                vmax = vmax + np.maximum(a, b)[:, grid[j, used]]
            bound = np.maximum(vmax, -vmin) if upper else np.maximum(vmin, -vmax)
            np.maximum(best, bound.max(axis=0), out=best)
        out[o, used] = out[o ^ full, used] = best
    return out.reshape(-1)


class MembershipOracle:
    """Exact, vectorised point membership in a fixed zonotope ``R``.

    Parameters
    ----------
    Z : Zonotope
        The set ``R`` in R^n, any ``n >= 1``.
    rtol : float
        Relative slack, as in ``Zonotope.contains``: the oracle accepts offsets
        beyond the facets of ``R`` up to ``tol = rtol * size + round-off`` (see
        the module docstring); the norm fallback accepts ``norm <= 1 + rtol``.
    n_directions : int, optional
        ``"bracket"`` only: number of direction pairs ``+-d`` of the outer
        polytope (and of support points spanning the inner hull).  Default:
        128, 96, 64, 48 for ``n = 3, 4, 5, 6``, ``4 n`` beyond (a second
        bracket, when built, has 2048, 768, 256, 128).  The directions are the unit
        vectors, the normals of the normal space of a flat ``R``, facet
        normals of ``R`` spanned by its longest generators, facet normals of a
        Girard reduction of ``R``, and unscrambled Sobol' directions, in that
        order of priority; all deterministic.
    method : {"auto", "point", "interval", "angular", "halfspace", "lookup", "bracket"}
        ``"auto"`` (default) picks ``"point"`` without generators,
        ``"interval"`` for ``n = 1``, ``"angular"`` for a full-dimensional
        planar ``R``, ``"halfspace"`` when the facet enumeration visits at
        most :data:`DIRECT_MAX_PAIRS` generator combinations or no more than
        the first bracket has rows, else ``"lookup"`` for a
        full-dimensional ``R`` in R^3 or R^4 and ``"bracket"`` otherwise.  Forcing a method that
        does not apply raises :class:`~fdsim.errors.ScenarioError`.
    max_facets : int
        ``"bracket"``'s exact fallback enumerates the facets when their number
        ``2 C(m, r - 1)`` is at most this (in R^3: at most the larger of this
        and ``tolerances.MAX_FACETS_3D``), else it solves the norm LP.

    Raises
    ------
    ScenarioError
        For a non-zonotope ``Z``, a negative or non-finite ``rtol``, a bad
        ``n_directions``, or an unknown or inapplicable ``method``.
    TooManyFacetsError
        For ``method="halfspace"`` when ``2 C(m, r - 1) > max_facets``.

    Notes
    -----
    The oracle keeps its work buffers per thread, so one oracle may be shared
    by the threads of a simulation; :attr:`stats` is updated under a lock.
    Pickling drops the buffers.

    Examples
    --------
    >>> import numpy as np
    >>> from fdsim.sets.zonotope import Zonotope
    >>> oracle = MembershipOracle(Zonotope([0.0, 0.0], np.eye(2)))
    >>> oracle.method
    'angular'
    >>> oracle.contains(np.array([[0.5, 1.0, 1.5], [0.5, -1.0, 0.0]]))
    array([ True,  True, False])
    """

    def __init__(self, Z: Zonotope, rtol: float = tolerances.MEMBERSHIP_RTOL,
                 n_directions: int | None = None, *, method: str = "auto",
                 max_facets: int = tolerances.MAX_FACETS):
        if not isinstance(Z, Zonotope):
            raise ScenarioError(f"MembershipOracle needs a Zonotope, got {type(Z).__name__}")
        if isinstance(rtol, bool) or not isinstance(rtol, (int, float, np.floating, np.integer)) \
                or not math.isfinite(rtol) or rtol < 0:
            raise ScenarioError(f"rtol must be a finite number >= 0, got {rtol!r}")
        if n_directions is not None and (isinstance(n_directions, bool)
                                         or not isinstance(n_directions, (int, np.integer))
                                         or n_directions < 1):
            raise ScenarioError(f"n_directions must be a positive integer, got {n_directions!r}")
        self._Z = Z
        self._n = Z.dim
        self._c = np.array(Z.center, dtype=np.float64)
        self._rtol = float(rtol)
        self._max_facets = int(max_facets)
        H = Z.generators
        self._size = float(np.abs(H).sum(axis=1).max()) if H.shape[1] else 0.0
        roundoff = tolerances.CENTER_ROUNDOFF_RTOL * float(np.abs(self._c).max())
        self._tol = self._rtol * self._size + roundoff

        Zc = Z.compact()
        self._G = np.array(Zc.generators)
        m = self._G.shape[1]
        if m:
            padded = self._G if m >= self._n else np.concatenate(
                [self._G, np.zeros((self._n, self._n - m))], axis=1)
            U, s, _ = np.linalg.svd(padded, full_matrices=False)
            self._rank = int(np.count_nonzero(s > tolerances.RANK_RTOL * s[0])) if s[0] > 0 else 0
            self._basis = U
        else:
            self._rank, self._basis = 0, np.eye(self._n)
        self._pairs = math.comb(m, self._rank - 1) if self._rank > 0 else 0

        auto = method == "auto"
        if auto:
            method = self._auto_method()
        if method not in _BUILDERS:
            raise ScenarioError(f"unknown membership method {method!r}; expected 'auto' or one of "
                                f"{', '.join(repr(k) for k in _BUILDERS)}")
        self._exact: _Rows | str | None = None
        self._exact_method = "none"
        self._points = 0
        self._n_exact = 0
        self._lock = threading.Lock()
        self._local = threading.local()
        try:
            _BUILDERS[method](self, n_directions)
        except _Declined:
            if not auto:
                raise
            # A polygon the angular table cannot order (nearly flat): decide
            # by the H-representation, or bracket it when that is too large.
            method = "halfspace" if 2 * self._pairs <= self._max_facets else "bracket"
            _BUILDERS[method](self, n_directions)
        if auto and method in ("bracket", "lookup") and self._pairs <= self._bracket_rows \
                and 2 * self._pairs <= self._max_facets:
            method = "halfspace"          # the H-representation is no larger
            self._build_halfspace(n_directions)
        self._method = method

    # -- set-up ---------------------------------------------------------------
    def _auto_method(self) -> str:
        if self._G.shape[1] == 0:
            return "point"
        if self._n == 1:
            return "interval"
        if self._n == 2 and self._rank == 2:
            return "angular"
        if self._pairs <= min(DIRECT_MAX_PAIRS, self._max_facets // 2):
            return "halfspace"
        if self._n in _LOOKUP_CELLS and self._rank == self._n:
            return "lookup"
        return "bracket"

    def _require(self, ok: bool, method: str, why: str) -> None:
        if not ok:
            raise _Declined(f"membership method {method!r} needs {why}")

    def _build_point(self, n_directions) -> None:
        self._require(self._G.shape[1] == 0, "point", "a zonotope without generators")
        A, b = self._Z.halfspaces()
        # Slack of the H-representation of a point (round-off), plus tol.
        self._point_tol = float(np.max(b - A @ self._c, initial=0.0)) + self._tol

    def _build_interval(self, n_directions) -> None:
        self._require(self._n == 1, "interval", "a zonotope in R^1")
        self._radius = float(np.abs(self._G).sum()) + self._tol

    def _build_halfspace(self, n_directions) -> None:
        self._require(self._G.shape[1] > 0, "halfspace", "at least one generator")
        self._direct = self._halfspace_rows(max_facets=max(self._max_facets // 2, 1))

    def _halfspace_rows(self, max_facets: int) -> _Rows:
        """The H-representation of R as scaled rows (raises TooManyFacetsError)."""
        A, b = self._Z.halfspaces(max_facets=max_facets)
        threshold = np.maximum(b - A @ self._c + self._tol, np.finfo(float).tiny)
        return _symmetric_rows(A, threshold)

    def _build_angular(self, n_directions) -> None:
        self._require(self._n == 2 and self._rank == 2, "angular", "a full-dimensional zonotope in R^2")
        G = self._G
        # Generators in the upper half-plane, sorted by angle: the boundary of
        # R - c is the CCW walk -S, -S + 2 g_0, ..., S, S - 2 g_0, ... [1]_.
        flip = (G[1] < 0) | ((G[1] == 0) & (G[0] < 0))
        Gs = np.where(flip, -G, G)
        Gs = Gs[:, np.argsort(np.arctan2(Gs[1], Gs[0]), kind="stable")]
        m = Gs.shape[1]
        N = np.stack([Gs[1], -Gs[0]]) / np.hypot(Gs[0], Gs[1])      # outward normal of edge j
        before = np.cumsum(Gs, axis=1) - Gs
        W = 2.0 * before - Gs.sum(axis=1)[:, None]                 # start vertex of edge j
        # Offset h_{R-c}(n_j) = sum_k |n_j . g_k| = n_j . (before_j - after_j) = n_j . W_j.
        off = np.maximum(np.einsum("ij,ij->j", N, W), 0.0)
        Nf = np.concatenate([N, -N], axis=1)                        # 2m edges, CCW
        Wf = np.concatenate([W, -W], axis=1)
        off_f = np.concatenate([off, off]) + self._tol
        # Vertices of {x : n_j . x <= off_j + tol}: vertex j joins edges j-1 and j
        # and moves by 2 tol (n_{j-1} + n_j) / |n_{j-1} + n_j|^2.
        Nsum = np.roll(Nf, 1, axis=1) + Nf
        nsq = np.einsum("ij,ij->j", Nsum, Nsum)
        if not np.all(nsq > tolerances.ANGULAR_MIN_TURN ** 2):
            raise _Declined("membership method 'angular' needs a polygon without "
                            "(nearly) reversing edges; use 'halfspace'")
        Wt = Wf + (2.0 * self._tol / nsq) * Nsum
        upper = (Wt[1] > 0) | ((Wt[1] == 0) & (Wt[0] > 0))
        starts = np.flatnonzero(upper & ~np.roll(upper, 1))
        if starts.size != 1 or np.count_nonzero(upper) != m:
            raise _Declined("membership method 'angular' could not order the vertices; "
                            "use 'halfspace'")
        s = int(starts[0])
        run = (s + np.arange(m)) % (2 * m)                          # upper vertices, CCW
        x, y = Wt[0, run], Wt[1, run]
        # Pseudo-angle key r = x / (|x| + y): decreasing in the angle on [0, pi].
        keys = np.minimum.accumulate(x / (np.abs(x) + y))
        self._keys = np.ascontiguousarray(keys[::-1])              # ascending
        # Entry t (t = number of keys below r) is the edge hit by the ray:
        # t = 0 leaves the upper half-plane, t = m enters it.
        edge = (s + m - 1 - np.arange(m + 1)) % (2 * m)
        scale = 1.0 / off_f[edge]
        # Slot m + 1 serves the bucket of NaN keys: the centre (0 / 0) passes
        # with the zero row, non-finite points fail (0 * inf is NaN).
        self._tx = np.concatenate([Nf[0, edge] * scale, [0.0]])
        self._ty = np.concatenate([Nf[1, edge] * scale, [0.0]])
        # Uniform buckets of r + 3 in [2, 4], indexed by the top mantissa bits.
        bits = int(np.clip(math.ceil(math.log2(_BUCKETS_PER_VERTEX * m)), _MIN_BUCKET_BITS,
                           _MAX_BUCKET_BITS))
        K = 1 << bits
        self._n_buckets = K
        self._shift = 52 - bits
        self._base = int(np.array(2.0).view(np.uint64)) >> self._shift
        edges_lo = -1.0 + 2.0 * np.arange(K + 1) / K
        margin = tolerances.ANGULAR_BUCKET_MARGIN
        t_lo = np.searchsorted(self._keys, edges_lo - margin)
        t_hi = np.searchsorted(self._keys, edges_lo + 2.0 / K + margin)
        bucket = np.where(t_lo == t_hi, t_lo, -1).astype(np.intp)   # -1: search the keys
        self._bucket = np.concatenate([bucket, [m + 1]]).astype(np.int32)   # half the cache of intp

    def _build_bracket(self, n_directions) -> None:
        self._require(self._G.shape[1] > 0 and self._n >= 2, "bracket",
                      "at least one generator and n >= 2")
        n = self._n
        k = n_directions if n_directions is not None else _DEFAULT_DIRECTIONS.get(n, 4 * n)
        first = self._bracket_level(k)
        # Stages, each an inner set (pass) then an outer polytope (fail):
        # a cheap least-norm certificate of a sub-zonotope first, for the many
        # points deep inside, then the hull of the support points.
        cert = self._certificate()
        if cert is None:
            self._levels = [first]
        else:
            self._levels = [_Bracket(cert, first.outer, first.directions)]
            if first.inner is not None:
                self._levels.append(_Bracket(first.inner, None, first.directions))
        self._bracket_rows = sum(level.n_rows for level in self._levels)
        # A finer second bracket for the points between the first one's
        # polytopes, when the exact test is much dearer than it (the LP, or a
        # large H-representation).
        k2 = _REFINE_DIRECTIONS.get(n, 0)
        lp = 2 * self._pairs > self._max_facets
        if self._rank == n and k2 > k and (lp or self._pairs > _REFINE_MIN_PAIRS):
            self._levels.append(self._bracket_level(k2))

    def _build_lookup(self, n_directions) -> None:
        """The bracket, behind a table of gauge bounds over cells of directions.

        A point ``p`` (relative to the centre, in coordinates ``W p`` in which
        ``R`` is round) is mapped to the octahedron: orthant ``sign(W p)`` and
        face coordinates ``a = |W p|_j / |W p|_1``, ``j < n - 1``, in a grid of
        ``k^(n-1)`` cells.  Over each (slightly widened) cell the table holds
        an upper bound of the gauge of the bracket's inner hull and a lower
        bound of the gauge of its outer polytope, both from the affine
        dependence of every row on ``a`` (a box minimum is a sum of per-axis
        minima).  A gauge is positively homogeneous, so with
        ``s = |W p|_1``: ``s * upper <= 1`` puts ``p`` in the inner hull
        (inside ``R``), ``s * lower > 1`` puts it outside the outer polytope
        (outside, as the bracket would say), both with a relative margin of
        ``_LOOKUP_MARGIN``; the few points in between go through the bracket
        and its exact test.  The answers are therefore the bracket's, for a
        cost per point that does not depend on the number of generators; it
        generalises the planar angular search to a direction lookup on the
        sphere."""
        n = self._n
        self._require(n in _LOOKUP_CELLS and self._rank == n and self._G.shape[1] > 0, "lookup",
                      f"a full-dimensional zonotope in R^{' or R^'.join(map(str, _LOOKUP_CELLS))}")
        self._build_bracket(n_directions)
        if _LOOKUP_LAST_DIRECTIONS[n] > self._levels[-1].directions.shape[0]:
            self._levels.append(self._bracket_level(_LOOKUP_LAST_DIRECTIONS[n]))
        fine = self._bracket_level(_LOOKUP_DIRECTIONS[n])
        if fine.inner is None:
            raise _Declined("membership method 'lookup' needs the inner hull of the support points")
        U, sv, _ = np.linalg.svd(self._G, full_matrices=False)
        self._whiten = np.ascontiguousarray((U / sv).T)          # W: R - c becomes round
        self._whiten_c = self._whiten @ self._c                  # W c, the shift of contains() (one sample at a time too)
        back = U * sv                                            # rows H act on W p as H @ back
        k = _LOOKUP_CELLS[n]
        lower = _gauge_bound_table(fine.outer.H @ back, n, k, upper=False)
        upper = _gauge_bound_table(fine.inner.H @ back, n, k, upper=True)
        with np.errstate(divide="ignore"):
            # pass when s <= pass_s, fail when s > fail_s (cells never hit: neither).
            self._pass_s = np.where(upper > 0, (1.0 - _LOOKUP_MARGIN) / upper, -1.0)
            self._fail_s = np.where(lower > 0, (1.0 + _LOOKUP_MARGIN) / lower, np.inf)
        self._cells = k

    def _certificate(self) -> _Rows | None:
        """``|T^+ (x - c)|_inf <= 1``, with ``T`` the (at most 16 n) longest
        generators: then ``x - c = T xi`` with ``|xi|_inf <= 1``, so ``x`` lies
        in ``<c, T>``, a sub-zonotope of R.  ``None`` for a flat or badly
        conditioned ``T``."""
        n, G = self._n, self._G
        if self._rank < n:
            return None
        top = G[:, np.argsort(-np.linalg.norm(G, axis=0), kind="stable")[:16 * n]]
        if not np.linalg.cond(top) < _MAX_INNER_COND:
            return None
        return _Rows(np.linalg.pinv(top), symmetric=True)

    def _bracket_level(self, k: int) -> _Bracket:
        """Outer and inner polytope from ``k`` direction pairs."""
        n, G = self._n, self._G
        D = self._bracket_directions(k)
        # Outer: |d . (x - c)| <= h_{R-c}(d) + tol  [2]_.
        h = np.abs(D @ G).sum(axis=1)
        outer = _Rows(D / (h + self._tol)[:, None], symmetric=True)
        # Inner: the hull of the support points +-(G sign(G^T d)), vertices (or
        # face centres) of R - c, hence inside it.
        inner = None
        if self._rank == n and n <= _MAX_HULL_DIM:      # hulls explode in high dimension
            S = np.sign(D @ G) @ G.T
            S = S[np.linalg.norm(S, axis=1) > 0]
            try:
                hull = ConvexHull(np.concatenate([S, -S]))
            except (QhullError, ValueError):
                hull = None
            if hull is not None:
                E = hull.equations
                if np.all(E[:, n] < 0):
                    inner = _Rows(_unique_up_to_sign(E[:, :n] / -E[:, n:]), symmetric=True)
        return _Bracket(inner, outer, D)

    def _bracket_directions(self, k: int) -> np.ndarray:
        n, G, rank = self._n, self._G, self._rank
        parts = [np.eye(n)]
        if rank < n:
            parts.append(self._basis[:, rank:].T)
        budget = max(k - n, 0) // 3
        if rank == n and budget:
            lengths = np.linalg.norm(G, axis=0)
            t = _largest_with_comb(n - 1, budget, n, G.shape[1])
            if t >= n:
                top = G[:, np.argsort(-lengths, kind="stable")[:t]]
                A, _ = Zonotope(np.zeros(n), top).halfspaces()
                parts.append(A)
            limit = _largest_with_comb(n - 1, budget, n + 1, 4 * n)
            if limit > n:
                A, _ = Zonotope(np.zeros(n), G).reduce((limit + 0.5) / n).halfspaces()
                parts.append(A)
        D = _unique_up_to_sign(np.concatenate(parts, axis=0))[:k]
        if D.shape[0] < k:
            extra = _sobol_directions(n, 2 * (k - D.shape[0]) + 8)
            D = _unique_up_to_sign(np.concatenate([D, extra], axis=0))[:k]
        return D / np.linalg.norm(D, axis=1)[:, None]

    # -- public ---------------------------------------------------------------
    @property
    def method(self) -> str:
        """The method in use (see the module docstring)."""
        return self._method

    @property
    def rtol(self) -> float:
        """The relative slack the oracle was built with."""
        return self._rtol

    @property
    def tol(self) -> float:
        """Absolute slack beyond the facets of ``R``, as in ``Zonotope.contains``."""
        return self._tol

    @property
    def zonotope(self) -> Zonotope:
        """The set ``R``."""
        return self._Z

    @property
    def dim(self) -> int:
        """Dimension ``n`` of the points."""
        return self._n

    @property
    def outer_box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``: the interval hull of ``R`` widened by ``tol``; a point
        outside it is outside ``R`` (a cheap rejection for callers)."""
        r = np.abs(self._Z.generators).sum(axis=1) + self._tol
        return self._c - r, self._c + r

    @property
    def stats(self) -> MembershipStats:
        """Counts so far, see :class:`MembershipStats`."""
        with self._lock:
            return MembershipStats(self._method, self._points, self._n_exact, self._exact_method)

    def angular_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        """``(centre, keys, tx, ty, bucket, n_buckets)`` of the ``"angular"`` method, for a
        compiled caller that tests many points against several oracles in one call
        (:func:`fdsim._jit.swept_labels`); it reports its points by :meth:`count`."""
        if self._method != "angular":
            raise ShapeError(f"angular_tables needs the 'angular' method, this oracle uses {self._method!r}")
        return self._c, self._keys, self._tx, self._ty, self._bucket, int(self._n_buckets)

    def count(self, points: int) -> None:
        """Add ``points`` tested elsewhere on this oracle's tables to its :attr:`stats`."""
        with self._lock:
            self._points += int(points)

    def reset_stats(self) -> None:
        """Reset the counts of points tested and of exact tests."""
        with self._lock:
            self._points = 0
            self._n_exact = 0

    def contains(self, points: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
        """Membership of the columns of ``points`` in ``R``.

        Parameters
        ----------
        points : ndarray, shape (n, N)
            One point per column (C-contiguous float64 avoids a copy).  For
            ``n = 1`` a vector of shape ``(N,)`` is accepted.
        out : ndarray of bool, shape (N,), optional
            Where to write the answer.

        Returns
        -------
        ndarray of bool, shape (N,)
            Non-finite points are outside.
        """
        return self._run(points, self._c, out)

    def contains_shifted(self, points: np.ndarray, shift: np.ndarray, *,
                         out: np.ndarray | None = None) -> np.ndarray:
        """Membership in ``R + shift``, i.e. ``contains(points - shift[:, None])``
        without forming the difference.  The slack is that of ``R``."""
        s = np.asarray(shift, dtype=np.float64).reshape(-1)
        if s.shape != (self._n,):
            raise ShapeError(f"shift must be a vector of length {self._n}, got shape "
                             f"{np.shape(shift)}")
        return self._run(points, self._c + s, out)

    # -- evaluation -----------------------------------------------------------
    def _run(self, points, centre, out) -> np.ndarray:
        P = np.asarray(points, dtype=np.float64)
        if P.ndim == 1 and self._n == 1:
            P = P[None, :]
        if P.ndim != 2 or P.shape[0] != self._n:
            raise ShapeError(f"points must have shape ({self._n}, N), one point per column, "
                             f"got {P.shape}")
        N = P.shape[1]
        if out is None:
            out = np.empty(N, dtype=bool)
        elif out.shape != (N,) or out.dtype != bool:
            raise ShapeError(f"out must be a bool array of shape ({N},), got {out.dtype} {out.shape}")
        exact = 0
        if N and self._method == "angular" and _jit.ENABLED:
            _jit.angular_contains(P[0], P[1], float(centre[0]), float(centre[1]), self._keys, self._tx,
                                  self._ty, self._bucket, self._n_buckets, out)
        elif N and self._method == "lookup" and _jit.ENABLED:     # no floating-point state to set: compiled
            exact = self._kernel_lookup(P, centre, out)
        elif N:
            with np.errstate(invalid="ignore", over="ignore"):
                exact = _KERNELS[self._method](self, P, centre, out)
        with self._lock:
            self._points += N
            self._n_exact += exact
        return out

    def _work(self, N: int):
        """Per-thread scratch: three float buffers, one index and one bool buffer."""
        bufs = getattr(self._local, "bufs", None)
        if bufs is None or bufs[0].size < N:
            bufs = (np.empty(N), np.empty(N), np.empty(N), np.empty(N, dtype=np.int32),
                    np.empty(N, dtype=bool))
            self._local.bufs = bufs
        return [b[:N] for b in bufs]

    def _kernel_point(self, P, centre, out) -> int:
        np.less_equal(np.abs(P - centre[:, None]).max(axis=0), self._point_tol, out=out)
        return 0

    def _kernel_interval(self, P, centre, out) -> int:
        a = self._work(P.shape[1])[0]
        np.subtract(P[0], centre[0], out=a)
        np.abs(a, out=a)
        np.less_equal(a, self._radius, out=out)
        return 0

    def _kernel_angular(self, P, centre, out) -> int:
        # The reference; fdsim._jit.angular_contains does the same operations compiled.
        a, b, c, idx, flag = self._work(P.shape[1])
        x, y = P[0], P[1]
        if centre[0] != 0.0 or centre[1] != 0.0:
            np.subtract(x, centre[0], out=a)
            np.subtract(y, centre[1], out=b)
            x, y = a, b
        # Fold to the upper half-plane (p -> -p when y < 0; R is symmetric).
        np.multiply(x, y, out=c)
        np.copysign(x, c, out=a)                 # folded x
        np.abs(y, out=b)                         # folded y
        np.abs(a, out=c)
        np.add(c, b, out=c)
        np.divide(a, c, out=c)                   # pseudo-angle key r in [-1, 1], NaN at the centre
        # Bucket of r: the top mantissa bits of r + 3 in [2, 4].
        np.add(c, 3.0, out=c)
        u = c.view(np.uint64)
        np.right_shift(u, self._shift, out=u)
        np.minimum(u, self._base + self._bucket.size - 1, out=u)    # NaN keys: the last slot
        iv = c.view(np.int64)
        np.subtract(iv, self._base, out=iv)
        # Indices are in range from here on: "wrap" is the cheap gather mode.
        np.take(self._bucket, iv, mode="wrap", out=idx)
        np.less(idx, 0, out=flag)
        amb = np.flatnonzero(flag)
        if amb.size:                             # buckets holding a vertex: binary search
            xa, ya = a[amb], b[amb]
            idx[amb] = np.searchsorted(self._keys, xa / (np.abs(xa) + ya))
        # One scaled edge test: n_t . p / (off_t + tol) <= 1.
        np.take(self._tx, idx, mode="wrap", out=c)
        np.multiply(c, a, out=c)
        np.take(self._ty, idx, mode="wrap", out=a)
        np.multiply(a, b, out=a)
        np.add(c, a, out=c)
        np.less_equal(c, 1.0, out=out)
        return 0

    def _kernel_halfspace(self, P, centre, out) -> int:
        rows = self._direct
        w = max(256, _CHUNK_ENTRIES // max(rows.n_rows, 1))
        for start in range(0, P.shape[1], w):
            Pc = P[:, start:start + w] - centre[:, None]
            out[start:start + w] = rows.passes(Pc)
        return 0

    def _kernel_lookup(self, P, centre, out) -> int:
        N = P.shape[1]
        undecided = getattr(self._local, "lookup_undecided", None)
        if undecided is None or undecided.size < N:
            undecided = self._local.lookup_undecided = np.empty(N, dtype=bool)
        undecided = undecided[:N]
        if _jit.ENABLED:                         # the same operations, compiled (fdsim._jit)
            shift = self._whiten_c if centre is self._c else self._whiten @ centre
            n_undecided = _jit.lookup_classify(P, self._whiten, shift, self._cells,
                                               self._pass_s, self._fail_s, out, undecided)
        else:
            n_undecided = self._lookup_classify(P, centre, out, undecided)
        if n_undecided == 0:
            return 0
        with np.errstate(invalid="ignore", over="ignore"):
            return self._undecided(P, centre, out, np.flatnonzero(undecided))

    def _lookup_classify(self, P, centre, out, undecided) -> int:
        """The direction lookup: ``out`` the points it finds inside, ``undecided``
        those it leaves to the bracket; returns their number.  ``W p`` is summed
        term by term, in the order of :func:`fdsim._jit.lookup_classify`."""
        n, N = P.shape
        k, d = self._cells, n - 1
        bufs = getattr(self._local, "lookup", None)
        if bufs is None or bufs[1].size < N:
            bufs = (np.empty((n, N)), np.empty(N), np.empty(N), np.empty(N, dtype=np.intp),
                    np.empty(N, dtype=bool), np.empty(N, dtype=bool), np.empty((n, N)))
            self._local.lookup = bufs
        Q, s, c, idx, flag, fail, term = (b[..., :N] for b in bufs)
        W = self._whiten
        np.multiply(W[:, :1], P[0], out=Q)
        for m in range(1, n):
            np.multiply(W[:, m:m + 1], P[m], out=term)
            Q += term
        Q -= (W @ centre)[:, None]
        # Orthant code sum_j 2^j [Q_j < 0]  (signbit: -0.0 may pick either side, both cells hold it).
        np.signbit(Q[0], out=flag)
        np.copyto(c, flag)
        for j in range(1, n):
            np.signbit(Q[j], out=flag)
            c += flag * float(1 << j)
        c *= float(k ** d)
        np.abs(Q, out=Q)
        np.add(Q[0], Q[1], out=s)
        for j in range(2, n):
            s += Q[j]
        # Face coordinates a_j = |Q_j| / s -> cell index; fmin maps NaN (centre, non-finite) into range.
        q = Q[0]
        for j in range(d):
            np.divide(Q[j], s, out=q)
            q *= k
            np.floor(q, out=q)
            np.fmin(q, k - 1, out=q)
            if k ** (d - 1 - j) != 1:
                q *= float(k ** (d - 1 - j))
            c += q
        np.copyto(idx, c, casting="unsafe")
        np.take(self._pass_s, idx, mode="wrap", out=c)
        np.less_equal(s, c, out=out)
        np.take(self._fail_s, idx, mode="wrap", out=c)
        np.greater(s, c, out=fail)
        np.logical_or(out, fail, out=flag)
        np.logical_not(flag, out=undecided)
        return int(np.count_nonzero(undecided))

    def _undecided(self, P, centre, out, amb) -> int:
        """The points ``amb`` that the lookup leaves undecided go through the bracket."""
        sub = np.empty(amb.size, dtype=bool)
        n_exact = self._kernel_bracket(np.ascontiguousarray(P[:, amb]), centre, sub)
        out[amb] = sub
        return n_exact

    def _kernel_bracket(self, P, centre, out) -> int:
        levels = self._levels
        w = max(256, _CHUNK_ENTRIES // max(level.n_rows for level in levels))
        n_exact = 0
        for start in range(0, P.shape[1], w):
            Q = P[:, start:start + w] - centre[:, None]
            res = out[start:start + w]
            res[...] = False
            todo = np.arange(Q.shape[1])
            for level in levels:
                if level.inner is not None:
                    ok = level.inner.passes(Q)
                    res[todo[ok]] = True
                    todo, Q = todo[~ok], Q[:, ~ok]
                if todo.size and level.outer is not None:
                    ok = level.outer.passes(Q)
                    todo, Q = todo[ok], Q[:, ok]
                if todo.size == 0:
                    break
            if todo.size:
                res[todo] = self._exact_test(Q)
                n_exact += todo.size
        return n_exact

    def _exact_test(self, Pc: np.ndarray) -> np.ndarray:
        """Exact membership of the points ``Pc`` (relative to the centre in use)."""
        if self._exact is None:
            with self._lock:
                if self._exact is None:
                    exact: _Rows | str = "lp"
                    # In R^3 a facet is a 3-vector of 2x2 determinants: a million take about a
                    # second to enumerate (as for the MDF, fdsim.analysis.mdf), and then every
                    # exact test is one product instead of a linear programme.
                    limit = max(self._max_facets, tolerances.MAX_FACETS_3D) if self._n == 3 else self._max_facets
                    if 2 * self._pairs <= limit:
                        try:
                            exact = self._halfspace_rows(max_facets=self._pairs)
                        except TooManyFacetsError:
                            pass
                    self._exact_method = "lp" if exact == "lp" else "halfspace"
                    self._exact = exact
        rows = self._exact
        if isinstance(rows, _Rows):
            w = max(64, _CHUNK_ENTRIES // rows.n_rows)
            return np.concatenate([rows.passes(Pc[:, i:i + w]) for i in range(0, Pc.shape[1], w)])
        # Zonotope.norm measures from R's own centre: shift the points back.
        return self._Z.norm((Pc + self._c[:, None]).T) <= 1.0 + self._rtol

    # -- pickling ---------------------------------------------------------------
    def __getstate__(self):
        state = self.__dict__.copy()
        del state["_lock"], state["_local"]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._lock = threading.Lock()
        self._local = threading.local()

    def __repr__(self) -> str:
        return (f"MembershipOracle(dim={self._n}, method={self._method!r}, "
                f"n_generators={self._Z.n_generators})")


_BUILDERS = {
    "point": MembershipOracle._build_point,
    "interval": MembershipOracle._build_interval,
    "angular": MembershipOracle._build_angular,
    "halfspace": MembershipOracle._build_halfspace,
    "bracket": MembershipOracle._build_bracket,
    "lookup": MembershipOracle._build_lookup,
}
_KERNELS = {
    "point": MembershipOracle._kernel_point,
    "interval": MembershipOracle._kernel_interval,
    "angular": MembershipOracle._kernel_angular,
    "halfspace": MembershipOracle._kernel_halfspace,
    "bracket": MembershipOracle._kernel_bracket,
    "lookup": MembershipOracle._kernel_lookup,
}
#: Method names accepted by :class:`MembershipOracle` besides ``"auto"``.
METHODS = tuple(_BUILDERS)
