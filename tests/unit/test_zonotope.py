"""Tests of fdsim.zonotope.

Layers: hand-computed examples, cross-checks between the H-representation and
the LP zonotope norm on random data, flat and degenerate sets, compaction and
reduction, set operations through support-function identities, planar
vertices, immutability, error handling and performance.
"""

import math
import pickle

import numpy as np
import pytest

from fdsim import tolerances
from fdsim.errors import (FdsimError, ScenarioError, ShapeError,
                          TooManyFacetsError)
from fdsim.sets.zonotope import Zonotope, nx_cross


def unit_rows(rng, k, n):
    D = rng.normal(size=(k, n))
    return D / np.linalg.norm(D, axis=1, keepdims=True)


def random_zonotope(rng, n, m):
    return Zonotope(rng.normal(size=n), rng.normal(size=(n, m)))


def sorted_rows(A, b):
    """Rows of [A | b] rounded and sorted, for order-free comparison."""
    M = np.round(np.column_stack([A, b]), 12) + 0.0
    return M[np.lexsort(M.T[::-1])]


def assert_same_hrep(A, b, A_expected, b_expected):
    np.testing.assert_allclose(sorted_rows(A, b),
                               sorted_rows(np.asarray(A_expected, float),
                                           np.asarray(b_expected, float)),
                               atol=1e-12)


def cyclic_equal(V, W):
    """Whether V is a cyclic rotation of W (same orientation)."""
    if V.shape != W.shape:
        return False
    return any(np.allclose(np.roll(V, s, axis=0), W, atol=1e-12)
               for s in range(V.shape[0]))


