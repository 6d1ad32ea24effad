"""Theorem 4.1 (steady-state law of e_g), eq. (10) and Theorem 5.1 (R_g)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from fdsim.analysis.core import analyse
from fdsim.analysis.gaussian import confidence_radius, confidence_zonotope, phi_kronecker, steady_state
from fdsim.model.linear import make_model
from fdsim.sets.zonotope import Zonotope

ALPHA = 0.05
RANDOM_SHAPES = [(1, 1, 21), (2, 2, 22), (3, 1, 23), (4, 3, 24), (5, 2, 25)]


def clopper_pearson(k: int, n: int, level: float = 0.999) -> tuple[float, float]:
    """Exact two-sided binomial confidence interval for a proportion."""
    a = 1.0 - level
    lo = stats.beta.ppf(a / 2, k, n - k + 1) if k > 0 else 0.0
    hi = stats.beta.ppf(1 - a / 2, k + 1, n - k) if k < n else 1.0
    return float(lo), float(hi)


def test_clopper_pearson_helper():
    lo, hi = clopper_pearson(950, 1000)
    assert lo < 0.95 < hi
    # closed forms at the ends: P(X = 0 | p) = (1 - p)^n = a / 2 at the upper bound
    n, a = 10, 0.001
    assert clopper_pearson(0, n) == pytest.approx((0.0, 1 - (a / 2) ** (1 / n)), rel=1e-12)
    assert clopper_pearson(n, n) == pytest.approx(((a / 2) ** (1 / n), 1.0), rel=1e-12)


@pytest.fixture(params=["manipulator", "vehicle", *RANDOM_SHAPES],
                ids=["manipulator", "vehicle", *[f"random{a}x{b}" for a, b, _ in RANDOM_SHAPES]])
def model(request, manipulator, vehicle, make_random_model):
    if request.param == "manipulator":
        return manipulator.model
    if request.param == "vehicle":
        return vehicle.model
    n_x, n_y, seed = request.param
    return make_random_model(np.random.default_rng(seed), n_x, n_y, rho=0.9, means=True)


def test_lyapunov_equals_kronecker(model):
    g = steady_state(model)
    K = phi_kronecker(model.A_cl, g.gamma_cov)
    np.testing.assert_allclose(g.Phi, K, rtol=1e-10, atol=1e-10 * np.abs(K).max())


def test_A8_residual_and_symmetry(model):
    g = steady_state(model)
    A = model.A_cl
    LF = model.L @ model.F_g
    Gamma = model.E_g @ model.Q_w @ model.E_g.T + LF @ model.Q_v @ LF.T
    np.testing.assert_allclose(g.gamma_cov, Gamma, rtol=1e-14, atol=1e-18)
    res = g.Phi - A @ g.Phi @ A.T - Gamma                       # (A.8)
    assert np.abs(res).max() <= 1e-12 * np.abs(Gamma).max()
    assert np.array_equal(g.Phi, g.Phi.T) and np.array_equal(g.Q, g.Q.T)
    assert np.linalg.eigvalsh(g.Phi).min() >= -1e-12 * np.abs(g.Phi).max()
    # (9a) and (10)
    beta = np.linalg.solve(np.eye(model.n_x) - A, model.E_g @ model.w_mean - LF @ model.v_mean)
    np.testing.assert_allclose(g.beta, beta, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(g.mu, model.C @ beta + model.F_g @ model.v_mean, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(g.Q, model.C @ g.Phi @ model.C.T + model.F_g @ model.Q_v @ model.F_g.T,
                               rtol=1e-12, atol=1e-15)


def simulate_rg(model, rng, chains, steps):
    """(6b) from e_g = 0 for ``steps`` steps; returns r_g (7c) at the last step."""
    A, C, L = model.A_cl, model.C, model.L
    Sw = np.linalg.cholesky(model.Q_w + 1e-300 * np.eye(len(model.Q_w)))
    Sv = np.linalg.cholesky(model.Q_v + 1e-300 * np.eye(len(model.Q_v)))
    e = np.zeros((chains, model.n_x))
    for k in range(steps + 1):
        w = model.w_mean + rng.standard_normal((chains, Sw.shape[0])) @ Sw.T
        v = model.v_mean + rng.standard_normal((chains, Sv.shape[0])) @ Sv.T
        if k == steps:
            return e @ C.T + v @ model.F_g.T
        e = e @ A.T + w @ model.E_g.T - v @ (L @ model.F_g).T


@pytest.mark.parametrize("case", ["manipulator", "vehicle", "random"])
def test_monte_carlo_covariance_of_rg(case, manipulator, vehicle, make_random_model):
    rng = np.random.default_rng(31)
    if case == "random":
        model = make_random_model(np.random.default_rng(32), 3, 2, rho=0.8, means=True)
    else:
        model = (manipulator if case == "manipulator" else vehicle).model
    rho = model.spectral_radius
    steps = int(np.ceil(np.log(1e-12) / np.log(rho)))    # rho^steps < 1e-12: stationary
    n = 10_000
    r = simulate_rg(model, rng, n, steps)
    g = steady_state(model)
    sd = np.sqrt(np.diag(g.Q))
    # sample mean: standard error sd / sqrt(n); allow 5 standard errors
    assert np.all(np.abs(r.mean(axis=0) - g.mu) <= 5 * sd / np.sqrt(n))
    # sample covariance: standard error of S_ij <= sqrt(2 / n) sd_i sd_j = 0.014 sd_i sd_j
    S = np.cov(r, rowvar=False).reshape(model.n_y, model.n_y)
    assert np.all(np.abs(S - g.Q) <= 0.06 * np.outer(sd, sd))
    # ... and the test can fail: a covariance 15 % too large is rejected
    assert not np.all(np.abs(S - 1.15 * g.Q) <= 0.06 * np.outer(sd, sd))


def _gaussian_samples(rng, mu, Q, n):
    lam, V = np.linalg.eigh(Q)
    lam = np.clip(lam, 0.0, None)
    return mu + (rng.standard_normal((n, len(mu))) * np.sqrt(lam)) @ V.T


def _coverage(rng, Z, mu, Q, n=200_000):
    x = _gaussian_samples(rng, mu, Q, n)
    k = int(np.count_nonzero(Z.contains(x)))
    return k, n


@pytest.mark.parametrize("method", ["paper", "exact-box"])
@pytest.mark.parametrize("case", ["manipulator", "vehicle", "random3"])
def test_confidence_zonotope_probability(method, case, manipulator, vehicle, make_random_model):
    rng = np.random.default_rng(41)
    if case == "random3":
        model = make_random_model(np.random.default_rng(42), 4, 3, means=True)
    else:
        model = (manipulator if case == "manipulator" else vehicle).model
    g = steady_state(model)
    conf = confidence_zonotope(g.mu, g.Q, ALPHA, method)
    assert conf.rank == model.n_y and conf.method == method
    np.testing.assert_allclose(conf.set.center, g.mu, rtol=0, atol=0)
    if method == "exact-box":
        assert conf.probability == pytest.approx(1 - ALPHA, abs=1e-12)
    else:
        assert conf.probability > 1 - ALPHA + 1e-3
        assert conf.radius == pytest.approx(np.sqrt(stats.chi2.ppf(1 - ALPHA, model.n_y)), rel=1e-12)
    # generators: H H^T = c^2 Q (the box around the ellipsoid in the eigenbasis of Q)
    H = conf.set.generators
    np.testing.assert_allclose(H @ H.T, conf.radius ** 2 * g.Q, rtol=1e-9, atol=1e-14 * np.abs(g.Q).max())
    k, n = _coverage(rng, conf.set, g.mu, g.Q)
    lo, hi = clopper_pearson(k, n)
    assert lo <= conf.probability <= hi, (k / n, conf.probability)
    # negative control: generators scaled by 0.8 cover clearly less than 1 - alpha
    small = Zonotope(g.mu, 0.8 * H)
    k, n = _coverage(rng, small, g.mu, g.Q)
    lo, hi = clopper_pearson(k, n)
    assert hi < 1 - ALPHA


def test_radius_formulas():
    # exact box: (2 Phi(c) - 1)^r = 1 - alpha
    for r in (1, 2, 3, 5):
        c = confidence_radius(ALPHA, r, 5, "exact-box")
        assert (2 * stats.norm.cdf(c) - 1) ** r == pytest.approx(1 - ALPHA, abs=1e-12)
    # paper in R^2: chi2_2 quantile is -2 ln(alpha)
    assert confidence_radius(ALPHA, 2, 2, "paper") == pytest.approx(np.sqrt(-2 * np.log(ALPHA)), rel=1e-12)
    with pytest.raises(ValueError, match="confidence_set must be one of paper, exact-box"):
        confidence_radius(ALPHA, 2, 2, "ellipsoid")


def semidefinite_model():
    """Q of rank 1: F_g has a zero row and the second output never sees the
    Gaussian noise.  A_cl = diag(0.5, 0.6), C = I, L = diag(0.3, 0.2),
    E_g = F_g = e_1: Phi = diag(gamma / (1 - 0.25), 0) with
    gamma = E_g^2 Q_w + 0.3^2 Q_v, and Q = diag(Phi_11 + Q_v, 0)."""
    L = np.diag([0.3, 0.2])
    return make_model(
        A=np.diag([0.5, 0.6]) + L, C=np.eye(2), L=L,
        E_z=np.eye(2), F_z=np.eye(2), W_z=Zonotope.box([0.01, 0.02]), V_z=Zonotope.box([0.01, 0.01]),
        E_g=[[1.0], [0.0]], F_g=[[1.0], [0.0]], Q_w=[[0.01]], Q_v=[[0.02]],
        G=np.eye(2), P=np.eye(2),
    )


@pytest.mark.parametrize("method", ["paper", "exact-box"])
def test_semidefinite_Q(method):
    model = semidefinite_model()
    g = steady_state(model)
    gamma = 0.01 + 0.09 * 0.02
    np.testing.assert_allclose(g.Q, np.diag([gamma / 0.75 + 0.02, 0.0]), rtol=1e-12, atol=1e-15)
    conf = confidence_zonotope(g.mu, g.Q, ALPHA, method)
    assert conf.rank == 1
    assert conf.set.generators.shape == (2, 1)
    assert np.all(np.isfinite(conf.set.generators)) and np.isfinite(conf.probability)
    if method == "exact-box":
        assert conf.radius == pytest.approx(stats.norm.ppf(1 - ALPHA / 2), rel=1e-12)
        assert conf.probability == pytest.approx(1 - ALPHA, abs=1e-12)
    else:   # the radius uses chi2 with n_y = 2 degrees of freedom, so P > 1 - alpha
        assert conf.radius == pytest.approx(np.sqrt(stats.chi2.ppf(1 - ALPHA, 2)), rel=1e-12)
        assert conf.probability > 1 - ALPHA
    k, n = _coverage(np.random.default_rng(51), conf.set, g.mu, g.Q, 100_000)
    lo, hi = clopper_pearson(k, n)
    assert lo <= conf.probability <= hi
    an = analyse(model, ALPHA, method)
    assert an.confidence.rank == 1
    for f in an.faults:
        assert np.isfinite(f.mdf) and f.mdf > 0
        assert f.mdf_facets == pytest.approx(f.mdf_lp, rel=1e-6)
    assert np.all(np.isfinite(an.R.generators))
