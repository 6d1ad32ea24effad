"""The noise law, checked against an independent reference.

The matched-draw comparisons (``tests/unit/test_simulate.py``) reuse the engine's
square roots of ``Q_w`` and ``Q_v`` and so cannot see a wrong factor.  Here
the filterpy reference draws its own noise through its own factor (pivoted
Cholesky) and the engine's residuals, in error and in plant mode, are compared
with it in distribution.

Statistic: ``T = mean_j (r_j - m)^T S^{-1} (r_j - m)`` at step K, with the
stationary moments ``m``, ``S`` of (10) under the same bounded model (zero
initial error; K = 20 is 4e-6 of the transient for the vehicle, ``A - L C``
having both eigenvalues 0.5).  For Gaussian residuals ``n_y N T`` is
chi-square with ``n_y N`` degrees of freedom, so the ratio of two such means
is F-distributed; its two-sided 1e-4 quantiles are the bounds.  (The bounded
part, 3% of the vehicle's residual variance, makes the residual slightly
lighter-tailed than Gaussian: the bounds are then conservative.)
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from fdsim.analysis import analyse
from fdsim.methods.compare import residual_moments
from fdsim.model.scenario import load_scenario
from fdsim.simulation.engine import BLOCK_RUNS, FaultInjection, make_plan, simulate_block
from fdsim.simulation.reference import noise_factor, reference_sample

from conftest import rebuild

STEPS = 20
N_REF = 1500
P_TWO_SIDED = 1e-4


@pytest.fixture(scope="module")
def veh(vehicle, vehicle_analysis):
    return vehicle, vehicle_analysis


def _stat(r: np.ndarray, mo) -> float:
    """Mean of the whitened squared residual (r: (n_y, N))."""
    d = r - mo.mean[:, None]
    return float(np.einsum("in,in->n", d, np.linalg.solve(mo.S, d)).mean())


def _f_bounds(n_y: int, n1: int, n2: int) -> tuple[float, float]:
    d1, d2 = n_y * n1, n_y * n2
    return (float(stats.f.ppf(P_TWO_SIDED / 2, d1, d2)), float(stats.f.ppf(1 - P_TWO_SIDED / 2, d1, d2)))


def _engine(model, an, mode, fault=None, seed=5):
    plan = make_plan(model, an, steps=STEPS, init="zero", mode=mode, disturbance="uniform", fault=fault)
    _, rec = simulate_block(plan, [], np.random.SeedSequence(seed), BLOCK_RUNS, record=True)
    return plan, rec["r"][-1]


@pytest.fixture(scope="module")
def reference(veh):
    """N_REF reference trajectories (healthy), their own draws."""
    sc, an = veh
    plan = make_plan(sc.model, an, steps=STEPS, init="zero", mode="error", disturbance="uniform")
    return reference_sample(plan, N_REF, np.random.default_rng(77))[:, -1, :].T     # (n_y, N_REF)


def test_noise_factor_is_a_square_root():
    rng = np.random.default_rng(3)
    B = rng.standard_normal((4, 2))
    for Q in (B @ B.T, B @ B.T + 0.1 * np.eye(4), np.diag([1e-3, 0.0, 2.0, 0.0]), np.zeros((3, 3))):
        F = noise_factor(Q)
        assert F.shape == (Q.shape[0], np.linalg.matrix_rank(Q))
        np.testing.assert_allclose(F @ F.T, Q, atol=1e-14 * max(1.0, np.abs(Q).max()))


@pytest.mark.parametrize("mode", ["error", "plant"])
def test_engine_residual_law_matches_the_reference(veh, reference, mode):
    sc, an = veh
    mo = residual_moments(sc.model, None, "uniform")
    _, r_eng = _engine(sc.model, an, mode)
    lo, hi = _f_bounds(sc.model.n_y, N_REF, BLOCK_RUNS)
    ratio = _stat(reference, mo) / _stat(r_eng, mo)
    assert lo < ratio < hi, (ratio, lo, hi)
    # Each against the theory (chi-square with n_y N degrees of freedom).
    for r in (reference, r_eng):
        d = sc.model.n_y * r.shape[1]
        t = _stat(r, mo) * d / sc.model.n_y
        assert stats.chi2.ppf(P_TWO_SIDED / 2, d) < t < stats.chi2.ppf(1 - P_TWO_SIDED / 2, d)


def test_reference_with_scaled_noise_is_caught(veh, reference):
    """Negative control: the same comparison against a reference whose Gaussian
    noise is 0.9 times too small (covariances times 0.81) fails."""
    sc, an = veh
    m = sc.model
    small = rebuild(m, Q_w=0.81 * m.Q_w, Q_v=0.81 * m.Q_v)
    plan = make_plan(small, analyse(small, sc.alpha), steps=STEPS, init="zero", disturbance="uniform")
    r_small = reference_sample(plan, N_REF, np.random.default_rng(78))[:, -1, :].T
    mo = residual_moments(m, None, "uniform")
    _, r_eng = _engine(m, an, "error")
    lo, hi = _f_bounds(m.n_y, N_REF, BLOCK_RUNS)
    ratio = _stat(r_small, mo) / _stat(r_eng, mo)
    assert not lo < ratio < hi, (ratio, lo, hi)
    assert ratio < lo


def test_faulty_residual_mean_matches_the_reference(veh):
    """A sensor fault shifts the mean: engine (plant mode) and reference agree
    within five standard errors of the difference."""
    sc, an = veh
    fault = FaultInjection("sensor", 1, 0.3)
    plan, r_eng = _engine(sc.model, an, "plant", fault)
    r_ref = reference_sample(plan, 1000, np.random.default_rng(79))[:, -1, :].T
    se = np.sqrt(r_eng.var(axis=1) / r_eng.shape[1] + r_ref.var(axis=1) / r_ref.shape[1])
    diff = r_eng.mean(axis=1) - r_ref.mean(axis=1)
    assert np.all(np.abs(diff) < 5 * se), (diff, se)
    shift = np.abs(r_eng.mean(axis=1) - residual_moments(sc.model, None, "uniform").mean)
    assert shift.max() > 20 * se.max()                      # the fault is visible against that bound
