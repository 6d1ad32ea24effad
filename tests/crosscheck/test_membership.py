"""Tests of fdsim.sets.membership: hand-computed cases first, then agreement with
an independent membership test of fdsim.sets.zonotope on points within 1e-6
(relative) of the boundary, then the shifted variant, a negative control and
the bookkeeping.

The independent test is the H-representation on the line and in the plane
(where the oracle does not use it) and the zonotope norm, a linear programme
per point, from n = 3 on (where the oracle's ``halfspace`` method and its
exact fallback evaluate the same H-representation)."""
from __future__ import annotations

import pickle
import threading
import zlib

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from fdsim import tolerances
from fdsim.errors import ScenarioError, ShapeError, TooManyFacetsError
from fdsim.sets.membership import MembershipOracle, _symmetric_rows
from fdsim.sets.zonotope import Zonotope


@pytest.fixture(autouse=True, scope="module")
def _single_blas_thread():
    # The products here are tiny; BLAS threads only add contention.
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def cols(points) -> np.ndarray:
    """(k, n) rows -> the oracle's (n, k) C-contiguous layout."""
    return np.ascontiguousarray(np.asarray(points, dtype=float).T)


def reach_set(rng, n_steps=1000, n_inputs=3, modulus=0.97, angle=0.3) -> Zonotope:
    """Generators A^i h of a stable 2x2 system with complex eigenvalues of the
    given modulus: many short, nearly parallel generators (3000 by default)."""
    T = np.array([[1.0, 0.6], [0.2, 0.8]])
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    A = T @ (modulus * rot) @ np.linalg.inv(T)
    H = rng.standard_normal((2, n_inputs))
    blocks = []
    for _ in range(n_steps):
        blocks.append(H)
        H = A @ H
    return Zonotope(rng.standard_normal(2), np.hstack(blocks))


