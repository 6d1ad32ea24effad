"""Numerical coverage of a polytope by a Gaussian: ``c(x) = P(x + r_g in R)``.

``r_g ~ N(mu, Q)`` is the stationary Gaussian residual (Theorem 4.1, (10)) and
``R`` a zonotope, here the healthy set ``R_z ⊕ R_g`` of (18a).  The coverage
is log-concave in ``x`` (Prekopa: the indicator of a convex set convolved with
a log-concave density), which is what the worst-case arguments of Theorem 5.2
rest on: its minimum over ``R_z`` is at a vertex, and the largest miss
probability of a fault is a concave maximisation of ``log c``.

Every evaluation returns its error, and none is a Monte Carlo estimate:

``erf`` (``n = 1``)
    ``Phi(b) - Phi(a)`` in closed form; error: a few ulp.
``owens-t`` (``n = 2``)
    Exact.  After whitening (``w = Lambda^{-1/2} V^T (y - mu - x)``) ``R``
    becomes a convex polygon ``P``.  Its mass under ``N(0, I)`` is the signed
    sum over edges of the mass of the triangle spanned by the origin and the
    edge; the triangle between the foot of the perpendicular (distance ``h``)
    and a point at signed distance ``s`` along the edge has mass
    ``atan2(s, h) / (2 pi) - T(h, s / h)``, with Owen's ``T`` function
    (``T(h, a) = (1/2pi) int_0^{atan a} exp(-h^2 / (2 cos^2 t)) dt``),
    evaluated to double precision by ``scipy.special.owens_t``.  Terms with
    ``|h| > OWENS_T_CUT`` are dropped; each dropped term is below ``Phi(-|h|)``,
    and their sum is part of the stated error.  The gradient in ``x`` is the
    boundary integral ``-sum_e n_e phi(h_e) (Phi(s_b) - Phi(s_a))`` (divergence
    theorem), also exact.
``rqmc`` (``n >= 3``)
    Genz's spherical-radial method with randomised quasi-Monte Carlo: with
    ``w = rho u`` (``rho ~ chi_n``, ``u`` uniform on the sphere, independent),
    ``P(w in P) = E_u[F_chi_n(rho_hi(u)) - F_chi_n(rho_lo(u))]``, where
    ``[rho_lo, rho_hi]`` is the ray's intersection with the polytope, exact
    from its halfspaces.  ``u`` comes from a scrambled Sobol sequence (with
    antithetic pairs); ``repeats`` independent scramblings give the estimate
    and its standard error, and the stated error is ``RQMC_ERROR_SIGMAS``
    standard errors.  The same seed gives the same numbers, so optimisers see a
    deterministic, smooth function.

Before evaluation the generators of ``R`` whose whitened lengths add up to at
most ``delta`` are dropped, where ``delta`` keeps the mass of the thin shell
``R' ⊕ B(delta) \\ R'`` below ``reduce_atol`` (surface times ``delta`` times
the largest density): the smaller ``R'`` gives a lower bound, and the shell is
added to the stated error.

References
----------
D. B. Owen, "Tables for computing bivariate normal probabilities", Ann. Math.
Statist. 27(4), 1075-1090, 1956 (the T function).  A. Genz and F. Bretz,
"Computation of Multivariate Normal and t Probabilities", Springer, 2009,
Section 4.1 (spherical-radial methods) and 4.2.2 (randomised QMC error).
A. Prekopa, "On logarithmic concave measures and functions", Acta Sci. Math.
34, 335-343, 1973.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from math import comb, gamma, sqrt

import numpy as np
from scipy import special

from fdsim import tolerances as tol
from fdsim.errors import FdsimError
from fdsim.analysis.gaussian import norm_pdf
from fdsim.sets.zonotope import Zonotope

#: Coverage methods by dimension, see the module docstring.
COVERAGE_METHODS = {1: "erf", 2: "owens-t"}
#: Owen's T terms with |h| above this are dropped (each is below Phi(-|h|)).
OWENS_T_CUT = 12.0
#: Points evaluated together in the planar method (bounds the memory).
_POINT_CHUNK = 16
#: Direction-by-facet entries per block of the spherical-radial method.
_RQMC_CHUNK = 1 << 20


@dataclass(frozen=True, eq=False)
class Coverage:
    """Coverage values at ``k`` points, with their stated error.

    ``value[i]`` is ``P(x_i + r_g in R)``; ``error[i]`` bounds
    ``|value[i] - exact|`` (a deterministic bound for ``erf`` and ``owens-t``;
    ``RQMC_ERROR_SIGMAS`` standard errors for ``rqmc``).  ``gradient`` (k, n)
    is ``d value / d x`` when requested.
    """

    value: np.ndarray
    error: np.ndarray
    method: str
    gradient: np.ndarray | None = None

    @property
    def lower(self) -> np.ndarray:
        """Lower bound on the coverage, ``value - error``."""
        return self.value - self.error

    @property
    def upper(self) -> np.ndarray:
        """Upper bound on the coverage, ``value + error``."""
        return self.value + self.error


@dataclass(frozen=True, eq=False)
class GaussianPolytope:
    """``R`` and ``N(mu, Q)`` in whitened coordinates, prepared once.

    Built by :meth:`prepare`; :meth:`coverage` evaluates at many points.
    ``W = Lambda^{-1/2} V^T`` whitens (``Q = V Lambda V^T``).
    """

    dim: int
    W: np.ndarray
    mu: np.ndarray
    center: np.ndarray              # whitened centre of R minus whitened mu
    generators: np.ndarray          # whitened generators kept
    reduce_error: float             # mass of the dropped shell (one-sided)
    vertices: np.ndarray | None     # (E, 2) CCW, n = 2
    A: np.ndarray | None            # (f, n) unit rows, n >= 3 (and n = 1)
    b: np.ndarray | None
    outer: tuple[np.ndarray, np.ndarray] | None   # halfspaces of an outer set when A, b describe an inner one
    rqmc_points: int
    repeats: int
    seed: int

    @classmethod
    def prepare(cls, R, mu, Q, *, reduce_atol: float = tol.COVERAGE_REDUCE_ATOL,
                max_facets: int = tol.COVERAGE_MAX_FACETS, rqmc_points: int = tol.RQMC_POINTS,
                repeats: int = tol.RQMC_REPEATS, seed: int = 0) -> "GaussianPolytope":
        """Whiten ``R = <c, H>`` (a :class:`~fdsim.sets.zonotope.Zonotope`) for ``N(mu, Q)``."""
        mu = np.asarray(mu, float)
        Q = np.asarray(Q, float)
        n = R.dim
        lam, V = np.linalg.eigh(0.5 * (Q + Q.T))
        if not lam.min(initial=np.inf) > tol.COVERAGE_MIN_EIG_RTOL * max(lam.max(initial=0.0), 1e-300):
            raise FdsimError(
                f"the numerical coverage P(x + r_g in R) needs a positive definite residual covariance Q of "
                f"(10); its eigenvalues are {lam.tolist()} (some output has no Gaussian noise: give it some in "
                f"gaussian.Q_v, or use confidence_set = 'paper' or 'exact-box')")
        W = (V / np.sqrt(lam)).T
        G = W @ R.generators
        c = W @ (R.center - mu)
        G, shell = _drop_thin(G, reduce_atol)
        vertices = A = b = None
        if n == 2:
            vertices = _zonotope_polygon(c, G)
            vertices.setflags(write=False)
        outer = None
        if n != 2:
            G = Zonotope(c, G).compact().generators
            keep = _facet_budget(G, max_facets)
            if keep is not None:
                # Inner <c, G_kept> ⊆ R ⊆ outer <c, [G_kept, box of the rest]> (Girard's reduction):
                # both are evaluated, and half their difference is part of the stated error.
                rest = np.abs(np.delete(G, keep, axis=1)).sum(axis=1)
                outer = _unit_halfspaces(Zonotope(c, np.hstack([G[:, keep], np.diag(rest)])), max_facets)
                G = G[:, keep]
            A, b = _unit_halfspaces(Zonotope(c, G), max_facets)
        return cls(n, W, mu, c, G, shell, vertices, A, b, outer, int(rqmc_points), int(repeats), int(seed))

    def coverage(self, points, *, gradient: bool = False) -> Coverage:
        """``P(x + r_g in R)`` at each row ``x`` of ``points`` (k, n) or (n,)."""
        X = np.atleast_2d(np.asarray(points, float))
        Z = X @ self.W.T                       # whitened points; mu is already in the centre
        if self.dim == 2:
            val, err, grad = _planar(self.vertices, Z, gradient)
            method = "owens-t"
        elif self.dim == 1:
            val, err, grad = _interval(self.A, self.b, Z, gradient)
            method = "erf"
        else:
            val, err, grad = _spherical_radial(self.A, self.b, Z, gradient, self.rqmc_points,
                                               self.repeats, self.seed)
            method = "rqmc"
            if self.outer is not None:
                v2, e2, g2 = _spherical_radial(*self.outer, Z, gradient, self.rqmc_points, self.repeats, self.seed)
                val, err = 0.5 * (val + v2), 0.5 * np.abs(v2 - val) + np.maximum(err, e2)
                grad = None if grad is None else 0.5 * (grad + g2)
        err = err + self.reduce_error
        if grad is not None:
            grad = grad @ self.W                  # d/dx = W^T d/dz, rows
        return Coverage(val, err, method, grad)


def coverage(R, mu, Q, points, *, gradient: bool = False, **kw) -> Coverage:
    """``c(x) = P(x + r_g in R)`` for ``r_g ~ N(mu, Q)`` at the rows of ``points``.

    One-off form of :meth:`GaussianPolytope.prepare` followed by
    :meth:`GaussianPolytope.coverage`; prepare once when evaluating repeatedly.
    """
    return GaussianPolytope.prepare(R, mu, Q, **kw).coverage(points, gradient=gradient)


# ---------------------------------------------------------------------------
# preparation
# ---------------------------------------------------------------------------
def _drop_thin(G: np.ndarray, atol: float) -> tuple[np.ndarray, float]:
    """Drop the shortest whitened generators while the shell they leave stays below ``atol``.

    With ``R'`` the zonotope of the kept generators, ``R' ⊆ R ⊆ R' ⊕ B(delta)``,
    ``delta`` the sum of the dropped lengths.  By Steiner's formula and the
    monotonicity of quermassintegrals (``R'`` lies in a ball of radius
    ``S = sum |g|``) the shell has volume at most
    ``omega_n ((S + delta)^n - S^n)``; in the plane, sharper, ``4 S delta + pi
    delta^2`` (the perimeter of a zonotope is ``4 sum |g|``).  Times the largest
    density ``(2 pi)^{-n/2}`` this bounds the lost mass.
    """
    n, m = G.shape
    if m <= n or atol <= 0:
        return G, 0.0
    lengths = np.linalg.norm(G, axis=0)
    order = np.argsort(lengths, kind="stable")
    S = float(lengths.sum())
    delta = np.cumsum(lengths[order])
    dmax = (2.0 * np.pi) ** (-n / 2.0)
    if n == 1:
        bound = dmax * 2.0 * delta
    elif n == 2:
        bound = dmax * (4.0 * S * delta + np.pi * delta ** 2)
    else:
        omega = np.pi ** (n / 2.0) / gamma(n / 2.0 + 1.0)
        bound = dmax * omega * ((S + delta) ** n - S ** n)
    j = min(int(np.searchsorted(bound, atol, side="right")), m - n)
    if j <= 0:
        return G, 0.0
    return G[:, np.sort(order[j:])], float(bound[j - 1])


def _unit_halfspaces(Z, max_facets):
    A, b = Z.halfspaces(max_facets=max_facets)
    nrm = np.linalg.norm(A, axis=1)
    return A / nrm[:, None], b / nrm


def _facet_budget(G: np.ndarray, max_facets: int) -> np.ndarray | None:
    """Indices of the generators to keep so that the facet count ``2 C(k, n-1)`` of
    the kept ones (plus ``n`` box generators) stays within ``max_facets``; ``None``
    when every generator fits.  Kept: the largest by Girard's criterion
    ``||h||_1 - ||h||_inf`` (what boxing them would lose)."""
    n, m = G.shape
    if 2 * comb(m, n - 1) <= max_facets:
        return None
    k = m
    while k > n and 2 * comb(k + n, n - 1) > max_facets:
        k -= 1
    A = np.abs(G)
    crit = A.sum(axis=0) - A.max(axis=0)
    return np.sort(np.argsort(-crit, kind="stable")[:k])


def _zonotope_polygon(c: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Vertices (CCW) of the planar zonotope ``<c, G>`` (no compaction: parallel
    generators only give collinear vertices, which the edge sum handles)."""
    G = G[:, np.linalg.norm(G, axis=0) > 0]
    flip = (G[1] < 0) | ((G[1] == 0) & (G[0] < 0))
    Gu = np.where(flip, -G, G)
    Gs = Gu[:, np.argsort(np.arctan2(Gu[1], Gu[0]), kind="stable")].T
    edges = np.concatenate([2.0 * Gs, -2.0 * Gs], axis=0)
    start = c - Gs.sum(axis=0)
    return start + np.concatenate([np.zeros((1, 2)), np.cumsum(edges[:-1], axis=0)])


