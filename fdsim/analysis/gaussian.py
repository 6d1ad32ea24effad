"""Steady-state law of the Gaussian error part (Theorem 4.1, eq. (10)) and the
confidence zonotope of Theorem 5.1.

References
----------
Theorem 4.1 and eqs. (9a), (9b), (10); Theorem 5.1 and its proof (A.10)-(A.16).
The covariance in (A.2) of the proof reads ``F_g Q_w F_g^T``; the body's (10),
``F_g Q_v F_g^T``, is the correct one and is used here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, special

from fdsim.sets.zonotope import Zonotope

from fdsim.choices import CONFIDENCE_SETS  # noqa: E402  (re-exported)


def chi2_ppf(q, df):
    """The chi-square quantile, ``scipy.stats.chi2.ppf(q, df)`` (the same
    ``2 gammaincinv(df / 2, q)``) without loading ``scipy.stats``."""
    return 2.0 * special.gammaincinv(0.5 * np.asarray(df, dtype=float), q)


def norm_pdf(x):
    """The standard normal density, as ``scipy.stats.norm.pdf`` evaluates it."""
    return np.exp(-np.square(x) / 2.0) / np.sqrt(2.0 * np.pi)


def _unknown_confidence_set(method) -> ValueError:
    return ValueError(f"confidence_set must be one of {', '.join(CONFIDENCE_SETS)}, got {method!r}")


@dataclass(frozen=True, eq=False)
class GaussianSteadyState:
    """``e_g,inf ~ N(beta, Phi)`` (Theorem 4.1) and ``r_g,inf ~ N(mu, Q)`` (10).

    ``gamma_cov`` is the covariance of the per-step input of (6b),
    ``E_g Q_w E_g^T + L F_g Q_v F_g^T L^T``.
    """

    beta: np.ndarray
    Phi: np.ndarray
    mu: np.ndarray
    Q: np.ndarray
    gamma_mean: np.ndarray
    gamma_cov: np.ndarray


def steady_state(model) -> GaussianSteadyState:
    """Theorem 4.1 (9a)-(9b) by the discrete Lyapunov equation (A.8), and (10)."""
    A_cl = model.A_cl
    n = model.n_x
    gamma_mean = model.E_g @ model.w_mean - model.L @ model.F_g @ model.v_mean
    LF = model.L @ model.F_g
    gamma_cov = model.E_g @ model.Q_w @ model.E_g.T + LF @ model.Q_v @ LF.T
    beta = np.linalg.solve(np.eye(n) - A_cl, gamma_mean)                       # (9a)
    Phi = linalg.solve_discrete_lyapunov(A_cl, gamma_cov)                        # (A.8)
    Phi = 0.5 * (Phi + Phi.T)
    mu = model.C @ beta + model.F_g @ model.v_mean                              # (10)
    Q = model.C @ Phi @ model.C.T + model.F_g @ model.Q_v @ model.F_g.T          # (10)
    Q = 0.5 * (Q + Q.T)
    return GaussianSteadyState(beta, Phi, mu, Q, gamma_mean, gamma_cov)


def phi_kronecker(A_cl: np.ndarray, gamma_cov: np.ndarray) -> np.ndarray:
    """(9b) literally: ``mat[(I - A ⊗ A)^{-1} vec(Γ)]`` (column-major vec)."""
    n = A_cl.shape[0]
    vec = gamma_cov.reshape(-1, order="F")
    sol = np.linalg.solve(np.eye(n * n) - np.kron(A_cl, A_cl), vec)
    return sol.reshape(n, n, order="F")


def confidence_radius(alpha: float, rank: int, n_y: int, method: str) -> float:
    """Half-width, in whitened units, of the confidence box.

    ``paper``: ``sqrt(chi2_{n_y}(1 - alpha))`` (Theorem 5.1), the box around the
    confidence ellipsoid; its probability exceeds ``1 - alpha``.
    ``exact-box``: ``Phi^{-1}((1 + (1 - alpha)^{1/r}) / 2)`` with ``r`` the rank
    of ``Q``; the whitened axes are independent, so its probability is exactly
    ``1 - alpha``.
    """
    if method == "paper":
        return float(np.sqrt(chi2_ppf(1.0 - alpha, n_y)))
    if method == "exact-box":
        return float(special.ndtri(0.5 * (1.0 + (1.0 - alpha) ** (1.0 / max(rank, 1)))))
    if method == "calibrated":
        raise ValueError("confidence_set 'calibrated' depends on R_z: use fdsim.analysis.calibration.calibrated_confidence")
    raise _unknown_confidence_set(method)


@dataclass(frozen=True, eq=False)
class ConfidenceZonotope:
    """``R_g = <mu, c S^T Lambda^{1/2}>`` and its exact probability under ``N(mu, Q)``.

    For ``calibrated`` also ``calibration`` (a :class:`fdsim.analysis.calibration.Calibration`:
    the scale relative to the paper's box, the smallest coverage over the
    vertices of ``R_z`` and its error); ``None`` otherwise.
    """

    set: Zonotope
    radius: float
    method: str
    probability: float
    rank: int
    calibration: object = None
    #: Radius relative to the paper's, ``c / sqrt(chi2_{n_y}(1 - alpha))``.
    scale: float = float("nan")


def confidence_zonotope(mu: np.ndarray, Q: np.ndarray, alpha: float, method: str = "paper") -> ConfidenceZonotope:
    """Theorem 5.1 (A.16): with ``Q = S^T Lambda S``, ``S^{-1} = S^T``.

    Only exactly-zero (or round-off negative) eigenvalues of a semidefinite ``Q``
    are dropped: a tiny but positive variance still gets its generator, so that
    ``R_g`` is never thinner than the simulated noise in any direction.
    """
    lam = np.linalg.eigvalsh(Q)           # Q = V diag(lam) V^T, so S = V^T
    r = int((lam > 0.0).sum())
    c = confidence_radius(alpha, r, Q.shape[0], method)
    return box_confidence(mu, Q, c, method, alpha)


def box_confidence(mu: np.ndarray, Q: np.ndarray, c: float, method: str, alpha: float,
                   calibration=None) -> ConfidenceZonotope:
    """The eigenbasis box of whitened half-width ``c`` (A.16) and its probability."""
    lam, V = np.linalg.eigh(Q)
    keep = lam > 0.0
    r = int(keep.sum())
    gens = c * V[:, keep] * np.sqrt(lam[keep])
    prob = float((2.0 * special.ndtr(c) - 1.0) ** r)
    paper = float(np.sqrt(chi2_ppf(1.0 - alpha, Q.shape[0])))
    return ConfidenceZonotope(Zonotope(mu, gens), float(c), method, prob, r, calibration, float(c) / paper)
