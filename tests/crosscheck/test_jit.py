"""The compiled kernels of fdsim._jit give bit-identical answers to their numpy
references: the planar angular membership on points at every scale, on and
near the boundary, at the centre and non-finite; the first-event tally; and a
whole engine run, count for count.  A negative control shows that the
comparison catches a kernel whose bucket index is off by one."""
from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fdsim import _jit
from fdsim.analysis.core import analyse
from fdsim.errors import ScenarioError
from fdsim.model.scenario import load_scenario
from fdsim.sets.membership import MembershipOracle
from fdsim.sets.zonotope import Zonotope
from fdsim.simulation.engine import FaultInjection, make_plan, run
from fdsim.study.core import hybrid_detector

pytestmark = pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba is not installed")


def _both(oracle: MembershipOracle, P: np.ndarray, shift=None, monkeypatch=None):
    """(compiled, numpy) answers of ``oracle`` for the columns of ``P``."""
    call = (lambda: oracle.contains(P)) if shift is None else (lambda: oracle.contains_shifted(P, shift))
    monkeypatch.setattr(_jit, "ENABLED", True)
    fast = call().copy()
    monkeypatch.setattr(_jit, "ENABLED", False)
    ref = call().copy()
    monkeypatch.setattr(_jit, "ENABLED", True)
    return fast, ref


def hard_points(Z: Zonotope, rng) -> np.ndarray:
    """Points a kernel can get wrong: random ones at five scales, the vertices
    and edge midpoints of R scaled by 1 +- a few ulps, the centre, the axes,
    signed zeros and non-finite values."""
    V = Z.vertices_2d()
    mid = 0.5 * (V + np.roll(V, -1, axis=0))
    c = Z.center
    blocks = [c[:, None] + s * rng.standard_normal((2, 200_000)) * np.abs(Z.generators).sum() / 3
              for s in (0.01, 0.3, 1.0, 1.5, 10.0)]
    for B in (V, mid):
        for f in (1 - 4e-16, 1 - 1e-12, 1.0, 1 + 1e-12, 1 + 4e-16):
            blocks.append((c + f * (B - c)).T)
    special = np.array([[0.0, -0.0, 0.0, -0.0, 1.0, -1.0, 0.0, 0.0, np.inf, -np.inf, np.nan, 1e308, 5e-324],
                        [0.0, 0.0, -0.0, -0.0, 0.0, 0.0, 1.0, -1.0, 0.0, 1.0, 0.0, -1e308, 0.0]])
    blocks.append(c[:, None] + special)
    blocks.append(special)
    return np.ascontiguousarray(np.hstack(blocks))


@pytest.fixture(scope="module")
def shipped():
    out = {}
    for name in ("vehicle", "manipulator"):
        sc = load_scenario(name)
        out[name] = (sc, analyse(sc.model, sc.alpha))
    return out


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_angular_kernel_is_bit_identical_on_the_shipped_sets(shipped, name, monkeypatch):
    sc, an = shipped[name]
    oracle = hybrid_detector(an).oracle
    assert oracle.method == "angular"
    P = hard_points(an.R, np.random.default_rng(5))
    fast, ref = _both(oracle, P, monkeypatch=monkeypatch)
    assert np.array_equal(fast, ref)
    # Both answers occur, on and near the boundary too (the comparison is not vacuous).
    assert 0.05 < fast.mean() < 0.95
    shift = an.fault("actuator", 1).direction * 0.7
    fast, ref = _both(oracle, P, shift=shift, monkeypatch=monkeypatch)
    assert np.array_equal(fast, ref)


@pytest.mark.parametrize("m", [2, 3, 7, 60, 3000])
def test_angular_kernel_is_bit_identical_off_centre(m, monkeypatch):
    rng = np.random.default_rng(m)
    Z = Zonotope([3.0, -7.5], rng.standard_normal((2, m)) * rng.uniform(0.01, 3, m))
    oracle = MembershipOracle(Z, method="angular")
    fast, ref = _both(oracle, hard_points(Z, rng), monkeypatch=monkeypatch)
    assert np.array_equal(fast, ref)