# ---------------------------------------------------------------------------
# kernels (whitened coordinates; the Gaussian is N(0, I) and the set is shifted by -z)
# ---------------------------------------------------------------------------
def _interval(A, b, Z, gradient):
    """n = 1: the set is ``{w : A w <= b}``, an interval."""
    lo = np.max(np.where(A[:, 0] < 0, -b, -np.inf))
    hi = np.min(np.where(A[:, 0] > 0, b, np.inf))
    z = Z[:, 0]
    val = special.ndtr(hi - z) - special.ndtr(lo - z)
    err = np.full(z.shape, 4 * np.finfo(float).eps)
    grad = None
    if gradient:
        grad = (norm_pdf(lo - z) - norm_pdf(hi - z))[:, None]
    return val, err, grad


def _edge_geometry(V: np.ndarray):
    """Unit directions ``u``, outward normals, offsets ``h0 = n . a``, ``s_a0 = u . a``
    and lengths of the non-degenerate edges of the CCW polygon ``V``."""
    e = np.roll(V, -1, axis=0) - V
    length = np.linalg.norm(e, axis=1)
    ok = length > 0
    Va, e, length = V[ok], e[ok], length[ok]
    u = e / length[:, None]
    nrm = np.stack([u[:, 1], -u[:, 0]], axis=1)          # outward for CCW
    return u, nrm, np.einsum("ij,ij->i", nrm, Va), np.einsum("ij,ij->i", u, Va), length


