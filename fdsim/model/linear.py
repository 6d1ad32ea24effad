"""The validated linear model (1)-(2): plant, observer gain, and uncertainty.

A :class:`Model` is built by :func:`make_model`, which converts and checks every
matrix once (shapes, finiteness, covariances, Schur stability of ``A - L C``).
Past this point the numerics assume a valid model.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from fdsim import tolerances as tol
from fdsim.errors import ScenarioError, ShapeError, StabilityError
from fdsim.model.checks import as_matrix, as_vector, check_covariance
from fdsim.sets.zonotope import Zonotope


@dataclass(frozen=True, eq=False)
class Model:
    """Plant (1), Luenberger observer (2) and the hybrid uncertainty of Section 3.

    Attributes follow the paper's notation: ``x+ = A x + B u + G f + E_z w_z + E_g w_g``,
    ``y = C x + P s + F_z v_z + F_g v_g``, ``w_z in W_z``, ``v_z in V_z``,
    ``w_g ~ N(w_mean, Q_w)``, ``v_g ~ N(v_mean, Q_v)``.  ``K`` is an optional
    state-feedback gain ``u = u_ref - K x_hat`` used only to stabilise the plant in
    plant-mode simulation; it is given as a matrix, or as ``"lqr"``, in which case
    it is computed on first use only (the analysis never needs it).  Either way
    ``A - B K`` is Schur stable, or using ``K`` raises :class:`StabilityError`.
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
    feedback_spec: np.ndarray | str | None = None
    feedback_name: str = "K"

    @functools.cached_property
    def K(self) -> np.ndarray | None:
        """The state-feedback gain (``None`` when not set); ``"lqr"`` is solved here."""
        spec = self.feedback_spec
        if not isinstance(spec, str):
            return spec
        K = lqr_gain(self.A, self.B, self.feedback_name)
        check_feedback(self.A, self.B, K, self.feedback_name, "\"lqr\"")
        K.setflags(write=False)
        return K

    @property
    def n_x(self) -> int:
        """State dimension (rows of ``A``)."""
        return self.A.shape[0]

    @property
    def n_y(self) -> int:
        """Output dimension (rows of ``C``)."""
        return self.C.shape[0]

    @property
    def A_cl(self) -> np.ndarray:
        """Error-dynamics matrix ``A - L C`` of (4)."""
        return self.A - self.L @ self.C

    @property
    def spectral_radius(self) -> float:
        """Spectral radius of the error dynamics ``A - L C`` (below 1 for a valid model)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.A_cl))))

    def fault_column(self, kind: str, index: int) -> np.ndarray:
        """Column ``G_i`` (actuator) or ``P_i`` (sensor); ``index`` is 1-based as in the paper."""
        return (self.G if kind == "actuator" else self.P)[:, index - 1]

    @property
    def n_faults(self) -> dict[str, int]:
        """Number of actuator faults (columns of ``G``) and sensor faults (columns of ``P``)."""
        return {"actuator": self.G.shape[1], "sensor": self.P.shape[1]}


def lqr_gain(A: np.ndarray, B: np.ndarray, name: str = "K") -> np.ndarray:
    """Infinite-horizon discrete LQR gain with unit weights, ``u = -K x`` (scipy's DARE).

    Raises :class:`StabilityError` naming ``name`` when the Riccati equation has
    no stabilising solution (an unstable mode that ``B`` cannot reach)."""

    from scipy import linalg  # deferred: only the plant mode's LQR gain needs it (fdsim's start-up time)

    try:
        with np.errstate(all="ignore"):
            P = linalg.solve_discrete_are(A, B, np.eye(A.shape[0]), np.eye(B.shape[1]))
            K = np.linalg.solve(np.eye(B.shape[1]) + B.T @ P @ B, B.T @ P @ A)
    except (ValueError, np.linalg.LinAlgError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise StabilityError(f'{name} = "lqr": the discrete Riccati equation of the plant has no stabilising '
                             f'solution ({reason}); give {name} as a matrix or use mode = "error"') from None
    if not np.all(np.isfinite(K)):
        raise StabilityError(f'{name} = "lqr": the discrete Riccati equation of the plant has no finite '
                             f'solution; give {name} as a matrix or use mode = "error"')
    return K


def check_feedback(A: np.ndarray, B: np.ndarray, K: np.ndarray, name: str = "K", shown: str = "") -> None:
    """Refuse a feedback gain unless ``A - B K`` is Schur stable (spectral radius < 1)."""
    rho = float(np.max(np.abs(np.linalg.eigvals(A - B @ K)))) if A.size else 0.0
    if not rho < 1.0:
        what = f"{name} = {shown}" if shown else name
        raise StabilityError(f"{what} does not stabilise the plant: A - B K must be Schur (spectral radius < 1), "
                             f"got spectral radius {rho:.4f}")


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
    elif K is not None:
        K = as_matrix(K, nm("K"), (B.shape[1], n_x), "n_u x n_x")
        check_feedback(A, B, K, nm("K"))
    rho = float(np.max(np.abs(np.linalg.eigvals(A - L @ C))))
    if not rho < 1.0:
        raise StabilityError(
            f"{nm('L')}: observer not stable: A - L C must be Schur (spectral radius < 1), got spectral radius {rho:.4f}"
        )
    _freeze(A, B, C, G, P, L, E_z, F_z, E_g, F_g, w_mean, Q_w, v_mean, Q_v,
            None if isinstance(K, str) else K)
    return Model(A=A, B=B, C=C, G=G, P=P, L=L, E_z=E_z, F_z=F_z, W_z=W_z, V_z=V_z, E_g=E_g, F_g=F_g,
                 w_mean=w_mean, Q_w=Q_w, v_mean=v_mean, Q_v=Q_v, feedback_spec=K, feedback_name=nm("K"))