@settings(max_examples=60, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.floats(allow_nan=True, allow_infinity=True, width=64),
                          st.floats(allow_nan=True, allow_infinity=True, width=64)), min_size=1, max_size=50))
def test_angular_kernel_on_arbitrary_floats(pts):
    Z = Zonotope([0.25, -0.5], np.array([[1.0, 0.3, -0.2], [0.1, 0.8, 0.5]]))
    oracle = MembershipOracle(Z, method="angular")
    P = np.ascontiguousarray(np.array(pts, dtype=float).T)
    before = _jit.ENABLED
    try:
        _jit.ENABLED = True
        fast = oracle.contains(P).copy()
        _jit.ENABLED = False
        ref = oracle.contains(P).copy()
    finally:
        _jit.ENABLED = before
    assert np.array_equal(fast, ref)


def test_a_shifted_bucket_is_caught(shipped):
    # Negative control: the same kernel with its bucket table shifted by one
    # slot (a label off by one) disagrees with the reference on these points.
    _, an = shipped["manipulator"]
    o = hybrid_detector(an).oracle
    P = hard_points(an.R, np.random.default_rng(6))
    good = np.empty(P.shape[1], dtype=bool)
    bad = np.empty_like(good)
    args = (P[0], P[1], float(o.zonotope.center[0]), float(o.zonotope.center[1]), o._keys, o._tx, o._ty)
    _jit.angular_contains(*args, o._bucket, o._n_buckets, good)
    _jit.angular_contains(*args, np.roll(o._bucket, 1), o._n_buckets, bad)
    assert np.count_nonzero(good != bad) > 0
    # ... and so does an edge normal off by one part in 10^4.
    _jit.angular_contains(*args[:5], o._tx * (1 + 1e-4), o._ty, o._bucket, o._n_buckets, bad)
    assert np.count_nonzero(good != bad) > 100


def _swept_points(det, an, rng) -> np.ndarray:
    """Points for the isolation labels: those of :func:`hard_points` for ``R``, and for
    each swept set the boundary points of its zonotope ``Z = R + lambda [0, 2 w]``
    (within a few ulps) moved along ``lambda`` to the start of the sweep and beyond."""
    blocks = [hard_points(an.R, rng)]
    for sw in det.swept:
        Z = sw.oracle.zonotope
        V = Z.vertices_2d()
        for f in (1 - 4e-16, 1.0, 1 + 4e-16):
            B = Z.center + f * (V - Z.center)
            for shift in (sw.f_min, 1.5 * sw.f_min, 4.0 * sw.f_min):
                blocks.append((B + shift * sw.direction).T)
    return np.ascontiguousarray(np.hstack(blocks))


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
@pytest.mark.parametrize("method", ["hybrid", "bounded"])
def test_the_isolation_labels_of_every_swept_set_in_one_call_are_those_of_numpy(shipped, name, method, monkeypatch):
    """swept_labels (every fault's swept set in one compiled call) against the numpy
    reference (each swept set by SweptSetOracle.contains, the angular membership in
    numpy), label for label, on the boundary and non-finite points too."""
    from fdsim.methods.compare import cached_bounded_analysis
    from fdsim.simulation.detectors import SetDetector

    sc, an = shipped[name]
    det = (hybrid_detector(an) if method == "hybrid" else
           SetDetector.from_sets("bounded", cached_bounded_analysis(sc, 3.0).R, cached_bounded_analysis(sc, 3.0).faults))
    assert det._swept_tables is not None                    # the compiled path is the one taken
    P = _swept_points(det, an, np.random.default_rng(8))
    rows = np.arange(P.shape[1])
    monkeypatch.setattr(_jit, "ENABLED", True)
    fast = det.decide_rows(P, rows)
    monkeypatch.setattr(_jit, "ENABLED", False)
    ref = det.decide_rows(P, rows)
    assert np.array_equal(fast, ref)
    F = len(det.fault_labels)
    assert len(np.unique(fast)) >= 3 and (fast == F + 1).any()  # several labels: the comparison sees something
    # Negative control: one fault's sweep starting 10 % earlier changes labels.
    packed = list(det._swept_tables)
    packed[6] = packed[6].copy()
    packed[6][0] *= 0.9
    bad = np.empty_like(fast)
    _jit.swept_labels(P[0], P[1], *packed, bad)
    assert np.count_nonzero(bad != fast) > 0


