"""Numerical coverage P(x + r_g in R): closed forms, gradients, seeded Monte Carlo,
the worst vertex of R_z."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from fdsim.analysis.coverage import GaussianPolytope, coverage, min_vertex_coverage
from fdsim.errors import FdsimError
from fdsim.sets.zonotope import Zonotope


def clopper_pearson(k: int, n: int, level: float = 0.999) -> tuple[float, float]:
    a = 1.0 - level
    lo = stats.beta.ppf(a / 2, k, n - k + 1) if k > 0 else 0.0
    hi = stats.beta.ppf(1 - a / 2, k + 1, n - k) if k < n else 1.0
    return float(lo), float(hi)


def _gaussian(n: int, seed: int):
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, n))
    return rng.standard_normal(n) * 0.3, M @ M.T + 0.3 * np.eye(n)


def _eigen_box(mu, Q, centre, half):
    """A box aligned with the eigenbasis of Q, and its closed-form coverage."""
    lam, V = np.linalg.eigh(Q)
    R = Zonotope(centre, V * half)
    sd = np.sqrt(lam)

    def exact(x):
        t = V.T @ (centre - mu - x)               # box centre relative to x + mu, eigen coordinates
        return float(np.prod(stats.norm.cdf((t + half) / sd) - stats.norm.cdf((t - half) / sd)))
    return R, exact


@pytest.mark.parametrize("n", [1, 2, 3])
def test_eigenbasis_box_is_a_product_of_erf(n):
    mu, Q = _gaussian(n, 3 + n)
    centre = np.linspace(-0.2, 0.4, n)
    half = np.linspace(1.1, 2.3, n)
    R, exact = _eigen_box(mu, Q, centre, half)
    X = np.array([np.zeros(n), np.full(n, 0.7), np.linspace(3.0, -1.0, n), np.full(n, 6.0)])
    cv = coverage(R, mu, Q, X)
    ref = np.array([exact(x) for x in X])
    assert np.all(np.abs(cv.value - ref) <= cv.error), (cv.value, ref, cv.error)
    if n <= 2:
        assert cv.method == ("erf" if n == 1 else "owens-t")
        assert np.all(cv.error < 1e-12)
        np.testing.assert_allclose(cv.value, ref, rtol=0, atol=1e-13)
    else:
        assert cv.method == "rqmc" and np.all(cv.error < 5e-3)


def test_planar_gradient_matches_finite_differences():
    mu, Q = _gaussian(2, 11)
    R = Zonotope([0.2, -0.1], [[1.0, 0.4, -0.3, 0.2], [0.1, 0.8, 0.5, -0.6]])
    gp = GaussianPolytope.prepare(R, mu, Q)
    X = np.array([[0.0, 0.0], [1.5, -0.4], [-2.0, 2.5]])      # inside, near the edge, outside
    g = gp.coverage(X, gradient=True).gradient
    h = 1e-6
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        fd = (gp.coverage(X + e).value - gp.coverage(X - e).value) / (2 * h)
        np.testing.assert_allclose(g[:, i], fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("n", [2, 3])
def test_coverage_against_seeded_monte_carlo(n):
    rng = np.random.default_rng(100 + n)
    mu, Q = _gaussian(n, 7 * n)
    H = rng.standard_normal((n, 7)) * 0.6
    R = Zonotope(rng.standard_normal(n) * 0.2, H)
    X = np.vstack([np.zeros(n), R.support_point(np.ones(n)) - R.center, rng.standard_normal(n) * 2.0])
    cv = coverage(R, mu, Q, X)
    lam, V = np.linalg.eigh(Q)
    N = 200_000
    for x, value, err in zip(X, cv.value, cv.error):
        r = mu + (rng.standard_normal((N, n)) * np.sqrt(lam)) @ V.T
        k = int(np.count_nonzero(R.contains(x + r)))
        lo, hi = clopper_pearson(k, N)
        assert lo - err <= value <= hi + err, (k / N, value, err)


def test_monte_carlo_check_can_fail():
    """Negative control: a 2 % larger set is outside the Monte Carlo interval."""
    mu, Q = _gaussian(2, 14)
    R = Zonotope([0.0, 0.0], [[1.0, 0.3], [0.2, 0.9]])
    rng = np.random.default_rng(5)
    N = 200_000
    lam, V = np.linalg.eigh(Q)
    r = mu + (rng.standard_normal((N, 2)) * np.sqrt(lam)) @ V.T
    lo, hi = clopper_pearson(int(np.count_nonzero(R.contains(r))), N)
    wrong = coverage(R * 1.02, mu, Q, np.zeros(2)).value[0]
    assert not lo <= wrong <= hi


def test_thin_generators_dropped_within_the_stated_error():
    mu, Q = _gaussian(2, 21)
    rng = np.random.default_rng(2)
    thin = rng.standard_normal((2, 200)) * 1e-13
    R = Zonotope([0.1, 0.0], np.hstack([[[1.0, 0.2], [0.3, 1.1]], thin]))
    X = np.array([[0.0, 0.0], [1.0, 1.0]])
    full = coverage(R, mu, Q, X, reduce_atol=0.0)
    red = GaussianPolytope.prepare(R, mu, Q)
    assert red.generators.shape[1] < 202 and red.reduce_error > 0
    cv = red.coverage(X)
    assert np.all(np.abs(cv.value - full.value) <= cv.error + full.error)


def test_singular_covariance_is_refused():
    R = Zonotope.box([1.0, 1.0])
    with pytest.raises(FdsimError, match="positive definite residual covariance Q"):
        coverage(R, np.zeros(2), np.diag([1.0, 0.0]), np.zeros(2))


def test_planar_worst_vertex_is_the_minimum_over_every_vertex(manip_analysis, vehicle_analysis):
    for an in (vehicle_analysis, manip_analysis):
        g = an.gaussian
        gp = GaussianPolytope.prepare(an.R, g.mu, g.Q)
        w = min_vertex_coverage(an.R_z, gp)
        V = an.R_z.vertices_2d()
        if V.shape[0] > 400:          # every vertex of the manipulator costs seconds: a seeded subset plus its neighbours
            i = int(np.argmin(np.linalg.norm(V - w.point, axis=1)))
            idx = np.unique(np.r_[np.random.default_rng(0).choice(V.shape[0], 300, replace=False),
                                  np.arange(i - 20, i + 21) % V.shape[0]])
            V = V[idx]
        every = gp.coverage(V)
        assert w.method == "exhaustive"
        assert w.coverage - w.error <= every.value.min() + every.error.max()
        assert np.all(every.value + every.error >= w.coverage - w.error)


def test_local_search_in_three_dimensions_is_no_worse_than_random_directions(make_random_model):
    from fdsim.analysis import analyse
    model = make_random_model(np.random.default_rng(8), 3, 3, rho=0.2)
    an = analyse(model, 0.05, mrpi_rtol=1e-3)
    g = an.gaussian
    gp = GaussianPolytope.prepare(an.R, g.mu, g.Q, rqmc_points=64, repeats=4)
    w = min_vertex_coverage(an.R_z, gp, n_random=16)
    rng = np.random.default_rng(12345)
    D = rng.standard_normal((16, 3))
    V = an.R_z.center + np.where(D @ an.R_z.generators >= 0, 1.0, -1.0) @ an.R_z.generators.T
    assert w.method == "local-search"
    assert w.coverage <= gp.coverage(V).value.min() + 1e-15
    assert an.R_z.contains(w.point)


def test_planar_values_do_not_depend_on_the_points_evaluated_with_them():
    # The planar method evaluates its points in chunks (to bound its memory; a chunk of points
    # all inside R takes the one-turn formula): every point's value is that of the point alone
    # within the two stated errors, across chunk edges, and so is its gradient, to rounding.
    from fdsim.analysis import coverage as cov

    rng = np.random.default_rng(5)
    R = Zonotope(np.zeros(2), 0.1 * rng.standard_normal((2, 40)))
    gp = GaussianPolytope.prepare(R, np.zeros(2), np.array([[2.0, 0.3], [0.3, 1.0]]))
    X = rng.standard_normal((3 * cov._POINT_CHUNK + 5, 2)) * 2
    whole = gp.coverage(X, gradient=True)
    alone = [gp.coverage(x, gradient=True) for x in X]
    v_alone, e_alone = np.array([a.value[0] for a in alone]), np.array([a.error[0] for a in alone])
    assert np.all(np.abs(whole.value - v_alone) <= whole.error + e_alone)
    assert whole.error.max() < 1e-11 and e_alone.max() < 1e-11
    assert whole.value.min() < 0.1 and whole.value.max() > 0.9       # points far from R and near its centre
    assert np.allclose(whole.gradient, np.vstack([a.gradient for a in alone]), rtol=1e-9, atol=1e-15)
    assert np.abs(whole.gradient).max() > 1e-3                # something to compare


def _shifted(R, mu, Q, sign=1.0):
    """``R`` moved off ``c_z + mu`` by a third of its extent: the coverage is no longer mirror-symmetric."""
    shift = sign * np.abs(R.generators).sum(axis=1) / 3.0
    return GaussianPolytope.prepare(Zonotope(R.center + shift, R.generators), mu, Q)


def test_the_coverage_at_a_vertex_equals_that_at_its_mirror(manip_analysis, vehicle_analysis):
    # R = R_z ⊕ R_g is centred at c_z + mu, so P(x + r_g in R) = P(2 c_z - x + r_g in R).
    from fdsim.analysis.coverage import _mirror_centre

    for an in (vehicle_analysis, manip_analysis):
        g = an.gaussian
        gp = GaussianPolytope.prepare(an.R, g.mu, g.Q)
        V = an.R_z.vertices_2d()
        V = V[::max(1, V.shape[0] // 200)]
        a, b = gp.coverage(V), gp.coverage(2.0 * an.R_z.center - V)
        assert np.all(np.abs(a.value - b.value) <= a.error + b.error)
        assert _mirror_centre(gp, an.R_z.compact()) is not None
        # Negative control: off centre, the two differ and the symmetry is not assumed.
        off = _shifted(an.R, g.mu, g.Q)
        a, b = off.coverage(V), off.coverage(2.0 * an.R_z.center - V)
        assert np.abs(a.value - b.value).max() > 1e-3
        assert _mirror_centre(off, an.R_z.compact()) is None


def test_the_half_polygon_search_is_the_whole_polygons(manip_analysis, vehicle_analysis, monkeypatch):
    from fdsim.analysis import coverage as cov

    for an in (vehicle_analysis, manip_analysis):
        g = an.gaussian
        gp = GaussianPolytope.prepare(an.R, g.mu, g.Q)
        half = min_vertex_coverage(an.R_z, gp)
        with monkeypatch.context() as m:
            m.setattr(cov, "_mirror_centre", lambda gp, Rz: None)
            whole = min_vertex_coverage(an.R_z, gp)
        assert abs(half.coverage - whole.coverage) <= half.error + whole.error
        # Half the vertices screened, each standing for itself and its mirror image.
        assert abs(2 * half.screened - whole.screened) <= 2
        assert half.evaluated < whole.evaluated
        # The same vertex, or its mirror image, with the same (or the opposite) support direction.
        c = an.R_z.center
        same = np.allclose(half.point, whole.point, atol=1e-9)
        mirror = np.allclose(half.point, 2.0 * c - whole.point, atol=1e-9)
        assert same or mirror
        assert np.allclose(half.direction, whole.direction if same else -whole.direction, atol=1e-9)


def test_off_centre_sets_are_searched_whole(vehicle_analysis, monkeypatch):
    # Off centre, the search takes every vertex; assuming the symmetry there would miss the
    # lowest vertex (the negative control: the check that decides it matters).
    from fdsim.analysis import coverage as cov

    an = vehicle_analysis
    g = an.gaussian
    V = an.R_z.vertices_2d()
    missed = []
    for sign in (1.0, -1.0):            # the lowest vertex is in one half or the other
        off = _shifted(an.R, g.mu, g.Q, sign)
        every = off.coverage(V)
        w = min_vertex_coverage(an.R_z, off)
        assert abs(w.coverage - every.value.min()) <= w.error + every.error.max()
        q = off.W @ an.R_z.center
        with monkeypatch.context() as m:
            m.setattr(cov, "_mirror_centre", lambda gp, Rz: q)
            wrong = min_vertex_coverage(an.R_z, off)
        missed.append(wrong.coverage - wrong.error > every.value.min() + every.error.max())
    assert any(missed)


@pytest.mark.parametrize("seed", range(4))
def test_a_decimated_chain_keeps_its_ends_and_every_dropped_vertex_is_near_its_chord(seed):
    from fdsim.analysis.coverage import _zonotope_polygon, decimate_polygon

    rng = np.random.default_rng(seed)
    V = _zonotope_polygon(np.zeros(2), rng.standard_normal((2, 60)))
    chain = V[: V.shape[0] // 2 + 1]
    delta = 0.05
    keep = decimate_polygon(chain, delta, closed=False)
    assert keep[0] == 0 and keep[-1] == chain.shape[0] - 1 and np.all(np.diff(keep) > 0)
    assert keep.size < chain.shape[0]                       # something was dropped
    for a, b in zip(keep[:-1], keep[1:]):
        d = chain[b] - chain[a]
        mid = chain[a + 1:b] - chain[a]
        dist = np.abs(d[0] * mid[:, 1] - d[1] * mid[:, 0]) / np.hypot(d[0], d[1])
        assert dist.size == 0 or dist.max() <= delta
    # Closed, the same polygon wraps round to its first vertex.
    closed = decimate_polygon(V, delta)
    assert closed[0] == 0 and closed[-1] < V.shape[0]


@pytest.mark.parametrize("seed", range(3))
def test_the_symmetric_decimation_is_a_decimation_and_symmetric(seed):
    # The polygon searched in the plane when the coverage is mirror-symmetric: its second
    # half is the mirror image of its first, it is convex and counter-clockwise, and every
    # vertex of the zonotope is within delta of it (the stated error of the search).
    from fdsim.analysis.coverage import _decimated, _zonotope_polygon

    rng = np.random.default_rng(seed)
    c = rng.standard_normal(2)
    Vw = _zonotope_polygon(c, rng.standard_normal((2, 80)))
    delta = 0.02
    Z, half = _decimated(Vw, c, delta)
    assert Z.shape[0] == 2 * half and half < Vw.shape[0] // 2
    np.testing.assert_allclose(Z[half:], 2.0 * c - Z[:half], atol=1e-12)
    e = np.roll(Z, -1, axis=0) - Z
    f = np.roll(e, -1, axis=0)                          # the next edge
    assert np.all(e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0] > 0)   # CCW, convex
    # Every vertex of Vw is inside Z grown by delta: its signed distance to each edge line.
    nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
    outside = np.einsum("vzk,zk->vz", Vw[:, None, :] - Z[None, :, :], nrm)
    assert outside.max() <= delta + 1e-12
    assert outside.max() > 0.1 * delta                  # the decimation dropped something
    # Without the symmetry, the whole polygon is decimated and searched.
    Z2, n2 = _decimated(Vw, None, delta)
    assert n2 == Z2.shape[0]
