"""The law of the initial estimation error (``[initial]``, ``init = "given"``):
``e_1 = e_z,1 + e_g,1`` with ``e_z,1`` in a zonotope and ``e_g,1`` Gaussian."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fdsim import tolerances as tol
from fdsim.errors import ScenarioError
from fdsim.model.checks import as_matrix, as_vector, check_covariance
from fdsim.sets.zonotope import Zonotope

__all__ = ["InitialLaw", "make_initial", "zero_initial"]


@dataclass(frozen=True, eq=False)
class InitialLaw:
    """Law of the initial estimation error ``e_1 = e_z,1 + e_g,1``:
    ``e_z,1`` anywhere in the zonotope ``E0`` (chosen by the bounded-disturbance
    model), ``e_g,1 ~ N(mean, cov)``."""

    E0: Zonotope
    mean: np.ndarray
    cov: np.ndarray


def make_initial(model, E0: Zonotope, mean=None, cov=None, prefix: str = "initial") -> InitialLaw:
    """Validate an initial law against ``model`` (errors name ``prefix.E_0`` etc.)."""
    n = model.n_x
    if not isinstance(E0, Zonotope):
        raise ScenarioError(f"{prefix}.E_0 must be a zonotope, got {type(E0).__name__}")
    if E0.dim != n:
        raise ScenarioError(f"{prefix}.E_0 must live in R^{n} (n_x), got R^{E0.dim}")
    mean = np.zeros(n) if mean is None else as_vector(mean, f"{prefix}.mean", n)
    cov = np.zeros((n, n)) if cov is None else as_matrix(cov, f"{prefix}.covariance", (n, n), "n_x x n_x")
    cov = check_covariance(cov, f"{prefix}.covariance", tol.COV_PSD_ATOL, tol.COV_SYM_RTOL)
    mean.setflags(write=False)
    cov.setflags(write=False)
    return InitialLaw(E0, mean, cov)


def zero_initial(model) -> InitialLaw:
    """The law of ``init = "zero"``: ``e_1 = 0``."""
    n = model.n_x
    return InitialLaw(Zonotope.point(np.zeros(n)), np.zeros(n), np.zeros((n, n)))