# ---------------------------------------------------------------------------
# hand-computed examples
# ---------------------------------------------------------------------------
class TestHandComputed:
    def test_interval_halfspaces(self):
        z = Zonotope([1.0], [[2.0, 0.5]])
        A, b = z.halfspaces()
        assert_same_hrep(A, b, [[1.0], [-1.0]], [3.5, 1.5])

    def test_interval_contains(self):
        z = Zonotope([1.0], [[2.0, 0.5]])
        np.testing.assert_array_equal(
            z.contains([[3.5], [-1.5], [3.51], [-1.51], [0.0]]),
            [True, True, False, False, True])

    def test_unit_square_facets_and_membership(self):
        sq = Zonotope(np.zeros(2), np.eye(2))
        A, b = sq.halfspaces()
        assert A.shape == (4, 2)
        assert_same_hrep(A, b, [[1, 0], [-1, 0], [0, 1], [0, -1]], [1] * 4)
        for method in ("halfspace", "lp", "auto"):
            assert sq.contains([0.99, 0.5], method=method) is True
            assert sq.contains([1.01, 0.0], method=method) is False

    def test_parallelogram_vertices(self):
        # g1 = (1, 0), g2 = (1, 1): vertices c +- g1 +- g2, counter-clockwise
        # from the lowest one: (-2,-1) -> (0,-1) -> (2,1) -> (0,1).
        z = Zonotope(np.zeros(2), [[1.0, 1.0], [0.0, 1.0]])
        expected = np.array([[-2.0, -1.0], [0.0, -1.0],
                             [2.0, 1.0], [0.0, 1.0]])
        assert cyclic_equal(z.vertices_2d(), expected)

    def test_parallelogram_halfspaces(self):
        # normal of g1 = (0, 1): offset |0| + |1| = 1;
        # normal of g2 = (1, -1)/sqrt2: offset (|1| + |0|)/sqrt2.
        z = Zonotope(np.zeros(2), [[1.0, 1.0], [0.0, 1.0]])
        A, b = z.halfspaces()
        r = 1 / math.sqrt(2)
        assert_same_hrep(A, b, [[0, 1], [0, -1], [r, -r], [-r, r]],
                         [1, 1, r, r])

    def test_support_by_hand(self):
        z = Zonotope([1.0, 2.0], [[1.0, 1.0], [0.0, 1.0]])
        D = [[1, 0], [0, 1], [1, -1], [-1, -1], [2, 0]]
        np.testing.assert_allclose(z.support(D), [3, 3, 0, 0, 6])
        assert z.support([1.0, 0.0]) == pytest.approx(3.0)
        assert isinstance(z.support([1.0, 0.0]), float)
        np.testing.assert_allclose(z.support_point([1.0, 0.0]), [3.0, 3.0])
        # H^T d = (-1, 1): c - g1 + g2
        np.testing.assert_allclose(z.support_point([-1.0, 2.0]), [1.0, 3.0])
        # H^T d = (-1, 0): coefficient 0 for g2, still a maximiser
        x = z.support_point([-1.0, 1.0])
        np.testing.assert_allclose(x, [0.0, 2.0])
        assert np.dot([-1.0, 1.0], x) == pytest.approx(z.support([-1.0, 1.0]))
        np.testing.assert_allclose(z.support_point([[1, 0], [-1, 2]]),
                                   [[3, 3], [1, 3]])

    def test_interval_hull_by_hand(self):
        z = Zonotope([1.0, 2.0], [[1.0, -1.0], [0.0, 3.0]])
        lo, hi = z.interval_hull()
        np.testing.assert_allclose(lo, [-1.0, -1.0])
        np.testing.assert_allclose(hi, [3.0, 5.0])

    def test_cube_3d(self):
        cube = Zonotope(np.zeros(3), np.eye(3))
        A, b = cube.halfspaces()
        assert_same_hrep(A, b, np.vstack([np.eye(3), -np.eye(3)]), [1] * 6)
        pts = [[1, 1, 1], [-1, 0.5, 0], [1 + 1e-6, 0, 0], [0, 0, -1.1]]
        expected = [True, True, False, False]
        for method in ("halfspace", "lp"):
            np.testing.assert_array_equal(cube.contains(pts, method=method),
                                          expected)

    def test_coplanar_generators_3d_dedup(self):
        # e1, e2, e1+e2 are coplanar: the three choices among them all give
        # the normal e3, which must appear once (as +-e3).  With e3 the other
        # normals are e2, e1 and (1, -1, 0)/sqrt2: 4 pairs, 8 rows.
        z = Zonotope(np.zeros(3), [[1, 0, 1, 0], [0, 1, 1, 0], [0, 0, 0, 1]])
        A, b = z.halfspaces()
        r = 1 / math.sqrt(2)
        N = np.array([[0, 0, 1], [0, 1, 0], [1, 0, 0], [r, -r, 0]])
        assert_same_hrep(A, b, np.vstack([N, -N]),
                         [1, 2, 2, 2 * r, 1, 2, 2, 2 * r])

    def test_degenerate_combinations_skipped_4d(self):
        # e1, e2, e1+e2 are coplanar, so the triple of them has a zero cross
        # product and must be skipped.  Distinct hyperplanes: span{e1,e2,e3}
        # and span{e1,e2,e4} (normals e4, e3) and span{a, e3, e4} for a in
        # {e1, e2, e1+e2} (normals e2, e1, (1,-1,0,0)/sqrt2): 10 rows.
        H = np.array([[1, 0, 1, 0, 0], [0, 1, 1, 0, 0],
                      [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]], dtype=float)
        z = Zonotope(np.zeros(4), H)
        A, b = z.halfspaces()
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(b))
        r = 1 / math.sqrt(2)
        N = np.array([[0, 0, 0, 1], [0, 0, 1, 0], [0, 1, 0, 0],
                      [1, 0, 0, 0], [r, -r, 0, 0]])
        assert_same_hrep(A, b, np.vstack([N, -N]),
                         [1, 1, 2, 2, 2 * r] * 2)

    def test_halfspaces_compact_first(self):
        g, h = np.array([1.0, 2.0]), np.array([-1.0, 1.0])
        z = Zonotope([0.5, 0.0], np.column_stack([g, np.zeros(2), -2 * g, h]))
        A, b = z.halfspaces()
        assert A.shape == (4, 2)
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(b))
        np.testing.assert_allclose(b, z.support(A), rtol=1e-12)

    def test_nx_cross_by_hand(self):
        np.testing.assert_allclose(nx_cross([[1, 0], [0, 1], [0, 0]]),
                                   [0, 0, 1])
        # 2-D: nX([a; b]) = [b, -a]
        np.testing.assert_allclose(nx_cross([[3.0], [4.0]]), [4.0, -3.0])
        # 1-D: the product of no vectors
        np.testing.assert_allclose(nx_cross(np.zeros((1, 0))), [1.0])

    def test_nx_cross_laplace_and_stack(self):
        rng = np.random.default_rng(0)
        for n in (2, 3, 4, 5):
            H = rng.normal(size=(7, n, n - 1))
            v = rng.normal(size=(7, n))
            X = nx_cross(H)
            assert X.shape == (7, n)
            dets = np.linalg.det(np.concatenate([v[:, :, None], H], axis=2))
            np.testing.assert_allclose(np.einsum("ki,ki->k", v, X), dets,
                                       atol=1e-10)
            np.testing.assert_allclose(np.einsum("kij,ki->kj", H, X), 0,
                                       atol=1e-10)
            np.testing.assert_allclose(nx_cross(H[3]), X[3])

    def test_nx_cross_bad_shape(self):
        with pytest.raises(ShapeError):
            nx_cross(np.zeros((3, 3)))