def boundary_distance(Z: Zonotope, D: np.ndarray) -> np.ndarray:
    """Distance from the centre to the boundary along unit rows of D, from the
    H-representation: min over facets with a.d > 0 of (b - a.c) / (a.d)."""
    A, b = Z.halfspaces()
    proj = D @ A.T
    slack = (b - A @ Z.center)[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(proj > 0, slack / np.where(proj > 0, proj, 1.0), np.inf)
    return ratio.min(axis=1)


def test_points(Z: Zonotope, rng, k_ray=1500, k_uniform=1500, rel=1e-6) -> np.ndarray:
    """(k, n): points at 1 +- rel times the boundary distance along random
    rays from the centre, plus uniform points in the widened interval hull."""
    n = Z.dim
    D = rng.standard_normal((k_ray, n))
    D /= np.linalg.norm(D, axis=1)[:, None]
    t = boundary_distance(Z, D) * np.where(rng.random(k_ray) < 0.5, 1 - rel, 1 + rel)
    lo, hi = Z.interval_hull()
    pad = 0.1 * (hi - lo)
    U = rng.uniform(lo - pad, hi + pad, (k_uniform, n))
    return np.vstack([Z.center + t[:, None] * D, U])


test_points.__test__ = False        # a helper, not a test


def reference(Z: Zonotope, P: np.ndarray) -> np.ndarray:
    """Membership by a test that shares no code path with the oracle's answer:
    the LP norm (``norm <= 1 + rtol``) for n >= 3, the H-representation below."""
    if Z.dim >= 3:
        return Z.contains(P, method="lp")
    return Z.contains(P, method="halfspace")


_NEAR: dict = {}


def near_boundary(name):
    """``(Z, P, reference(Z, P))`` for the default test points of case ``name``
    (seed 17), computed once: the LP reference is the dear part."""
    if name not in _NEAR:
        Z = case(name)
        k = (600, 300) if name in LOOKUP_CASES else (1500, 1500)
        P = test_points(Z, np.random.default_rng(17), *k)
        _NEAR[name] = (Z, P, reference(Z, P))
    return _NEAR[name]


# -- cases ----------------------------------------------------------------------
def _case(name):
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    if name == "2d-5":
        return Zonotope(np.zeros(2), rng.standard_normal((2, 5)))
    if name == "2d-50":
        return Zonotope(np.zeros(2), rng.standard_normal((2, 50)))
    if name == "2d-5-offcentre":
        return Zonotope([3.0, -7.5], rng.standard_normal((2, 5)))
    if name == "2d-reach-3000":
        return reach_set(rng)
    if name == "1d":
        return Zonotope([0.7], rng.standard_normal((1, 12)))
    if name == "3d-15":
        return Zonotope(rng.standard_normal(3), rng.standard_normal((3, 15)))
    if name == "4d-12":
        return Zonotope(rng.standard_normal(4), rng.standard_normal((4, 12)))
    if name == "6d-12":
        return Zonotope(rng.standard_normal(6), rng.standard_normal((6, 12)))
    if name == "3d-60":           # C(60, 2) = 1770 facet pairs: the direction lookup
        return Zonotope(rng.standard_normal(3), rng.standard_normal((3, 60)))
    if name == "3d-elongated":    # half-widths spread over two decades, as a residual set
        return Zonotope(rng.standard_normal(3), np.diag([1.0, 30.0, 0.3]) @ rng.standard_normal((3, 40)))
    if name == "4d-24":           # C(24, 3) = 2024 facet pairs
        return Zonotope(rng.standard_normal(4), rng.standard_normal((4, 24)))
    raise KeyError(name)


CASES = ["2d-5", "2d-50", "2d-5-offcentre", "2d-reach-3000", "1d", "3d-15", "4d-12", "6d-12"]
#: Cases of the direction lookup (n = 3, 4 with many facets), tested on fewer
#: points: the LP reference is the dear part.
LOOKUP_CASES = ["3d-60", "3d-elongated", "4d-24"]
_CACHE: dict = {}


def case(name) -> Zonotope:
    if name not in _CACHE:
        _CACHE[name] = _case(name)
    return _CACHE[name]


# -- hand-computed ----------------------------------------------------------------
@pytest.mark.parametrize("method", ["auto", "halfspace", "bracket"])
def test_unit_square_by_hand(method):
    Z = Zonotope.from_bounds([0.0, 0.0], [1.0, 1.0])       # centre (0.5, 0.5)
    oracle = MembershipOracle(Z, method=method)
    assert oracle.method == ("angular" if method == "auto" else method)
    eps = 1e-6
    pts = [
        ((0.5, 0.5), True), ((0.2, 0.9), True), ((0.999, 0.001), True),
        ((0.0, 0.0), True), ((1.0, 0.0), True), ((1.0, 1.0), True), ((0.0, 1.0), True),  # vertices
        ((1.0, 0.5), True), ((0.0, 0.5), True), ((0.5, 1.0), True), ((0.5, 0.0), True),  # edge midpoints
        ((1.0 + eps, 0.5), False), ((-eps, 0.5), False), ((0.5, 1 + eps), False), ((0.5, -eps), False),
        ((1.0 + eps, 1.0 + eps), False), ((-eps, -eps), False), ((1.5, 0.5), False),
        ((1.0 - eps, 0.5), True), ((eps, 0.5), True),
    ]
    P = cols([p for p, _ in pts])
    expect = np.array([e for _, e in pts])
    np.testing.assert_array_equal(oracle.contains(P), expect)


def test_square_about_origin_signed_zeros():
    # The fold p -> -p must treat y = +0.0 and y = -0.0 alike, on both sides.
    oracle = MembershipOracle(Zonotope(np.zeros(2), np.eye(2)))
    assert oracle.method == "angular"
    x = np.array([0.5, -0.5, 1.0, -1.0, 1.0 + 1e-6, -1.0 - 1e-6, 0.0, 0.0, 0.0])
    expect = np.array([True, True, True, True, False, False, True, True, True])
    for zero in (0.0, -0.0):
        P = np.vstack([x, np.full(x.size, zero)])
        np.testing.assert_array_equal(oracle.contains(P), expect)
    # and x = +-0 on the vertical axis
    P = np.array([[0.0, -0.0, 0.0, -0.0], [1.0, 1.0, -1.0 - 1e-6, 1.0 + 1e-6]])
    np.testing.assert_array_equal(oracle.contains(P), [True, True, False, False])


def test_interval_by_hand():
    Z = Zonotope([1.0], [[0.5, -0.25]])                    # [0.25, 1.75]
    oracle = MembershipOracle(Z)
    assert oracle.method == "interval"
    x = np.array([1.0, 0.25, 1.75, 0.25 - 1e-6, 1.75 + 1e-6, 0.2500001, 5.0, -1.0])
    expect = [True, True, True, False, False, True, False, False]
    np.testing.assert_array_equal(oracle.contains(x[None, :]), expect)
    np.testing.assert_array_equal(oracle.contains(x), expect)              # (N,) accepted for n = 1
    # R + 1 = [1.25, 2.75] and R - 0.75 = [-0.5, 1.0]
    np.testing.assert_array_equal(oracle.contains_shifted(x, [1.0]),
                                  [False, False, True, False, True, False, False, False])
    np.testing.assert_array_equal(oracle.contains_shifted(x, [-0.75]),
                                  [True, True, False, True, False, True, False, False])


def test_point_zonotope():
    oracle = MembershipOracle(Zonotope.point([1.0, -2.0]))
    assert oracle.method == "point"
    P = cols([[1.0, -2.0], [1.0 + 1e-6, -2.0], [1.0, -2.0 - 1e-6], [0.0, 0.0]])
    np.testing.assert_array_equal(oracle.contains(P), [True, False, False, False])


@pytest.mark.parametrize("method", ["auto", "bracket"])
def test_segment_in_the_plane(method):
    # Two parallel generators merge into one: the segment from (-3,-3) to (3,3).
    Z = Zonotope(np.zeros(2), [[1.0, 2.0], [1.0, 2.0]])
    oracle = MembershipOracle(Z, method=method)
    assert oracle.method == ("halfspace" if method == "auto" else "bracket")
    P = cols([[0, 0], [1.5, 1.5], [3, 3], [-3, -3], [3 + 1e-6, 3 + 1e-6], [1, 1 + 1e-6], [1, -1]])
    np.testing.assert_array_equal(oracle.contains(P), [True, True, True, True, False, False, False])


# -- agreement with the H-representation and the norm --------------------------------
def _methods(Z):
    if Z.dim in (3, 4):
        return ["auto", "bracket", "lookup"]
    return ["auto", "bracket"] if Z.dim >= 3 else ["auto"]


@pytest.mark.parametrize("name", CASES)
def test_agrees_with_reference_near_the_boundary(name):
    Z, P, ref = near_boundary(name)
    near = ref[:1500]
    assert 0.3 < near.mean() < 0.7, "the near-boundary points must fall on both sides"
    for method in _methods(Z):
        oracle = MembershipOracle(Z, method=method)
        got = oracle.contains(cols(P))
        mismatch = np.flatnonzero(got != ref)
        assert mismatch.size == 0, f"{oracle.method}: {mismatch.size} disagreements, e.g. {P[mismatch[:3]]}"
        if oracle.method == "bracket":      # all three paths were taken
            st = oracle.stats
            assert 0 < st.exact < st.points and st.exact_method == "halfspace"
    if Z.dim == 2:
        assert MembershipOracle(Z).method == "angular"


@pytest.mark.parametrize("name", LOOKUP_CASES)
def test_lookup_agrees_with_reference_near_the_boundary(name):
    Z, P, ref = near_boundary(name)
    assert 0.3 < ref[:600].mean() < 0.7, "the near-boundary points must fall on both sides"
    assert MembershipOracle(Z).method == "lookup"
    oracle = MembershipOracle(Z, method="lookup")
    sent = []
    bracket = oracle._kernel_bracket
    oracle._kernel_bracket = lambda Q, c, out: sent.append(Q.shape[1]) or bracket(Q, c, out)
    got = oracle.contains(cols(P))
    mismatch = np.flatnonzero(got != ref)
    assert mismatch.size == 0, f"{mismatch.size} disagreements, e.g. {P[mismatch[:3]]}"
    # The points within 1e-6 of the boundary reached the bracket and its exact
    # test; the table itself decided most of the uniform ones, both ways.
    assert sent and oracle.stats.exact > 0
    sent.clear()
    uniform = cols(P[600:])
    np.testing.assert_array_equal(oracle.contains(uniform), ref[600:])
    assert sum(sent) < 0.2 * uniform.shape[1]
    assert ref[600:].any() and not ref[600:].all()


@pytest.mark.parametrize("name", LOOKUP_CASES)
def test_lookup_answers_are_the_brackets(name):
    # Many points spread like residuals, on both sides, and a shifted set:
    # the table only decides where the bracket would decide the same.
    Z = case(name)
    rng = np.random.default_rng(43)
    P = Z.center[:, None] + Z.generators @ rng.standard_normal((Z.n_generators, 20000)) * (0.4 * np.sqrt(Z.n_generators))
    lookup, bracket = MembershipOracle(Z, method="lookup"), MembershipOracle(Z, method="bracket")
    got = lookup.contains(P)
    assert 0.05 < got.mean() < 0.95
    np.testing.assert_array_equal(got, bracket.contains(P))
    shift = 0.5 * (Z.interval_hull()[1] - Z.center)
    np.testing.assert_array_equal(lookup.contains_shifted(P, shift), bracket.contains_shifted(P, shift))


@pytest.mark.parametrize("name", LOOKUP_CASES)
@pytest.mark.parametrize("factor", [1 - 1e-5, 1 + 1e-5])
def test_a_wrong_lookup_is_caught(name, factor):
    Z, P, ref = near_boundary(name)
    wrong = MembershipOracle(Zonotope(Z.center, factor * Z.generators), method="lookup")
    assert np.count_nonzero(wrong.contains(cols(P)) != ref) > 180     # of the 600 near-boundary points


def test_lookup_cells_bound_the_gauge():
    # The table's per-cell bounds hold at the cell's own directions: sample
    # directions, compute the exact gauge by the LP norm, and compare.
    Z = case("3d-elongated")
    oracle = MembershipOracle(Z, method="lookup")
    rng = np.random.default_rng(47)
    D = rng.standard_normal((300, 3))
    g = Z.norm(Z.center + D)                                   # gauge of R - c at D
    Q = D @ oracle._whiten.T
    s = np.abs(Q).sum(axis=1)
    k = oracle._cells
    orth = (np.signbit(Q) * (1 << np.arange(3))).sum(axis=1)
    a = np.minimum(np.floor(np.abs(Q[:, :2]) / s[:, None] * k), k - 1)
    cell = (orth * k * k + a[:, 0] * k + a[:, 1]).astype(int)
    # pass_s = (1 - margin) / upper bound, fail_s = (1 + margin) / lower bound
    upper = (1 - 1e-12) / oracle._pass_s[cell]
    lower = (1 + 1e-12) / oracle._fail_s[cell]
    assert np.all(lower * s <= g * (1 + 1e-9)) and np.all(g <= upper * s * (1 + 1e-9))
    assert np.median(upper / lower) < 1.2                         # and they are tight


def test_flat_zonotope_in_3d():
    # Generators spanning a plane: T is the plane polygon, thickened by slack.
    rng = np.random.default_rng(23)
    B = np.linalg.qr(rng.standard_normal((3, 3)))[0][:, :2]
    Z = Zonotope(rng.standard_normal(3), B @ rng.standard_normal((2, 8)))
    normal = np.cross(B[:, 0], B[:, 1])
    D = rng.standard_normal((600, 2)) @ B.T
    D /= np.linalg.norm(D, axis=1)[:, None]
    t = boundary_distance(Z, D) * np.where(rng.random(600) < 0.5, 1 - 1e-6, 1 + 1e-6)
    in_plane = Z.center + t[:, None] * D
    off_plane = Z.center + 0.5 * t[:, None] * D + 1e-6 * normal
    P = np.vstack([in_plane, off_plane])
    ref = reference(Z, P)
    assert 0.3 < ref[:600].mean() < 0.7 and not ref[600:].any()
    for method in ("auto", "bracket"):
        np.testing.assert_array_equal(MembershipOracle(Z, method=method).contains(cols(P)), ref)


@pytest.mark.parametrize("k", [3, 10, 400])
def test_any_number_of_directions(k):
    Z = case("3d-15")
    P = test_points(Z, np.random.default_rng(31), 600, 600)
    oracle = MembershipOracle(Z, n_directions=k, method="bracket")
    np.testing.assert_array_equal(oracle.contains(cols(P)), reference(Z, P))


def test_seven_dimensions():
    # Beyond n = 6 the bracket has no hull, only the least-norm certificate.
    rng = np.random.default_rng(37)
    Z = Zonotope(rng.standard_normal(7), rng.standard_normal((7, 10)))
    P = np.vstack([test_points(Z, rng, 300, 100),
                   Z.center + rng.uniform(-0.3, 0.3, (300, 10)) @ Z.generators.T])
    oracle = MembershipOracle(Z, method="bracket")
    np.testing.assert_array_equal(oracle.contains(cols(P)), reference(Z, P))
    assert oracle.stats.exact < 500


def test_expected_methods():
    assert MembershipOracle(case("1d")).method == "interval"
    assert MembershipOracle(case("2d-reach-3000")).method == "angular"
    assert MembershipOracle(case("3d-15")).method == "halfspace"          # small H-representation
    assert MembershipOracle(case("6d-12"), method="bracket").method == "bracket"
    big = Zonotope(np.zeros(3), np.random.default_rng(3).standard_normal((3, 120)))
    assert MembershipOracle(big).method == "lookup"                      # many facets, n = 3
    assert MembershipOracle(big, method="bracket").method == "bracket"
    assert MembershipOracle(case("6d-12")).method == "halfspace"
    wide = Zonotope(np.zeros(5), np.random.default_rng(4).standard_normal((5, 40)))
    assert MembershipOracle(wide).method == "bracket"                    # no lookup beyond n = 4


@pytest.mark.parametrize("name", ["2d-5", "2d-reach-3000", "4d-12", "6d-12"])
def test_agrees_with_zonotope_norm(name):
    Z = case(name)
    rng = np.random.default_rng(29)
    P = test_points(Z, rng, k_ray=30, k_uniform=10)
    by_norm = Z.norm(P) <= 1.0 + tolerances.MEMBERSHIP_RTOL
    for method in _methods(Z):
        np.testing.assert_array_equal(MembershipOracle(Z, method=method).contains(cols(P)), by_norm)


@pytest.mark.parametrize("name", ["2d-5", "2d-50", "2d-5-offcentre", "2d-reach-3000"])
def test_vertices_and_axis_points(name):
    Z = case(name)
    oracle = MembershipOracle(Z)
    V = Z.vertices_2d()
    assert oracle.contains(cols(V)).all()
    # Just outside each vertex, radially.
    out = Z.center + (1 + 1e-6) * (V - Z.center)
    assert not oracle.contains(cols(out)).any()
    # The horizontal and vertical axes through the centre, both directions.
    D = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    t = boundary_distance(Z, D)
    for scale, expect in ((1.0, True), (1 - 1e-6, True), (1 + 1e-6, False), (0.5, True), (0.0, True)):
        P = Z.center + (scale * t)[:, None] * D
        got = oracle.contains(cols(P))
        np.testing.assert_array_equal(got, reference(Z, P))
        assert (got == expect).all(), (scale, got)


@pytest.mark.parametrize("name", ["2d-50", "2d-reach-3000", "1d", "3d-15", "6d-12"])
def test_contains_shifted_matches_contains(name):
    Z = case(name)
    rng = np.random.default_rng(41)
    shift = rng.standard_normal(Z.dim)
    P = test_points(Z, rng, k_ray=500, k_uniform=500) + shift
    for method in _methods(Z):
        oracle = MembershipOracle(Z, method=method)
        got = oracle.contains_shifted(cols(P), shift)
        np.testing.assert_array_equal(got, oracle.contains(cols(P - shift)))
        np.testing.assert_array_equal(got, reference(Z + shift, P))


# -- negative control ---------------------------------------------------------------
@pytest.mark.parametrize("name", ["2d-50", "2d-reach-3000", "3d-15", "6d-12"])
@pytest.mark.parametrize("factor", [0.99, 1 - 1e-5, 1 + 1e-5])
def test_a_wrong_oracle_is_caught(name, factor):
    # An oracle of a slightly different set must disagree on the near-boundary
    # points: the agreement test above can fail.
    Z, P, ref = near_boundary(name)
    wrong = MembershipOracle(Zonotope(Z.center, factor * Z.generators))
    disagree = np.count_nonzero(wrong.contains(cols(P)) != ref)
    assert disagree > 450                   # of the 1500 near-boundary points


# -- edge cases and bookkeeping ---------------------------------------------------------
@pytest.mark.parametrize("name", ["2d-5-offcentre", "1d", "3d-15"])
def test_non_finite_points_are_outside(name):
    Z = case(name)
    n = Z.dim
    bad = []
    for v in (np.inf, -np.inf, np.nan):
        for i in range(n):
            p = Z.center.copy()
            p[i] = v
            bad.append(p)
    P = np.vstack(bad + [Z.center])
    for method in _methods(Z) + (["bracket"] if n == 2 else []):
        got = MembershipOracle(Z, method=method).contains(cols(P))
        np.testing.assert_array_equal(got, [False] * len(bad) + [True])


def test_stats_count_the_exact_fallback():
    Z = case("6d-12")
    oracle = MembershipOracle(Z, method="bracket")
    rng = np.random.default_rng(5)
    P = test_points(Z, rng, k_ray=400, k_uniform=400)
    oracle.contains(cols(P))
    st = oracle.stats
    assert st.method == "bracket" and st.points == 800
    assert 0 < st.exact < 800 and st.exact_method == "halfspace"
    assert st.exact_fraction == st.exact / 800
    oracle.reset_stats()
    assert oracle.stats.points == 0 and oracle.stats.exact == 0
    deep = Z.center[:, None] + 1e-3 * rng.standard_normal((6, 50))
    oracle.contains(deep)
    assert oracle.stats.exact == 0                     # deep inside: an inner set decides
    angular = MembershipOracle(case("2d-5"))
    angular.contains(cols(test_points(case("2d-5"), rng, 100, 100)))
    assert angular.stats.exact == 0 and angular.stats.exact_method == "none"


def test_norm_fallback_when_facets_are_too_many():
    Z = Zonotope(np.zeros(4), np.random.default_rng(8).standard_normal((4, 16)))
    oracle = MembershipOracle(Z, method="bracket", max_facets=100)
    rng = np.random.default_rng(9)
    P = test_points(Z, rng, k_ray=40, k_uniform=20)
    # The oracle's exact test is the LP norm here, so the reference is the other one.
    np.testing.assert_array_equal(oracle.contains(cols(P)), Z.contains(P, method="halfspace"))
    assert oracle.stats.exact_method == "lp" and oracle.stats.exact > 0


def test_three_dimensions_enumerate_facets_for_the_exact_test():
    # In R^3 the exact fallback enumerates up to MAX_FACETS_3D facets whatever max_facets says.
    Z = Zonotope(np.zeros(3), np.random.default_rng(8).standard_normal((3, 40)))
    oracle = MembershipOracle(Z, method="bracket", max_facets=100)
    P = test_points(Z, np.random.default_rng(9), k_ray=40, k_uniform=20)
    np.testing.assert_array_equal(oracle.contains(cols(P)), Z.contains(P, method="lp"))
    assert oracle.stats.exact_method == "halfspace" and oracle.stats.exact > 0


def test_batch_sizes_and_out_argument():
    Z = case("2d-reach-3000")
    oracle = MembershipOracle(Z)
    rng = np.random.default_rng(11)
    P = test_points(Z, rng, k_ray=3000, k_uniform=17000)
    ref = reference(Z, P)
    C = cols(P)
    for size in (16384, 7, 20000, 1):
        np.testing.assert_array_equal(oracle.contains(C[:, :size]), ref[:size])
    out = np.empty(20000, dtype=bool)
    assert oracle.contains(C, out=out) is out
    np.testing.assert_array_equal(out, ref)
    assert oracle.contains(np.zeros((2, 0))).shape == (0,)
    # a non-contiguous (Fortran-ordered) input gives the same answers
    np.testing.assert_array_equal(oracle.contains(np.asfortranarray(C)), ref)


def test_threads_and_pickle():
    Z = case("2d-50")
    oracle = MembershipOracle(Z)
    rng = np.random.default_rng(13)
    batches = [cols(test_points(Z, rng, 2000, 2000 + 100 * i)) for i in range(4)]
    expect = [oracle.contains(B) for B in batches]
    results = [None] * 4

    def work(i):
        for _ in range(20):
            results[i] = oracle.contains(batches[i])

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for got, exp in zip(results, expect):
        np.testing.assert_array_equal(got, exp)
    clone = pickle.loads(pickle.dumps(oracle))
    np.testing.assert_array_equal(clone.contains(batches[0]), expect[0])


def test_unpaired_rows():
    # A triangle {x >= 0, y >= 0, x + y <= 1}: rows that are not +- pairs.
    A = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 1.0]])
    rows = _symmetric_rows(A, np.array([0.5, 0.5, 1.0]))       # thresholds > 0: x, y >= -0.5
    assert not rows.symmetric
    P = cols([[-0.5, -0.5], [-0.5 - 1e-9, 0], [1.0, 0.0], [1.0 + 1e-9, 0.0], [0.2, 0.2]])
    np.testing.assert_array_equal(rows.passes(P), [True, False, True, False, True])
    paired = _symmetric_rows(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([2.0, 1.0]))
    assert paired.symmetric                                    # |x| <= min(2, 1)
    np.testing.assert_array_equal(paired.passes(cols([[1.0, 5.0], [-1.0, 0.0], [1.5, 0.0]])),
                                  [True, True, False])


