"""Rare-event estimation of the steady false-alarm rate (and of the miss rate at
the MDF, see :func:`estimate_miss`) by importance sampling.

At small ``alpha`` the false-alarm probability ``p = P(r_K not in R)`` of
Theorem 5.2 is so small that plain Monte Carlo needs about ``5.3 / alpha`` runs
to say ``holds``.  This module estimates ``p`` with far fewer runs by tilting the
Gaussian noise of every step towards the boundary of ``R`` and weighting each
run by its exact likelihood ratio; under ``uniform`` and ``vertex`` the bounded
draws are tilted too (see *Tilting the bounded draws too*), under ``worst`` they
are the adversary's.

The Gaussian part of the residual is linear in the noises
----------------------------------------------------------
With the stacked standard normals ``zeta = (z_0, z_1, ..., z_K)`` (``z_0`` draws
the stationary initial error ``e_g ~ N(beta, Phi)``, ``z_k`` the noises of step
``k``), the error equations (6b) and the residual (5) give

    r_K = r_z,K + mu + G zeta,    G zeta = C A_cl^{K-1} S_0 z_0
                                           + sum_{k<K} C A_cl^{K-1-k} M_e z_k + M_r z_K,

with ``G G^T = Q`` (10) under the stationary start.  For a facet ``a^T r <= b``
of ``R`` and the worst-case bounded residual ``x*`` (the support point of ``R_z``
in ``a``), the Gaussian part must reach ``a^T G zeta >= t sigma`` with
``sigma^2 = a^T Q a`` and ``t = (b - h_Rz(a) - a^T mu) / sigma`` (whitened
distance).  The smallest shift of ``zeta`` that puts its mean on that facet is

    m = (t / sigma) G^T a,    |m| = t,

so step ``k`` is tilted by ``(t / sigma) G_k^T a``: most for the recent steps,
least for the old ones whose effect on ``r_K`` has decayed.

The proposal is a defensive mixture
-----------------------------------
Each run picks component ``j`` with probability ``pi_j``: ``j = 0`` untilted,
the others a shift ``m_j`` aimed at one facet.  The facets are the ``2 n_y``
facets of the box ``R_g`` (always) and, under ``worst``, the facets of ``R`` nearest to the
worst-case bounded residual (smallest ``t``; components closer than
:data:`MIN_SHIFT_GAP` to one already chosen are skipped).  The likelihood
ratio of the whole noise sequence is exact and depends on ``zeta`` only through
``g = G zeta``:

    w = phi(zeta) / sum_j pi_j phi(zeta - m_j)
      = 1 / (pi_0 + sum_j pi_j exp(t_j a_j^T g / sigma_j - t_j^2 / 2)).

Each run contributes ``Y = w 1{r_K not in R}``; ``E_q[Y] = p`` exactly.

Tilting the bounded draws too
-----------------------------
Under ``uniform`` and ``vertex`` the bounded part is random as well, and it is
rarely near the worst vertex of ``R_z``: the alarms lie further out than the
shifts above aim, and the few runs whose bounded part happens to come near that
vertex carry the estimate (on a three-output tank at alpha = 1e-3, 5 to 15
effective alarm runs of 20000).  So a component aimed at facet ``j`` of ``R``
tilts the whole run along ``S_j = a_j^T r_K``: the Gaussian noises are shifted
by ``theta_j G^T a_j`` and each step draw ``xi_kl`` of the bounded part (uniform
on [0, 1], or a fair coin) is drawn from ``e^{beta xi} / M(beta)`` with
``beta_kl = theta_j (B_k^T a_j)_l`` (``B_k`` maps the step-``k`` draws to
``r_K``, ``M`` their moment generating function).  ``theta_j`` is the saddle
point, ``E_theta S_j = b_j``, and the component's probability follows the
saddle-point estimate of ``P(S_j > b_j)``.  Its density ratio is
``exp(theta_j a_j^T (g + v) - t_j^2 / 2 - sum_kl log M(beta_kl))`` with
``t_j = theta_j sigma_j`` and ``v = sum_k B_k xi_k``, exact again.  The box
components shift the Gaussian noises alone, so the weight bound below, which
rests on them, is unchanged.  When ``R`` has too many facets to list, the
components aim at the supporting half-spaces of ``R`` in the directions of the
box facets instead (beyond them is an alarm too).

The interval
------------
``Y`` is bounded: ``w <= 1 / pi_0`` always, and on the alarm set much less.
An alarm needs ``g`` outside the box ``R_g - mu`` (since ``r_z,K`` lies in
``R_z`` and ``R = R_z ⊕ R_g``), i.e. beyond a box facet ``i``, where the
component aimed at that facet alone gives ``w < 1 / (pi_0 + pi_i exp(t_i^2/2))``.
With the paper's box in the plane ``exp(-t_i^2/2) = alpha``, so ``Y <= b`` with
``b`` a small multiple of ``alpha``.  The verdict uses the empirical-Bernstein
interval of Maurer and Pontil (2009, Theorem 4) for i.i.d. variables in
``[0, b]``:

    p <= mean(Y) + sqrt(2 V ln(2/delta) / n) + 7 b ln(2/delta) / (3 (n - 1))

(``V`` the unbiased sample variance, ``delta = (1 - level) / 2`` per side, and
the same bound on ``b - Y`` for the lower end).  It is a finite-sample bound:
when a few weights dominate it stays valid and simply gets wider, and with no
alarm at all it still bounds ``p`` by the ``b`` term.  A CLT interval
``mean +- z sqrt(V / n)`` is reported beside it; it is only trusted (with
``interval="clt"``) when the effective number of alarm runs
``(sum Y)^2 / sum Y^2`` is at least :data:`MIN_ESS`, else the verdict is
``inconclusive``.  If any alarm run carries a weight above ``b`` (which only a
membership test inconsistent with ``R ⊇ R_z ⊕ R_g`` could cause), the bound
falls back to ``1 / pi_0`` and the result says so.

Under the adversary
-------------------
The guarantee is for every target vertex of ``R_z``, so under ``worst`` the
headline is the worst vertex, by the successive elimination of plain Monte
Carlo (:class:`fdsim.stats.Elimination`, same groups, schedule and rounds): each
group's interval is the empirical-Bernstein one above at the level adjusted over
the groups and rounds, and the average over the vertices counts as one group
more (its lower end bounds the largest rate from below).

Scope
-----
The steady false-alarm rate at the evaluation step ``K`` of the hybrid set
detector, healthy runs, ``init = "stationary"``, ``mode = "error"``.  Not
covered: the per-step rates before ``K``, the any-alarm-over-the-horizon
fraction (for a mission window see :mod:`fdsim.simulation.mission_rare`), the miss rate of faulty runs, the comparison detectors (their
healthy sets are not ``R_z ⊕ R_g``, so the weight bound does not apply), plant
mode and the zero start (whose Gaussian part at ``K`` is not ``N(mu, Q)``).

References
----------
A. Maurer and M. Pontil, "Empirical Bernstein bounds and sample variance
penalization", COLT 2009.  A. B. Owen and Y. Zhou, "Safe and effective
importance sampling", JASA 95(449), 2000 (defensive mixtures).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
from scipy.special import expit, logsumexp, ndtri

from fdsim._format import json_value
from fdsim.analysis.mdf import fault_direction
from fdsim.errors import SimulationError, TooManyFacetsError
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.engine import (
    FaultInjection,
    SimulationPlan,
    _draw_bounded,
    block_seeds,
    config_seed,
    fault_residual_at,
    fault_transient,
    make_plan,
    map_blocks,
)
from fdsim.stats import Elimination, Verdict, elimination_outcome, headline_name, verdict_of
from fdsim.tolerances import TRANSIENT_RTOL

#: Probability of the untilted component of the mixture (bounds every weight by 1/pi_0).
DEFENSIVE = 0.1
#: Share of the mixture given to the 2 n_y facets of the box R_g (they bound the alarm weights).
BOX_SHARE = 0.5
#: Largest number of tilted components.
MAX_COMPONENTS = 64
#: Facets whose whitened distance t has exp(-(t^2 - t_min^2)/2) below this are not aimed at.
FACET_RELATIVE_MASS = 1e-4
#: A facet component is skipped when its shift is closer than this (in noise units)
#: to one already in the mixture: the two proposals would overlap almost entirely.
MIN_SHIFT_GAP = 0.5
#: Above this many facets of R the saddle points are first found quickly, with the draws
#: of the last JOINT_RANK_STEPS steps exact and the older ones as a Gaussian, to choose
#: the components; the chosen ones are then solved exactly.
JOINT_CANDIDATES = 256
JOINT_RANK_STEPS = 16
#: Effective number of alarm runs below which the CLT interval is not trusted.
MIN_ESS = 100
#: Below this effective number of event runs a row is flagged (``low_ess``): the
#: estimate rests on a handful of weighted runs and varies widely between seeds.
LOW_ESS = 30
INTERVALS = ("bernstein", "clt")
#: The events estimated: a false alarm of a healthy run (r_K not in R), a miss of a faulty one (r_K in R).
EVENTS = ("alarm", "miss")
#: Runs per arm (group of worst-case target vertices) of the elimination, as in plain Monte Carlo.
GROUP_MIN_RUNS = 1000


@dataclass(frozen=True, eq=False)
class TiltMixture:
    """The proposal: ``J`` mean shifts of the stacked noise and the untilted law.

    ``normals`` (J, n_y) unit facet normals, ``t`` their whitened distances from
    the worst-case bounded residual, ``sigma`` the standard deviations of
    ``a^T G zeta``, ``probs`` (J,) the component probabilities (``defensive``
    is the untilted one), ``box`` which components aim at a facet of ``R_g``.
    ``step_shift[k]`` (p_g, J + 1) is the shift of the step-``k`` noises for
    each component (last column: untilted), ``init_shift`` the same for ``z_0``;
    ``G_steps[k]`` (n_y, p_g) and ``G_init`` map the noises to ``r_K``.
    ``weight_bound`` bounds ``w`` on the alarm set (``1 / defensive`` when no
    sharper bound is available).
    """

    normals: np.ndarray
    t: np.ndarray
    sigma: np.ndarray
    probs: np.ndarray
    defensive: float
    box: np.ndarray
    step_shift: np.ndarray
    init_shift: np.ndarray
    G_steps: np.ndarray
    G_init: np.ndarray
    covariance: np.ndarray
    weight_bound: float
    weight_bound_source: str
    #: ``beta[k]`` (p_b, J + 1): the exponential tilt of the step-``k`` bounded draws per
    #: component (last column and Gaussian-only components: zero), or ``None``.
    bounded_tilt: np.ndarray | None = None
    #: ``sum_{k,l} log M(beta_kl)`` per component (J,): the log normaliser of that tilt.
    bounded_log_mgf: np.ndarray | None = None
    #: ``B[k]`` (n_y, p_b): how the step-``k`` bounded draws enter ``r_K``.
    B_steps: np.ndarray | None = None

    @property
    def n_components(self) -> int:
        """Number of tilted components (excluding the defensive one)."""
        return int(self.normals.shape[0])

    @property
    def joint(self) -> np.ndarray | None:
        """Which components tilt the bounded draws too (J,): those aimed at a facet of
        ``R``, when there is a bounded tilt (``beta_j = theta_j B_k^T a_j``)."""
        return None if self.bounded_tilt is None else ~self.box

    def log_weights(self, g: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
        """``log w`` for centred Gaussian parts ``g = G zeta`` (n_y, n) and, with a
        bounded tilt, ``v = sum_k B_k xi_k`` (n_y, n), the part of ``r_K`` from the
        step draws: component ``j``'s density ratio is
        ``exp(theta_j a_j^T (g + v) - t_j^2 / 2 - sum log M(beta_j))`` with
        ``theta_j = t_j / sigma_j`` (``v`` only for the components in :attr:`joint`)."""
        theta = (self.t / self.sigma)[:, None]
        expo = theta * (self.normals @ g) - 0.5 * (self.t ** 2)[:, None]
        if self.bounded_tilt is not None:
            tilted = self.joint
            expo[tilted] += theta[tilted] * (self.normals[tilted] @ v) - self.bounded_log_mgf[tilted, None]
        terms = np.vstack([np.full((1, g.shape[1]), math.log(self.defensive)),
                           np.log(self.probs)[:, None] + expo])
        return -logsumexp(terms, axis=0)


def _maps_to_r_K(plan: SimulationPlan, cols: slice) -> tuple[np.ndarray, np.ndarray]:
    """How the step-``k`` inputs in the columns ``cols`` of the step matrices enter
    ``r_K``, (K, n_y, len(cols)), by (4)-(5): the last step's directly (5), step ``k``'s
    through ``e_{k+1}`` (4), ``C A_cl^{K-2-k}``; and ``C A_cl^{K-1}``, the initial error's map."""
    n_x, K = plan.n_x, plan.steps
    T = plan.T_healthy
    A, C = T[:n_x, :n_x], T[n_x:, :n_x]
    Me, Mr = T[:n_x, cols], T[n_x:, cols]
    out = np.empty((K, plan.n_y, Mr.shape[1]))
    out[K - 1] = Mr
    M = C.copy()                                    # C A_cl^{K-1-k}
    for k in range(K - 2, -1, -1):
        out[k] = M @ Me
        M = M @ A
    return out, M


