"""Importance sampling of ``P(any false alarm within T steps)`` for a mission set.

At small ``beta`` plain Monte Carlo needs about ``5.3 / beta`` windows to say
``holds``.  The any-alarm event of a window is a union of per-step exits, so the
proposal is a defensive mixture over the steps of the window: component ``(k, j)``
tilts the Gaussian noises so that the mean of the Gaussian part ``g_k`` of ``r_k``
(centred, (7c)) sits on facet ``j`` of the box ``R_g - mu`` at step ``k``; the
untilted law keeps probability ``pi_0`` (:data:`fdsim.simulation.rare.DEFENSIVE`).
The bounded part keeps its disturbance model (``uniform``, ``vertex``, or the
window adversary of :func:`fdsim.simulation.mission.window_worst_plan`) and is not
reweighted.

With the stacked standard normals ``zeta = (z_0, z_1, ..., z_T)`` of the
stationary start (Theorem 4.1) and the steps, ``g_k = G_k zeta`` with

    G_k zeta = C A_cl^k S_0 z_0 + sum_{l < k} C A_cl^{k-1-l} M_e z_l + M_r z_k,

(6b), (7c), and ``G_k G_k^T = Q`` (10) at every step.  For a box facet ``a_j^T g <= h_j``
(``sigma_j^2 = a_j^T Q a_j``, ``t_j = h_j / sigma_j``: the whitened radius of the
set) the shift ``m_kj = (t_j / sigma_j) G_k^T a_j`` has ``|m_kj| = t_j``, and the
likelihood ratio of the whole noise sequence is exact,

    w = 1 / (pi_0 + sum_{k, j} pi_kj exp(t_j a_j^T g_k / sigma_j - t_j^2 / 2)),

a function of ``g_1..g_T`` alone.  Each window contributes ``Y = w 1{alarm in the
window}`` (the detector's own rule, :class:`fdsim.model.persistence.Persistence`),
``E_q[Y] = P(alarm in the window)``.

The bound on ``Y``: an alarm needs an exit of ``R = R_z ⊕ R_g`` at some step ``k``,
hence ``g_k`` beyond some box facet ``j`` (``r_z,k`` lies in ``R_z``), where the
component ``(k, j)`` alone gives ``w < 1 / (pi_0 + pi_kj exp(t_j^2 / 2))``: with
``pi_kj = (1 - pi_0) / (2 r T)`` and ``exp(-t^2/2)`` of the order of ``beta / T``
on a mission set, ``b`` is a small multiple of ``beta``.  The interval is the
empirical-Bernstein one of :mod:`fdsim.simulation.rare` (finite-sample, valid for
i.i.d. ``Y`` in ``[0, b]``), the verdict three-way against ``beta``.

Scope: healthy windows, stationary start, ``mode = "error"``, the nominal model;
the set's ``R_g`` full-dimensional (a box with ``2 n_y`` facets).  Not covered:
ARL0 (the first-alarm time is not reweighted), the faulty windows.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.special import logsumexp

from fdsim.errors import SimulationError
from fdsim.model.persistence import Persistence
from fdsim.simulation.engine import SimulationPlan, _draw_bounded, block_seeds, map_blocks
from fdsim.simulation.rare import (DEFENSIVE, ISBlock, RareEstimate, _box_facets, bounded_start, check_plan,
                                  summarise)

__all__ = ["WindowTilt", "build_window_tilt", "simulate_window_is_block", "estimate_window_alarm"]


@dataclass(frozen=True, eq=False)
class WindowTilt:
    """The proposal over a window of ``T`` steps: ``J = 2 r`` box facets at every step.

    ``normals`` (J, n_y), ``t`` (J,) the whitened distances of the facets, ``sigma``
    (J,); each of the ``T J`` tilted components has probability ``pi`` and the
    untilted one ``defensive``.  ``lag[l]`` (p_g, J) is the shift of the noise of
    step ``k - 1 - l`` for a component aimed at step ``k``, ``direct`` (p_g, J) that of
    step ``k`` itself, ``init[k]`` (q_0, J) that of ``z_0``; ``weight_bound`` bounds
    ``w`` on the alarm set.
    """

    T: int
    normals: np.ndarray
    t: np.ndarray
    sigma: np.ndarray
    pi: float
    defensive: float
    lag: np.ndarray
    direct: np.ndarray
    init: np.ndarray
    weight_bound: float
    weight_bound_source: str = "box facets of R_g at every step"

    @property
    def n_components(self) -> int:
        """Tilted components: one per step and box facet."""
        return int(self.T * self.normals.shape[0])

    def log_terms(self, g: np.ndarray) -> np.ndarray:
        """``log sum_j pi exp(t_j a_j^T g / sigma_j - t_j^2 / 2)`` for the Gaussian parts ``g`` (n_y, n) of one step."""
        expo = (self.t / self.sigma)[:, None] * (self.normals @ g) - 0.5 * (self.t ** 2)[:, None]
        return math.log(self.pi) + logsumexp(expo, axis=0)


def _blocks(plan: SimulationPlan):
    n_x = plan.n_x
    b1 = n_x + 1 + plan.p_b
    Th = plan.T_healthy
    return Th[:n_x, :n_x], Th[n_x:, :n_x], Th[:n_x, b1:], Th[n_x:, b1:]


def build_window_tilt(plan: SimulationPlan, analysis, *, defensive: float = DEFENSIVE) -> WindowTilt:
    """The mixture of :class:`WindowTilt` for the window of ``plan`` (``plan.steps`` steps)
    and the set ``analysis`` (its box ``R_g``)."""
    if not 0.0 < defensive < 1.0:
        raise SimulationError(f"defensive must be in (0, 1), got {defensive}")
    box = _box_facets(analysis)
    if box is None:
        raise SimulationError("importance sampling of a mission window needs a full-dimensional R_g")
    N, h = box
    Q = analysis.gaussian.Q
    sigma = np.sqrt(np.einsum("ij,jk,ik->i", N, Q, N))
    t = h / sigma
    coef = (t / sigma)[None, :] * N.T                       # (n_y, J): (t_j / sigma_j) a_j
    A, C, Me, Mr = _blocks(plan)
    T = plan.steps
    lag = np.empty((T, Me.shape[1], N.shape[0]))
    init = np.empty((T, plan.e_g_factor.shape[1], N.shape[0]))
    M = C.copy()                                            # C A_cl^l
    for l in range(T):
        lag[l] = (M @ Me).T @ coef                          # z_{k-1-l} -> g_k (6b)
        init[l] = (M @ plan.e_g_factor).T @ coef            # z_0 -> g_l (Theorem 4.1)
        M = M @ A
    pi = (1.0 - defensive) / (T * N.shape[0])
    bound = float(np.max(1.0 / (defensive + pi * np.exp(0.5 * t ** 2))))
    return WindowTilt(T, N, t, sigma, pi, float(defensive), lag, Mr.T @ coef, init, bound)


def simulate_window_is_block(plan: SimulationPlan, detector, tilt: WindowTilt, seed: np.random.SeedSequence,
                             n: int, first_run: int = 0, record: bool = False):
    """``n`` windows under the tilted law: whether the detector (with its alarm rule)
    raises an alarm in the window, and the likelihood ratio of each.  With ``record``
    also the per-run arrays (``component`` (-1: untilted), ``log_weight``, ``alarm``)."""
    rng = np.random.Generator(np.random.SFC64(seed))
    T, n_x = plan.steps, plan.n_x
    J = tilt.normals.shape[0]
    u = rng.random(n)
    tilted = u >= tilt.defensive
    comp = np.where(tilted, np.minimum(((u - tilt.defensive) / (1.0 - tilt.defensive) * T * J).astype(np.int64),
                                       T * J - 1), -1)
    kstar, jj = comp // J, comp % J
    vert = (first_run + np.arange(n)) % plan.n_vertices if plan.disturbance == "worst" else None
    e = bounded_start(plan, rng, n, vert)
    z0 = rng.standard_normal((plan.e_g_factor.shape[1], n))
    on = np.flatnonzero(tilted)
    z0[:, on] += tilt.init[kstar[on], :, jj[on]].T
    eg = plan.e_g_factor @ z0                               # the centred Gaussian error
    e += plan.e_g_mean[:, None] + eg
    A, C, Me, Mr = _blocks(plan)
    rows = n_x + 1 + plan.p_b + plan.p_g
    X, Xn = np.empty((rows, n)), np.empty((rows, n))
    X[n_x] = Xn[n_x] = 1.0
    X[:n_x] = e
    b0, b1 = n_x + 1, n_x + 1 + plan.p_b
    r = np.empty((plan.n_y, n))
    state = Persistence.of(getattr(detector, "persistence", 1)).start(n)
    alarm = np.zeros(n, dtype=bool)
    acc = np.full(n, math.log(tilt.defensive))
    for k in range(T):
        _draw_bounded(plan, rng, X[b0:b1], k, vert)
        z = X[b1:]
        rng.standard_normal(out=z)
        ahead = on[kstar[on] > k]                           # aimed at a later step: a lagged shift
        z[:, ahead] += tilt.lag[kstar[ahead] - 1 - k, :, jj[ahead]].T
        here = on[kstar[on] == k]
        z[:, here] += tilt.direct[:, jj[here]]
        g = C @ eg + Mr @ z                                 # the centred Gaussian part of r_k (7c)
        np.logaddexp(acc, tilt.log_terms(g), out=acc)
        np.matmul(plan.T_healthy[n_x:], X, out=r)           # r_k (5)
        np.matmul(plan.T_healthy[:n_x], X, out=Xn[:n_x])    # e_{k+1} (4)
        X, Xn = Xn, X
        eg = A @ eg + Me @ z                                # (6b)
        alarm |= state.update(~detector.inside(r))
    logw = -acc
    w = np.exp(logw)
    y = np.where(alarm, w, 0.0)
    empty_i, empty_f = np.zeros(0, np.int64), np.zeros(0)
    blk = ISBlock(first_run, n, int(alarm.sum()), float(y.sum()), float((y * y).sum()), float(w.sum()),
                  float((w * w).sum()), float(w[alarm].max()) if alarm.any() else 0.0, empty_i, empty_f, empty_f)
    if record:
        return blk, {"component": comp, "log_weight": logw, "alarm": alarm}
    return blk


def estimate_window_alarm(plan: SimulationPlan, detector, runs: int, seed, *, analysis, beta: float,
                          level: float = 0.99, jobs: int = 2, client=None, tilt: WindowTilt | None = None,
                          progress=None) -> RareEstimate:
    """Importance-sampling estimate of ``P(alarm within the plan's window)`` of the set
    ``analysis`` (its ``detector``, with its alarm rule), judged against ``beta``: the
    estimate, its empirical-Bernstein interval at ``level``, the effective sample sizes
    and the verdict (:class:`fdsim.simulation.rare.RareEstimate`; ``steps`` of the plan
    is the window length ``T``).  The numbers do not depend on ``jobs`` or ``client``."""
    check_plan(plan, "alarm")
    if runs < 2:
        raise SimulationError(f"runs must be >= 2, got {runs}")
    tilt = tilt if tilt is not None else build_window_tilt(plan, analysis)
    parts: list[ISBlock] = []

    def done(blk):
        parts.append(blk)
        if progress:
            progress(sum(p.runs for p in parts))

    t0 = time.perf_counter()
    map_blocks(lambda ss, first, n: simulate_window_is_block(plan, detector, tilt, ss, n, first),
               block_seeds(seed, runs), jobs, done, client=client)
    est = summarise(parts, tilt, plan, beta, level, "bernstein")
    return replace(est, seconds=time.perf_counter() - t0)