# ---------------------------------------------------------------------------
# H-representation against the LP norm on random data
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_halfspace_membership_agrees_with_lp(n):
    rng = np.random.default_rng(100 + n)
    for m in (n, n + 3):
        z = random_zonotope(rng, n, m)
        A, b = z.halfspaces()
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(b))
        np.testing.assert_allclose(np.linalg.norm(A, axis=1), 1.0)
        rays = unit_rows(rng, 40, n)
        # boundary point along each ray from the centre, via the LP norm
        boundary = z.center + rays / z.norm(z.center + rays)[:, None]
        # the LP boundary lies on the H-representation boundary
        np.testing.assert_allclose((boundary @ A.T - b).max(axis=1), 0,
                                   atol=1e-9)
        inner = z.center + (1 - 1e-3) * (boundary - z.center)
        outer = z.center + (1 + 1e-3) * (boundary - z.center)
        pts = np.vstack([inner, outer])
        expected = np.r_[np.ones(40, bool), np.zeros(40, bool)]
        np.testing.assert_array_equal(z.contains(pts, method="halfspace"),
                                      expected)
        np.testing.assert_array_equal(z.contains(pts, method="lp"), expected)
        np.testing.assert_array_equal(z.contains(pts), expected)
        # uniform points of the interval hull: both methods agree
        lo, hi = z.interval_hull()
        cloud = lo + (hi - lo) * rng.random((200, n))
        np.testing.assert_array_equal(z.contains(cloud, method="halfspace"),
                                      z.contains(cloud, method="lp"))


@pytest.mark.parametrize("n", [2, 3, 4])
def test_random_combinations_of_generators_are_inside(n):
    rng = np.random.default_rng(7 + n)
    z = random_zonotope(rng, n, n + 2)
    xi = rng.uniform(-1, 1, size=(100, n + 2))
    xi[:20] = np.sign(xi[:20])          # vertices c + H sign(.)
    pts = z.center + xi @ z.generators.T
    assert z.contains(pts, method="halfspace").all()
    assert z.contains(pts, method="lp").all()
    np.testing.assert_array_less(z.norm(pts), 1 + 1e-9)