def noise_map(plan: SimulationPlan) -> tuple[np.ndarray, np.ndarray]:
    """``G_k`` (K, n_y, p_g) and ``G_init`` (n_y, q_0): the Gaussian part of ``r_K``
    as a linear map of the step noises and of ``z_0``, from (4)-(5) (6b)."""
    G, M = _maps_to_r_K(plan, slice(plan.n_x + 1 + plan.p_b, None))
    return G, M @ plan.e_g_factor                   # M = C A_cl^{K-1}


def bounded_map(plan: SimulationPlan) -> np.ndarray:
    """``B_k`` (K, n_y, p_b): the step-``k`` bounded draws ``xi_k`` (in [0, 1]) as they
    enter ``r_K``, from (4)-(5) (the columns of ``xi`` in the step matrices)."""
    return _maps_to_r_K(plan, slice(plan.n_x + 1, plan.n_x + 1 + plan.p_b))[0]


def mean_residual(plan: SimulationPlan) -> np.ndarray:
    """``E r_K`` (n_y,) of a healthy run: the bounded draws at their mean 1/2 (burn-in
    included) and the stationary Gaussian start at its mean ``beta``, by (4)-(5)."""
    n_x, T = plan.n_x, plan.T_healthy
    b0, b1 = n_x + 1, n_x + 1 + plan.p_b
    x = np.zeros(T.shape[1])
    x[n_x], x[b0:b1] = 1.0, 0.5
    e = np.zeros(n_x)
    if plan.disturbance != "worst":
        for _ in range(plan.burn_in):
            e = plan.model.A_cl @ e + plan.c_W                         # H_W (2 xi - 1) has mean 0
    x[:n_x] = e + plan.e_g_mean
    for _ in range(plan.steps - 1):
        x[:n_x] = T[:n_x] @ x
    return T[n_x:] @ x


def _log_mgf(beta: np.ndarray, disturbance: str) -> np.ndarray:
    """``log E exp(beta xi)``: ``xi`` uniform on [0, 1] (``log((e^b - 1) / b)``) or
    a fair 0/1 coin (``vertex``: ``log((1 + e^b) / 2)``)."""
    if disturbance == "vertex":
        return np.logaddexp(0.0, beta) - math.log(2.0)
    a = np.abs(beta)
    small = a < 1e-6
    safe = np.where(small, 1.0, a)
    pos = safe + np.log(-np.expm1(-safe)) - np.log(safe)             # log M(|b|); log M(-a) = log M(a) - a
    return np.where(small, beta / 2.0 + beta ** 2 / 24.0, np.where(beta >= 0, pos, pos - a))


