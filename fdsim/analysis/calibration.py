"""Calibrated confidence sets: the smallest eigenbasis box that keeps the guarantee.

Theorem 5.2 needs ``P(r_z + r_g in R_z ⊕ R_g) >= 1 - alpha`` for every
admissible bounded residual ``r_z in R_z``.  The paper's box (Theorem 5.1)
satisfies it with a wide margin because it ignores ``R_z``: it asks
``P(r_g in R_g) >= 1 - alpha`` on its own.  The calibrated set keeps the
paper's shape, ``R_g(c) = <mu, c S^T Lambda^{1/2}>``, and takes the smallest
whitened half-width ``c`` with

    min over vertices x of R_z of P(x + r_g in R_z ⊕ R_g(c)) = 1 - alpha.

The minimum over ``R_z`` is at a vertex because the coverage is log-concave
(:mod:`fdsim.analysis.coverage`), and it grows with ``c`` (the set grows), so a
bracketing root finder (Brent) on ``[0, c_exact]`` finds it: at the exact box's
half-width ``c_exact`` the coverage is at least ``P(r_g - mu in box) = 1 - alpha``
at every ``x``.  The returned half-width is the upper end of the final bracket,
so the guarantee holds up to the stated coverage error.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from fdsim import tolerances as tol
from fdsim.analysis.coverage import GaussianPolytope, VertexCoverage, min_vertex_coverage
from fdsim.analysis.gaussian import ConfidenceZonotope, box_confidence, chi2_ppf, confidence_radius
from fdsim.errors import FdsimError


#: Scale (relative to the paper's radius) of the first full vertex search.
GUESS_SCALE = 0.75


@dataclass(frozen=True, eq=False)
class Calibration:
    """How the calibrated half-width was found.

    ``radius`` is the whitened half-width ``c``, ``scale`` = ``c`` over the
    paper's ``sqrt(chi2_{n_y}(1 - alpha))``; ``worst`` is the smallest vertex
    coverage at ``c`` (its ``error`` includes the evaluation error), and
    ``bracket`` the final bracket of ``c``, with ``xtol`` its width.
    ``evaluations``: coverage minimisations performed.
    """

    radius: float
    scale: float
    worst: VertexCoverage
    bracket: tuple[float, float]
    xtol: float
    evaluations: int

    @property
    def min_coverage(self) -> float:
        """Smallest coverage over the vertices of ``R_z`` (that of :attr:`worst`)."""
        return self.worst.coverage

    @property
    def error(self) -> float:
        """Numerical error bound on the coverage of the worst vertex."""
        return self.worst.error


def _healthy_set(R_z, mu, Q, c):
    conf = box_confidence(mu, Q, c, "calibrated", 0.5)
    return (R_z + conf.set).compact()


def worst_vertex(R_z, mu, Q, c, **kw) -> VertexCoverage:
    """The vertex of ``R_z`` with the smallest ``P(x + r_g in R_z ⊕ R_g(c))``."""
    R = _healthy_set(R_z, mu, Q, c)
    return min_vertex_coverage(R_z, GaussianPolytope.prepare(R, mu, Q), **kw)


def calibrated_confidence(R_z, mu, Q, alpha: float, *, atol: float = tol.CALIBRATION_ATOL,
                          **kw) -> ConfidenceZonotope:
    """The calibrated ``R_g`` (module docstring), with its :class:`Calibration`.

    ``atol`` bounds the half-width bracket, in whitened units, at the end of
    Brent's method; the coverage error adds the evaluation error of
    :func:`fdsim.analysis.coverage.min_vertex_coverage`.
    """
    n = Q.shape[0]
    lam = np.linalg.eigvalsh(Q)
    if not lam.min() > tol.COVERAGE_MIN_EIG_RTOL * max(lam.max(), 1e-300):
        raise FdsimError(
            "confidence_set 'calibrated' needs a positive definite residual covariance Q; "
            f"its eigenvalues are {lam.tolist()} (use 'exact-box')")
    target = 1.0 - alpha
    c_hi = confidence_radius(alpha, n, n, "exact-box")
    if n == 1:
        return _calibrated_1d(R_z, mu, Q, alpha, c_hi, atol)
    count = [0]
    cache: dict[float, VertexCoverage] = {}

    def full(c):
        count[0] += 1
        cache[c] = worst_vertex(R_z, mu, Q, c, **kw)
        return cache[c]

    # At c_exact the coverage is >= 1 - alpha at every x (the box alone holds 1 - alpha), so
    # [0, c_exact] brackets the root.  The first full search is at a guess near the root
    # (about 0.73 times the paper's radius on the shipped cases); its lowest vertices seed Brent.
    paper = float(np.sqrt(chi2_ppf(target, n)))
    first = full(min(GUESS_SCALE * paper, c_hi))
    cand = first.candidates

    def restricted(c):
        # Brent's iterations use the lowest vertices of the last full search; every
        # result is checked by a full search below.
        count[0] += 1
        gp = GaussianPolytope.prepare(_healthy_set(R_z, mu, Q, c), mu, Q)
        return float(gp.coverage(cand).value.min()) - target

    def root(lo, hi):
        """The root of ``restricted`` in ``[lo, hi]``, bracketed first: the numerical
        coverage can miss the theoretical signs at the ends by its own error."""
        f_hi = restricted(hi)
        if not f_hi > 0:
            return hi
        f_lo = restricted(lo) if lo > 0 else -1.0
        if not f_lo < 0:
            return lo
        from scipy.optimize import brentq  # deferred: fdsim mdf loads this module and needs no scipy.optimize

        return brentq(restricted, lo, hi, xtol=atol, rtol=4 * np.finfo(float).eps)

    lo = 0.0
    # At c = 0, R_z - x lies in a half-space through 0 for every vertex x, so the
    # coverage is at most 1/2 (< 1 - alpha when alpha < 1/2).
    f_lo = 0.5 - target if alpha < 0.5 else full(0.0).coverage - target
    if f_lo >= 0:
        c = 0.0
        full(c)
    else:
        hi = c_hi
        while True:
            c0 = root(lo, hi)
            c = min(c0 + atol, c_hi)
            w = full(c)
            # At c_exact the guarantee holds exactly (module docstring), whatever the
            # numerical coverage says within its error.
            if w.coverage >= target or c >= c_hi:
                break
            # The minimiser was outside the candidates: they are refreshed and the bracket moves up.
            lo, cand = c, np.vstack([cand, w.candidates])
        lo = max(lo, c0 - atol)
    worst = cache[c]
    cal = Calibration(float(c), float(c / np.sqrt(chi2_ppf(target, n))), worst,
                      (float(lo), float(c)), float(atol), count[0])
    return box_confidence(mu, Q, c, "calibrated", alpha, calibration=cal)


def _calibrated_1d(R_z, mu, Q, alpha: float, c_hi: float, atol: float) -> ConfidenceZonotope:
    """One output, exactly.  With ``R_z = [z - rho, z + rho]`` and ``r_g ~ N(mu, s^2)``,
    the coverage at the vertex ``z + rho`` (and, by symmetry, at ``z - rho``) of
    ``R = [z + mu - rho - c s, z + mu + rho + c s]`` is
    ``Phi(c) - Phi(-c - 2 rho / s)``, increasing in ``c``, ``< 1 - alpha`` at 0 and
    ``>= 1 - alpha`` at the exact box's ``c_hi = Phi^-1(1 - alpha / 2)``."""
    s = float(np.sqrt(Q[0, 0]))
    rho = float(np.abs(R_z.generators).sum())
    z = float(R_z.center[0])
    target = 1.0 - alpha

    def cover(c):
        return float(special.ndtr(c) - special.ndtr(-c - 2.0 * rho / s))

    if cover(0.0) >= target:
        c, lo = 0.0, 0.0
    else:
        from scipy.optimize import brentq  # deferred: as above

        root = brentq(lambda c: cover(c) - target, 0.0, c_hi, xtol=atol, rtol=4 * np.finfo(float).eps)
        c, lo = min(root + atol, c_hi), max(0.0, root - atol)
    worst = VertexCoverage(point=np.array([z + rho]), coverage=cover(c), error=0.0, method="exact (one output)",
                           direction=np.array([1.0]), evaluated=2, screened=0)
    cal = Calibration(float(c), float(c / np.sqrt(chi2_ppf(target, 1))), worst, (float(lo), float(c)),
                      float(atol), 1)
    return box_confidence(mu, Q, c, "calibrated", alpha, calibration=cal)
