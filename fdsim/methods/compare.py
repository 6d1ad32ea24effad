"""Comparison methods of Section 6.2 (Figs. 7-8) and the classic stochastic test.

Three families of residual evaluators are compared on the *same* simulated
residuals (the residual of the scenario's observer (2)-(5) under the hybrid
noise), so that every rate and every delay is paired:

``hybrid``
    The method of the paper, :func:`fdsim.analysis.analyse`.
``bounded``
    The bounded-only set-based method of Tan, Olaru, Roman and Xu (2019):
    every uncertainty is treated as bounded.  Each Gaussian component is
    enclosed, per step, in ``w_mean +- kappa sqrt(diag(Q_w))`` (and the same
    for ``v_g``), which turns ``E_g w_g`` and ``F_g v_g`` into zonotopes that
    join the bounded input set of (6a) and the residual (8).  The mRPI set,
    the residual set ``R_b`` and the MDFs follow from the hybrid machinery
    (:func:`bounded_only_analysis`).  A Gaussian sample leaves its box with a
    positive probability, so this method has **no** false-alarm guarantee; the
    Monte Carlo reports its actual rate.
``chi2`` and its variants
    The residual test ``(r - m)^T S^{-1} (r - m) > chi2_{n_y}(1 - alpha)``
    with ``m``, ``S`` the stationary mean and covariance of the residual
    (:class:`Chi2Detector`).  Variants (:data:`CHI2_VARIANTS`):

    ============================  ====================  =========================
    name                          gain                  bounded terms
    ============================  ====================  =========================
    ``chi2``                      scenario ``L``        moment-matched
    ``chi2-gauss-only``           scenario ``L``        ignored
    ``chi2-kalman``               steady Kalman gain    moment-matched
    ``chi2-kalman-gauss-only``    steady Kalman gain    ignored
    ============================  ====================  =========================

    *Moment-matched* replaces the bounded inputs by independent noises of the
    same mean and covariance, separately for each disturbance model the test
    is judged under (:data:`CHI2_MATCHED_MODEL`): generator coefficients
    ``U[-1, 1]`` have variance 1/3 (``uniform``), random signs variance 1
    (``vertex``).  Under ``worst`` the test is the one matched to ``uniform``,
    the nominal random model: the adversary is not a distribution but a
    deterministic sign sequence chosen per target vertex (its coefficients
    have mean ``+-1`` per run, not 0), so there are no moments of its own to
    match, and the point of the ``worst`` rows is how a test designed for
    random disturbances fares against it.  (Matching the adversary's
    second moment, variance 1, instead lowers the vehicle's false-alarm rate
    under ``worst`` from about 0.12 to about 0.11: still more than twice
    alpha.)
    With the Kalman gain the test is applied to the innovation of a Kalman
    predictor run, as a monitor, on the same measurements: it is obtained from
    the scenario residual by the linear filter ``d+ = (A - K C) d + (K - L) r``,
    ``r_K = r - C d`` (``d`` the difference of the two state estimates, zero at
    ``k = 0``, so the first steps are not stationary).  That filter has a state
    per run, so the Kalman variants are evaluated by :func:`run_paired` with a
    fresh state per block and are not available to
    :func:`fdsim.study.core.run_study`; the scenario-gain variants are stateless and
    are registered in :data:`fdsim.methods.registry.DETECTOR_BUILDERS`.

Under purely Gaussian noise (and a stationary start) the chi-square false-alarm
rate equals ``alpha`` exactly.  Under the hybrid noise the residual is not
Gaussian and the rate need not equal ``alpha``; the comparison table shows
which way it goes.

References
----------
J. Tan, S. Olaru, M. Roman, F. Xu, "Minimal detectable fault computation for
LPV systems via zonotopic invariant sets" (2019), cited in Section 6.2 of the
paper.  The stationary covariances follow Theorem 4.1 and (10).  The
steady-state Kalman gain: B. D. O. Anderson and J. B. Moore, *Optimal
Filtering*, Prentice-Hall, 1979, Chapter 4 (the discrete algebraic Riccati
equation of the one-step predictor).
"""
from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass, fields, replace