def _tilted_mean_var(beta: np.ndarray, disturbance: str) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance of ``xi`` under the tilt ``e^{beta xi} / M(beta)``."""
    if disturbance == "vertex":
        m = expit(beta)
        return m, m * (1.0 - m)
    a = np.abs(beta)
    small = a < 1e-4
    safe = np.where(small, 1.0, a)
    mp = 1.0 / (-np.expm1(-safe)) - 1.0 / safe                        # mean at |b|
    m = np.where(small, 0.5 + beta / 12.0, np.where(beta >= 0, mp, 1.0 - mp))
    v = np.where(small, 1.0 / 12.0 - beta ** 2 / 240.0,
                 1.0 / safe ** 2 - np.exp(-safe) / np.expm1(-safe) ** 2)
    return m, v


def tilted_draw(u: np.ndarray, beta: np.ndarray, disturbance: str) -> None:
    """Turn uniform draws ``u`` in place into draws of the tilted law of ``xi``: the
    inverse distribution function ``log(1 + u (e^b - 1)) / b`` (``u`` where ``b = 0``),
    or the coin ``u < e^b / (1 + e^b)`` (``vertex``)."""
    if disturbance == "vertex":
        np.less(u, expit(beta), out=u, casting="unsafe")
        return
    nz = beta != 0.0
    safe = np.where(nz, beta, 1.0)
    np.copyto(u, np.log1p(u * np.expm1(safe)) / safe, where=nz)


def _joint_facets(plan: SimulationPlan, N: np.ndarray, b: np.ndarray, sigma: np.ndarray, B: np.ndarray,
                  exact_steps: int | None = None, iters: int = 60):
    """The joint exponential tilt aimed at each facet ``a_j^T r <= b_j`` of ``R``: the
    saddle point ``theta_j >= 0`` of ``S_j = a_j^T r_K`` (``E_theta S_j = b_j``, by
    bisection; the Gaussian part shifted by ``theta sigma^2``, each bounded draw tilted
    by ``beta = theta B_k^T a_j``) and the saddle-point estimate of ``log P(S_j > b_j)``,
    ``K(theta) - theta b - log(theta sqrt(2 pi K''(theta)))`` with ``K`` the cumulant
    function of ``S_j``.  With ``exact_steps`` only the draws of the last steps are
    treated exactly and the older ones (whose weight in ``r_K`` has decayed) as a
    Gaussian of their variance, a quick ranking of many facets.  Returns ``theta``
    (F,), ``beta`` (F, K, p_b; the exact steps), ``log M`` (F,) and the log
    probabilities (F,)."""
    dist = plan.disturbance
    K = B.shape[0]
    first = 0 if exact_steps is None else max(K - exact_steps, 0)
    h = np.einsum("kyl,fy->fkl", B[first:], N)                          # (F, steps, p_b)
    var0 = 0.25 if dist == "vertex" else 1.0 / 12.0
    old = np.einsum("kyl,kzl->yz", B[:first], B[:first])
    s0 = N @ mean_residual(plan)
    sig2 = sigma ** 2 + var0 * np.einsum("fy,yz,fz->f", N, old, N)
    lo = np.zeros(len(b))
    hi = np.maximum(b - s0, 0.0) / sig2                                # Gaussian alone: an upper end
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        m, _ = _tilted_mean_var(mid[:, None, None] * h, dist)
        over = s0 + mid * sig2 + (h * (m - 0.5)).sum(axis=(1, 2)) >= b
        hi, lo = np.where(over, mid, hi), np.where(over, lo, mid)
    theta = hi
    beta = theta[:, None, None] * h
    log_m = _log_mgf(beta, dist).sum(axis=(1, 2))
    _, v = _tilted_mean_var(beta, dist)
    cum = theta * s0 + 0.5 * theta ** 2 * sig2 + log_m - (beta / 2.0).sum(axis=(1, 2))
    curv = sig2 + (h ** 2 * v).sum(axis=(1, 2))
    logp = np.where(theta > 0, cum - theta * b - np.log(np.maximum(theta, 1e-300) * np.sqrt(2 * np.pi * curv)),
                    math.log(0.5))
    return theta, beta, log_m, logp


def _box_facets(analysis):
    """Unit normals and half-widths of the facets of the parallelotope ``R_g - mu``
    (both signs), or ``None`` when ``R_g`` is not full-dimensional."""
    Gam = analysis.R_g.generators
    n = Gam.shape[0]
    if Gam.shape[1] != n or np.linalg.matrix_rank(Gam) < n:
        return None
    N = np.linalg.inv(Gam)                          # rows: the dual basis, N Gam = I
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    h = np.abs(N @ Gam).sum(axis=1)
    return np.vstack([N, -N]), np.concatenate([h, h])


def build_mixture(plan: SimulationPlan, analysis, *, defensive: float = DEFENSIVE, box_share: float = BOX_SHARE,
                  max_components: int = MAX_COMPONENTS, event: str = "alarm",
                  bounded_tilt: bool = True) -> TiltMixture:
    """The defensive mixture of mean shifts for one configuration.

    For ``event = "miss"`` (a faulty run at ``f >= MDF``) only the box facets
    are aimed at: a miss ``r_K in R`` needs the Gaussian part outside the box
    ``R_g - mu`` (inside it, ``r_K`` lies in ``R + lambda f``, which meets ``R``
    at most on its boundary, Theorem 5.3), which is where the box components
    bound the weights; the facets of ``R`` lie the other way.

    For alarms under ``uniform`` and ``vertex`` the components aimed at the facets
    of ``R`` tilt the bounded draws too (see the module notes); ``bounded_tilt =
    False`` shifts the Gaussian noises alone, from the worst-case bounded residual,
    as under ``worst``."""
    if not 0.0 < defensive < 1.0:
        raise SimulationError(f"defensive must be in (0, 1), got {defensive}")
    if not 0.0 < box_share < 1.0 - defensive:
        raise SimulationError(f"box_share must be in (0, {1.0 - defensive:g}), got {box_share}")
    G, G0 = noise_map(plan)
    cov = np.einsum("kij,klj->il", G, G) + G0 @ G0.T
    mu = analysis.gaussian.mu
    box = _box_facets(analysis)
    cand_N, cand_b = [], []
    if event == "miss" and box is None:
        raise SimulationError("importance sampling of the miss rate needs a full-dimensional R_g")
    try:
        if event == "alarm":
            A_h, b_h = analysis.R.halfspaces()
            cand_N.append(A_h)
            cand_b.append(b_h)
    except TooManyFacetsError:
        if event == "alarm" and box is not None:
            # Supporting half-spaces of R instead of its facets: beyond a^T r = h_R(a) is an
            # alarm too.  In the directions of the box facets of R_g.
            cand_N.append(box[0])
            cand_b.append(analysis.R.support(box[0]))
    normals, t, is_box = [], [], []

    def sigma_of(Nm):
        return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", Nm, cov, Nm), 0.0))

    if box is not None:
        Nb, hb = box
        normals.append(Nb)
        t.append(hb / sigma_of(Nb))
        is_box.append(np.ones(len(hb), bool))
    joint = bounded_tilt and event == "alarm" and plan.disturbance in ("uniform", "vertex") and plan.p_b > 0
    B = bounded_map(plan) if joint else None
    logp_kept, tilt_beta, tilt_logm = [], None, None
    if cand_N:
        Nf, bf = np.vstack(cand_N), np.concatenate(cand_b)
        sf = sigma_of(Nf)
        ok = sf > 0
        Nf, bf, sf = Nf[ok], bf[ok], sf[ok]
        quick = joint and len(bf) > JOINT_CANDIDATES
        if joint:
            # Random bounded draws: tilt them too, towards the facet (the saddle point of a_j^T r_K);
            # many facets are first ranked quickly, and the chosen ones then solved exactly.
            theta, _, _, logp = _joint_facets(plan, Nf, bf, sf, B, JOINT_RANK_STEPS if quick else None,
                                              30 if quick else 60)
            tf = theta * sf
        else:
            tf = (bf - analysis.R_z.support(Nf) - Nf @ mu) / sf   # distance from the worst-case r_z
            logp = -0.5 * tf ** 2
        order = np.argsort(-logp, kind="stable")
        # Shifts m = (t / sigma) G^T a; in noise space <m_1, m_2> = (t_1 t_2 / s_1 s_2) a_1^T cov a_2.
        U = [a * (tt / s) for a, tt, s in zip(normals[0], t[0], sigma_of(normals[0]))] if box is not None else []
        chosen = []
        for i in order:
            if len(U) >= max_components or logp[order[0]] - logp[i] > -math.log(FACET_RELATIVE_MASS):
                break
            u = Nf[i] * (tf[i] / sf[i])
            if U and min(float((u - x) @ cov @ (u - x)) for x in U) < MIN_SHIFT_GAP ** 2:
                continue
            U.append(u)
            chosen.append(i)
        if chosen:
            c = np.array(chosen)
            t_c, logp_kept = tf[c], logp[c]
            if joint:
                # The exact saddle points of the chosen facets (elementwise: the same as the
                # full pass, when the ranking was not the quick one).
                theta, tilt_beta, tilt_logm, logp_kept = _joint_facets(plan, Nf[c], bf[c], sf[c], B)
                t_c = theta * sf[c]
            normals.append(Nf[c])
            t.append(t_c)
            is_box.append(np.zeros(len(c), bool))
    if not normals:
        raise SimulationError("importance sampling needs facets to aim at: R_g is flat and R has too many facets")
    Nm = np.vstack(normals)
    tt = np.concatenate(t)
    bx = np.concatenate(is_box)
    sg = sigma_of(Nm)
    n_box, n_other = int(bx.sum()), int((~bx).sum())
    tilted = 1.0 - defensive
    probs = np.empty(len(tt))
    if n_box and n_other:
        probs[bx] = box_share / n_box
        rel = np.exp(logp_kept - logp_kept.max())                       # each facet's share of the alarms
        probs[~bx] = (tilted - box_share) * rel / rel.sum()
    else:
        probs[:] = tilted / len(tt)
    # Shifts of every step (closed form: m_k = (t / sigma) G_k^T a) and of z_0; last column untilted.
    step_shift, init_shift = _shifts(G, G0, Nm, tt, sg)
    slack = None
    if event == "miss" and plan.fault is not None:
        # What is left of the fault's transient at K moves the box a little (see _box_bound).
        offset = transient_offset(plan)
        slack = np.where(bx, np.abs(Nm @ offset) / sg, 0.0)
    bound, source = _box_bound(defensive, probs, tt, bx, slack)
    tilt = {}
    if tilt_beta is not None:
        bt = np.zeros((plan.steps, plan.p_b, len(tt) + 1))
        bt[:, :, np.flatnonzero(~bx)] = np.moveaxis(tilt_beta, 0, -1)
        logm = np.zeros(len(tt))
        logm[~bx] = tilt_logm
        tilt = {"bounded_tilt": bt, "bounded_log_mgf": logm, "B_steps": B}
    return TiltMixture(Nm, tt, sg, probs, float(defensive), bx, step_shift, init_shift, G, G0, cov,
                       bound, source, **tilt)


def _shifts(G: np.ndarray, G0: np.ndarray, normals: np.ndarray, t: np.ndarray, sigma: np.ndarray):
    """Step and initial shifts of the components (closed form ``m_k = (t / sigma) G_k^T a``), last column untilted."""
    coef = (t / sigma)[None, :] * normals.T                          # (n_y, J)
    step_shift = np.concatenate([np.einsum("kij,ic->kjc", G, coef), np.zeros((G.shape[0], G.shape[2], 1))], axis=2)
    init_shift = np.concatenate([G0.T @ coef, np.zeros((G0.shape[1], 1))], axis=1)
    return step_shift, init_shift


def transient_offset(plan: SimulationPlan) -> np.ndarray:
    """``delta``: the fault's noise-free residual at K less its steady value ``lambda f``
    (zero once the transient has passed; :func:`fdsim.simulation.engine.fault_transient`
    is its size relative to ``lambda``)."""
    f, m = plan.fault, plan.model
    return fault_residual_at(m, f, plan.steps, plan.onset) - f.magnitude * fault_direction(m, f.kind, f.index)


def _box_bound(defensive: float, probs: np.ndarray, t: np.ndarray, box: np.ndarray,
               slack: np.ndarray | None = None) -> tuple[float, str]:
    """Beyond box facet ``i`` the component aimed at it alone gives ``w < 1/(pi_0 + pi_i e^{t_i^2/2})``.

    A missed run of a fault at >= 1 x its MDF has ``r_K = r_z + mu + g + delta + lambda f``
    in ``R``: ``g + delta`` is outside the box ``R_g - mu`` (inside it ``r_K`` would be in
    ``R + lambda f``, which meets ``R`` at most on its boundary, Theorem 5.3), so beyond some
    facet ``a_i^T g / sigma_i >= t_i - eps_i`` with ``eps_i = |a_i^T delta| / sigma_i``
    (``slack``; ``delta`` the rest of the transient at K, :func:`transient_offset`), and then
    ``w < 1/(pi_0 + pi_i e^{t_i^2/2 - t_i eps_i})``."""
    if box.any():
        eps = np.zeros_like(t) if slack is None else slack
        b = float(np.max(1.0 / (defensive + probs[box] * np.exp(0.5 * t[box] ** 2 - t[box] * eps[box]))))
        if slack is not None and np.any(slack[box] > 0):
            return b, "box facets of R_g, less the fault's transient at K"
        return b, "box facets of R_g"
    return 1.0 / defensive, "defensive component"


@dataclass(frozen=True, eq=False)
class ISBlock:
    """Sums of one block of importance-sampled runs (floats added in block order)."""

    first_run: int
    runs: int
    alarms: int
    sum_y: float
    sum_y2: float
    sum_w: float
    sum_w2: float
    max_alarm_weight: float
    vertex_runs: np.ndarray
    vertex_sum_y: np.ndarray
    vertex_sum_y2: np.ndarray
    #: Event runs per target vertex (under ``worst``; empty otherwise).
    vertex_alarms: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def check_plan(plan: SimulationPlan, event: str = "alarm") -> None:
    """Raise ``SimulationError`` unless the plan is healthy (``event = "alarm"``) or
    faulty (``event = "miss"``), in ``error`` mode and started stationary (what
    importance sampling needs)."""
    if event not in EVENTS:
        raise SimulationError(f"event must be one of {', '.join(EVENTS)}, got {event!r}")
    if event == "alarm" and plan.fault is not None:
        raise SimulationError("importance sampling estimates the healthy false-alarm rate; the plan has a fault")
    if event == "miss" and plan.fault is None:
        raise SimulationError("the miss rate needs a plan with a fault")
    if plan.mode != "error":
        raise SimulationError(f"importance sampling needs mode = \"error\", got {plan.mode!r}")
    if plan.init != "stationary":
        raise SimulationError(f"importance sampling needs init = \"stationary\", got {plan.init!r}")


def bounded_start(plan: SimulationPlan, rng, n: int, vert) -> np.ndarray:
    """The bounded part of a stationary initial error, ``(n_x, n)``: the adversary's
    start under ``worst`` (``vert``: each run's target), else the bounded burn-in of
    (4) from zero, as the engine's stationary start draws it."""
    e = np.zeros((plan.n_x, n))
    if plan.disturbance == "worst":
        return e + plan.worst_init[:, vert]
    xi = np.empty((plan.p_b, n))
    for _ in range(plan.burn_in):
        _draw_bounded(plan, rng, xi, 0, None)
        e = plan.model.A_cl @ e + plan.H_W @ (2.0 * xi - 1.0) + plan.c_W[:, None]
    return e


def simulate_is_block(plan: SimulationPlan, detector, mix: TiltMixture, seed: np.random.SeedSequence, n: int,
                      first_run: int = 0, record: bool = False, vertex_of_run: np.ndarray | None = None):
    """``n`` runs under the tilted law; the event at step ``K`` (an alarm of a
    healthy plan, a miss of a faulty one) and the likelihood ratio of each.  With
    ``record`` also returns the per-run arrays (component, log weight, the event
    as ``alarm``, r_K and the centred Gaussian part ``g``).  Under ``worst`` the
    runs cycle through the target vertices, or ``vertex_of_run`` (indexed by run
    number) gives each run's target (a round of :class:`fdsim.stats.Elimination`)."""
    rng = np.random.Generator(np.random.SFC64(seed))
    K, n_x, n_y = plan.steps, plan.n_x, plan.n_y
    J = mix.n_components
    comp = np.searchsorted(np.cumsum(np.concatenate([mix.probs, [mix.defensive]]))[:-1], rng.random(n),
                           side="right")          # J: untilted
    vert = None
    if plan.disturbance == "worst":
        vert = ((first_run + np.arange(n)) % plan.n_vertices if vertex_of_run is None
                else np.asarray(vertex_of_run[first_run:first_run + n], dtype=np.int64))
    # Stationary initial error: e_z by the bounded burn-in (or the adversary's start), e_g tilted.
    e = bounded_start(plan, rng, n, vert)
    z0 = rng.standard_normal((plan.e_g_factor.shape[1], n))
    z0 += mix.init_shift[:, comp]
    e += plan.e_g_mean[:, None] + plan.e_g_factor @ z0
    g = mix.G_init @ z0
    rows = n_x + 1 + plan.p_b + plan.p_g
    X = np.empty((rows, n))
    Xn = np.empty((rows, n))
    X[n_x] = Xn[n_x] = 1.0
    X[:n_x] = e
    b0, b1 = n_x + 1, n_x + 1 + plan.p_b
    r = np.empty((n_y, n))
    bt = mix.bounded_tilt
    v = None if bt is None else np.zeros((n_y, n))
    for k in range(K):
        if bt is None:
            _draw_bounded(plan, rng, X[b0:b1], k, vert)
        else:
            u = X[b0:b1]
            rng.random(out=u)
            tilted_draw(u, bt[k][:, comp], plan.disturbance)
            v += mix.B_steps[k] @ u
        z = X[b1:]
        rng.standard_normal(out=z)
        z += mix.step_shift[k][:, comp]
        g += mix.G_steps[k] @ z                     # the fault moves the mean only: the same map
        T = plan.T_faulty if k >= plan.onset else plan.T_healthy
        if k == K - 1:
            np.matmul(T[n_x:], X, out=r)            # r_K (5)
        else:
            np.matmul(T[:n_x], X, out=Xn[:n_x])     # e_{k+1} (4)
            X, Xn = Xn, X
    alarm = detector.inside(r) if plan.fault is not None else ~detector.inside(r)
    logw = mix.log_weights(g, v)
    w = np.exp(logw)
    y = np.where(alarm, w, 0.0)
    nv = plan.n_vertices
    if vert is not None:
        vr = np.bincount(vert, minlength=nv)
        vy = np.bincount(vert, weights=y, minlength=nv)
        vy2 = np.bincount(vert, weights=y * y, minlength=nv)
        va = np.bincount(vert[alarm], minlength=nv)
    else:
        vr = va = np.zeros(0, np.int64)
        vy = vy2 = np.zeros(0)
    blk = ISBlock(first_run, n, int(alarm.sum()), float(y.sum()), float((y * y).sum()), float(w.sum()),
                  float((w * w).sum()), float(w[alarm].max()) if alarm.any() else 0.0, vr, vy, vy2, va)
    if record:
        return blk, {"component": comp, "log_weight": logw, "alarm": alarm, "r": r, "g": g, "v": v, "J": J}
    return blk


def bernstein_interval(mean, var, n, b: float, level: float):
    """Two-sided empirical-Bernstein interval for the mean of i.i.d. variables in
    ``[0, b]`` (Maurer and Pontil 2009, Theorem 4, each side at ``(1 - level)/2``);
    ``[0, b]`` for fewer than two runs.  Elementwise on arrays (floats for scalars)."""
    mean, var, n = np.asarray(mean, dtype=float), np.asarray(var, dtype=float), np.asarray(n, dtype=float)
    L = math.log(2.0 / ((1.0 - level) / 2.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        half = np.sqrt(2.0 * np.maximum(var, 0.0) * L / n) + 7.0 * b * L / (3.0 * (n - 1))
    lo = np.where(n < 2, 0.0, np.maximum(0.0, mean - half))
    hi = np.where(n < 2, b, np.minimum(b, mean + half))
    return (float(lo), float(hi)) if lo.ndim == 0 else (lo, hi)


def clt_interval(mean, var, n, level: float):
    """Normal-approximation interval ``mean +- z sqrt(var / n)`` at ``level``, clipped at 0.
    Elementwise on arrays (floats for scalars)."""
    mean, var, n = np.asarray(mean, dtype=float), np.asarray(var, dtype=float), np.asarray(n, dtype=float)
    z = float(ndtri(0.5 + level / 2.0))
    half = z * np.sqrt(np.maximum(var, 0.0) / np.maximum(n, 1))
    lo, hi = np.maximum(0.0, mean - half), mean + half
    return (float(lo), float(hi)) if lo.ndim == 0 else (lo, hi)


def _runs_to_decide(mean: float, var: float, n: int, b: float, level: float, bound: float,
                    cap: int = 10 ** 12) -> int | None:
    """Runs for the Bernstein interval to decide if mean and variance per run stay the same."""
    if mean == bound:
        return None
    decided = lambda m: verdict_of(*bernstein_interval(mean, var, m, b, level), bound) is not Verdict.INCONCLUSIVE  # noqa: E731
    lo, hi = max(n, 2), max(n, 2)
    while not decided(hi):
        lo, hi = hi, hi * 2
        if hi > cap:
            return None
    while hi - lo > max(1, lo // 100):
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if decided(mid) else (mid, hi)
    return int(hi)


@dataclass(frozen=True)
class RareEstimate:
    """The importance-sampling estimate of one configuration: the false-alarm
    rate of a healthy one (``event = "alarm"``) or the miss rate of a faulty one
    (``event = "miss"``, ``fault`` and ``magnitude`` set; ``alarm_runs`` then
    counts the missed runs).

    ``rate`` is unbiased; ``ci_low``/``ci_high`` the interval the verdict uses
    (``interval``), ``clt_low``/``clt_high`` the CLT interval for comparison.
    ``ess`` is the Kish effective sample size of all weights, ``ess_alarm``
    that of the alarm runs' weights (how many runs effectively carry the
    estimate).  ``weight_bound`` is the a-priori bound ``b`` of ``Y``.
    ``worst_vertex`` (adversary only): the worst target vertex (group) by
    successive elimination (:func:`fdsim.stats.elimination_outcome`: the deciding
    arm, its interval at the level adjusted over the arms and rounds, and the
    simultaneous interval ``max_ci_low``/``max_ci_high`` for the largest rate);
    then ``rate`` and its intervals are the average over the vertices, from the
    rounds before the first group was dropped (``pooled_runs`` runs), and
    ``verdict`` is the worst vertex's.
    """

    disturbance: str
    runs: int
    alarm_runs: int
    rate: float
    ci_low: float
    ci_high: float
    clt_low: float
    clt_high: float
    level: float
    bound: float
    verdict: Verdict
    interval: str
    ess: float
    ess_alarm: float
    weight_bound: float
    weight_bound_source: str
    max_alarm_weight: float
    components: int
    min_distance: float
    runs_to_decide: int | None
    worst_vertex: dict | None = None
    notes: tuple[str, ...] = ()
    seconds: float = 0.0
    trajectory_steps: int = 0
    event: str = "alarm"
    fault: str | None = None
    magnitude: float | None = None
    #: Runs of the pooled ``rate`` (under the adversary: of the rounds before the first drop; else ``runs``).
    pooled_runs: int | None = None

    def as_dict(self) -> dict:
        """The estimate as a flat dict (verdict as its value, the worst vertex's headline in
        ``rate``, ``ci_low``, ``ci_high`` and the estimate over the runs in ``pooled_*``, notes joined)."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("worst_vertex", "notes")}
        d["verdict"] = self.verdict.value
        wv = self.worst_vertex
        # Under the adversary the headline is the worst target vertex (the simultaneous
        # interval of the elimination); the estimate over the runs is the pooled average.
        d.update(pooled_rate=self.rate, pooled_ci_low=self.ci_low, pooled_ci_high=self.ci_high,
                 pooled_runs=self.runs if self.pooled_runs is None else self.pooled_runs,
                 headline=headline_name(wv), vertices_per_group=None if wv is None else wv["vertices_per_group"],
                 groups=None if wv is None else wv["groups"], survivors=None if wv is None else len(wv["survivors"]),
                 low_ess=bool(self.ess_alarm < LOW_ESS))
        if wv is not None:
            d.update(rate=wv["max_rate"], ci_low=wv["max_ci_low"], ci_high=wv["max_ci_high"])
        d["notes"] = "; ".join(self.notes)
        return d


def _combine(blocks: list[ISBlock]):
    """The sums of one round's blocks, added in block order."""
    blocks = sorted(blocks, key=lambda b: b.first_run)
    tot = {k: np.sum([getattr(b, k) for b in blocks]) for k in ("runs", "alarms", "sum_y", "sum_y2", "sum_w", "sum_w2")}
    tot["max_alarm_weight"] = max(b.max_alarm_weight for b in blocks)
    if blocks[0].vertex_runs.size:
        for k in ("vertex_runs", "vertex_alarms", "vertex_sum_y", "vertex_sum_y2"):
            tot[k] = np.sum([getattr(b, k) for b in blocks], axis=0)
    return tot


def _add_totals(tots: list[dict]) -> dict:
    """The sums of several rounds, added in round order."""
    out = dict(tots[0])
    for t in tots[1:]:
        for k, v in t.items():
            out[k] = max(out[k], v) if k == "max_alarm_weight" else out[k] + v
    return out


def _mean_var(sy: float, sy2: float, n: int) -> tuple[float, float]:
    mean = sy / n
    var = max(sy2 - n * mean * mean, 0.0) / (n - 1) if n > 1 else 0.0
    return mean, var


def _weight_bound(mix: TiltMixture, max_weight: float) -> tuple[float, str, bool]:
    """The range ``b`` of ``Y``, its source, and whether an event run's weight above the
    box bound forced the fallback to the defensive bound ``1 / pi_0``."""
    if max_weight > mix.weight_bound * (1.0 + 1e-9):
        return 1.0 / mix.defensive, "defensive component", True
    return mix.weight_bound, mix.weight_bound_source, False


def arm_intervals(elimination: Elimination, vertex_runs, vertex_sum_y, vertex_sum_y2, b: float,
                  interval: str = "bernstein"):
    """Every arm's interval at ``elimination.each`` from the per-vertex sums of ``Y``:
    the empirical-Bernstein interval on ``[0, b]`` (or the CLT one), ``[0, b]`` for an
    arm with fewer than two runs.  Returns ``lo, hi, mean, var, runs`` per arm."""
    n, sy, sy2 = elimination.arm_sums(np.asarray(vertex_runs, dtype=np.int64), vertex_sum_y, vertex_sum_y2)
    m = np.maximum(n, 1)
    mean = sy / m
    var = np.where(n > 1, np.maximum(sy2 - m * mean * mean, 0.0) / np.maximum(n - 1, 1), 0.0)    # as _mean_var
    lo, hi = (bernstein_interval(mean, var, n, b, elimination.each) if interval == "bernstein"
              else clt_interval(mean, var, n, elimination.each))
    few = n < 2
    lo, hi = np.where(few, 0.0, lo), np.where(few, float(b), hi)
    return lo, hi, mean, var, n


def _worst_vertex(elim: Elimination, tot: dict, b: float, interval: str, bound: float, plan, rounds,
                  floor: float = 0.0) -> dict:
    """The worst target vertex (group) by elimination: the simultaneous interval for the
    largest rate over the arms (:meth:`fdsim.stats.Elimination.decide`, ``floor`` the
    lower end of the average over the arms), with each arm's interval at ``elim.each``
    on its last sums, and the arm that decides."""
    lo, hi, mean, var, n = arm_intervals(elim, tot["vertex_runs"], tot["vertex_sum_y"], tot["vertex_sum_y2"], b,
                                         interval)
    d = elim.decide(lo, hi, bound, floor)
    j = d["index"]
    (alarms,) = elim.arm_sums(tot["vertex_alarms"])
    need = None
    if d["verdict"] is Verdict.INCONCLUSIVE and interval == "bernstein" and n[j] >= 2:
        need = _runs_to_decide(float(mean[j]), float(var[j]), int(n[j]), b, elim.each, bound)
    worst = {"alarms": int(alarms[j]), "runs": int(n[j]), "rate": float(mean[j]), "ci_low": float(lo[j]),
             "ci_high": float(hi[j]), "level": elim.each, "runs_to_decide": need}
    return elimination_outcome(elim, tot["vertex_runs"], plan.worst_directions, d, worst, float(mean[d["lead"]]),
                               rounds)


def summarise(blocks: list[ISBlock], mix: TiltMixture, plan: SimulationPlan, bound: float, level: float,
              interval: str = "bernstein", group_min_runs: int = GROUP_MIN_RUNS) -> RareEstimate:
    """The estimate, its intervals, the effective sample sizes and the verdict of one
    pass of runs.  Under the adversary the worst vertex group is bounded by a single
    look (:meth:`fdsim.stats.Elimination.single`: each group, and the average over
    them, at ``1 - (1 - level) / (groups + 1)``); :func:`estimate_false_alarm` and
    :func:`estimate_miss` eliminate instead."""
    tot = _combine(blocks)
    elim = (Elimination.single(tot["vertex_runs"].size, int(tot["runs"]), level, group_min_runs, pooled=True)
            if "vertex_runs" in tot else None)
    return _summary(tot, None, mix, plan, bound, level, interval, elim, None)


def _summary(tot: dict, screen: dict | None, mix: TiltMixture, plan: SimulationPlan, bound: float, level: float,
             interval: str, elim: Elimination | None, rounds: dict | None) -> RareEstimate:
    """The estimate from the sums ``tot`` of every run.  Without the adversary the verdict
    is the pooled interval's; with it (``elim``) the headline is the worst vertex
    (:func:`_worst_vertex`), which alone gives the verdict, and the pooled estimate,
    the average over the vertices, is that of ``screen`` (the rounds in which every
    arm was alive, so that each has the same runs), or of every run; its interval is
    then at ``elim.each`` (the average is one more arm of the elimination) and its
    lower end a lower end for the worst vertex too."""
    if interval not in INTERVALS:
        raise SimulationError(f"interval must be one of {', '.join(INTERVALS)}, got {interval!r}")
    n = int(tot["runs"])
    notes = []
    b, source, fell_back = _weight_bound(mix, tot["max_alarm_weight"])
    if fell_back:
        notes.append(f"a{'n alarm' if plan.fault is None else ' missed'} run has weight "
                     f"{tot['max_alarm_weight']:.3g} above the box bound {mix.weight_bound:.3g}; "
                     f"using the defensive bound {1.0 / mix.defensive:g}")
    base = tot if screen is None else screen
    n0 = int(base["runs"])
    mean, var = _mean_var(base["sum_y"], base["sum_y2"], n0)
    plevel = elim.each if elim is not None and elim.pooled else level
    eb = bernstein_interval(mean, var, n0, b, plevel)
    clt = clt_interval(mean, var, n0, plevel)
    ess = tot["sum_w"] ** 2 / tot["sum_w2"] if tot["sum_w2"] > 0 else 0.0
    ess_alarm = tot["sum_y"] ** 2 / tot["sum_y2"] if tot["sum_y2"] > 0 else 0.0
    if ess_alarm < MIN_ESS:
        notes.append(f"effective number of {'alarm' if plan.fault is None else 'missed'} runs {ess_alarm:.1f} < "
                     f"{MIN_ESS}: the CLT interval is not "
                     "trusted" + (" (verdict inconclusive)" if interval == "clt" else
                                  "; the empirical-Bernstein interval stays valid"))
    lo, hi = eb if interval == "bernstein" else clt
    worst = (None if elim is None else
             _worst_vertex(elim, tot, b, interval, bound, plan, rounds, lo if elim.pooled else 0.0))
    # The guarantee is for every target vertex: under the adversary the worst decides alone.
    verdict = verdict_of(lo, hi, bound) if worst is None else Verdict(worst["verdict"])
    if interval == "clt" and ess_alarm < MIN_ESS:
        verdict = Verdict.INCONCLUSIVE
    need = None
    if verdict is Verdict.INCONCLUSIVE and interval == "bernstein":
        need = _runs_to_decide(mean, var, n0, b, level, bound) if worst is None else worst["runs_to_decide"]
    f = plan.fault
    return RareEstimate(plan.disturbance, n, int(tot["alarms"]), mean, lo, hi, clt[0], clt[1], level, bound,
                        verdict, interval, float(ess), float(ess_alarm), float(b), source,
                        float(tot["max_alarm_weight"]), mix.n_components, float(mix.t.min()), need, worst,
                        tuple(notes), 0.0,
                        n * (plan.steps + (plan.burn_in if plan.disturbance != "worst" else 0)),
                        "alarm" if f is None else "miss", None if f is None else f.label,
                        None if f is None else float(f.magnitude), pooled_runs=n0)


def _eliminate(plan: SimulationPlan, detector, mix: TiltMixture, runs: int, seed, bound: float, level: float,
               jobs: int, client, interval: str, progress) -> RareEstimate:
    """The runs under the adversary by successive elimination of the target vertices
    (:class:`fdsim.stats.Elimination` with :data:`GROUP_MIN_RUNS` runs per arm): a
    screening round over every vertex group, the later rounds on the survivors, each
    round ``j`` from ``seed`` extended by ``j`` (the first from ``seed``); every arm's
    interval is the empirical-Bernstein one (:func:`arm_intervals`) at the level
    adjusted over the arms and rounds, the average over the arms counted as one arm
    more (``pooled``)."""
    elim = Elimination.make(plan.n_vertices, runs, level, min_runs=GROUP_MIN_RUNS, pooled=True)
    tots: list[dict] = []

    def sample(j, vertex_of_run):
        parts: list[ISBlock] = []
        before = sum(int(t["runs"]) for t in tots)

        def done(blk):
            parts.append(blk)
            if progress:
                progress(before + sum(p.runs for p in parts))

        map_blocks(lambda ss, first, n: simulate_is_block(plan, detector, mix, ss, n, first,
                                                          vertex_of_run=vertex_of_run),
                   block_seeds(seed if j == 0 else extend_seed(seed, j), len(vertex_of_run)), jobs, done,
                   client=client)
        tots.append(_combine(parts))
        t = _add_totals(tots)
        return t["vertex_runs"], t["vertex_sum_y"], t["vertex_sum_y2"], t["max_alarm_weight"]

    def bounds(vertex_runs, sum_y, sum_y2, max_weight):
        return arm_intervals(elim, vertex_runs, sum_y, sum_y2, _weight_bound(mix, max_weight)[0], interval)[:2]

    out = elim.run(sample, bounds=bounds)
    if progress and out["runs"] < runs:
        progress(runs)                                  # the configuration is done
    # The average over the vertices: the rounds before the first arm was dropped.
    balanced = min([d for d in out["dropped_after"] if d is not None] + [out["rounds"]])
    return _summary(_add_totals(tots), _add_totals(tots[:balanced]), mix, plan, bound, level, interval, elim, out)


def estimate_false_alarm(plan: SimulationPlan, detector, runs: int, seed, *, analysis, alpha: float,
                         level: float = 0.99, jobs: int = 2, client=None, interval: str = "bernstein",
                         mixture: TiltMixture | None = None, progress=None) -> RareEstimate:
    """Importance-sampling estimate of ``P(r_K not in R)`` for a healthy plan.

    ``detector`` is the hybrid set detector of ``analysis``; ``alpha`` the bound
    of the verdict.  Blocks are those of the plain engine (one SeedSequence
    child each), run on ``jobs`` threads or on the Dask ``client``; the result
    does not depend on either.
    """
    return _estimate(plan, detector, runs, seed, "alarm", analysis=analysis, alpha=alpha, level=level, jobs=jobs,
                     client=client, interval=interval, mixture=mixture, progress=progress)


def estimate_miss(plan: SimulationPlan, detector, runs: int, seed, *, analysis, alpha: float,
                  level: float = 0.99, jobs: int = 2, client=None, interval: str = "bernstein",
                  mixture: TiltMixture | None = None, progress=None) -> RareEstimate:
    """Importance-sampling estimate of the miss rate ``P(r_K in R)`` for a faulty plan.

    Theorem 5.3 bounds it by ``alpha`` for a fault of at least its MDF (once its
    transient has passed at ``K``).  The mixture aims at the facets of the box
    ``R_g`` only (:func:`build_mixture` with ``event = "miss"``); the interval and
    the checks are those of :func:`estimate_false_alarm`: if a missed run ever
    carries a weight above the box bound (a fault below its MDF, or a transient
    at ``K``), the bound falls back to the defensive one and the result says so.
    """
    return _estimate(plan, detector, runs, seed, "miss", analysis=analysis, alpha=alpha, level=level, jobs=jobs,
                     client=client, interval=interval, mixture=mixture, progress=progress)


def _estimate(plan, detector, runs, seed, event, *, analysis, alpha, level, jobs, client, interval, mixture,
              progress) -> RareEstimate:
    check_plan(plan, event)
    if runs < 2:
        raise SimulationError(f"runs must be >= 2, got {runs}")
    mix = mixture if mixture is not None else build_mixture(plan, analysis, event=event)
    t0 = time.perf_counter()
    parts: list[ISBlock] = []

    def done(blk):
        parts.append(blk)
        if progress:
            progress(sum(p.runs for p in parts))

    if plan.disturbance == "worst" and plan.n_vertices > 0:
        est = _eliminate(plan, detector, mix, runs, seed, alpha, level, jobs, client, interval, progress)
    else:
        map_blocks(lambda ss, first, n: simulate_is_block(plan, detector, mix, ss, n, first),
                   block_seeds(seed, runs), jobs, done, client=client)
        est = summarise(parts, mix, plan, alpha, level, interval)
    return replace(est, seconds=time.perf_counter() - t0)


def extend_seed(seed, *key) -> list[int]:
    """``seed`` (an integer or a list of them) extended by ``key``."""
    return [*(seed if isinstance(seed, (list, tuple)) else [seed]), *key]


#: Columns of ``false_alarm_is.csv`` (see docs/outputs.md).
TABLE_COLUMNS = ("method", "disturbance", "estimator", "rate", "ci_low", "ci_high", "level", "alpha", "verdict",
                 "interval", "clt_low", "clt_high", "runs", "alarm_runs", "ess", "ess_alarm", "weight_bound",
                 "weight_bound_source", "max_alarm_weight", "components", "min_distance", "runs_to_decide",
                 "low_ess", "headline", "vertices_per_group", "groups", "survivors", "pooled_rate", "pooled_ci_low",
                 "pooled_ci_high", "pooled_runs", "trajectory_steps", "notes")


#: ``false_alarm_is.csv`` columns named after the event, and their names in ``miss_is.csv``.
MISS_RENAMED = {"alarm_runs": "missed_runs", "ess_alarm": "ess_missed", "max_alarm_weight": "max_missed_weight"}
#: Columns of ``miss_is.csv``: the fault, its magnitude and the transient check, then those of the table above.
MISS_COLUMNS = ("method", "fault", "magnitude", "magnitude_mdf", "transient_at_K", "guaranteed",
                *(MISS_RENAMED.get(c, c) for c in TABLE_COLUMNS[1:]))


@dataclass
class RareStudyResult:
    """Importance-sampling estimates of one scenario (hybrid detector): the steady
    false-alarm rate, one per disturbance model, and the miss rate of every fault
    at its MDF, one per fault and disturbance model (``misses``; ``transients``
    gives each fault's distance from steady state at ``K``, and a miss is judged
    only within ``TRANSIENT_RTOL``)."""

    scenario: str
    alpha: float
    options: object
    estimates: list[RareEstimate]
    timing: dict = field(default_factory=dict)
    misses: list[RareEstimate] = field(default_factory=list)
    transients: dict = field(default_factory=dict)

    def guaranteed(self, e: RareEstimate) -> bool:
        """Whether the bound applies to the estimate: every false alarm, a miss at >= 1 x its
        MDF once the fault's transient has passed at ``K``."""
        return e.event == "alarm" or self.transients.get(e.fault, math.inf) <= TRANSIENT_RTOL

    @property
    def miss_table(self):
        """The miss estimates as a DataFrame with the columns ``MISS_COLUMNS``."""

        rows = []
        for e in self.misses:
            d = e.as_dict()
            d.update(method="hybrid", estimator="is", alpha=self.alpha, magnitude_mdf=1.0,
                     transient_at_K=self.transients.get(e.fault), guaranteed=self.guaranteed(e))
            d = {MISS_RENAMED.get(k, k): v for k, v in d.items()}
            rows.append({c: d.get(c) for c in MISS_COLUMNS})
        return pd.DataFrame(rows, columns=list(MISS_COLUMNS))

    @property
    def table(self):
        """The estimates as a DataFrame with the columns ``TABLE_COLUMNS``."""

        rows = []
        for e in self.estimates:
            d = e.as_dict()
            d.update(method="hybrid", estimator="is", alpha=self.alpha)
            rows.append({c: d.get(c) for c in TABLE_COLUMNS})
        return pd.DataFrame(rows, columns=list(TABLE_COLUMNS))

    def verdict_counts(self) -> dict:
        """How many guaranteed estimates (false alarms and misses) hold, are violated, are inconclusive."""
        counts = {v.value: 0 for v in Verdict}
        for e in [*self.estimates, *self.misses]:
            if self.guaranteed(e):
                counts[e.verdict.value] += 1
        return counts

    def summary(self) -> dict:
        """The JSON-ready summary: options, estimates and verdict counts."""

        o = self.options
        recs = [{k: json_value(v) for k, v in r.items()} for r in self.table.to_dict("records")]
        return {"scenario": self.scenario, "alpha": self.alpha, "estimator": "is", "runs": o.runs,
                "steps": o.steps, "seed": o.seed, "init": o.init, "mode": o.mode, "level": o.level,
                "evaluation_step": o.steps, "false_alarm": recs,
                "miss": [{k: json_value(v) for k, v in r.items()} for r in self.miss_table.to_dict("records")],
                "verdict_counts": self.verdict_counts(), "scope": SCOPE}

    def files(self) -> dict:
        """The result files by name: ``false_alarm_is.csv``, ``miss_is.csv`` (with misses)
        as frames and ``summary.json`` as a document (no timings, so that the same seed
        gives the same bytes on any backend); :mod:`fdsim.study.result` writes them."""
        out = {"false_alarm_is.csv": self.table}
        if self.misses:
            out["miss_is.csv"] = self.miss_table
        out["summary.json"] = self.summary()
        return out


SCOPE = ("steady false-alarm rate and miss rate at 1 x MDF at the evaluation step K of the hybrid detector "
         "(stationary start, error mode); not the per-step rates before K, the any-alarm fraction, detection "
         "delays or the comparison detectors")


def rare_study(sc, analysis, opts, *, client=None, progress=None, interval: str = "bernstein",
               misses_too: bool = True) -> RareStudyResult:
    """The importance-sampling study of a scenario: the false-alarm rate, one
    estimate per disturbance model of ``opts`` (a :class:`fdsim.model.config.StudyConfig`)
    with seed ``config_seed(seed, "is", "healthy", model)``; with ``misses_too``
    (and a full-dimensional ``R_g``) also the miss rate of every simulable fault at
    its MDF per model, seed ``config_seed(seed, "is", "miss", fault, model)``.
    ``progress(label, done, total)``.  The verdict bound is ``analysis.alpha``."""

    if opts.init != "stationary" or opts.mode != "error":
        raise SimulationError(f"--estimator is needs init = stationary and mode = error, got init {opts.init!r}, "
                              f"mode {opts.mode!r}")
    if getattr(opts, "max_runs", None) is not None:
        raise SimulationError("--estimator is needs a fixed number of runs (its interval is not sequential): "
                              "give --runs N")
    if getattr(opts, "truth", None) is not None:
        raise SimulationError("--estimator is simulates the nominal model; a model mismatch ([truth] / --truth) "
                              "is not supported")
    det = SetDetector.from_sets("hybrid", analysis.R, analysis.faults)
    out = []
    for dist in opts.disturbances:
        plan = make_plan(sc.model, analysis, steps=opts.steps, onset=opts.onset, disturbance=dist)
        cb = (lambda done, d=dist: progress(f"healthy/{d} (is)", done, opts.runs)) if progress else None
        out.append(estimate_false_alarm(plan, det, opts.runs, config_seed(opts.seed, "is", "healthy", dist),
                                        analysis=analysis, alpha=analysis.alpha, level=opts.level, jobs=opts.jobs,
                                        client=client, interval=interval, progress=cb))
    misses, transients = [], {}
    if misses_too and analysis.R_g.generators.shape[1] == analysis.R_g.dim:
        for fm in analysis.faults:
            if not fm.simulable:
                continue
            transients[fm.label] = fault_transient(sc.model, FaultInjection(fm.kind, fm.index, 1.0), opts.steps,
                                                   opts.onset, fm.direction)
            for dist in opts.disturbances:
                plan = make_plan(sc.model, analysis, steps=opts.steps, onset=opts.onset, disturbance=dist,
                                 fault=FaultInjection(fm.kind, fm.index, fm.mdf))
                cb = (lambda done, d=dist, f=fm.label: progress(f"{f} at MDF/{d} (is)", done, opts.runs)) \
                    if progress else None
                misses.append(estimate_miss(plan, det, opts.runs, config_seed(opts.seed, "is", "miss", fm.label, dist),
                                            analysis=analysis, alpha=analysis.alpha, level=opts.level,
                                            jobs=opts.jobs, client=client, interval=interval, progress=cb))
    return RareStudyResult(sc.name, float(analysis.alpha), opts, out,
                           {"seconds": sum(e.seconds for e in [*out, *misses])}, misses, transients)