def test_norm_scaling_and_special_values():
    rng = np.random.default_rng(3)
    z = Zonotope(np.zeros(3), rng.normal(size=(3, 5)))
    d = unit_rows(rng, 10, 3)
    nd = z.norm(d)
    # gauge is positively homogeneous: norm(t d) = t norm(d)
    np.testing.assert_allclose(z.norm(2.5 * d), 2.5 * nd, rtol=1e-9)
    # 1 / norm(d) is the distance to the boundary: d / norm(d) is on it
    A, b = z.halfspaces()
    np.testing.assert_allclose((d / nd[:, None] @ A.T - b).max(axis=1), 0,
                               atol=1e-9)
    assert z.norm(np.zeros(3)) == 0.0
    assert isinstance(z.norm(d[0]), float)
    # for the box the zonotope norm is the scaled infinity norm
    box = Zonotope.box([1.0, 2.0], center=[1.0, 1.0])
    np.testing.assert_allclose(box.norm([[2.0, 1.0], [1.0, -3.0], [1.5, 2]]),
                               [1.0, 2.0, 0.5])


# ---------------------------------------------------------------------------
# flat and degenerate zonotopes
# ---------------------------------------------------------------------------
class TestFlat:
    def test_segment_in_plane(self):
        z = Zonotope([1.0, 1.0], [[1.0], [1.0]])
        A, b = z.halfspaces()
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(b))
        np.testing.assert_allclose(np.linalg.norm(A, axis=1), 1.0)
        inside = [[1, 1], [2, 2], [0, 0], [1.5, 1.5]]
        outside = [[1 + 1e-3, 1 - 1e-3], [2.01, 2.01], [-0.01, -0.01], [1, 2]]
        for method in ("halfspace", "lp"):
            assert z.contains(inside, method=method).all()
            assert not z.contains(outside, method=method).any()
        assert z.norm([1.0, 2.0]) == np.inf
        assert z.norm([2.0, 2.0]) == pytest.approx(1.0)

    def test_planar_zonotope_in_3d(self):
        rng = np.random.default_rng(11)
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        H0 = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
        c = np.array([1.0, 2.0, 3.0])
        z = Zonotope(c, R @ H0)
        normal = R[:, 2]
        A, b = z.halfspaces()
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(b))
        np.testing.assert_allclose(np.linalg.norm(A, axis=1), 1.0)
        H = z.generators
        tips = np.vstack([c, c + H.T, c - H.T, c + H.sum(axis=1)])
        combos = c + rng.uniform(-1, 1, size=(50, 3)) @ H.T
        off = np.vstack([combos[:10] + 1e-3 * normal,
                         combos[10:20] - 1e-3 * normal,
                         c + 1.01 * H.sum(axis=1)])
        for method in ("halfspace", "lp"):
            assert z.contains(tips, method=method).all()
            assert z.contains(combos, method=method).all()
            assert not z.contains(off, method=method).any()
        assert np.all(z.norm(off[:20]) == np.inf)

    def test_point_zonotope(self):
        p = Zonotope.point([1.0, 2.0])
        assert p.n_generators == 0
        A, b = p.halfspaces()
        assert A.shape == (4, 2)
        assert_same_hrep(A, b, [[1, 0], [-1, 0], [0, 1], [0, -1]],
                         [1, -1, 2, -2])
        for method in ("halfspace", "lp"):
            assert p.contains([1.0, 2.0], method=method)
            assert not p.contains([1.0, 2.0 + 1e-6], method=method)
        assert p.norm([1.0, 2.0]) == 0.0
        assert p.norm([1.0, 3.0]) == np.inf
        np.testing.assert_allclose(p.vertices_2d(), [[1.0, 2.0]])

    def test_zero_generators_only(self):
        z = Zonotope([0.0, 0.0, 0.0], np.zeros((3, 2)))
        A, b = z.halfspaces()
        assert A.shape == (6, 3) and np.all(np.isfinite(A))
        assert z.contains([0.0, 0.0, 0.0]) and not z.contains([0, 0, 1e-3])

    def test_segment_in_3d_and_interval(self):
        z = Zonotope([0.0, 0.0, 1.0], [[1.0, 2.0], [1.0, 2.0], [0.0, 0.0]])
        A, b = z.halfspaces()
        assert np.all(np.isfinite(A))
        assert z.contains([[3, 3, 1], [-3, -3, 1], [0, 0, 1]]).all()
        assert not z.contains([[3.1, 3.1, 1], [0, 0, 1.001], [1, 0, 1]]).any()