def test_advance_pending_matches_numpy():
    rng = np.random.default_rng(0)
    inside = rng.random(10_001) < 0.9
    pending = rng.random(10_001) < 0.7
    expect_p = pending & inside
    n_in, left = _jit.advance_pending(inside, pending)
    assert (n_in, left) == (int(inside.sum()), int(expect_p.sum()))
    assert np.array_equal(pending, expect_p)


@pytest.mark.parametrize("disturbance, fault", [("uniform", None), ("worst", None),
                                                ("vertex", FaultInjection("sensor", 2, 0.3))])
def test_engine_counts_are_identical_without_the_kernels(shipped, disturbance, fault, monkeypatch):
    sc, an = shipped["vehicle"]
    det = hybrid_detector(an)
    plan = make_plan(sc.model, an, steps=40, disturbance=disturbance, fault=fault)
    monkeypatch.setattr(_jit, "ENABLED", True)
    fast = run(plan, [det], 3000, [7], jobs=2)["hybrid"]
    monkeypatch.setattr(_jit, "ENABLED", False)
    ref = run(plan, [det], 3000, [7], jobs=2)["hybrid"]
    for field in ("alarms", "first_alarm", "first_detection", "first_isolation", "final_decision",
                  "vertex_alarms", "vertex_runs"):
        assert np.array_equal(getattr(fast, field), getattr(ref, field)), field
    assert fast.alarms.sum() > 0                     # something to compare


def test_bad_switch_is_refused(monkeypatch):
    monkeypatch.setenv("FDSIM_JIT", "yes")
    with pytest.raises(ScenarioError, match=r"FDSIM_JIT must be 0 or 1, got 'yes'"):
        _jit._enabled_from_env()
    monkeypatch.setenv("FDSIM_JIT", "0")
    assert _jit._enabled_from_env() is False


def _lookup_points(Z: Zonotope, rng, k=40_000) -> np.ndarray:
    """Residual-like points for the direction lookup: Gaussian clouds of several
    sizes around the centre, points on rays at 1 +- 1e-9 of the boundary
    distance (from the H-representation), the centre, signed zeros, non-finite."""
    n = Z.dim
    scale = np.abs(Z.generators).sum(axis=1)
    clouds = [Z.center[:, None] + s * scale[:, None] * rng.standard_normal((n, k)) for s in (0.05, 0.3, 0.6, 1.2)]
    A, b = Z.halfspaces()
    D = rng.standard_normal((n, 3000))
    D /= np.linalg.norm(D, axis=0)
    proj = A @ D
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(proj > 0, (b - A @ Z.center)[:, None] / np.where(proj > 0, proj, 1.0), np.inf).min(axis=0)
    rays = [Z.center[:, None] + f * t * D for f in (1 - 1e-9, 1 + 1e-9)]
    special = np.zeros((n, 4))
    special[0, 1] = -0.0
    special[:, 2] = np.inf
    special[1, 3] = np.nan
    return np.ascontiguousarray(np.hstack([*clouds, *rays, Z.center[:, None] + special, special]))


@pytest.mark.parametrize("n, m", [(3, 60), (4, 24)])
def test_lookup_kernel_gives_the_same_answers(n, m, monkeypatch):
    rng = np.random.default_rng(100 + n)
    Z = Zonotope(rng.standard_normal(n), rng.standard_normal((n, m)))
    oracle = MembershipOracle(Z, method="lookup")
    P = _lookup_points(Z, rng)
    fast, ref = _both(oracle, P, monkeypatch=monkeypatch)
    assert np.array_equal(fast, ref)
    assert 0.05 < fast.mean() < 0.95
    fast, ref = _both(oracle, P, shift=0.3 * Z.generators[:, 0], monkeypatch=monkeypatch)
    assert np.array_equal(fast, ref)


