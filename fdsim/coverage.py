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

from dataclasses import dataclass
from math import gamma, sqrt

import numpy as np
from scipy import special, stats
from scipy.stats import qmc

from . import tolerances as tol
from .errors import FdsimError

#: Coverage methods by dimension, see the module docstring.
COVERAGE_METHODS = {1: "erf", 2: "owens-t"}
#: Owen's T terms with |h| above this are dropped (each is below Phi(-|h|)).
OWENS_T_CUT = 12.0
#: Points evaluated together in the planar method (bounds the memory).
_POINT_CHUNK = 64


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
        return self.value - self.error

    @property
    def upper(self) -> np.ndarray:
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
    rqmc_points: int
    repeats: int
    seed: int

    @classmethod
    def prepare(cls, R, mu, Q, *, reduce_atol: float = tol.COVERAGE_REDUCE_ATOL,
                max_facets: int = tol.COVERAGE_MAX_FACETS, rqmc_points: int = tol.RQMC_POINTS,
                repeats: int = tol.RQMC_REPEATS, seed: int = 0) -> "GaussianPolytope":
        """Whiten ``R = <c, H>`` (a :class:`~fdsim.zonotope.Zonotope`) for ``N(mu, Q)``."""
        mu = np.asarray(mu, float)
        Q = np.asarray(Q, float)
        n = R.dim
        lam, V = np.linalg.eigh(0.5 * (Q + Q.T))
        if not lam.min(initial=np.inf) > tol.COVERAGE_MIN_EIG_RTOL * max(lam.max(initial=0.0), 1e-300):
            raise FdsimError(
                f"coverage needs a positive definite covariance; its eigenvalues are {lam.tolist()}")
        W = (V / np.sqrt(lam)).T
        G = W @ R.generators
        c = W @ (R.center - mu)
        G, shell = _drop_thin(G, reduce_atol)
        vertices = A = b = None
        if n == 2:
            vertices = _zonotope_polygon(c, G)
        else:
            from .zonotope import Zonotope      # local: keeps this module free of set types
            Z = Zonotope(c, G)
            A, b = Z.halfspaces(max_facets=max_facets)
            nrm = np.linalg.norm(A, axis=1)
            A, b = A / nrm[:, None], b / nrm
        return cls(n, W, mu, c, G, shell, vertices, A, b, int(rqmc_points), int(repeats), int(seed))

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
        grad = (stats.norm.pdf(lo - z) - stats.norm.pdf(hi - z))[:, None]
    return val, err, grad


def _planar(V: np.ndarray, Z: np.ndarray, gradient: bool):
    """Exact N(0, I) mass of the polygon ``V - z`` for each row ``z`` of ``Z``."""
    k = Z.shape[0]
    val = np.empty(k)
    err = np.empty(k)
    grad = np.empty((k, 2)) if gradient else None
    E = V.shape[0]
    e = np.roll(V, -1, axis=0) - V                       # edge vectors (E, 2)
    length = np.linalg.norm(e, axis=1)
    ok = length > 0
    Va, e, length = V[ok], e[ok], length[ok]
    u = e / length[:, None]
    nrm = np.stack([u[:, 1], -u[:, 0]], axis=1)          # outward for CCW
    h0 = np.einsum("ij,ij->i", nrm, Va)                  # distance of each edge line from the origin
    sa0 = np.einsum("ij,ij->i", u, Va)
    eps = np.finfo(float).eps
    for start in range(0, k, _POINT_CHUNK):
        z = Z[start:start + _POINT_CHUNK]                # (c, 2)
        h = h0[None, :] - z @ nrm.T                      # signed: > 0 when z is inside the half-plane
        sa = sa0[None, :] - z @ u.T
        sb = sa + length[None, :]
        ah = np.abs(h)
        sg = np.sign(h)
        ang = (np.arctan2(sb, ah) - np.arctan2(sa, ah)) / (2.0 * np.pi)
        near = (ah <= OWENS_T_CUT) & (ah > 0)
        tt = np.zeros_like(h)
        hn = ah[near]
        with np.errstate(divide="ignore", over="ignore"):
            ta = np.clip(sa[near] / hn, -1e300, 1e300)
            tb = np.clip(sb[near] / hn, -1e300, 1e300)
        tt[near] = special.owens_t(hn, tb) - special.owens_t(hn, ta)
        terms = sg * (ang - tt)
        val[start:start + z.shape[0]] = terms.sum(axis=1)
        far = ah > OWENS_T_CUT
        err[start:start + z.shape[0]] = (np.where(far, special.ndtr(-ah), 0.0).sum(axis=1)
                                         + 16 * E * eps * (1.0 + np.abs(terms).sum(axis=1)))
        if gradient:
            line = stats.norm.pdf(h) * (special.ndtr(sb) - special.ndtr(sa))   # int_edge phi_2 ds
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
        pts = qmc.Sobol(n, scramble=True, seed=np.random.default_rng(s)).random(m)
        g = special.ndtri(np.clip(pts, 1e-16, 1 - 1e-16))
        g /= np.linalg.norm(g, axis=1, keepdims=True)
        out[i, :m], out[i, m:] = g, -g
    return out


def _spherical_radial(A, b, Z, gradient, m, repeats, seed):
    n = Z.shape[1]
    U = _sphere_points(n, m, repeats, seed).reshape(-1, n)          # (repeats * 2m, n)
    T = U @ A.T                                                     # (N, f)
    k = Z.shape[0]
    val = np.empty(k)
    err = np.empty(k)
    grad = np.empty((k, n)) if gradient else None
    pos = T > 0
    neg = T < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(T != 0, 1.0 / T, 0.0)
    for i in range(k):
        s = b - A @ Z[i]                                            # slack at the point (f,)
        ratio = s[None, :] * inv
        hi = np.min(np.where(pos, ratio, np.inf), axis=1)
        lo = np.max(np.where(neg, ratio, -np.inf), axis=1)
        blocked = np.any((T == 0) & (s[None, :] < 0), axis=1)
        lo = np.maximum(lo, 0.0)
        good = (hi > lo) & ~blocked
        mass = np.where(good, _chi_cdf(hi, n) - _chi_cdf(np.where(good, lo, 0.0), n), 0.0)
        per = mass.reshape(repeats, -1).mean(axis=1)
        val[i] = per.mean()
        err[i] = tol.RQMC_ERROR_SIGMAS * per.std(ddof=1) / sqrt(repeats) + 1e-15
        if gradient:
            mom = np.where(good, _chi_moment(hi, n) - _chi_moment(np.where(good, lo, 0.0), n), 0.0)
            grad[i] = (mom[:, None] * U).mean(axis=0)               # E[w; w in P - z] = d/dz
    return np.clip(val, 0.0, 1.0), err, grad