# ---------------------------------------------------------------------------
# compaction and reduction
# ---------------------------------------------------------------------------
class TestCompactReduce:
    def test_compact_merges_parallel_and_drops_zero(self):
        g = np.array([1.0, 2.0, -1.0])
        h = np.array([0.0, 1.0, 1.0])
        k = np.array([1.0, 0.0, 0.0])
        H = np.column_stack([g, -2 * g, np.zeros(3), h, 3 * h, k, 0.5 * g])
        z = Zonotope([1.0, 0.0, -1.0], H)
        zc = z.compact()
        assert zc.n_generators == 3
        # merged generators: +-3.5 g, 4 h, k (order of first occurrence)
        G = zc.generators
        np.testing.assert_allclose(np.abs(G[:, 0]), 3.5 * np.abs(g))
        np.testing.assert_allclose(np.abs(G[:, 1]), 4 * np.abs(h))
        np.testing.assert_allclose(np.abs(G[:, 2]), np.abs(k))
        D = unit_rows(np.random.default_rng(0), 200, 3)
        np.testing.assert_allclose(zc.support(D), z.support(D), rtol=1e-12)
        np.testing.assert_array_equal(zc.center, z.center)

    def test_compact_random_keeps_set(self):
        rng = np.random.default_rng(1)
        base = rng.normal(size=(4, 6))
        H = np.concatenate([base, -0.3 * base[:, :3], 2 * base[:, 4:],
                            rng.normal(size=(4, 5))], axis=1)
        z = Zonotope(rng.normal(size=4), H[:, rng.permutation(H.shape[1])])
        zc = z.compact()
        assert zc.n_generators == 11
        D = unit_rows(rng, 200, 4)
        np.testing.assert_allclose(zc.support(D), z.support(D), rtol=1e-12)

    def test_compact_one_dimensional_and_all_zero(self):
        z = Zonotope([0.0], [[1.0, -2.0, 0.5]])
        zc = z.compact()
        assert zc.n_generators == 1
        assert abs(zc.generators[0, 0]) == pytest.approx(3.5)
        zero = Zonotope([1.0, 2.0], np.zeros((2, 3)))
        assert zero.compact().n_generators == 0

    def test_reduce_is_outer_with_right_count(self):
        rng = np.random.default_rng(2)
        D = unit_rows(rng, 200, 3)
        z = random_zonotope(rng, 3, 20)
        for order, expected in ((1, 3), (2, 6), (3.5, 10)):
            zr = z.reduce(order)
            assert zr.n_generators == expected
            np.testing.assert_array_equal(zr.center, z.center)
            assert np.all(zr.support(D) >= z.support(D) - 1e-12)
        assert z.reduce(7) is z

    def test_reduce_girard_choice_by_hand(self):
        # criteria ||h||_1 - ||h||_inf: (1,0) -> 0, (0,1) -> 0, (1,1) -> 1,
        # (3,-2) -> 2.  Order 1.5 in R^2 keeps 3 - 2 = 1 generator: (3,-2);
        # the others are boxed into diag(2, 2).
        z = Zonotope(np.zeros(2), [[1, 0, 1, 3], [0, 1, 1, -2]])
        zr = z.reduce(1.5)
        np.testing.assert_allclose(zr.generators, [[3, 2, 0], [-2, 0, 2]])

    def test_reduce_rejects_small_order(self):
        z = Zonotope(np.zeros(2), np.eye(2))
        with pytest.raises(ScenarioError, match="order"):
            z.reduce(0.5)