def test_outer_box_contains_the_set():
    Z = case("3d-15")
    lo, hi = MembershipOracle(Z).outer_box
    V = Z.support_point(np.random.default_rng(2).standard_normal((200, 3)))
    assert np.all(V >= lo) and np.all(V <= hi)


def test_errors():
    Z = case("2d-5")
    oracle = MembershipOracle(Z)
    with pytest.raises(ShapeError, match=r"points must have shape \(2, N\).*got \(3, 4\)"):
        oracle.contains(np.zeros((3, 4)))
    with pytest.raises(ShapeError, match=r"points must have shape \(2, N\).*got \(4,\)"):
        oracle.contains(np.zeros(4))
    with pytest.raises(ShapeError, match=r"shift must be a vector of length 2, got shape \(3,\)"):
        oracle.contains_shifted(np.zeros((2, 4)), np.zeros(3))
    with pytest.raises(ShapeError, match=r"out must be a bool array of shape \(4,\)"):
        oracle.contains(np.zeros((2, 4)), out=np.empty(3, dtype=bool))
    with pytest.raises(ScenarioError, match="unknown membership method 'fast'; expected 'auto' or one of"):
        MembershipOracle(Z, method="fast")
    with pytest.raises(ScenarioError, match="membership method 'angular' needs a full-dimensional"):
        MembershipOracle(case("3d-15"), method="angular")
    with pytest.raises(ScenarioError, match="membership method 'interval' needs a zonotope in R"):
        MembershipOracle(Z, method="interval")
    with pytest.raises(ScenarioError, match=r"rtol must be a finite number >= 0, got -1"):
        MembershipOracle(Z, rtol=-1.0)
    with pytest.raises(ScenarioError, match="n_directions must be a positive integer, got 0"):
        MembershipOracle(Z, n_directions=0)
    with pytest.raises(ScenarioError, match="MembershipOracle needs a Zonotope, got list"):
        MembershipOracle([[1.0]])
    with pytest.raises(TooManyFacetsError, match="more than max_facets"):
        MembershipOracle(case("4d-12"), method="halfspace", max_facets=100)
    with pytest.raises(AttributeError):
        oracle.tol = 1.0                                     # read-only
