"""A slow, per-trajectory reference built on filterpy.

The plant (1) is stepped in plain numpy and the Luenberger observer (2) by
filterpy's :class:`~filterpy.kalman.KalmanFilter` used as a fixed-gain
observer: its ``predict`` step with ``F = A - L C`` and control input
``[u; y]`` through ``B = [B  L]`` is exactly (2a), and ``residual_of`` is (3b).

Two ways to feed it noise:

:func:`reference_residuals`
    the engine's recorded draws (:func:`fdsim.simulation.engine.simulate_block`
    with ``record=True``), turned into noise by the engine's own convention,
    so that residuals can be compared to round-off: this checks the dynamics,
    the fault and the feedback, not the noise law.
:func:`reference_sample`
    draws of its own, from its own generator, through its own square root of
    each covariance (the pivoted Cholesky factor, :func:`noise_factor`), and
    its own bounded coefficients; the residuals are then compared with the
    engine's in distribution.  This checks the noise law: a wrong factor in the
    engine (or in its plant mode) changes the residual covariance.
"""
from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.linalg import lapack

from fdsim.errors import SimulationError
from fdsim.simulation.engine import _sqrt_factor


def noise_factor(Q: np.ndarray) -> np.ndarray:
    """``F`` (n x rank) with ``F F^T = Q``, by LAPACK's pivoted Cholesky
    factorisation ``P^T Q P = L L^T`` (``dpstrf``), so that semidefinite
    covariances are handled; independent of the engine's eigen-decomposition."""
    Q = np.asarray(Q, dtype=float)
    n = Q.shape[0]
    if n == 0 or not np.any(Q):
        return np.zeros((n, 0))
    c, piv, rank, info = lapack.dpstrf(Q, lower=1, tol=-1.0)
    if info < 0:
        raise SimulationError(f"pivoted Cholesky factorisation failed (LAPACK info {info})")
    L = np.tril(c)[:, :rank]
    F = np.empty_like(L)
    F[piv - 1] = L                                       # undo the pivoting: F = P L
    return F


def _trajectory(plan, e0: np.ndarray, noise) -> np.ndarray:
    """Residuals ``(K, n_y)`` of one trajectory; ``noise(k)`` returns the
    bounded coefficients ``xi`` in ``[-1, 1]`` and the Gaussian noises
    ``(w_g, v_g)`` of step ``k`` (0-based)."""
    m = plan.model
    n_x, n_y = m.n_x, m.n_y
    n_u = m.B.shape[1]
    K_fb = np.zeros((n_u, n_x)) if plan.plant is None else plan.plant["K"]
    u_ref = np.zeros(n_u) if plan.plant is None else plan.plant["u_ref"]
    kf = KalmanFilter(dim_x=n_x, dim_z=n_y, dim_u=n_u + n_y)
    kf.F = m.A - m.L @ m.C
    kf.B = np.hstack([m.B, m.L])
    kf.H = m.C
    kf.x = np.zeros((n_x, 1))
    kf.Q = np.zeros((n_x, n_x))            # covariance propagation is irrelevant here
    x = (kf.x[:, 0] + e0).copy()
    Hw, Hv = m.W_z.generators, m.V_z.generators
    n_w = Hw.shape[1]
    out = np.empty((plan.steps, n_y))
    for k in range(plan.steps):
        xi, w_g, v_g = noise(k)
        w_z = m.W_z.center + Hw @ xi[:n_w]
        v_z = m.V_z.center + Hv @ xi[n_w:]
        f = np.zeros(n_x)
        s = np.zeros(n_y)
        if plan.fault is not None and k >= plan.onset:
            col = m.fault_column(plan.fault.kind, plan.fault.index) * plan.fault.magnitude
            if plan.fault.kind == "actuator":
                f = col
            else:
                s = col
        u = u_ref - K_fb @ kf.x[:, 0]
        y = m.C @ x + s + m.F_z @ v_z + m.F_g @ v_g                 # (1b)
        out[k] = kf.residual_of(y[:, None])[:, 0]                    # (3b)
        x = m.A @ x + m.B @ u + f + m.E_z @ w_z + m.E_g @ w_g         # (1a)
        kf.predict(u=np.concatenate([u, y])[:, None])                # (2a)
    return out


def reference_residuals(plan, draws: np.ndarray, e0: np.ndarray) -> np.ndarray:
    """Residuals ``(K, n_y)`` of one trajectory on the engine's draws.

    ``draws`` is ``(K, p_b + p_g)``: the bounded coefficients (as the engine
    draws them) and the standard normals of each step; ``e0`` the initial error.
    The normals become noise through the engine's square roots of ``Q_w`` and
    ``Q_v`` (the convention the draws were made in).
    """

    m = plan.model
    Sw, Sv = _sqrt_factor(m.Q_w), _sqrt_factor(m.Q_v)
    p_b = plan.p_b

    def noise(k):
        xi = draws[k, :p_b]
        if plan.disturbance in ("uniform", "vertex"):
            xi = 2.0 * xi - 1.0
        z = draws[k, p_b:]
        return xi, m.w_mean + Sw @ z[: Sw.shape[1]], m.v_mean + Sv @ z[Sw.shape[1]:]

    return _trajectory(plan, e0, noise)


def reference_sample(plan, runs: int, rng: np.random.Generator) -> np.ndarray:
    """Residuals ``(runs, K, n_y)`` of independent trajectories with noise of
    the reference's own making: ``xi ~ U[-1, 1]`` (``uniform``) or random signs
    (``vertex``), ``w_g = w_mean + F_w z``, ``v_g = v_mean + F_v z`` with
    :func:`noise_factor` and ``z`` standard normal from ``rng``.  Zero initial
    error (``init = "zero"``); the adversary (``worst``) is not a random model
    and is not sampled here."""
    if plan.disturbance not in ("uniform", "vertex"):
        raise SimulationError(f"reference_sample draws uniform or vertex disturbances, got {plan.disturbance!r}")
    if plan.init != "zero":
        raise SimulationError(f"reference_sample starts from a zero initial error (init = \"zero\"), "
                              f"got init = {plan.init!r}")
    m = plan.model
    Fw, Fv = noise_factor(m.Q_w), noise_factor(m.Q_v)
    p_b = m.W_z.n_generators + m.V_z.n_generators
    e0 = np.zeros(m.n_x)

    def noise(k):
        xi = rng.uniform(-1.0, 1.0, p_b) if plan.disturbance == "uniform" else rng.choice([-1.0, 1.0], p_b)
        return (xi, m.w_mean + Fw @ rng.standard_normal(Fw.shape[1]),
                m.v_mean + Fv @ rng.standard_normal(Fv.shape[1]))

    return np.stack([_trajectory(plan, e0, noise) for _ in range(runs)])