# ---------------------------------------------------------------------------
# set operations
# ---------------------------------------------------------------------------
class TestOperations:
    @pytest.fixture
    def setup(self):
        rng = np.random.default_rng(5)
        return rng, random_zonotope(rng, 3, 4), random_zonotope(rng, 3, 2)

    def test_linear_map(self, setup):
        rng, z, _ = setup
        M = rng.normal(size=(2, 3))
        D = unit_rows(rng, 200, 2)
        mz = M @ z
        assert mz.dim == 2 and mz.n_generators == 4
        np.testing.assert_allclose(mz.support(D), z.support(D @ M),
                                   rtol=1e-12)
        mz_list = M.tolist() @ z
        np.testing.assert_allclose(mz_list.support(D), mz.support(D))

    def test_minkowski_sum(self, setup):
        rng, z, w = setup
        D = unit_rows(rng, 200, 3)
        s = z + w
        assert s.n_generators == 6
        np.testing.assert_allclose(s.support(D), z.support(D) + w.support(D),
                                   rtol=1e-12)
        np.testing.assert_allclose((z + (-w)).support(D),
                                   z.support(D) + w.support(-D), rtol=1e-12)

    def test_scaling(self, setup):
        rng, z, _ = setup
        D = unit_rows(rng, 200, 3)
        for s in (2.0, -0.5, np.float64(3.0), 0):
            for scaled in (s * z, z * s):
                np.testing.assert_allclose(scaled.support(D),
                                           z.support(s * D), atol=1e-12)
        np.testing.assert_allclose((2.0 * z).center, 2.0 * z.center)

    def test_translation_and_negation(self, setup):
        rng, z, _ = setup
        D = unit_rows(rng, 200, 3)
        v = np.array([1.0, -2.0, 0.5])
        expected = z.support(D) + D @ v
        for t in (z + v, v + z, z + v.tolist(), z - (-v)):
            np.testing.assert_allclose(t.support(D), expected, rtol=1e-12)
        np.testing.assert_allclose((-z).support(D), z.support(-D))
        np.testing.assert_allclose((v - z).support(D),
                                   z.support(-D) + D @ v, rtol=1e-12)
        np.testing.assert_array_equal((-z).generators, -z.generators)

    def test_translate_shares_read_only_generators(self, setup):
        # A translate holds its parent's generator array, not a copy (the MDF
        # sets of a long MDF-within-d table), and stays as immutable as it.
        _, z, _ = setup
        v = np.array([1.0, -2.0, 0.5])
        for t in (z + v, z - v, v + z):
            assert np.shares_memory(t.generators, z.generators)
            assert not t.generators.flags.writeable and not t.center.flags.writeable
            with pytest.raises(ValueError):
                t.generators[0, 0] = 1.0
        back = pickle.loads(pickle.dumps(z + v))
        np.testing.assert_array_equal(back.center, z.center + v)
        np.testing.assert_array_equal(back.generators, z.generators)
        for bad in (np.array([np.inf, 0.0, 0.0]), np.array([np.nan, 0.0, 0.0])):
            with pytest.raises(ScenarioError, match="center contains NaN or infinite"):
                z + bad
            with pytest.raises(ScenarioError, match="center contains NaN or infinite"):
                z - bad

    def test_minkowski_difference_rejected(self, setup):
        _, z, w = setup
        with pytest.raises(TypeError, match="Minkowski difference"):
            z - w

    def test_dimension_mismatch(self, setup):
        _, z, _ = setup
        with pytest.raises(ShapeError):
            z + Zonotope(np.zeros(2), np.eye(2))
        with pytest.raises(ShapeError):
            z + np.ones(2)
        with pytest.raises(ShapeError):
            np.ones((2, 2)) @ z
        with pytest.raises(TypeError):
            z * np.ones(3)
        with pytest.raises(TypeError):
            z + "abc"


