"""Worst-case bounded disturbances, argued from the numerical coverage.

The bounded residual at the evaluation step ``K`` is
``r_z,K = c + G_K theta`` with ``|theta| <= 1``, where
``G_K = [C A_cl^{K-1} G_E, C A_cl^j H_W (j = 0..K-2), F_z H_v]`` (initial
bounded error ``e_1 = c_e + G_E eta`` in the mRPI set, inputs of steps
``1..K-1``, measurement error of step ``K``) and ``c`` the centre of ``R_z``.
The support point of this set in a direction ``d`` is realised by the sign
tables of :func:`fdsim.simulation.engine._worst_case_tables`; any convex
combination of support points is realised by the same combination of tables,
because ``r_z,K`` is linear in the inputs.

Healthy runs (Theorem 5.2): the coverage ``c(x) = P(x + r_g in R)`` is
log-concave, so its minimum is at a vertex.  In the plane every vertex is
simulated already.  For ``n_y >= 3`` :func:`healthy_target` finds the vertex
of ``R_z`` of smallest coverage by a local search from support directions
(:func:`fdsim.analysis.coverage.min_vertex_coverage`).

Faulty runs (Theorem 5.3): the hardest bounded residual for a fault of
magnitude ``f`` maximises ``g(x) = log P(x + lambda f + r_g in R)`` over the
reachable set, a concave maximisation.  :func:`faulty_target` solves it by
Frank-Wolfe (conditional gradient): the linear step is a support point, and
the duality gap ``grad g(x)^T (s - x) >= g(x*) - g(x)`` certifies the
tolerance, in units of log-coverage.  In the plane the coverage is exact; for
``n_y >= 3`` it is estimated by importance sampling on common random numbers
(:class:`_SampledCoverage`), the gap is then an estimate, and the point found
is kept only if an independent sample finds it harder than the facet-normal
point.

References
----------
M. Frank and P. Wolfe, "An algorithm for quadratic programming", Naval Res.
Logist. Quart. 3, 95-110, 1956; M. Jaggi, "Revisiting Frank-Wolfe:
projection-free sparse convex optimization", ICML 2013 (the duality gap).
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
from scipy import optimize
from scipy.optimize import lsq_linear

from fdsim import tolerances as tol
from fdsim.analysis.coverage import GaussianPolytope, min_vertex_coverage, screening_rule
from fdsim.sets.membership import MembershipOracle


def _prepared(analysis) -> GaussianPolytope:
    gp = _GP_CACHE.get(analysis)
    if gp is None:
        g = analysis.gaussian
        gp = GaussianPolytope.prepare(analysis.R, g.mu, g.Q)
        _GP_CACHE[analysis] = gp
    return gp


_GP_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_HEALTHY_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_FAULTY_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_ORACLE_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def reach_generators(model, analysis, steps: int) -> np.ndarray:
    """``G_K`` of the module docstring (n_y, m_E + (K-1) p_b + n_v)."""
    A_cl, C = model.A_cl, model.C
    H_W = analysis.mrpi.H_W
    blocks = []
    M = C.copy()
    for _ in range(steps - 1):
        blocks.append(M @ H_W)
        M = M @ A_cl
    blocks.append(M @ analysis.mrpi.set.generators)
    blocks.append(model.F_z @ model.V_z.generators)
    return np.hstack(blocks)


def _unit(v: np.ndarray) -> np.ndarray:
    """``v / |v|``, also where the squares of ``v``'s entries underflow (a gradient of
    ``log c`` far out in the tail, about 1e-258) or overflow: then ``v`` is first
    divided by its largest entry."""
    with np.errstate(over="ignore", under="ignore"):
        n = np.linalg.norm(v)
    if 0.0 < n < np.inf:
        return v / n
    w = v / np.max(np.abs(v))
    return w / np.linalg.norm(w)


def support_point(center: np.ndarray, G: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Support point of the zonotope ``(center, G)`` in direction ``d``: the vertex
    maximising ``d^T x``."""
    return center + G @ np.where(G.T @ d >= 0, 1.0, -1.0)