import numpy as np
from scipy import linalg, special

from fdsim import _jit
from fdsim.analysis.core import Analysis, analyse, healthy_sets
from fdsim.errors import SimulationError
from fdsim.model.config import check_alpha
from fdsim.sets.zonotope import Zonotope
from fdsim.simulation.detectors import SetDetector
from fdsim.tolerances import KALMAN_ITER_RTOL, MRPI_MAX_TERMS, MRPI_RTOL, SINGULAR_RTOL

#: Variance of one bounded generator coefficient under each disturbance model
#: of :mod:`fdsim.simulation.engine` (``worst`` drives the inputs to vertices: variance 1).
BOUNDED_VARIANCE = {"uniform": 1.0 / 3.0, "vertex": 1.0, "worst": 1.0}
#: The bounded model whose moments the chi-square test is matched to, by the
#: disturbance model it is judged under (see the module docstring for ``worst``).
CHI2_MATCHED_MODEL = {"uniform": "uniform", "vertex": "vertex", "worst": "uniform"}


class ComparisonError(SimulationError):
    """Invalid settings of a comparison method, or a test that cannot be built."""


@dataclass(frozen=True)
class Chi2Variant:
    """One chi-square design: which observer gain, whether bounded terms count."""

    gain: str              # "scenario" | "kalman"
    bounded: bool          # moment-matched (True) or ignored (False)
    description: str


#: The chi-square designs, by method name.
CHI2_VARIANTS: dict[str, Chi2Variant] = {
    "chi2": Chi2Variant("scenario", True, "scenario gain L, bounded terms moment-matched"),
    "chi2-gauss-only": Chi2Variant("scenario", False, "scenario gain L, bounded terms ignored"),
    "chi2-kalman": Chi2Variant("kalman", True, "steady Kalman gain, bounded terms moment-matched"),
    "chi2-kalman-gauss-only": Chi2Variant("kalman", False, "steady Kalman gain, bounded terms ignored"),
}
#: Every method this module provides.
COMPARISON_METHODS = ("bounded", *CHI2_VARIANTS)


def check_kappa(kappa) -> float:
    """``kappa`` as a finite float > 0, else :class:`ComparisonError`."""
    try:
        k = float(kappa)
    except (TypeError, ValueError):
        raise ComparisonError(f"kappa must be a finite number > 0, got {kappa!r}") from None
    if not (math.isfinite(k) and k > 0):
        raise ComparisonError(f"kappa must be a finite number > 0, got {k:g}")
    return k


def check_methods(methods, known) -> tuple[str, ...]:
    """Every name in ``methods`` must be in ``known``, else :class:`ComparisonError`."""
    known = tuple(known)
    for m in methods:
        if m not in known:
            raise ComparisonError(f"unknown method {m!r}; expected one of {', '.join(known)}")
    return tuple(methods)


def _check_bounded_model(disturbance: str | None) -> None:
    if disturbance is not None and disturbance not in BOUNDED_VARIANCE:
        raise ComparisonError(f"disturbance must be one of {', '.join(BOUNDED_VARIANCE)}, got {disturbance!r}")


# ------------------------------------------------------------ bounded only
@dataclass(frozen=True, eq=False)
class BoundedOnlyAnalysis(Analysis):
    """:class:`fdsim.analysis.Analysis` of the bounded-only method.

    ``model`` is the *augmented*, purely bounded model (its Gaussian part is
    zero and its bounded sets include the ``+-kappa sigma`` boxes), so that
    ``R = R_z = R_b``.  ``source_model`` is the scenario's model; ``W_g_box``
    and ``V_g_box`` are the per-step boxes that replace ``w_g`` and ``v_g``.
    """

    kappa: float = 3.0
    source_model: object = None
    W_g_box: Zonotope | None = None
    V_g_box: Zonotope | None = None

    @property
    def R_b(self) -> Zonotope:
        """The bounded-only residual set (alias of ``R``)."""
        return self.R