# ---------------------------------------------------------------------------
# planar vertices
# ---------------------------------------------------------------------------
class TestVertices:
    def test_random_polygon(self):
        rng = np.random.default_rng(8)
        H = rng.normal(size=(2, 7))
        H = np.concatenate([H, -2 * H[:, :2], np.zeros((2, 1))], axis=1)
        z = Zonotope(rng.normal(size=2), H)
        V = z.vertices_2d()
        assert V.shape == (2 * z.compact().n_generators, 2) == (14, 2)
        np.testing.assert_allclose(z.norm(V), 1.0, atol=1e-9)
        E = np.roll(V, -1, axis=0) - V
        turn = E[:, 0] * np.roll(E, -1, axis=0)[:, 1] \
            - E[:, 1] * np.roll(E, -1, axis=0)[:, 0]
        assert np.all(turn > 0)             # convex, counter-clockwise
        # the support of the polygon equals the zonotope's
        D = unit_rows(rng, 200, 2)
        np.testing.assert_allclose((D @ V.T).max(axis=1), z.support(D),
                                   rtol=1e-12)

    def test_many_generators(self):
        rng = np.random.default_rng(9)
        z = random_zonotope(rng, 2, 500)
        V = z.vertices_2d()
        assert V.shape == (1000, 2)
        A, b = z.halfspaces()
        assert A.shape == (1000, 2)
        assert np.abs(V @ A.T - b).min(axis=0).max() < 1e-9
        assert (V @ A.T - b).max() < 1e-9

    def test_degenerate(self):
        seg = Zonotope([1.0, 1.0], [[1.0, -2.0], [0.5, -1.0]])
        V = seg.vertices_2d()
        assert V.shape == (2, 2)
        np.testing.assert_allclose(sorted(V.tolist()), [[-2, -0.5], [4, 2.5]])
        assert Zonotope.point([3.0, 4.0]).vertices_2d().shape == (1, 2)

    def test_wrong_dimension(self):
        with pytest.raises(ValueError, match="R\\^2"):
            Zonotope(np.zeros(3), np.eye(3)).vertices_2d()


