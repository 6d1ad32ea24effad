"""The stationary start's bounded part (``init = "stationary"``).

With the Gaussian part switched off (Q_w = Q_v = 0) the initial error is the
bounded error after the burn-in alone, so:

* the spread of r_1 equals that of r_K in every direction: their variances
  agree with each other and with the stationary covariance of the residual
  under the same bounded model, ``C P C^T + Sigma_v`` with ``P`` the Lyapunov
  solution for the bounded inputs at their variance (1/3 uniform, 1 vertex);
* e_0 lies in the mRPI set E_z (under every model, the adversary's support
  points included).

Variance bounds: for ``n`` runs the sample variance of a sum of independent
uniform or sign terms (kurtosis at most 3) has a relative standard deviation
at most ``sqrt(2 / n)``; five of them is the tolerance against the theory,
and ``5 sqrt(4 / n)`` between two sample variances.
"""
from __future__ import annotations

import numpy as np
import pytest

from fdsim.analysis import analyse
from fdsim.methods.compare import residual_moments
from fdsim.model.scenario import load_scenario
from fdsim.simulation.engine import BLOCK_RUNS, make_plan, simulate_block

from conftest import rebuild

N = BLOCK_RUNS
DIRECTIONS = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, -1.0]]).T / np.array([1, 1, 2 ** 0.5, 2 ** 0.5])
STEPS = {"vehicle": 40, "manipulator": 300}


def _bounded_only(name):
    sc = load_scenario(f"scenarios/{name}.toml")
    m = rebuild(sc.model, Q_w=0 * sc.model.Q_w, Q_v=0 * sc.model.Q_v)
    return name, m, analyse(m, sc.alpha, mrpi_rtol=sc.mrpi_rtol)


@pytest.fixture(scope="module", params=["vehicle", "manipulator"])
def bounded_only(request):
    return _bounded_only(request.param)


def _record(m, an, steps, dist, init="stationary", seed=21, n=N):
    plan = make_plan(m, an, steps=steps, disturbance=dist, init=init)
    _, rec = simulate_block(plan, [], np.random.SeedSequence(seed), n, record=True)
    return rec


def _var(r, d):
    return float(np.var(d @ r, ddof=1))


@pytest.mark.parametrize("dist", ["uniform", "vertex"])
def test_spread_of_r1_equals_that_of_rK(bounded_only, dist):
    name, m, an = bounded_only
    rec = _record(m, an, STEPS[name], dist)
    S = residual_moments(m, None, dist).S
    tol_theory, tol_pair = 5 * np.sqrt(2 / N), 5 * np.sqrt(4 / N)
    for d in DIRECTIONS.T:
        v1, vK, th = _var(rec["r"][0], d), _var(rec["r"][-1], d), float(d @ S @ d)
        assert abs(v1 / vK - 1) < tol_pair, (d, v1, vK)
        assert abs(v1 / th - 1) < tol_theory, (d, v1, th)
        assert abs(vK / th - 1) < tol_theory, (d, vK, th)
    # The means agree too (centred boxes: zero), within five standard errors.
    se = np.sqrt(np.diag(S) / N)
    assert np.all(np.abs(rec["r"][0].mean(axis=1) - rec["r"][-1].mean(axis=1)) < 5 * np.sqrt(2) * se)


def test_zero_start_is_caught(bounded_only):
    """Negative control: without the burn-in (zero initial error) r_1 carries
    only the output noise and its spread is far below that of r_K."""
    name, m, an = bounded_only
    rec = _record(m, an, STEPS[name], "uniform", init="zero")
    ratios = [_var(rec["r"][0], d) / _var(rec["r"][-1], d) for d in DIRECTIONS.T]
    assert max(ratios) < 0.8, ratios
    assert max(abs(x - 1) for x in ratios) > 20 * np.sqrt(4 / N)


@pytest.mark.parametrize("dist", ["uniform", "vertex", "worst"])
@pytest.mark.parametrize("name", ["vehicle", pytest.param("manipulator", marks=pytest.mark.slow)])
def test_initial_error_lies_in_the_mrpi_set(name, dist):
    name, m, an = _bounded_only(name)
    # The vehicle's E_z is planar (exact half-space test); the manipulator's is 4-D
    # with 3180 generators, tested by the zonotope-norm LP, whose solution is
    # accurate to about 1e-7 relative (HiGHS drops matrix entries below 1e-9):
    # fewer points and that slack.
    n, rtol = (N, 1e-9) if name == "vehicle" else (24, 1e-6)
    rec = _record(m, an, 12, dist, n=n)
    E = an.mrpi.set
    e0 = rec["e0"]
    assert E.contains(e0.T, rtol=rtol).all()
    if dist == "worst":
        # The adversary starts at support points of E_z, on its boundary: pushed
        # out by 1% they leave it (the containment check is sharp).
        out = E.center[:, None] + 1.01 * (e0 - E.center[:, None])
        assert not E.contains(out.T, rtol=rtol).any()