_GEOMETRY: "dict[int, tuple]" = {}


def _planar(V: np.ndarray, Z: np.ndarray, gradient: bool):
    """Exact N(0, I) mass of the polygon ``V - z`` for each row ``z`` of ``Z``."""
    k = Z.shape[0]
    val = np.empty(k)
    err = np.empty(k)
    grad = np.empty((k, 2)) if gradient else None
    E = V.shape[0]
    hit = _GEOMETRY.get(id(V))
    if hit is None or hit[0] is not V:
        hit = (V, _edge_geometry(V))
        if not V.flags.writeable:          # only the read-only vertex arrays of prepared sets are cached
            if len(_GEOMETRY) > 64:
                _GEOMETRY.clear()
            _GEOMETRY[id(V)] = hit
    u, nrm, h0, sa0, length = hit[1]
    eps = np.finfo(float).eps
    for start in range(0, k, _POINT_CHUNK):
        z = Z[start:start + _POINT_CHUNK]                # (c, 2)
        h = h0[None, :] - z @ nrm.T                      # signed: > 0 when z is inside the half-plane
        sa = sa0[None, :] - z @ u.T
        sb = sa + length[None, :]
        ah = np.abs(h)
        near = (ah <= OWENS_T_CUT) & (ah > 0)
        tt = np.zeros_like(h)
        hn = ah[near]
        with np.errstate(divide="ignore", over="ignore"):
            ta = np.clip(sa[near] / hn, -1e300, 1e300)
            tb = np.clip(sb[near] / hn, -1e300, 1e300)
        tt[near] = special.owens_t(hn, tb) - special.owens_t(hn, ta)
        inside = np.all(h > 0, axis=1)
        if np.all(inside):
            # The origin is inside: the angles of the triangles add up to one turn.
            terms = -tt
            val[start:start + z.shape[0]] = 1.0 + terms.sum(axis=1)
        else:
            ang = (np.arctan2(sb, ah) - np.arctan2(sa, ah)) / (2.0 * np.pi)
            terms = np.sign(h) * (ang - tt)
            val[start:start + z.shape[0]] = terms.sum(axis=1)
        far = ah > OWENS_T_CUT
        err[start:start + z.shape[0]] = (np.where(far, special.ndtr(-ah), 0.0).sum(axis=1)
                                         + 16 * E * eps * (1.0 + np.abs(terms).sum(axis=1)))
        if gradient:
            line = norm_pdf(h) * (special.ndtr(sb) - special.ndtr(sa))   # int_edge phi_2 ds
            grad[start:start + z.shape[0]] = -line @ nrm        # d/dz = -(boundary integral of phi n)
    return np.clip(val, 0.0, 1.0), err, grad