def gaussian_box(mean: np.ndarray, Q: np.ndarray, kappa: float) -> Zonotope:
    """``mean +- kappa sqrt(diag(Q))``, per component (zero-variance components
    contribute no generator)."""
    return Zonotope.box(kappa * np.sqrt(np.clip(np.diag(Q), 0.0, None)), center=mean)


def _product(Z1: Zonotope, Z2: Zonotope) -> Zonotope:
    """Cartesian product ``Z1 x Z2``."""
    return Zonotope(np.concatenate([Z1.center, Z2.center]), linalg.block_diag(Z1.generators, Z2.generators))


def bounded_only_model(model, kappa: float = 3.0):
    """The model with ``w_g``, ``v_g`` replaced by their ``+-kappa sigma`` boxes.

    ``E_z' = [E_z, E_g]``, ``W_z' = W_z x Wg_box``, ``F_z' = [F_z, F_g]``,
    ``V_z' = V_z x Vg_box``; the Gaussian part becomes zero (zero means and
    covariances), so (6a) gets the extra inputs ``E_g Wg_box`` and
    ``-L F_g Vg_box`` and (8) the extra ``F_g Vg_box``.
    """
    kappa = check_kappa(kappa)
    Wg = gaussian_box(model.w_mean, model.Q_w, kappa)
    Vg = gaussian_box(model.v_mean, model.Q_v, kappa)
    n_wg, n_vg = model.E_g.shape[1], model.F_g.shape[1]
    aug = replace(
        model,
        E_z=np.hstack([model.E_z, model.E_g]), W_z=_product(model.W_z, Wg),
        F_z=np.hstack([model.F_z, model.F_g]), V_z=_product(model.V_z, Vg),
        w_mean=np.zeros(n_wg), Q_w=np.zeros((n_wg, n_wg)), v_mean=np.zeros(n_vg), Q_v=np.zeros((n_vg, n_vg)),
    )
    for a in (aug.E_z, aug.F_z, aug.w_mean, aug.Q_w, aug.v_mean, aug.Q_v):
        a.setflags(write=False)
    return aug, Wg, Vg


def bounded_only_analysis(model, alpha: float, kappa: float = 3.0, mrpi_rtol: float | None = None,
                          confidence_set: str = "paper", mdf_method: str = "auto") -> BoundedOnlyAnalysis:
    """The analysis of the bounded-only method: ``R_b`` and its MDFs.

    The mRPI set of (6a) for the augmented inputs (:func:`bounded_only_model`),
    the residual set ``R_b`` (8) and the MDF of every fault (Theorem 5.3) are
    computed by :func:`fdsim.analysis.analyse` on the augmented model, whose
    Gaussian set ``R_g`` is the single point 0.
    """
    kw = {} if mrpi_rtol is None else {"mrpi_rtol": mrpi_rtol}
    aug, Wg, Vg = bounded_only_model(model, kappa)
    if confidence_set == "calibrated":
        # The calibration is the hybrid method's (its Gaussian part against R_z); this
        # method has no Gaussian part, its R_g is the point 0 under any construction.
        confidence_set = "paper"
    an = analyse(aug, alpha, confidence_set, mdf_method=mdf_method, **kw)
    base = {f.name: getattr(an, f.name) for f in fields(Analysis)}
    return BoundedOnlyAnalysis(**base, kappa=float(kappa), source_model=model, W_g_box=Wg, V_g_box=Vg)


