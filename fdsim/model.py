"""The validated linear model (1)-(2): plant, observer gain, and uncertainty.

A :class:`Model` is built by :func:`make_model`, which converts and checks every
matrix once (shapes, finiteness, covariances, Schur stability of ``A - L C``).
Past this point the numerics assume a valid model.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fdsim import tolerances as tol
from fdsim._validate import as_matrix, as_vector, check_covariance
from fdsim.errors import ScenarioError, ShapeError, StabilityError
from fdsim.sets.zonotope import Zonotope


@dataclass(frozen=True, eq=False)
class Model:
    """Plant (1), Luenberger observer (2) and the hybrid uncertainty of Section 3.

    Attributes follow the paper's notation: ``x+ = A x + B u + G f + E_z w_z + E_g w_g``,
    ``y = C x + P s + F_z v_z + F_g v_g``, ``w_z in W_z``, ``v_z in V_z``,
    ``w_g ~ N(w_mean, Q_w)``, ``v_g ~ N(v_mean, Q_v)``.  ``K`` is an optional
    state-feedback gain used only to stabilise the plant in plant-mode simulation.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    G: np.ndarray
    P: np.ndarray
    L: np.ndarray
    E_z: np.ndarray
    F_z: np.ndarray
    W_z: Zonotope
    V_z: Zonotope
    E_g: np.ndarray
    F_g: np.ndarray
    w_mean: np.ndarray
    Q_w: np.ndarray
    v_mean: np.ndarray
    Q_v: np.ndarray
    K: np.ndarray | None = None

    @property
    def n_x(self) -> int:
        return self.A.shape[0]

    @property
    def n_y(self) -> int:
        return self.C.shape[0]

    @property
    def A_cl(self) -> np.ndarray:
        """Error-dynamics matrix ``A - L C`` of (4)."""
        return self.A - self.L @ self.C

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.A_cl))))

    def fault_column(self, kind: str, index: int) -> np.ndarray:
        """Column ``G_i`` (actuator) or ``P_i`` (sensor); ``index`` is 1-based as in the paper."""
        return (self.G if kind == "actuator" else self.P)[:, index - 1]

    @property
    def n_faults(self) -> dict[str, int]:
        return {"actuator": self.G.shape[1], "sensor": self.P.shape[1]}


def lqr_gain(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Infinite-horizon discrete LQR gain with unit weights, ``u = -K x`` (scipy's DARE)."""
    from scipy import linalg

    P = linalg.solve_discrete_are(A, B, np.eye(A.shape[0]), np.eye(B.shape[1]))
    return np.linalg.solve(np.eye(B.shape[1]) + B.T @ P @ B, B.T @ P @ A)


def _freeze(*arrays):
    for a in arrays:
        if a is not None:
            a.setflags(write=False)


def make_model(
    *,
    A,
    C,
    L,
    E_z,
    F_z,
    W_z: Zonotope,
    V_z: Zonotope,
    E_g,
    F_g,
    Q_w,
    Q_v,
    B=None,
    G=None,
    P=None,
    w_mean=None,
    v_mean=None,
    K=None,
    prefix: dict[str, str] | None = None,
) -> Model:
    """Validate and assemble a :class:`Model`.

    ``prefix`` maps argument names to the names used in error messages (the
    scenario loader passes e.g. ``{"C": "plant.C"}``).
    """
    prefix = prefix or {}
    nm = lambda key: prefix.get(key, key)  # noqa: E731
    A = as_matrix(A, nm("A"), (None, None))
    n_x = A.shape[0]
    if A.shape[1] != n_x:
        raise ShapeError(f"{nm('A')} must be square (n_x x n_x), got {A.shape[0]}x{A.shape[1]}")
    C = as_matrix(C, nm("C"), (None, n_x), "n_y x n_x")
    n_y = C.shape[0]
    B = np.zeros((n_x, 0)) if B is None else as_matrix(B, nm("B"), (n_x, None), "n_x x n_u")
    G = np.zeros((n_x, 0)) if G is None else as_matrix(G, nm("G"), (n_x, None), "n_x x n_f")
    P = np.zeros((n_y, 0)) if P is None else as_matrix(P, nm("P"), (n_y, None), "n_y x n_s")
    L = as_matrix(L, nm("L"), (n_x, n_y), "n_x x n_y")
    E_z = as_matrix(E_z, nm("E_z"), (n_x, None), "n_x x n_wz")
    F_z = as_matrix(F_z, nm("F_z"), (n_y, None), "n_y x n_vz")
    E_g = as_matrix(E_g, nm("E_g"), (n_x, None), "n_x x n_wg")
    F_g = as_matrix(F_g, nm("F_g"), (n_y, None), "n_y x n_vg")

    if W_z.dim != E_z.shape[1]:
        raise ShapeError(f"{nm('W_z')} must live in R^{E_z.shape[1]} (columns of {nm('E_z')}), got R^{W_z.dim}")
    if V_z.dim != F_z.shape[1]:
        raise ShapeError(f"{nm('V_z')} must live in R^{F_z.shape[1]} (columns of {nm('F_z')}), got R^{V_z.dim}")
    n_wg, n_vg = E_g.shape[1], F_g.shape[1]
    Q_w = check_covariance(as_matrix(Q_w, nm("Q_w"), (n_wg, n_wg), "n_wg x n_wg"), nm("Q_w"), tol.COV_PSD_ATOL, tol.COV_SYM_RTOL)
    Q_v = check_covariance(as_matrix(Q_v, nm("Q_v"), (n_vg, n_vg), "n_vg x n_vg"), nm("Q_v"), tol.COV_PSD_ATOL, tol.COV_SYM_RTOL)
    w_mean = np.zeros(n_wg) if w_mean is None else as_vector(w_mean, nm("w_mean"), n_wg)
    v_mean = np.zeros(n_vg) if v_mean is None else as_vector(v_mean, nm("v_mean"), n_vg)
    if isinstance(K, str):
        if K != "lqr":
            raise ScenarioError(f"{nm('K')} must be a matrix or \"lqr\", got {K!r}")
        if B.shape[1] == 0:
            raise ScenarioError(f"{nm('K')} = \"lqr\" needs {nm('B')} with at least one column")
        K = lqr_gain(A, B)
    elif K is not None:
        K = as_matrix(K, nm("K"), (B.shape[1], n_x), "n_u x n_x")
    rho = float(np.max(np.abs(np.linalg.eigvals(A - L @ C))))
    if not rho < 1.0:
        raise StabilityError(
            f"{nm('L')}: observer not stable: A - L C must be Schur (spectral radius < 1), got spectral radius {rho:.4f}"
        )
    _freeze(A, B, C, G, P, L, E_z, F_z, E_g, F_g, w_mean, Q_w, v_mean, Q_v, K)
    return Model(A=A, B=B, C=C, G=G, P=P, L=L, E_z=E_z, F_z=F_z, W_z=W_z, V_z=V_z, E_g=E_g, F_g=F_g,
                 w_mean=w_mean, Q_w=Q_w, v_mean=v_mean, Q_v=Q_v, K=K)
