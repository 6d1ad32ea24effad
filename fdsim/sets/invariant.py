"""Outer approximation of the minimal robust positively invariant set of (6a).

For ``e+ = A_cl e + w`` with ``w`` in the zonotope ``W = <c_W, H_W>`` the mRPI set is
``F_inf = c_e + sum_{i>=0} A_cl^i <0, H_W>`` with ``c_e = (I - A_cl)^{-1} c_W``: the
centre is handled exactly and separately, so non-zero centres of ``W_z`` and
``V_z`` are not assumed away.

References
----------
S. V. Rakovic, E. C. Kerrigan, K. I. Kouramas and D. Q. Mayne, "Invariant
approximations of the minimal robust positively invariant set", IEEE Trans.
Automatic Control 50(3), 406-410, 2005.  Theorem 1 and Section IV: if
``A^s W ⊆ a W`` with ``0 <= a < 1`` then ``F_inf ⊆ (1 - a)^{-1} F_s``, and
``(1 - a)^{-1} F_s`` is itself robust positively invariant.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from fdsim import tolerances as tol
from fdsim.errors import FdsimError
from fdsim.sets.zonotope import Zonotope


@dataclass(frozen=True, eq=False)
class MRPIResult:
    """An outer approximation of the mRPI set, with the accuracy it achieved.

    Attributes
    ----------
    set : Zonotope
        The outer approximation ``E_z``.  Its generators are ordered by lag:
        ``scale * [A^0 H_W, A^1 H_W, ..., A^{s-1} H_W]`` followed, for the
        ``tail-box`` method only, by ``n_x`` box generators.
    terms : int
        ``s``, the number of powers of ``A_cl`` summed.
    a : float
        The contraction factor with ``A^s W ⊆ a W`` (``rakovic``) or the
        induced infinity norm of ``A^s`` (``tail-box``).
    scale : float
        ``1 / (1 - a)`` for ``rakovic``, 1 for ``tail-box``.
    hausdorff_bound : float
        Upper bound, in the infinity norm, of the Hausdorff distance between
        ``set`` and the true mRPI set.
    rtol : float
        The requested relative precision (``hausdorff_bound / radius(F_s)``).
    achieved_rtol : float
        The achieved relative precision.
    converged : bool
        Whether ``achieved_rtol <= rtol`` within ``max_terms``.
    method : str
        ``"rakovic"`` (W full-dimensional) or ``"tail-box"``.
    A_cl, H_W, c_W : ndarray
        The dynamics and the disturbance set the approximation was built from.
    contraction : str
        How ``a`` was found for ``rakovic``: ``facets`` (exact, from the facets
        of ``W``), ``inverse`` (exact, ``W`` a parallelotope) or
        ``pseudo-inverse`` (an upper bound of the exact factor, for ``W`` with
        too many facets); ``""`` for ``tail-box``.
    """

    set: Zonotope
    terms: int
    a: float
    scale: float
    hausdorff_bound: float
    rtol: float
    achieved_rtol: float
    converged: bool
    method: str
    A_cl: np.ndarray
    H_W: np.ndarray
    c_W: np.ndarray
    contraction: str = ""

    @property
    def n_lag_generators(self) -> int:
        """Number of generators that correspond to (lag, input) pairs."""
        return self.terms * self.H_W.shape[1]


def _contraction_full_dim(AsH: np.ndarray, A_h: np.ndarray, b_h: np.ndarray) -> float:
    """Smallest ``a`` with ``<0, AsH> ⊆ a <0, H_W>``: max_t h(A_t) / b_t (exact for polytopes)."""
    return float(np.max(np.abs(A_h @ AsH).sum(axis=1) / b_h))


#: The exact contraction factor of a full-dimensional W with more generators
#: than dimensions needs its facets (Lemma 2.1); past this many generator
#: combinations an upper bound from the pseudo-inverse is used instead.
EXACT_CONTRACTION_MAX_COMBINATIONS = 2_000


def _contraction_rule(W0: Zonotope):
    """``(name, a(A^s H))``: the smallest (or a valid upper bound of the smallest)
    ``a`` with ``<0, A^s H> ⊆ a <0, H>``.

    With ``H Gamma = A^s H`` the inclusion holds for ``a = ||Gamma||_inf`` (row
    sums), since ``<0, H Gamma> = H <0, Gamma>`` and ``<0, Gamma>`` lies in the
    box of half-width ``||Gamma||_inf``.  For a square ``H`` this ``Gamma`` is
    unique and the factor exact; otherwise ``Gamma = H^+ A^s H`` (``H`` has full
    row rank) gives a valid, possibly larger, factor.
    """
    H = W0.generators
    n, m = H.shape
    if W0._combination_count() <= EXACT_CONTRACTION_MAX_COMBINATIONS:
        A_h, b_h = W0.halfspaces()
        return "facets", lambda AsH: _contraction_full_dim(AsH, A_h, b_h)
    M = np.linalg.inv(H) if m == n else np.linalg.pinv(H)
    return ("inverse" if m == n else "pseudo-inverse"), lambda AsH: float(np.abs(M @ AsH).sum(axis=1).max())


def mrpi_outer(
    A_cl: np.ndarray,
    W: Zonotope,
    rtol: float = tol.MRPI_RTOL,
    max_terms: int = 20_000,
) -> MRPIResult:
    """Outer approximation of ``sum_i A_cl^i W`` with relative precision ``rtol``.

    The relative precision is the Hausdorff-distance bound divided by the
    infinity-norm radius of the partial sum ``F_s``.

    Parameters
    ----------
    A_cl : (n, n) Schur matrix.
    W : Zonotope in R^n, the disturbance set ``E_z W_z ⊕ (-L F_z) V_z`` of (6a).
    rtol : requested relative precision.
    max_terms : give up (with a warning and ``converged=False``) after this many terms
        (the scenario setting ``analysis.mrpi_max_terms``).
    """
    n = A_cl.shape[0]
    c_W = W.center
    # Keep the generator order [E_z H_w, -L F_z H_v]: generator j of lag i is input j at lag i.
    W0 = Zonotope(np.zeros(n), W.generators)
    H_W = W0.generators
    c_e = np.linalg.solve(np.eye(n) - A_cl, c_W)
    if H_W.shape[1] == 0:
        return MRPIResult(Zonotope.point(c_e), 0, 0.0, 1.0, 0.0, rtol, 0.0, True, "rakovic", A_cl, H_W, c_W)
    full_dim = np.linalg.matrix_rank(H_W) == n
    rule = ""
    if full_dim:
        rule, contraction = _contraction_rule(W0)
    blocks = []
    radius = np.zeros(n)          # support of F_s in the directions +-e_j
    Ai_H = H_W.copy()
    As = np.eye(n)
    s = 0
    a = np.inf
    achieved = np.inf
    while s < max_terms:
        blocks.append(Ai_H)
        radius += np.abs(Ai_H).sum(axis=1)
        s += 1
        Ai_H = A_cl @ Ai_H              # now A^s H_W
        if full_dim:
            a = contraction(Ai_H)
        else:
            As = A_cl @ As                  # A^s, so that a always belongs to the final s
            a = float(np.abs(As).sum(axis=1).max())
        achieved = a / (1.0 - a) if a < 1 else np.inf
        if achieved <= rtol:
            break
    converged = achieved <= rtol
    if not a < 1.0:
        # No contraction yet: (1 - a)^{-1} F_s (or the tail box) would be unbounded.
        raise FdsimError(
            f"mRPI approximation found no contraction within {max_terms} terms "
            f"(contraction factor {a:.3g} >= 1); raise analysis.mrpi_max_terms (now {max_terms})"
        )
    if not converged:
        warnings.warn(
            f"mRPI approximation reached {max_terms} terms with relative precision {achieved:.3g} > {rtol:.3g}; "
            f"raise analysis.mrpi_max_terms (now {max_terms}) or analysis.mrpi_rtol",
            RuntimeWarning,
            stacklevel=2,
        )
    gens = np.hstack(blocks)
    M = float(radius.max())
    if full_dim:
        scale = 1.0 / (1.0 - a) if a < 1 else np.inf
        Z = Zonotope(c_e, scale * gens)
        method = "rakovic"
    else:
        # F_inf = F_s + A^s F_inf and ||x||_inf <= M/(1-a) on F_inf, so the tail lies in a box.
        scale = 1.0
        tail = a * M / (1.0 - a) if a < 1 else np.inf
        Z = Zonotope(c_e, np.hstack([gens, tail * np.eye(n)]))
        method = "tail-box"
    return MRPIResult(
        set=Z, terms=s, a=a, scale=scale, hausdorff_bound=achieved * M, rtol=rtol,
        achieved_rtol=achieved, converged=converged, method=method, A_cl=A_cl, H_W=H_W, c_W=c_W,
        contraction=rule,
    )