def test_bad_switch_on_the_command_line_is_one_line(tmp_path):
    import os
    import subprocess
    import sys

    env = dict(os.environ, FDSIM_JIT="yes")
    p = subprocess.run([sys.executable, "-m", "fdsim", "run", "vehicle", "--runs", "10", "--out", str(tmp_path)],
                       capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == ["fdsim: error: FDSIM_JIT must be 0 or 1, got 'yes'"]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("n, m", [(3, 60), (4, 24)])
def test_lookup_decisions_are_bit_identical(n, m):
    # The lookup's own decisions (inside / left to the bracket), before the bracket
    # hides any difference, point by point.
    rng = np.random.default_rng(200 + n)
    Z = Zonotope(rng.standard_normal(n), rng.standard_normal((n, m)))
    o = MembershipOracle(Z, method="lookup")
    P = _lookup_points(Z, rng)
    centre = o.zonotope.center + 0.1 * Z.generators[:, 0]
    N = P.shape[1]
    ref_in, ref_und = np.empty(N, dtype=bool), np.empty(N, dtype=bool)
    fast_in, fast_und = np.empty(N, dtype=bool), np.empty(N, dtype=bool)
    with np.errstate(invalid="ignore", over="ignore"):          # as in MembershipOracle._run
        n_ref = o._lookup_classify(P, centre, ref_in, ref_und)
    n_fast = _jit.lookup_classify(P, o._whiten, o._whiten @ centre, o._cells, o._pass_s, o._fail_s,
                                  fast_in, fast_und)
    assert n_ref == n_fast > 0
    assert np.array_equal(ref_in, fast_in) and np.array_equal(ref_und, fast_und)
    assert 0.05 < ref_in.mean() < 0.95
    # Negative control: clamping the cell index to the wrong end changes decisions.
    bad_in, bad_und = np.empty(N, dtype=bool), np.empty(N, dtype=bool)
    _jit._lookup_classify(P[:, :4000], o._whiten, o._whiten @ centre, o._cells, o._pass_s[::-1].copy(),
                          o._fail_s[::-1].copy(), bad_in[:4000], bad_und[:4000])
    assert not (np.array_equal(bad_in[:4000], ref_in[:4000]) and np.array_equal(bad_und[:4000], ref_und[:4000]))


# ------------------------------------------------------------------ the chi-square statistic
def _chi2_case(n: int, rng):
    """A whitening W (inverse Cholesky factor of a random covariance), a mean and residuals at
    several scales, with signed zeros and non-finite values."""
    from fdsim.methods.compare import Chi2Detector

    M = rng.standard_normal((n, n))
    det = Chi2Detector.from_moments("chi2", rng.standard_normal(n), M @ M.T + 0.1 * np.eye(n), 0.01)
    r = np.hstack([s * rng.standard_normal((n, 50_000)) for s in (1e-3, 1.0, 30.0)])
    special = np.zeros((n, 4))
    special[0, 1] = -0.0
    special[:, 2] = np.inf
    special[-1, 3] = np.nan
    return det, np.hstack([r, special])


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_chi2_kernel_is_bit_identical(n, monkeypatch):
    from fdsim.methods.compare import chi2_statistic_reference

    det, r = _chi2_case(n, np.random.default_rng(300 + n))
    monkeypatch.setattr(_jit, "ENABLED", True)
    fast = det.statistic(r)
    strided = det.statistic(np.repeat(r, 2, axis=1)[:, ::2])     # a non-contiguous view of r: the same
    monkeypatch.setattr(_jit, "ENABLED", False)
    ref = det.statistic(r)
    assert np.array_equal(fast, ref, equal_nan=True)
    assert np.array_equal(strided, ref, equal_nan=True)
    assert np.array_equal(ref, chi2_statistic_reference(r, det.W, det.mean), equal_nan=True)
    # It is the statistic (r - m)^T S^-1 (r - m), to rounding.
    d = r[:, :-2] - det.mean[:, None]
    want = np.einsum("ij,ij->j", d, np.linalg.solve(det.S, d))
    assert np.allclose(fast[:-2], want, rtol=1e-9, atol=1e-12)
    # A non-finite residual has no finite statistic and raises an alarm.
    assert not np.isfinite(fast[-2:]).any() and not det.inside(r[:, -2:]).any()


def test_a_transposed_whitening_is_caught():
    # The bit-for-bit comparison above catches a kernel that reads W transposed.
    det, r = _chi2_case(2, np.random.default_rng(302))
    good, bad = np.empty(r.shape[1]), np.empty(r.shape[1])
    _jit.chi2_statistic(np.ascontiguousarray(r), det.W, det.mean, good)
    _jit.chi2_statistic(np.ascontiguousarray(r), np.ascontiguousarray(det.W.T), det.mean, bad)
    assert np.count_nonzero(good[:-2] != bad[:-2]) > 1000


def test_comparison_runs_are_identical_without_the_kernels(shipped, monkeypatch):
    # Every method of the comparison (the chi-square test and its Kalman variants included),
    # count for count and run for run.
    from fdsim.methods.paired import comparison_detectors, run_paired
    from fdsim.study.core import options_from_scenario

    sc, an = shipped["vehicle"]
    dets = comparison_detectors(sc, an, options_from_scenario(sc, methods=("hybrid", "bounded", "chi2")))
    f = an.faults[0]
    plan = make_plan(sc.model, an, steps=40, disturbance="uniform", fault=FaultInjection(f.kind, f.index, f.mdf))
    monkeypatch.setattr(_jit, "ENABLED", True)
    fast = run_paired(plan, dets, 3000, [8], 2)
    monkeypatch.setattr(_jit, "ENABLED", False)
    ref = run_paired(plan, dets, 3000, [8], 2)
    assert len(fast.counts) >= 4
    for name, c in fast.counts.items():
        for field in ("alarms", "first_alarm", "first_detection", "final_decision"):
            assert np.array_equal(getattr(c, field), getattr(ref.counts[name], field)), (name, field)
        assert np.array_equal(fast.detection_delay[name], ref.detection_delay[name]), name
        assert c.alarms.sum() > 0, name


@pytest.mark.parametrize("n_x, n_y", [(2, 1), (4, 2), (3, 3)])
def test_kalman_kernel_is_bit_identical_over_many_steps(n_x, n_y):
    from fdsim.methods.compare import kalman_step_reference

    rng = np.random.default_rng(400 + n_x)
    C, G = rng.standard_normal((n_y, n_x)), rng.standard_normal((n_x, n_y))
    A_K = 0.9 * np.linalg.qr(rng.standard_normal((n_x, n_x)))[0]           # stable: spectral radius 0.9
    n = 20_000
    d_fast = d_ref = d_plain = np.zeros((n_x, n))
    for _ in range(30):
        r = rng.standard_normal((n_y, n))
        e, dn = np.empty_like(r), np.empty_like(d_fast)
        _jit.kalman_step(r, C, A_K, G, d_fast, e, dn)
        e_ref, dn_ref = kalman_step_reference(r, C, A_K, G, d_ref)
        assert np.array_equal(e, e_ref) and np.array_equal(dn, dn_ref)
        # ... and it is the predictor's innovation and next state, to rounding.
        e_plain = r - C @ d_plain
        d_plain = A_K @ d_plain + G @ r
        assert np.allclose(e, e_plain, rtol=1e-9, atol=1e-12)
        assert np.allclose(dn, d_plain, rtol=1e-9, atol=1e-12)
        d_fast, d_ref = dn, dn_ref
