"""A slow, per-trajectory reference built on filterpy.

The plant (1) is stepped in plain numpy and the Luenberger observer (2) by
filterpy's :class:`~filterpy.kalman.KalmanFilter` used as a fixed-gain
observer: its ``predict`` step with ``F = A - L C`` and control input
``[u; y]`` through ``B = [B  L]`` is exactly (2a), and ``residual_of`` is (3b).
It consumes the same random draws as :func:`fdsim.simulation.engine.simulate_block`
(taken from a recorded draw array), so that residuals can be compared.
"""
from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter


def reference_residuals(plan, draws: np.ndarray, e0: np.ndarray) -> np.ndarray:
    """Residuals ``(K, n_y)`` of one trajectory.

    ``draws`` is ``(K, p_b + p_g)``: the bounded coefficients (as the engine
    draws them) and the standard normals of each step; ``e0`` the initial error.
    """
    from fdsim.simulation.engine import _sqrt_factor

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
    Sw, Sv = _sqrt_factor(m.Q_w), _sqrt_factor(m.Q_v)
    n_w, p_b = Hw.shape[1], plan.p_b
    out = np.empty((plan.steps, n_y))
    for k in range(plan.steps):
        xi = draws[k, :p_b]
        if plan.disturbance in ("uniform", "vertex"):
            xi = 2.0 * xi - 1.0
        z = draws[k, p_b:]
        w_z = m.W_z.center + Hw @ xi[:n_w]
        v_z = m.V_z.center + Hv @ xi[n_w:]
        w_g = m.w_mean + Sw @ z[: Sw.shape[1]]
        v_g = m.v_mean + Sv @ z[Sw.shape[1]:]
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