def bounded_only_set(model, alpha: float, kappa: float = 3.0, mrpi_rtol: float | None = None,
                     confidence_set: str = "paper") -> Zonotope:
    """``R_b`` (8) of the bounded-only method alone, without its MDFs: the set
    :func:`bounded_only_analysis` finds, by the same computation."""
    aug, _, _ = bounded_only_model(model, kappa)
    confidence_set = "paper" if confidence_set == "calibrated" else confidence_set   # as bounded_only_analysis
    return healthy_sets(aug, check_alpha(alpha, "alpha"), confidence_set,
                        MRPI_RTOL if mrpi_rtol is None else mrpi_rtol, MRPI_MAX_TERMS)[-1]


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_CACHE_LOCK = threading.Lock()


def cached_bounded_analysis(sc, kappa: float) -> BoundedOnlyAnalysis:
    """:func:`bounded_only_analysis` of a scenario, computed once per
    (scenario model, kappa, alpha, analysis settings)."""
    kappa = check_kappa(kappa)
    key = (kappa, float(sc.alpha), float(sc.mrpi_rtol), sc.confidence_set, sc.mdf_method)
    with _CACHE_LOCK:
        per_model = _CACHE.setdefault(sc.model, {})
        if key not in per_model:
            per_model[key] = bounded_only_analysis(sc.model, sc.alpha, kappa, sc.mrpi_rtol, sc.confidence_set,
                                                   sc.mdf_method)
        return per_model[key]


def bounded_detector(bounded: BoundedOnlyAnalysis, isolation: str = "swept"):
    """SetDetector ``bounded``: alarm when ``r_k`` is not in ``R_b``; isolation by
    the rule ``isolation`` on its own sets: the swept sets
    ``R_b + {lambda_i f : f >= f_i,b*}`` (``"swept"``) or the faulty sets
    ``R_b + lambda_i f_i,b*`` at its own MDFs (``"at-mdf"``)."""

    return SetDetector.from_sets("bounded", bounded.R, bounded.faults, isolation=isolation)


# -------------------------------------------------------------- chi-square
@dataclass(frozen=True, eq=False)
class ResidualMoments:
    """Stationary mean and covariance of a residual ``r = C e + F v``.

    ``P`` is the stationary error covariance, solution of
    ``P = A_K P A_K^T + Gamma`` with ``A_K = A - K C`` and
    ``Gamma = Sigma_w + K Sigma_v K^T`` (Theorem 4.1 (A.8)), and
    ``S = C P C^T + Sigma_v`` ((10)); ``Sigma_w``, ``Sigma_v`` are the
    per-step covariances of the state and output noise (Gaussian, plus the
    moment-matched bounded inputs when ``bounded`` is set).  The measurement
    noise ``v_k`` enters both ``e_{k+1}`` (through ``-K F v_k``) and ``r_k``;
    that cross term, ``cov(e_{k+1}, r_k) = A_K P C^T - K Sigma_v``, shapes the
    residual's autocorrelation but not ``S``, because ``e_k`` is independent
    of ``v_k``.
    """

    gain: np.ndarray
    mean: np.ndarray
    S: np.ndarray
    P: np.ndarray
    error_mean: np.ndarray
    Sigma_w: np.ndarray
    Sigma_v: np.ndarray
    bounded: str | None
    A_K: np.ndarray
    C: np.ndarray

    @property
    def lag1_cross(self) -> np.ndarray:
        """``cov(e_{k+1}, r_k) = A_K P C^T - K Sigma_v`` at steady state."""
        return self.A_K @ self.P @ self.C.T - self.gain @ self.Sigma_v


def noise_moments(model, bounded: str | None):
    """Per-step means and covariances of the state and output noise
    ``(m_w, Sigma_w, m_v, Sigma_v)`` in state and output space."""
    _check_bounded_model(bounded)
    m_w = model.E_g @ model.w_mean
    m_v = model.F_g @ model.v_mean
    Sw = model.E_g @ model.Q_w @ model.E_g.T
    Sv = model.F_g @ model.Q_v @ model.F_g.T
    if bounded is not None:
        s = BOUNDED_VARIANCE[bounded]
        Hw = model.E_z @ model.W_z.generators
        Hv = model.F_z @ model.V_z.generators
        m_w = m_w + model.E_z @ model.W_z.center
        m_v = m_v + model.F_z @ model.V_z.center
        Sw = Sw + s * Hw @ Hw.T
        Sv = Sv + s * Hv @ Hv.T
    return m_w, 0.5 * (Sw + Sw.T), m_v, 0.5 * (Sv + Sv.T)