def _chi_cdf(r: np.ndarray, n: int) -> np.ndarray:
    return special.gammainc(n / 2.0, 0.5 * r * r)


def _chi_moment(r: np.ndarray, n: int) -> np.ndarray:
    """``E[rho; rho <= r]`` for ``rho ~ chi_n``."""
    c = sqrt(2.0) * gamma((n + 1) / 2.0) / gamma(n / 2.0)
    return c * special.gammainc((n + 1) / 2.0, 0.5 * r * r)


def _sphere_points(n: int, m: int, repeats: int, seed: int) -> np.ndarray:
    """(repeats, 2 m, n) unit directions: scrambled Sobol (one scrambling per repeat)
    mapped by the normal inverse CDF and normalised, with antithetic pairs."""
    ss = np.random.SeedSequence(seed).spawn(repeats)
    out = np.empty((repeats, 2 * m, n))
    for i, s in enumerate(ss):
        from scipy.stats import qmc  # deferred: scipy.stats loads in seconds, only rqmc needs it

        pts = qmc.Sobol(n, scramble=True, seed=np.random.default_rng(s)).random(m)
        g = special.ndtri(np.clip(pts, 1e-16, 1 - 1e-16))
        g /= np.linalg.norm(g, axis=1, keepdims=True)
        out[i, :m], out[i, m:] = g, -g
    return out