def steady_push(model, analysis, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The constant bounded inputs that move the steady residual furthest along ``d``.

    With the process disturbance ``w = c_W + G_W xi_w`` and the measurement noise
    ``v = c_V + G_V xi_v`` held at one vertex of their boxes, the bounded error of the
    error dynamics (4) settles at ``e = (I - A_cl)^{-1} H_W xi`` (``H_W = [E_z G_W, -L F_z G_V]``), and
    the residual (5) at ``C e + F_z G_V xi_v`` (plus the centres).  Its component along
    ``d`` is linear in ``xi``; each sign is that of its coefficient::

        xi_w = sign(d^T C S_W),   xi_v = sign(d^T (C S_V + F_z G_V)),   S = (I - A_cl)^{-1} H_W.

    A log driven so is pushed toward the boundary of R along ``d`` at every step; no
    constant input does better along ``d`` (a vertex of ``R_z`` itself needs inputs that
    change sign with the lag, the adversary of one evaluation step)."""
    d = np.asarray(direction, dtype=float).reshape(-1)
    n_w = model.W_z.n_generators
    S = np.linalg.solve(np.eye(model.n_x) - model.A_cl, analysis.mrpi.H_W)
    g = d @ model.C @ S
    g[n_w:] += d @ model.F_z @ model.V_z.generators
    xi = np.where(g >= 0, 1.0, -1.0)
    return xi[:n_w], xi[n_w:]


@dataclass(frozen=True, eq=False)
class HealthyTarget:
    """The vertex of ``R_z`` chosen for healthy worst-case runs (``n_y >= 3``).

    ``coverage`` at the chosen vertex and ``random_coverage``, the smallest over
    the support points of the seeded random directions the engine used before;
    ``direction`` is the support direction of the chosen vertex.
    """

    direction: np.ndarray
    point: np.ndarray
    coverage: float
    error: float
    random_coverage: float
    method: str


def healthy_target(analysis, n_random: int = 512, seed: int = 12345) -> HealthyTarget:
    """Local search over the vertices of ``R_z`` for the smallest coverage (cached per analysis)."""
    hit = _HEALTHY_CACHE.get(analysis)
    if hit is not None:
        return hit
    gp = _prepared(analysis)
    w = min_vertex_coverage(analysis.R_z, gp, n_random=n_random, seed=seed)
    rng = np.random.default_rng(seed)
    D = rng.standard_normal((analysis.R_z.dim, n_random))
    D /= np.linalg.norm(D, axis=0)
    Rz = analysis.R_z.compact()
    X = Rz.center[None, :] + np.where(D.T @ Rz.generators >= 0, 1.0, -1.0) @ Rz.generators.T
    # The random directions' lowest vertex by the screening rule, evaluated with the full rule.
    i = int(np.argmin(screening_rule(gp).coverage(X).value))
    rand = float(gp.coverage(X[i]).value[0])
    out = HealthyTarget(w.direction, w.point, w.coverage, w.error, rand, w.method)
    _HEALTHY_CACHE[analysis] = out
    return out


@dataclass(frozen=True, eq=False)
class FaultyTarget:
    """The hardest reachable bounded residual for one fault magnitude.

    ``point`` is ``r_z,K``, realised by the convex combination ``weights`` of
    the support points of ``directions`` (columns).  ``coverage`` is
    ``P(point + lambda f + r_g in R)`` (the miss probability), ``facet_coverage``
    the same at the facet-normal target used before (support point in ``-n``);
    ``gap`` is the final Frank-Wolfe duality gap, a bound on how much
    ``log coverage`` could still grow, and ``converged`` whether it is within
    ``tol``.
    """

    point: np.ndarray
    directions: np.ndarray
    weights: np.ndarray
    coverage: float
    facet_coverage: float
    gap: float
    iterations: int
    converged: bool
    method: str = "exact"
    coverage_error: float = 0.0


def faulty_target(model, analysis, fault_mdf, magnitude: float, steps: int, *,
                  gap_tol: float = tol.ADVERSARY_GAP_TOL, max_iter: int = 200) -> FaultyTarget:
    """Frank-Wolfe maximisation of ``log P(x + lambda f + r_g in R)`` over the reachable set
    (cached per analysis, fault, magnitude, steps and settings)."""
    key = (fault_mdf.kind, fault_mdf.index, float(magnitude), int(steps), float(gap_tol), int(max_iter))
    per = _FAULTY_CACHE.setdefault(analysis, {})
    if key not in per:
        solve = _faulty_target if analysis.R.dim <= 2 else _faulty_target_sampled
        per[key] = solve(model, analysis, fault_mdf, magnitude, steps, gap_tol, max_iter)
    return per[key]


def _start(model, analysis, fault_mdf, magnitude, steps):
    """Reach generators, the centre of R_z, the fault's shift ``lambda f``, and the
    facet-normal start: the direction ``-n`` and its support point."""
    G = reach_generators(model, analysis, steps)
    c = analysis.R_z.center
    d0 = fault_mdf.facet_normal if fault_mdf.facet_normal is not None else fault_mdf.direction
    d0 = -np.asarray(d0, float) / np.linalg.norm(d0)
    return G, c, fault_mdf.direction * magnitude, d0, support_point(c, G, d0)


def _faulty_target(model, analysis, fault_mdf, magnitude, steps, gap_tol, max_iter) -> FaultyTarget:
    gp = _prepared(analysis)
    G, c, shift, d0, x = _start(model, analysis, fault_mdf, magnitude, steps)

    def value(p):
        return float(gp.coverage(p + shift).value[0])

    facet_cov = value(x)
    dirs = [d0]
    weights = [1.0]
    gap = np.inf
    it = 0
    for it in range(1, max_iter + 1):
        cv = gp.coverage(x + shift, gradient=True)
        cval = float(cv.value[0])
        if not cval > 0:
            break
        grad = cv.gradient[0] / cval                          # grad log c
        if not np.any(grad):
            gap = 0.0
            break
        d = _unit(grad)
        s = support_point(c, G, d)
        gap = float(grad @ (s - x))
        if gap <= gap_tol:
            break
        step = s - x
        res = optimize.minimize_scalar(lambda t: -np.log(max(value(x + t * step), 1e-300)),
                                       bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-6})
        t = float(res.x)
        if value(x + t * step) < cval:
            t = 0.0
        if t <= 0.0:
            break
        x = x + t * step
        weights = [w * (1.0 - t) for w in weights] + [t]
        dirs.append(d)
    W = np.asarray(weights)
    keep = W > 0
    return FaultyTarget(x, np.array(dirs).T[:, keep], W[keep], value(x), facet_cov, float(gap), it,
                        bool(gap <= gap_tol))


class _SampledCoverage:
    """``c(p) = P(p + r_g in R)`` and its gradient by importance sampling with common
    random numbers, for ``n_y >= 3`` (where the spherical-radial rule costs seconds
    per point and ``c`` near the MDF is far too small for plain sampling).

    The samples ``g_i`` come from the defensive mixture ``pi_0 N(mu, Q) + (1 - pi_0)
    N(m, Q)``, ``m`` the dominant point of the miss region ``R - p_0`` (its point of
    smallest Mahalanobis distance from ``mu``: a box-constrained least-squares
    problem over the generators of ``R``), with weights ``w_i = phi(g_i) / q(g_i)``.
    Then ``c(p) = E_q[w 1{p + g in R}]`` exactly and, since ``c(p) = int 1{y in R}
    phi(y - p) dy``, ``grad c(p) = E_q[w 1{p + g in R} Q^{-1} (g - mu)]``.
    """

    def __init__(self, analysis, p0: np.ndarray, n: int, seed: int, defensive: float = 0.1):


        g = analysis.gaussian
        Q = 0.5 * (g.Q + g.Q.T)
        L = np.linalg.cholesky(Q)
        R = analysis.R.compact()
        fit = lsq_linear(np.linalg.solve(L, R.generators), np.linalg.solve(L, p0 + g.mu - R.center), bounds=(-1, 1))
        delta = R.center + R.generators @ fit.x - p0 - g.mu           # dominant point minus mu
        rng = np.random.default_rng(seed)
        Z = rng.standard_normal((Q.shape[0], n))
        Z[:, rng.random(n) >= defensive] += np.linalg.solve(L, delta)[:, None]
        self.samples = np.ascontiguousarray(g.mu[:, None] + L @ Z)
        self.score = np.linalg.solve(L.T, Z)                           # Q^{-1} (g - mu)
        u = np.linalg.solve(L, delta)
        self.weights = 1.0 / (defensive + (1.0 - defensive) * np.exp(u @ Z - 0.5 * u @ u))
        self.oracle = _ORACLE_CACHE.get(analysis)
        if self.oracle is None:
            self.oracle = _ORACLE_CACHE[analysis] = MembershipOracle(analysis.R)
        self.n = n

    def value(self, p) -> tuple[float, float]:
        """``c(p)`` and its standard error."""
        y = np.where(self.oracle.contains(self.samples + p[:, None]), self.weights, 0.0)
        return float(y.mean()), float(y.std(ddof=1) / math.sqrt(self.n))

    def value_grad(self, p) -> tuple[float, np.ndarray]:
        """``c(p)`` and ``grad c(p)``."""
        inside = self.oracle.contains(self.samples + p[:, None])
        w = self.weights[inside]
        return float(w.sum()) / self.n, (self.score[:, inside] * w).sum(axis=1) / self.n


def _faulty_target_sampled(model, analysis, fault_mdf, magnitude, steps, gap_tol, max_iter) -> FaultyTarget:
    """Frank-Wolfe as in :func:`_faulty_target`, on the sampled coverage of
    :class:`_SampledCoverage`, with a 16-point line search on the common random
    numbers.  Its gap is an estimate, not a certificate, so the result is never
    ``converged``.  The point found is kept only when, on an independent sample,
    it is harder than the facet-normal point (``coverage``, ``facet_coverage`` and
    ``coverage_error`` are from that sample)."""
    G, c, shift, d0, x0 = _start(model, analysis, fault_mdf, magnitude, steps)
    x = x0
    cov = _SampledCoverage(analysis, x0 + shift, tol.ADVERSARY_SAMPLES, tol.ADVERSARY_SEED)
    dirs, weights = [d0], [1.0]
    gap, it = np.inf, 0
    grid = np.linspace(0.0, 1.0, 17)[1:]
    for it in range(1, min(max_iter, tol.ADVERSARY_SAMPLED_MAX_ITER) + 1):
        cval, grad = cov.value_grad(x + shift)
        if not cval > 0 or not np.any(grad):
            break
        grad = grad / cval                                             # grad log c
        s_pt = support_point(c, G, _unit(grad))
        gap = float(grad @ (s_pt - x))
        if gap <= gap_tol:
            break
        vals = [cov.value(x + t * (s_pt - x) + shift)[0] for t in grid]
        k = int(np.argmax(vals))
        if not vals[k] > cval:
            break
        t = float(grid[k])
        x = x + t * (s_pt - x)
        weights = [w * (1.0 - t) for w in weights] + [t]
        dirs.append(grad / np.linalg.norm(grad))
    check = _SampledCoverage(analysis, x0 + shift, tol.ADVERSARY_SAMPLES, tol.ADVERSARY_SEED + 1)
    (found, se), (facet, se0) = check.value(x + shift), check.value(x0 + shift)
    if not found > facet:                                              # keep the facet-normal point
        x, dirs, weights, found, se = x0, [d0], [1.0], facet, se0
    W = np.asarray(weights)
    keep = W > 0
    return FaultyTarget(x, np.array(dirs).T[:, keep], W[keep], found, facet, float(gap), it, False,
                        "sampled", max(se, se0))