def residual_moments(model, gain: np.ndarray | None = None, bounded: str | None = "uniform") -> ResidualMoments:
    """Stationary law of the residual of the observer with gain ``gain``
    (default: the scenario's ``L``), see :class:`ResidualMoments`."""
    K = model.L if gain is None else np.asarray(gain, dtype=float)
    A_K = model.A - K @ model.C
    rho = float(np.max(np.abs(np.linalg.eigvals(A_K))))
    if not rho < 1.0:
        raise ComparisonError(f"observer gain is not stabilising: spectral radius of A - K C is {rho:.4f}")
    m_w, Sw, m_v, Sv = noise_moments(model, bounded)
    Gamma = Sw + K @ Sv @ K.T
    P = linalg.solve_discrete_lyapunov(A_K, Gamma)                        # (A.8)
    P = 0.5 * (P + P.T)
    e_mean = np.linalg.solve(np.eye(model.n_x) - A_K, m_w - K @ m_v)      # (9a)
    mean = model.C @ e_mean + m_v                                          # (10)
    S = model.C @ P @ model.C.T + Sv                                       # (10)
    return ResidualMoments(K, mean, 0.5 * (S + S.T), P, e_mean, Sw, Sv, bounded, A_K, model.C)


def _whitening(S: np.ndarray, what: str, rtol: float = SINGULAR_RTOL) -> np.ndarray:
    """``W`` with ``W^T W = S^{-1}``; :class:`ComparisonError` naming the
    noise-free outputs (or output combination) when ``S`` is singular."""
    lam, V = np.linalg.eigh(S)
    top = float(lam.max(initial=0.0))
    small = lam <= rtol * top if top > 0 else np.ones(lam.size, dtype=bool)
    if np.any(small):
        d = np.diag(S)
        zero = np.flatnonzero(d <= rtol * max(top, 0.0)) if top > 0 else np.arange(d.size)
        if zero.size:
            outs = ", ".join(f"y{i + 1}" for i in zero)
            verb = "has" if zero.size == 1 else "have"
            raise ComparisonError(f"{what}: the residual covariance is singular: output {outs} {verb} no noise "
                                  f"(zero residual variance); the chi-square test needs noise on every output")
        v = V[:, int(np.argmin(lam))]
        v = v if v[np.argmax(np.abs(v))] > 0 else -v
        comb = _linear_combination(v)
        raise ComparisonError(f"{what}: the residual covariance is singular (rank {int((~small).sum())} of "
                              f"{lam.size}): the output combination {comb} has no noise")
    return np.linalg.inv(np.linalg.cholesky(S))


def _linear_combination(v: np.ndarray) -> str:
    """``0.707 y1 - 0.707 y2`` for the coefficients ``v``."""
    out = ""
    for i, c in enumerate(v):
        if abs(c) <= 1e-12:
            continue
        if not out:
            out = f"{'-' if c < 0 else ''}{abs(c):.3g} y{i + 1}"
        else:
            out += f" {'-' if c < 0 else '+'} {abs(c):.3g} y{i + 1}"
    return out