def _spherical_radial(A, b, Z, gradient, m, repeats, seed):
    n = Z.shape[1]
    U = _sphere_points(n, m, repeats, seed).reshape(-1, n)          # (repeats * 2m, n)
    N = U.shape[0]
    k = Z.shape[0]
    mass = np.zeros((k, N))
    mom = np.zeros((k, N)) if gradient else None
    S = b[None, :] - Z @ A.T                                         # slack at each point (k, f)
    step = max(1, _RQMC_CHUNK // max(A.shape[0], 1))
    for start in range(0, N, step):
        T = U[start:start + step] @ A.T                              # (c, f)
        if not np.all(S > 0):
            pos, neg = T > 0, T < 0
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = np.where(T != 0, 1.0 / T, 0.0)
            zero = T == 0
        for i in range(k):
            if np.all(S[i] > 0):
                # The point is inside: the ray leaves once, at 1 / max_f (u . a_f) / s_f.
                gauge = np.max(T * (1.0 / S[i])[None, :], axis=1)
                hi_g = np.where(gauge > 0, 1.0 / np.maximum(gauge, 1e-300), np.inf)
                mass[i, start:start + step] = _chi_cdf(hi_g, n)
                if gradient:
                    mom[i, start:start + step] = _chi_moment(hi_g, n)
                continue
            ratio = S[i][None, :] * inv
            hi = np.min(np.where(pos, ratio, np.inf), axis=1)
            lo = np.maximum(np.max(np.where(neg, ratio, -np.inf), axis=1), 0.0)
            good = (hi > lo) & ~np.any(zero & (S[i][None, :] < 0), axis=1)
            hi_g, lo_g = np.where(good, hi, 0.0), np.where(good, lo, 0.0)
            mass[i, start:start + step] = _chi_cdf(hi_g, n) - _chi_cdf(lo_g, n)
            if gradient:
                mom[i, start:start + step] = _chi_moment(hi_g, n) - _chi_moment(lo_g, n)
    per = mass.reshape(k, repeats, -1).mean(axis=2)
    val = per.mean(axis=1)
    err = tol.RQMC_ERROR_SIGMAS * per.std(axis=1, ddof=1) / sqrt(repeats) + 1e-15
    grad = (mom @ U) / N if gradient else None                        # E[w; w in P - z] = d/dz
    return np.clip(val, 0.0, 1.0), err, grad


# ---------------------------------------------------------------------------
# the worst vertex of R_z
# ---------------------------------------------------------------------------
#: ``|grad c| <= E|w| = sqrt(2) Gamma((n+1)/2) / Gamma(n/2)`` in whitened units:
#: ``grad c = E[w; w in P - z]``.
def _lipschitz(n: int) -> float:
    return sqrt(2.0) * gamma((n + 1) / 2.0) / gamma(n / 2.0)


def decimate_polygon(V: np.ndarray, delta: float, closed: bool = True) -> np.ndarray:
    """Indices of a subset of the vertices of the convex polygon ``V`` (CCW)
    such that every dropped vertex lies within ``delta`` of the chord joining
    the kept vertices around it (greedy, one pass).  With ``closed=False``,
    ``V`` is a chain of the boundary from ``V[0]`` to ``V[-1]``, and both ends
    are kept."""
    E = V.shape[0]
    if E <= 3 or delta <= 0:
        return np.arange(E)
    last = E if closed else E - 1
    keep = [0]
    i = 0
    while i < last:
        j = i + 2
        a = V[i]
        while j <= last:
            b = V[j % E]
            mid = V[i + 1:j]
            d = b - a
            L = float(np.hypot(d[0], d[1]))
            if L > 0:
                dist = np.abs(d[0] * (mid[:, 1] - a[1]) - d[1] * (mid[:, 0] - a[0])) / L
            else:
                dist = np.hypot(mid[:, 0] - a[0], mid[:, 1] - a[1])
            if dist.max() > delta:
                break
            j += 1
        i = j - 1
        if i < E:
            keep.append(i)
    return np.asarray(keep)


def _decimated(Vw: np.ndarray, q: np.ndarray | None, delta: float) -> tuple[np.ndarray, int]:
    """The decimated polygon of the zonotope polygon ``Vw`` (:func:`decimate_polygon`),
    and how many of its first vertices are to be evaluated: all of them, or with
    ``q`` (the centre, when the coverage is mirror-symmetric) the first half.

    ``Vw[m + k] = 2 q - Vw[k]`` (:func:`_zonotope_polygon`, 2 m vertices): the chain
    ``Vw[0..m]`` is decimated and the other half is its mirror image, so the decimated
    polygon is symmetric too, and its first half stands for the whole."""
    m = Vw.shape[0] // 2
    if q is None or m < 3:
        Z = Vw[decimate_polygon(Vw, delta)]
        return Z, Z.shape[0]
    H = Vw[decimate_polygon(Vw[:m + 1], delta, closed=False)[:-1]]     # up to, not with, Vw[m] = 2 q - Vw[0]
    return np.vstack([H, 2.0 * q - H]), H.shape[0]


def _mirror_centre(gp: GaussianPolytope, Rz) -> np.ndarray | None:
    """The whitened centre ``q`` of ``R_z`` when ``R`` is centred at ``c_z + mu``, else ``None``.

    Then ``P(x + r_g in R) = P(2 c_z - x + r_g in R)`` for every ``x``: ``R - mu`` and
    ``N(0, Q)`` are both symmetric about the origin once shifted by ``c_z``, so the
    coverage at a vertex of ``R_z`` equals that at its mirror vertex.
    """
    q = gp.W @ Rz.center
    scale = max(1.0, float(np.abs(q).max()), float(np.abs(gp.generators).sum(axis=1).max(initial=0.0)))
    return q if float(np.abs(gp.center - q).max()) <= tol.COVERAGE_MIRROR_RTOL * scale else None


def _area(V: np.ndarray) -> float:
    x, y = V[:, 0], V[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


@dataclass(frozen=True, eq=False)
class VertexCoverage:
    """The smallest coverage over the vertices of ``R_z``.

    ``coverage`` is the value at ``point`` (a vertex of ``R_z``, or within
    ``vertex_delta`` of one in whitened units), ``error`` bounds
    ``|coverage - min over vertices|`` (in the plane: evaluation error plus
    ``Lipschitz * vertex_delta``, since the coverage is quasi-concave, so on a
    chord it is at least its smaller end value).  ``method`` is ``exhaustive``
    (every vertex, n <= 2) or ``local-search`` (n >= 3: descent over vertices
    from support directions, a local minimum).  ``evaluated``: vertices
    evaluated exactly; ``screened``: vertices bounded in the screening pass (in
    the plane, when ``R`` is centred at ``c_z + mu``, those of one half of the
    polygon: the other half are their mirror images, of the same coverage).
    ``direction`` is a support direction of ``R_z`` whose support point is
    ``point``.
    """

    point: np.ndarray
    coverage: float
    error: float
    method: str
    direction: np.ndarray
    evaluated: int
    screened: int
    #: The lowest vertices evaluated exactly (at most ``CANDIDATES_KEPT``), lowest first.
    candidates: np.ndarray | None = None


#: The cheaper rule that screens vertices in n >= 3 (Sobol points per scrambling, scramblings).
SCREEN_POINTS = 32
SCREEN_REPEATS = 2
#: Vertices kept in :attr:`VertexCoverage.candidates`.  In the plane they are taken
#: from one half of the polygon, whose other half has the same coverages
#: (:func:`_mirror_centre`): 32 stand for the 64 lowest vertices of the whole polygon.
CANDIDATES_KEPT = 32


def _support_points(R_z, D: np.ndarray) -> np.ndarray:
    """Support points (k, n) of ``R_z`` in the directions D (k, n)."""
    G = R_z.generators
    return R_z.center[None, :] + (np.where(D @ G >= 0, 1.0, -1.0)) @ G.T


def screening_rule(gp: GaussianPolytope) -> GaussianPolytope:
    """The same set with the cheaper rule (``SCREEN_POINTS``, ``SCREEN_REPEATS``) in n >= 3."""
    return gp if gp.dim <= 2 else replace(gp, rqmc_points=SCREEN_POINTS, repeats=SCREEN_REPEATS)


def min_vertex_coverage(R_z, gp: GaussianPolytope, *, vertex_delta: float = tol.COVERAGE_VERTEX_DELTA,
                        screen_delta: float = tol.COVERAGE_SCREEN_DELTA, n_random: int = 512,
                        seed: int = 12345, starts: int = 4, max_iter: int = 12) -> VertexCoverage:
    """``min over the vertices v of R_z of P(v + r_g in R)`` (``gp`` prepared for ``R``).

    In the plane every vertex is bounded in a screening pass on an inner
    polygon of ``R`` (a subset of its vertices, lost mass ``area / (2 pi)``
    exactly), and only those whose lower bound is below the smallest upper
    bound are evaluated on ``R`` itself.  When ``R`` is centred at ``c_z + mu``
    (as ``R_z ⊕ R_g`` is) the coverage takes the same value at a vertex and at its
    mirror image through ``c_z`` (:func:`_mirror_centre`), so only one half of the
    polygon is screened and evaluated.  In higher dimension: the support
    points of ``n_random`` seeded directions are evaluated, and from the
    ``starts`` lowest the descent ``x <- support point of R_z in -grad c(x)``
    is iterated until it repeats a vertex.
    """
    n = R_z.dim
    Rz = R_z.compact()
    if n == 1:
        pts = np.array([[Rz.center[0] - np.abs(Rz.generators).sum()], [Rz.center[0] + np.abs(Rz.generators).sum()]])
        cv = gp.coverage(pts)
        i = int(np.argmin(cv.value))
        return VertexCoverage(pts[i], float(cv.value[i]), float(cv.error[i]), "exhaustive",
                              np.array([2.0 * i - 1.0]), 2, 2)
    if n == 2:
        Vw = _zonotope_polygon(gp.W @ Rz.center, gp.W @ Rz.generators)
        Zw, half = _decimated(Vw, _mirror_centre(gp, Rz), vertex_delta)
        Winv = np.linalg.inv(gp.W)
        X = Zw @ Winv.T
        # Screening on an inner polygon of R.
        Vr = gp.vertices
        sub = decimate_polygon(Vr, screen_delta)
        lost = max(_area(Vr) - _area(Vr[sub]), 0.0) / (2.0 * np.pi)
        if sub.size < Vr.shape[0]:
            val, err, _ = _planar(Vr[sub], Zw[:half], False)
            lo, hi = val - err, val + err + lost + gp.reduce_error
            cand = np.flatnonzero(lo <= hi.min())
        else:
            cand = np.arange(half)
        cv = gp.coverage(X[cand])
        i = int(np.argmin(cv.value))
        v = int(cand[i])
        # A support direction of the vertex: bisector of the outward normals of its edges (original coordinates).
        prev_e = X[v] - X[v - 1]
        next_e = X[(v + 1) % X.shape[0]] - X[v]
        nrm = lambda e: np.array([e[1], -e[0]]) / max(np.hypot(e[0], e[1]), 1e-300)  # noqa: E731
        d = nrm(prev_e) + nrm(next_e)
        err = float(cv.error[i]) + _lipschitz(2) * vertex_delta
        low = X[cand[np.argsort(cv.value)[:CANDIDATES_KEPT]]]
        return VertexCoverage(X[v], float(cv.value[i]), err, "exhaustive", d / np.linalg.norm(d),
                              int(cand.size), int(half), low)
    rng = np.random.default_rng(seed)
    D = rng.standard_normal((n_random, n))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    X = _support_points(Rz, D)
    # Screening and descent on a cheaper rule (fewer directions); the vertices met are
    # then evaluated with the full rule.
    cheap = screening_rule(gp)
    cv = cheap.coverage(X)
    order = np.argsort(cv.value)[:starts]
    met = {}
    for s in order:
        x, d = X[s], D[s]
        for _ in range(max_iter):
            key = tuple(np.sign(d @ Rz.generators).astype(int))
            if key in met:
                break
            met[key] = (x, d)
            g = cheap.coverage(x, gradient=True).gradient[0]
            if not np.any(g):
                break
            d = -g / np.linalg.norm(g)
            x = _support_points(Rz, d[None, :])[0]
    pts = np.array([v[0] for v in met.values()])
    dirs = np.array([v[1] for v in met.values()])
    full = gp.coverage(pts)
    i = int(np.argmin(full.value))
    best = (float(full.value[i]), float(full.error[i]), pts[i], dirs[i])
    evaluated = len(met)
    return VertexCoverage(best[2], best[0], best[1], "local-search", best[3], evaluated, n_random,
                          best[2][None, :])
