"""A false-alarm guarantee over a whole mission of ``T`` steps.

Theorem 5.2 bounds the false-alarm probability at one step.  Over a window of
``T`` steps the residual is ``r_k = r_z,k + r_g,k`` (7a) with ``r_z,k`` in
``R_z`` (8) for every admissible bounded sequence.  If ``r_g,k`` lies in ``R_g``
for every ``k`` of the window then ``r_k`` lies in ``R = R_z ⊕ R_g`` (18a) for
every ``k``, whatever the bounded sequence; so

    P(some k in the window: r_k not in R) <= P(some k in the window: r_g,k not in R_g),

which depends only on the stationary Gaussian process of Theorem 4.1 (6b),
(7c), (10).  ``R_g`` keeps the shape of Theorem 5.1, the box in the eigenbasis
of ``Q`` (A.16), and only its whitened half-width ``rho`` changes:

* ``per_step``: today's radius (the analysis' confidence set);
* ``bonferroni``: the exact box at ``alpha = beta / T``, sound and analytic;
* ``horizon``: ``rho_T``, the ``1 - beta`` quantile of the window maximum
  ``M_T = max_k max_i |u_k,i|`` of the whitened process ``u_k = Lambda^{-1/2} S (r_g,k - mu)``;
* ``persistence_<m>``: an alarm after ``m`` consecutive exits; the same argument
  bounds its window probability by ``P(M_T,m > rho)``, with
  ``M_T,m = max_j min_{i < m} max_axis |u_j+i|`` (some run of ``m`` consecutive
  Gaussian exits), and ``rho_T,m`` is its ``1 - beta`` quantile;
* ``persistence_<m>of<n>``: an alarm once ``m`` of the last ``n`` steps were exits
  (:class:`fdsim.model.persistence.Persistence`); every ``n``-step stretch holds at
  most as many exits of ``R`` as of ``R_g``, so the window probability is at most
  ``P(M_T,m/n > rho)``, ``M_T,m/n = max_k`` of the ``m``-th largest
  ``max_axis |u_j|`` over the ``n`` steps ending at ``k``.
  The alarms of every detector come from one rule,
  :meth:`fdsim.model.persistence.AlarmState.update`, in the engine and in
  :func:`window_exit_rate` alike.

The quantiles are estimated by simulating the Gaussian process alone, in the
engine's blocks and seeds (the same numbers whatever the number of workers),
and the radius used is a one-sided upper confidence bound: the order statistic
``X_(j)`` with ``j - 1 = F^{-1}_Bin(n, 1 - beta)(confidence)``, for which
``P(X_(j) >= q_{1-beta}) >= confidence``.  The set is then sound (window
probability ``<= beta``) with that confidence.  The quantile is plain Monte Carlo
on the Gaussian part alone (cheap): a small ``beta`` takes ``n`` of order ``50 / beta``
paths by default.  The check of the full residual at small ``beta`` is by importance
sampling (:mod:`fdsim.simulation.mission_rare`).

Detection (Theorem 5.3): a fault at or above the MDF of a set keeps the steady
residual in ``R^{a,i}`` (disjoint from ``R``) with probability ``>= 1 - alpha_rho``
per step, ``alpha_rho = 1 - (2 Phi(rho) - 1)^r``; by the union bound it leaves ``R``
at ``m`` consecutive steps, and so raises a persistence alarm within ``m`` steps of
the steady state, with probability ``>= 1 - m alpha_rho`` (an ``m``-of-``n`` rule too:
``m`` exits in a row are ``m`` of the last ``n``).  An ``m``-of-``n`` rule misses
the fault over its first ``n`` steady steps only with ``n - m + 1`` misses among
them; by Markov's inequality on the number of misses (mean ``<= n alpha_rho``) it
alarms within ``n`` steps with probability ``>= 1 - n alpha_rho / (n - m + 1)``.
The delay cost: an alarm needs ``m`` exits, so it comes at least ``m - 1`` steps
after the first exit (:attr:`fdsim.model.persistence.Persistence.delay_floor`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from fdsim.analysis.core import analyse, with_radius
from fdsim.analysis.gaussian import confidence_radius
from fdsim.errors import SimulationError
from fdsim.model.checks import as_int
from fdsim.model.config import check_beta, check_horizon, check_persistence
from fdsim.model.persistence import Persistence
from fdsim.simulation.engine import _sqrt_factor, _worst_case_tables, block_seeds, config_seed, map_blocks
from fdsim.simulation.engine import worst_case_directions
from fdsim.stats import binomial_quantile, clopper_pearson

#: Gaussian paths of the quantile estimate (at least, and per unit of 1 / beta), and the
#: confidence of its upper bound.
DEFAULT_SAMPLES = 20_000
SAMPLES_PER_INVERSE_BETA = 50
DEFAULT_CONFIDENCE = 0.99


# ------------------------------------------------------------ the Gaussian process alone
def _whitening(Q: np.ndarray) -> np.ndarray:
    """``Lambda^{-1/2} S`` on the axes of positive variance (the axes of the box, (A.16))."""
    lam, V = np.linalg.eigh(Q)
    keep = lam > 0.0
    return (V[:, keep] / np.sqrt(lam[keep])).T


def window_statistic(s: np.ndarray, m=1) -> np.ndarray:
    """The smallest radius at which the rule ``m`` (an integer: ``m`` consecutive
    exits, ``max_j min_{i < m} s[j + i]``; or ``"m/n"``, a :class:`Persistence`) raises
    no alarm over the window (axis 0).  ``m = 1``: the maximum."""
    return Persistence.of(m).window_statistic(s)


def gaussian_sup_norms(model, gss, T: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """``max_axis |u_k|`` for ``k = 1..T`` of ``n`` stationary Gaussian paths, (T, n).

    ``e_g,1 ~ N(beta_inf, Phi_inf)`` (Theorem 4.1); ``r_g,k = C e_g,k + F_g v_g,k`` (7c),
    ``e_g,k+1 = A_cl e_g,k + E_g w_g,k - L F_g v_g,k`` (6b)."""
    Sw, Sv = _sqrt_factor(model.Q_w), _sqrt_factor(model.Q_v)
    W = _whitening(gss.Q)
    P = _sqrt_factor(gss.Phi)
    e = gss.beta[:, None] + P @ rng.standard_normal((P.shape[1], n))            # Theorem 4.1
    Me = np.hstack([model.E_g @ Sw, -model.L @ model.F_g @ Sv])
    ce = (model.E_g @ model.w_mean - model.L @ model.F_g @ model.v_mean)[:, None]
    Mr = np.hstack([np.zeros((model.n_y, Sw.shape[1])), model.F_g @ Sv])
    cr = (model.F_g @ model.v_mean - gss.mu)[:, None]
    out = np.empty((T, n))
    z = np.empty((Me.shape[1], n))
    for k in range(T):
        rng.standard_normal(out=z)
        r = model.C @ e + Mr @ z + cr                                   # (7c), centred
        out[k] = np.abs(W @ r).max(axis=0)
        e = model.A_cl @ e + Me @ z + ce                                # (6b)
    return out


def window_sample(model, gss, T: int, samples: int, seed, persistences=(1,), jobs: int = 2) -> dict:
    """``{m: M_T,m}`` of ``samples`` Gaussian paths for each rule ``m`` of ``persistences``
    (an integer, ``"m/n"`` or a :class:`Persistence`; the keys as given), in the engine's
    blocks (the numbers do not depend on ``jobs``)."""
    blocks = block_seeds(seed, samples)
    parts: dict[int, list] = {}
    rules = {m: Persistence.of(m) for m in persistences}

    def one(ss, first, n):
        s = gaussian_sup_norms(model, gss, T, n, np.random.Generator(np.random.SFC64(ss)))
        return first, {m: rule.window_statistic(s) for m, rule in rules.items()}

    def keep(res):
        parts[res[0]] = res[1]

    map_blocks(one, blocks, jobs, keep)
    return {m: np.concatenate([parts[f][m] for f in sorted(parts)]) for m in persistences}


# ------------------------------------------------------------ quantile and its bound
def order_statistic_bound(x: np.ndarray, p: float, confidence: float) -> tuple[float, float, int]:
    """``(estimate, upper bound, j)`` of the ``p`` quantile of ``x``: the estimate
    ``X_(ceil(n p))`` and the order statistic ``X_(j)``, ``j - 1`` the ``confidence``
    quantile of ``Bin(n, p)``, so that ``P(X_(j) >= q_p) >= confidence``."""
    n = x.size
    j = binomial_quantile(confidence, n, p) + 1
    if j > n:
        raise SimulationError(f"{n} Gaussian samples cannot bound the {p:g} quantile at confidence "
                              f"{confidence:g}; use at least {int(np.ceil(3.0 / (1.0 - p)))} samples")
    xs = np.sort(x)
    return float(xs[max(int(np.ceil(n * p)), 1) - 1]), float(xs[j - 1]), j


@dataclass(frozen=True)
class HorizonRadius:
    """The whitened half-width of ``R_g`` that keeps ``P(alarm in T steps) <= beta``.

    ``persistence`` is the alarm rule (:class:`fdsim.model.persistence.Persistence`).
    ``radius`` is the estimated ``1 - beta`` quantile of ``M_T,m``; ``radius_ci_high``
    its upper confidence bound at ``confidence`` (order statistic ``order`` of
    ``samples``), the radius the set uses.  ``exit_rate`` is the fraction of the
    calibration sample above ``radius_ci_high`` (at most ``beta``).
    """

    T: int
    beta: float
    persistence: Persistence
    radius: float
    radius_ci_high: float
    confidence: float
    samples: int
    order: int
    exit_rate: float
    seed: tuple


def horizon_radius(model, gss, T: int, beta: float, persistence=1, *, samples: int = DEFAULT_SAMPLES,
                   seed: int = 0, confidence: float = DEFAULT_CONFIDENCE, jobs: int = 2,
                   sample: np.ndarray | None = None) -> HorizonRadius:
    """:class:`HorizonRadius` for a window of ``T`` steps and the alarm rule ``persistence``
    (``m`` consecutive exits, or ``"m/n"``; a given ``sample`` of ``M_T,m`` is used
    instead of a new one)."""
    rule = Persistence.of(persistence, "persistence", T)
    key = config_seed(seed, "gaussian-window", T)
    if sample is None:
        sample = window_sample(model, gss, T, samples, key, (rule,), jobs)[rule]
    est, hi, j = order_statistic_bound(sample, 1.0 - beta, confidence)
    return HorizonRadius(T, beta, rule, est, hi, confidence, int(sample.size), j,
                         float(np.mean(sample > hi)), tuple(key))


def bonferroni_radius(T: int, beta: float, rank: int) -> float:
    """The exact box at ``alpha = beta / T`` (union bound over the window)."""
    return confidence_radius(beta / T, rank, rank, "exact-box")


def window_exit_rate(model, gss, T: int, radius: float, persistence=1, *, samples: int, seed,
                     jobs: int = 2) -> tuple[int, int]:
    """``(alarms, samples)``: Gaussian paths of ``T`` steps on which the alarm rule
    ``persistence`` (``m`` consecutive exits, or ``"m/n"``), applied to the exits of the
    box of half-width ``radius``, raises an alarm (a fresh sample from ``seed``).  The
    alarms come from the detectors' own rule (:meth:`Persistence.alarms`), not from the
    window statistic that calibrates the radius."""
    rule = Persistence.of(persistence, "persistence", T)
    blocks = block_seeds(seed, samples)
    hits: dict[int, int] = {}

    def one(ss, first, n):
        s = gaussian_sup_norms(model, gss, T, n, np.random.Generator(np.random.SFC64(ss)))
        return first, int(np.count_nonzero(rule.alarms(s > radius).any(axis=0)))

    def keep(res):
        hits[res[0]] = res[1]

    map_blocks(one, blocks, jobs, keep)
    return int(sum(hits.values())), int(samples)


# ------------------------------------------------------------ the mission analysis
@dataclass(frozen=True, eq=False)
class Mission:
    """The sets of a mission of ``T`` steps with ``P(any false alarm) <= beta``, and their MDFs.

    ``sets`` maps ``per_step``, ``bonferroni``, ``horizon`` and ``persistence_<m>``
    (``persistence_<m>of<n>`` for an ``m``-of-``n`` rule) to an
    :class:`fdsim.Analysis` with that radius (same ``R_z``, same box shape; the horizon
    and persistence sets take the smaller of their simulated bound and Bonferroni's
    radius, both sound); ``radii``
    maps the ``horizon`` and ``persistence_<m>`` sets to their :class:`HorizonRadius`.
    ``per_step_any_alarm_bound`` is the Gaussian bound on ``P(any alarm in T)`` for
    today's set, ``P(M_T > rho_today)``, with its Clopper-Pearson interval at ``level``.

    Examples
    --------
    >>> import fdsim
    >>> mi = fdsim.mission(fdsim.load_scenario("vehicle").system, T=50, beta=0.05, samples=4000)
    >>> sorted(mi.sets)
    ['bonferroni', 'horizon', 'per_step']
    >>> mi.per_step_any_alarm_bound > 0.5       # today's set over 50 steps, Gaussian part alone
    True
    """

    T: int
    beta: float
    persistence: tuple[Persistence, ...]
    sets: dict
    radii: dict
    bonferroni_radius: float
    per_step_any_alarm_bound: float
    per_step_bound_ci: tuple[float, float]
    level: float
    samples: int

    @property
    def horizon(self):
        """The :class:`fdsim.Analysis` of the horizon set."""
        return self.sets["horizon"]

    def radius(self, name: str) -> float:
        """The whitened half-width of the set ``name``."""
        return float(self.sets[name].confidence.radius)

    def rule(self, name: str) -> Persistence:
        """The alarm rule of the set ``name`` (an alarm at every exit but for the persistence sets)."""
        return next((p for p in self.persistence if p.name == name), Persistence())

    def guarantee(self, name: str) -> dict:
        """What the set ``name`` promises: its detection bound within ``m`` steps of the
        steady state, ``1 - m alpha_rho``, within ``n`` steps, ``1 - n alpha_rho / (n - m + 1)``
        (Markov on the misses), and the delay floor ``m - 1`` (module docstring)."""
        p = self.rule(name)
        a = float(self.sets[name].alpha)
        return {"set": name, "persistence": p.m, "persistence_n": p.n, "rule": str(p), "per_step_alpha": a,
                "detection_within_m": max(0.0, 1.0 - p.m * a),
                "detection_within_n": max(0.0, 1.0 - p.n * a / (p.n - p.m + 1)), "delay_floor": p.delay_floor}

    def to_frame(self) -> pd.DataFrame:
        """One row per fault: ``mdf`` under the horizon set, ``mdf_bonferroni``,
        ``mdf_per_step`` and ``mdf_persistence_<m>`` (``mdf_persistence_<m>of<n>``)."""
        rows = []
        for i, f in enumerate(self.horizon.faults):
            row = {"fault": f.label, "kind": f.kind, "index": f.index, "mdf": f.mdf,
                   "mdf_bonferroni": self.sets["bonferroni"].faults[i].mdf,
                   "mdf_per_step": self.sets["per_step"].faults[i].mdf}
            for p in self.persistence:
                row[f"mdf_{p.name}"] = self.sets[p.name].faults[i].mdf
            rows.append(row)
        return pd.DataFrame(rows)

    def document(self) -> dict:
        """The ``horizon`` entry of ``fdsim mdf --json``."""
        h = self.radii["horizon"]
        doc = {"T": self.T, "beta": self.beta, "radius": h.radius, "radius_ci_high": h.radius_ci_high,
               "set_radius": self.radius("horizon"),
               "set_radius_source": "bonferroni" if h.radius_ci_high >= self.bonferroni_radius else "simulated",
               "confidence": h.confidence, "samples": h.samples, "bonferroni_radius": self.bonferroni_radius,
               "per_step_radius": self.radius("per_step"),
               "per_step_any_alarm_bound": self.per_step_any_alarm_bound,
               "per_step_any_alarm_ci": list(self.per_step_bound_ci)}
        if self.persistence:
            doc["persistence"] = [{"m": p.m, "n": p.n, "radius": self.radii[p.name].radius,
                                   "radius_ci_high": self.radii[p.name].radius_ci_high,
                                   "set_radius": self.radius(p.name),
                                   **self.guarantee(p.name)} for p in self.persistence]
        return doc

    def __repr__(self) -> str:
        return (f"Mission(T={self.T}, beta={self.beta:g}, radius per step {self.radius('per_step'):.4g}, "
                f"horizon {self.radius('horizon'):.4g}, Bonferroni {self.bonferroni_radius:.4g}, "
                f"P(any alarm, per-step set) <= {self.per_step_any_alarm_bound:.3g})")


def _persistences(persistence, T: int, name: str = "persistence") -> tuple[Persistence, ...]:
    if persistence is None:
        return ()
    # A list or tuple is several rules ((2, 3): two and three consecutive); "2/3" is one.
    items = persistence if isinstance(persistence, (list, tuple)) else (persistence,)
    return tuple(sorted({check_persistence(m, name, T) for m in items}, key=lambda p: (p.m, p.n)))


def mission(system, T: int = 100, beta: float = 0.05, persistence=None, *, seed: int = 0,
            samples: int | None = None, confidence: float = DEFAULT_CONFIDENCE, level: float = 0.99,
            analysis=None, jobs: int = 2) -> Mission:
    """The mission-level sets of ``system``: ``P(any false alarm within T steps) <= beta``.

    Parameters
    ----------
    system : System, Model or Scenario
        The system (or pass its ``analysis``).
    T : int
        Window length in steps (after the burn-in: the error is stationary).
    beta : float
        Bound on the probability of at least one false alarm in the window.
    persistence : int, str, Persistence or a list of them, optional
        Also the sets of an alarm after ``m`` consecutive exits (an integer, ``1 <= m <= T``)
        or after ``m`` of the last ``n`` exits (``"m/n"`` or ``Persistence(m, n)``, ``n <= T``).
    seed, samples, confidence
        The Gaussian sample of the quantiles (default: the larger of :data:`DEFAULT_SAMPLES`
        and ``50 / beta``, about 50 paths beyond the quantile) and the confidence of their
        upper bound.
    level : float
        Level of the interval of ``per_step_any_alarm_bound``.

    Returns
    -------
    Mission

    Examples
    --------
    >>> import fdsim
    >>> mi = fdsim.mission(fdsim.load_scenario("vehicle").system, T=100, beta=0.05, persistence=2, samples=4000)
    >>> mi.radius("horizon") <= mi.bonferroni_radius        # a nearly white residual: Bonferroni's
    True
    >>> mi.radius("persistence_2") < mi.radius("horizon")   # two consecutive exits before an alarm
    True
    >>> list(mi.to_frame().columns)
    ['fault', 'kind', 'index', 'mdf', 'mdf_bonferroni', 'mdf_per_step', 'mdf_persistence_2']
    """
    T = check_horizon(T, "T")
    beta = check_beta(beta, "beta")
    ms = _persistences(persistence, T)
    samples = (max(DEFAULT_SAMPLES, int(math.ceil(SAMPLES_PER_INVERSE_BETA / beta))) if samples is None else
               as_int(samples, "samples", low=1))
    an = analysis if analysis is not None else analyse(system)
    model, gss = an.model, an.gaussian
    key = config_seed(seed, "gaussian-window", T)
    sample = window_sample(model, gss, T, samples, key, (Persistence(), *ms), jobs)
    rank = an.confidence.rank
    sets = {"per_step": an}
    radii = {}
    c_bonf = bonferroni_radius(T, beta, rank)
    sets["bonferroni"] = with_radius(an, c_bonf, "bonferroni", alpha=beta / T)
    for name, m in (("horizon", Persistence()), *((p.name, p) for p in ms)):
        h = horizon_radius(model, gss, T, beta, m, seed=seed, confidence=confidence, sample=sample[m])
        radii[name] = dataclasses.replace(h, seed=tuple(key))
        # Both radii are sound, so the smaller is: on a nearly white residual the
        # sampled bound can exceed Bonferroni's by its sampling margin.
        sets[name] = with_radius(an, min(h.radius_ci_high, c_bonf), name)
    k = int(np.count_nonzero(sample[Persistence()] > an.confidence.radius))
    lo, hi = clopper_pearson(k, samples, level)
    return Mission(T, beta, ms, sets, radii, c_bonf, k / samples, (float(lo), float(hi)), level, samples)


# ------------------------------------------------------------ an adversary over the window
def window_worst_tables(model, analysis, T: int, period: int, directions: np.ndarray):
    """Sign tables (T, p_b, n_dir) and initial errors that drive ``d^T r_z`` to the
    support of ``R_z`` at every ``period``-th step of the window (targets
    ``period, 2 period, ..., T``), not only at its end: between two targets the
    inputs are the signs of ``d^T C A_cl^{t-1-k} H_W`` for the next target ``t``
    (:func:`fdsim.simulation.engine._worst_case_tables`); at a target step the
    measurement error points along ``d`` and the process input aims at the next target.
    ``period = T`` is the adversary of the evaluation step alone; ``period = 1``
    pushes at every step."""
    targets = list(range(period, T + 1, period))
    if not targets or targets[-1] != T:
        targets.append(T)
    n_w = model.W_z.n_generators
    H_W = analysis.mrpi.H_W
    # The sign of d^T C A_cl^j H_W for each lag j: row i of a segment ending at target t
    # (0-based, i < t - 1) has lag t - 2 - i, as in the engine's table for K = t.
    lag = np.empty((T, H_W.shape[1], directions.shape[1]), dtype=np.int8)
    M = model.C.copy()
    for j in range(T):
        lag[j] = np.where((M @ H_W).T @ directions >= 0, 1, -1)
        M = M @ model.A_cl
    direct = np.where((model.F_z @ model.V_z.generators).T @ directions >= 0, 1, -1)
    signs = np.empty_like(lag)
    start = 0
    for i, t in enumerate(targets):
        signs[start:t - 1] = lag[t - 2 - np.arange(start, t - 1)]
        signs[t - 1, n_w:] = direct
        signs[t - 1, :n_w] = lag[targets[i + 1] - 1 - t, :n_w] if i + 1 < len(targets) else 1
        start = t
    # The initial bounded error: the support point for the first target (the engine's rule).
    init = _worst_case_tables(model, analysis, targets[0], directions)[1]
    return signs, init


def window_worst_plan(plan, model, analysis, period: int):
    """``plan`` (a ``worst`` plan of the engine) with the window adversary of ``period``."""
    dirs = worst_case_directions(analysis.R_z, analysis=analysis)
    signs, init = window_worst_tables(model, analysis, plan.steps, period, dirs)
    return dataclasses.replace(plan, worst_signs=signs, worst_init=init, worst_directions=dirs)


def adversary_periods(T: int) -> tuple[int, ...]:
    """The periods of the window adversary: every step, every quarter window, the end."""
    return tuple(sorted({1, max(1, T // 4), T}))


__all__ = ["Mission", "HorizonRadius", "mission", "horizon_radius", "bonferroni_radius", "window_statistic",
           "window_sample", "window_exit_rate", "gaussian_sup_norms", "order_statistic_bound",
           "window_worst_tables", "window_worst_plan", "adversary_periods"]