# ---------------------------------------------------------------------------
# construction, immutability, errors
# ---------------------------------------------------------------------------
class TestConstruction:
    def test_immutability(self):
        c = np.array([1.0, 2.0])
        H = np.eye(2)
        z = Zonotope(c, H)
        with pytest.raises(ValueError):
            z.center[0] = 5.0
        with pytest.raises(ValueError):
            z.generators[0, 0] = 5.0
        with pytest.raises(AttributeError):
            z.center = np.zeros(2)
        c[0] = 100.0
        H[0, 0] = 100.0
        np.testing.assert_array_equal(z.center, [1.0, 2.0])
        np.testing.assert_array_equal(z.generators, np.eye(2))
        A, b = z.halfspaces()
        A[:] = 0.0                      # copies: the cache is unaffected
        assert z.contains([1.5, 2.5]) and not z.contains([3.0, 2.0])

    def test_pickle_round_trip(self):
        z = Zonotope([1.0, 2.0], [[1.0, 0.5], [0.0, 1.0]])
        z.halfspaces()
        y = pickle.loads(pickle.dumps(z))
        np.testing.assert_array_equal(y.generators, z.generators)
        with pytest.raises(ValueError):
            y.center[0] = 0.0

    def test_dtype_and_shapes(self):
        z = Zonotope([1, 2], [[1, 0, 3], [0, 1, 4]])
        assert z.center.dtype == np.float64
        assert z.generators.dtype == np.float64
        assert (z.dim, z.n_generators) == (2, 3)
        assert repr(z) == "Zonotope(dim=2, n_generators=3)"
        assert Zonotope([1.0, 2.0], np.zeros((2, 0))).n_generators == 0
        with pytest.raises(ShapeError):
            Zonotope([1.0, 2.0], np.eye(3))
        with pytest.raises(ShapeError):
            Zonotope([1.0, 2.0], [1.0, 2.0])
        with pytest.raises(ShapeError):
            Zonotope([], np.zeros((0, 0)))
        with pytest.raises(ScenarioError):
            Zonotope([1.0, np.nan], np.eye(2))
        with pytest.raises(ShapeError):
            Zonotope(np.zeros(2), np.eye(2)).contains(np.zeros(3))

    def test_box_and_bounds(self):
        b = Zonotope.box([1.0, 0.0, 2.0])
        np.testing.assert_array_equal(b.center, np.zeros(3))
        np.testing.assert_array_equal(b.generators,
                                      [[1.0, 0.0], [0.0, 0.0], [0.0, 2.0]])
        b2 = Zonotope.box(0.5, center=[1.0, 1.0])
        np.testing.assert_array_equal(b2.generators, 0.5 * np.eye(2))
        with pytest.raises(ScenarioError, match="center"):
            Zonotope.box(0.5)
        with pytest.raises(ScenarioError):
            Zonotope.box([-1.0, 1.0])
        with pytest.raises(ShapeError):
            Zonotope.box([1.0, 1.0], center=[0.0, 0.0, 0.0])
        f = Zonotope.from_bounds([0.0, -1.0], [2.0, 3.0])
        np.testing.assert_array_equal(f.center, [1.0, 1.0])
        lo, hi = f.interval_hull()
        np.testing.assert_allclose(lo, [0.0, -1.0])
        np.testing.assert_allclose(hi, [2.0, 3.0])
        with pytest.raises(ScenarioError):
            Zonotope.from_bounds([1.0], [0.0])

    def test_contains_return_types(self):
        z = Zonotope(np.zeros(2), np.eye(2))
        assert z.contains([0.0, 0.0]) is True
        out = z.contains([[0.0, 0.0], [2.0, 0.0]])
        assert out.dtype == bool and out.shape == (2,)
        with pytest.raises(ValueError, match="method"):
            z.contains([0.0, 0.0], method="simplex")

    def test_too_many_facets(self):
        z = random_zonotope(np.random.default_rng(4), 4, 30)
        with pytest.raises(TooManyFacetsError,
                           match=r"C\(30, 3\) = 4060.*linear programme"):
            z.halfspaces(max_facets=1000)
        assert issubclass(TooManyFacetsError, (FdsimError, ValueError))
        A, _ = z.halfspaces(max_facets=5000)
        assert A.shape[0] == 2 * 4060

    def test_auto_falls_back_to_lp(self):
        rng = np.random.default_rng(6)
        z = random_zonotope(rng, 3, 700)    # C(700, 2) = 244650 > MAX_FACETS
        assert math.comb(700, 2) > tolerances.MAX_FACETS
        with pytest.raises(TooManyFacetsError):
            z.halfspaces()
        pts = np.vstack([z.center, z.center + 1e4])
        np.testing.assert_array_equal(z.contains(pts), [True, False])


@pytest.mark.parametrize("n", [3, 5, 8])
def test_a_parallelotope_has_the_facets_of_the_general_construction(n):
    # The square-generator shortcut (rows of G^-1) against Lemma 2.1: the facet of
    # each choice of n - 1 generators has the normal of their cross product.
    from fdsim.sets import zonotope as zmod

    rng = np.random.default_rng(n)
    G = rng.normal(size=(n, n))
    N_fast, s_fast = zmod._facets_nd(G)
    rows = []
    for j in range(n):
        x = nx_cross(np.delete(G, j, axis=1)[None])[0]
        x = x / np.linalg.norm(x)
        rows.append(x)
    N_gen = np.array(rows)
    s_gen = np.abs(N_gen @ G).sum(axis=1)
    sign = lambda N: N * np.sign(N[:, :1])                       # noqa: E731
    assert_same_hrep(sign(N_fast), s_fast, sign(N_gen), s_gen)
    # and the set it describes is {x : |G^-1 x|_inf <= 1}
    pts = rng.normal(size=(2000, n)) * 2
    inside = np.all(np.abs(pts @ N_fast.T) <= s_fast + 1e-12, axis=1)
    np.testing.assert_array_equal(inside, np.abs(np.linalg.solve(G, pts.T)).max(axis=0) <= 1)