def chi2_statistic_reference(r: np.ndarray, W: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``|W (r - m)|^2`` of every column of ``r`` (n_y, n): each product added
    to a sum started at 0, in increasing order, as the compiled
    ``fdsim._jit.chi2_statistic`` does (so that both give the same bits)."""
    acc = np.zeros(r.shape[1])
    with np.errstate(invalid="ignore", over="ignore"):     # a non-finite residual: a non-finite statistic
        d = r - m[:, None]
        for i in range(r.shape[0]):
            z = np.zeros(r.shape[1])
            for j in range(r.shape[0]):
                z += W[i, j] * d[j]
            acc += z * z
    return acc


def kalman_step_reference(r, C, A_K, G, d):
    """One step of the Kalman predictor of every run: the innovation ``r - C d`` and
    the next state ``A_K d + G r``, the sums in the order of the compiled
    ``fdsim._jit.kalman_step``."""
    e = np.array(r, dtype=np.float64)
    dn = np.zeros_like(d)
    with np.errstate(invalid="ignore", over="ignore"):
        for i in range(r.shape[0]):
            for j in range(d.shape[0]):
                e[i] -= C[i, j] * d[j]
        for i in range(d.shape[0]):
            for j in range(d.shape[0]):
                dn[i] += A_K[i, j] * d[j]
            for j in range(r.shape[0]):
                dn[i] += G[i, j] * r[j]
    return e, dn


@dataclass(frozen=True, eq=False)
class Chi2Detector:
    """Alarm when ``(r - m)^T S^{-1} (r - m) > chi2_{n_y}(1 - alpha)``.

    ``inside(r)`` evaluates ``|W (r - m)|^2 <= threshold`` for all runs at once
    (``W^T W = S^{-1}``, ``W`` the inverse Cholesky factor).  No isolation: the
    decision is ``healthy`` (no alarm) or ``unknown`` (alarm).
    """

    name: str
    mean: np.ndarray
    S: np.ndarray
    W: np.ndarray
    threshold: float
    alpha: float
    moments: ResidualMoments | None = None
    description: str = ""

    @classmethod
    def from_moments(cls, name: str, mean, S, alpha: float, moments=None, description: str = "") -> "Chi2Detector":
        """The test of residual mean ``mean`` and covariance ``S`` (n_y, n_y) at false-alarm rate ``alpha``;
        the threshold is the ``1 - alpha`` quantile of the chi-square law with n_y degrees of freedom."""
        mean = np.asarray(mean, dtype=float)
        S = np.asarray(S, dtype=float)
        W = _whitening(S, f"chi-square test {name!r}")
        thr = float(2.0 * special.gammaincinv(S.shape[0] / 2.0, 1.0 - alpha))   # chi2.ppf(1 - alpha, n_y)
        return cls(name, mean, S, W, thr, float(alpha), moments, description)

    @property
    def labels(self) -> tuple[str, ...]:
        """Decision labels: ``healthy`` (0), ``unknown`` (1), ``ambiguous`` (2)."""
        return ("healthy", "unknown", "ambiguous")

    @property
    def can_isolate(self) -> bool:
        """Always ``False``: the test detects but does not isolate."""
        return False

    def statistic(self, r: np.ndarray) -> np.ndarray:
        """The test statistic ``(r - m)^T S^{-1} (r - m)`` of every run.

        Parameters
        ----------
        r : ndarray, shape (n_y, n_runs)
            Residuals, one column per run.

        Returns
        -------
        ndarray, shape (n_runs,)
        """
        r = np.asarray(r, dtype=np.float64)
        if not _jit.ENABLED:
            return chi2_statistic_reference(r, self.W, self.mean)
        out = np.empty(r.shape[1])
        _jit.chi2_statistic(np.ascontiguousarray(r), self.W, self.mean, out)   # one call without the lock
        return out

    def inside(self, r: np.ndarray) -> np.ndarray:
        """Boolean array of shape ``(n_runs,)``: no alarm (statistic at most the threshold) for each column of
        ``r``."""
        return self.statistic(r) <= self.threshold

    def decide(self, r: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """Labels of shape ``(n_runs,)``: 0 (healthy) where ``inside``, else 1 (unknown)."""
        return np.where(inside, 0, 1).astype(np.int64)


@dataclass(frozen=True, eq=False)
class KalmanChi2Detector:
    """Chi-square test on the innovation of a Kalman predictor run beside the
    scenario observer (see the module docstring).  Stateful: call
    :meth:`fresh` for every block of runs (:func:`run_paired` does)."""

    name: str
    test: Chi2Detector              # on the Kalman innovation
    A_K: np.ndarray                 # A - K C
    K_minus_L: np.ndarray
    C: np.ndarray
    gain: np.ndarray

    @property
    def labels(self) -> tuple[str, ...]:
        """Decision labels, those of the chi-square test."""
        return self.test.labels

    @property
    def can_isolate(self) -> bool:
        """Always ``False``: the test detects but does not isolate."""
        return False

    def fresh(self) -> "_KalmanBlock":
        """A new per-block evaluator with a zero filter state."""
        return _KalmanBlock(self)

    def inside(self, r):
        """Not available: raises :class:`ComparisonError` (use :meth:`fresh` per block)."""
        raise ComparisonError(f"{self.name} keeps a filter state per run; evaluate it with "
                              f"fdsim.methods.paired.run_paired, which gives every block a fresh state")

    decide = inside


class _KalmanBlock:
    """Per-block state of a :class:`KalmanChi2Detector`; ``inside`` must be
    called once per step, in order (as the simulator does)."""

    def __init__(self, spec: KalmanChi2Detector):
        self.spec = spec
        self.name, self.labels, self.can_isolate = spec.name, spec.labels, False
        self.d = None

    def inside(self, r: np.ndarray) -> np.ndarray:
        """Advance the Kalman predictor one step and test its innovation.

        Parameters
        ----------
        r : ndarray, shape (n_y, n_runs)
            Residuals of the current step, one column per run.

        Returns
        -------
        ndarray of bool, shape (n_runs,)
            ``True`` where the innovation raises no alarm.
        """
        s = self.spec
        r = np.ascontiguousarray(r, dtype=np.float64)
        if self.d is None:
            self.d = np.zeros((s.A_K.shape[0], r.shape[1]))
        if _jit.ENABLED:                      # one call without the interpreter lock (fdsim._jit)
            innov, dn = np.empty_like(r), np.empty_like(self.d)
            _jit.kalman_step(r, s.C, s.A_K, s.K_minus_L, self.d, innov, dn)
        else:
            innov, dn = kalman_step_reference(r, s.C, s.A_K, s.K_minus_L, self.d)
        self.d = dn
        return s.test.inside(innov)

    def decide(self, r: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """Labels of shape ``(n_runs,)``: 0 (healthy) where ``inside``, else 1 (unknown)."""
        return np.where(inside, 0, 1).astype(np.int64)


def kalman_covariances(model, bounded: str | None = None):
    """Process and measurement noise covariances ``(E_g Q_w E_g^T, F_g Q_v F_g^T)``
    (plus the moment-matched bounded covariances when ``bounded`` is set)."""
    _, Sw, _, Sv = noise_moments(model, bounded)
    return Sw, Sv


def _predictor_gain(A, C, P, R):
    K_f = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    return A @ K_f


def kalman_gain_dare(model, bounded: str | None = None) -> np.ndarray:
    """Steady Kalman predictor gain ``A P C^T (C P C^T + R)^{-1}`` with ``P`` the
    solution of the filtering DARE (scipy's ``solve_discrete_are(A^T, C^T, Q, R)``).

    It is the gain of the observer form (2), ``x+ = A x + B u + K (y - C x)``.
    """
    Qp, R = kalman_covariances(model, bounded)
    _check_measurement_noise(R)
    try:
        P = linalg.solve_discrete_are(model.A.T, model.C.T, Qp, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ComparisonError(f"steady-state Kalman gain: the Riccati equation has no stabilising solution "
                              f"({exc})") from None
    return _predictor_gain(model.A, model.C, P, R)


def _check_measurement_noise(R: np.ndarray) -> None:
    d = np.diag(R)
    zero = np.flatnonzero(d <= SINGULAR_RTOL * max(float(d.max(initial=0.0)), 1e-300))
    if zero.size:
        outs = ", ".join(f"y{i + 1}" for i in zero)
        raise ComparisonError(f"steady-state Kalman gain: the measurement noise covariance is singular: output "
                              f"{outs} has no measurement noise")


def kalman_gain_filterpy(model, bounded: str | None = None, rtol: float = KALMAN_ITER_RTOL,
                         max_iter: int = 100_000) -> np.ndarray:
    """The same gain as :func:`kalman_gain_dare`, by iterating filterpy's
    ``KalmanFilter.predict`` / ``update`` until the gain stops changing
    (an independent computation: the Riccati recursion, Joseph form)."""
    from filterpy.kalman import KalmanFilter  # deferred: filterpy, only for the Kalman comparison

    Qp, R = kalman_covariances(model, bounded)
    _check_measurement_noise(R)
    n_x, n_y = model.n_x, model.n_y
    kf = KalmanFilter(dim_x=n_x, dim_z=n_y)
    kf.F = np.array(model.A, dtype=float)
    kf.H = np.array(model.C, dtype=float)
    kf.Q = Qp.copy()
    kf.R = R.copy()
    kf.P = np.eye(n_x)
    z = np.zeros((n_y, 1))
    prev = None
    for _ in range(max_iter):
        kf.predict()
        P_prior = kf.P.copy()
        kf.update(z)
        K = kf.K.copy()
        if prev is not None and np.max(np.abs(K - prev)) <= rtol * max(1.0, float(np.max(np.abs(K)))):
            return _predictor_gain(model.A, model.C, P_prior, R)
        prev = K
    raise ComparisonError(f"steady-state Kalman gain: the filterpy Riccati iteration did not converge in "
                          f"{max_iter} steps")


def chi2_detector(model, alpha: float, variant: str = "chi2", disturbance: str = "uniform"):
    """Build the chi-square test ``variant`` (a key of :data:`CHI2_VARIANTS`)
    for judging under the disturbance model ``disturbance``: its bounded terms
    are moment-matched to ``CHI2_MATCHED_MODEL[disturbance]``."""
    if variant not in CHI2_VARIANTS:
        raise ComparisonError(f"unknown method {variant!r}; expected one of {', '.join(CHI2_VARIANTS)}")
    if disturbance not in CHI2_MATCHED_MODEL:
        raise ComparisonError(f"disturbance must be one of {', '.join(CHI2_MATCHED_MODEL)}, got {disturbance!r}")
    spec = CHI2_VARIANTS[variant]
    bounded = CHI2_MATCHED_MODEL[disturbance] if spec.bounded else None
    if spec.gain == "scenario":
        mo = residual_moments(model, None, bounded)
        return Chi2Detector.from_moments(variant, mo.mean, mo.S, alpha, mo, spec.description)
    K = kalman_gain_dare(model, bounded)
    mo = residual_moments(model, K, bounded)
    test = Chi2Detector.from_moments(variant, mo.mean, mo.S, alpha, mo, spec.description)
    return KalmanChi2Detector(variant, test, model.A - K @ model.C, K - model.L, model.C, K)


# ------------------------------------------------------------ builders
def _build_bounded(sc, analysis, opts):
    return bounded_detector(cached_bounded_analysis(sc, opts.kappa), opts.isolation)


def _chi2_builder(variant):
    def build(sc, analysis, opts):
        return chi2_detector(sc.model, sc.alpha, variant, opts.disturbances[0])
    return build


def stateless_builders() -> dict:
    """Builders ``(scenario, analysis, options) -> detector`` of the comparison
    methods that keep no state per run (usable by :func:`fdsim.study.core.run_study`).
    A builder makes the detector for the disturbance model ``opts.disturbances[0]``
    (:func:`fdsim.methods.registry.build_detectors` sets it per model)."""
    out = {"bounded": _build_bounded}
    for name, spec in CHI2_VARIANTS.items():
        if spec.gain == "scenario":
            out[name] = _chi2_builder(name)
    return out
