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
tolerance, in units of log-coverage.

References
----------
M. Frank and P. Wolfe, "An algorithm for quadratic programming", Naval Res.
Logist. Quart. 3, 95-110, 1956; M. Jaggi, "Revisiting Frank-Wolfe:
projection-free sparse convex optimization", ICML 2013 (the duality gap).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from fdsim import tolerances as tol
from fdsim.analysis.coverage import GaussianPolytope, min_vertex_coverage, screening_rule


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


def support_point(center: np.ndarray, G: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Support point of the zonotope ``(center, G)`` in direction ``d``: the vertex
    maximising ``d^T x``."""
    return center + G @ np.where(G.T @ d >= 0, 1.0, -1.0)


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


def faulty_target(model, analysis, fault_mdf, magnitude: float, steps: int, *,
                  gap_tol: float = tol.ADVERSARY_GAP_TOL, max_iter: int = 200) -> FaultyTarget:
    """Frank-Wolfe maximisation of ``log P(x + lambda f + r_g in R)`` over the reachable set
    (cached per analysis, fault, magnitude, steps and settings)."""
    key = (fault_mdf.kind, fault_mdf.index, float(magnitude), int(steps), float(gap_tol), int(max_iter))
    per = _FAULTY_CACHE.setdefault(analysis, {})
    if key not in per:
        per[key] = _faulty_target(model, analysis, fault_mdf, magnitude, steps, gap_tol, max_iter)
    return per[key]


def _faulty_target(model, analysis, fault_mdf, magnitude, steps, gap_tol, max_iter) -> FaultyTarget:
    gp = _prepared(analysis)
    G = reach_generators(model, analysis, steps)
    c = analysis.R_z.center
    shift = fault_mdf.direction * magnitude
    d0 = fault_mdf.facet_normal if fault_mdf.facet_normal is not None else fault_mdf.direction
    d0 = -np.asarray(d0, float) / np.linalg.norm(d0)
    x = support_point(c, G, d0)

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
        d = grad / np.linalg.norm(grad)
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
