"""Swept-set isolation pinned down against independent recomputations.

``SweptSetOracle`` decides ``r in R + {lambda f : f >= f*}`` by one membership
test in the zonotope ``R + lambda [0, 2 w]`` after a shift along ``lambda``.
Here the same question is answered without it:

* by brute force: a dense grid of ``f >= f*`` and ``r - lambda f in R`` by the
  zonotope's own half-space test (points whose exact answer is within the grid's
  resolution of changing are left out);
* exactly, by the interval of feasible ``f`` from the facets of ``R``, written
  out here (each facet ``a^T x <= b`` bounds ``f (a^T lambda) >= a^T r - b``);

on random points and sets in one, two and three dimensions and on the shipped
scenarios' ``R`` (the manipulator's has 3182 generators); then the detector's
decisions on simulated residuals, by label name, against the same recomputation.
Negative controls: the at-MDF rule calls a fault at twice its MDF ``unknown``;
a detector whose labels are rotated fails the recomputation.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fdsim.methods.registry import hybrid_detector
from fdsim.sets.swept import SweptSetOracle, feasible_interval
from fdsim.sets.zonotope import Zonotope
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.engine import FaultInjection, make_plan, simulate_block

SEED = np.random.SeedSequence(21_2026)


def interval_by_facets(R: Zonotope, lam: np.ndarray, r: np.ndarray):
    """Feasible ``f`` with ``r - lam f in R`` from the facets of ``R`` (written out
    here, independently of :func:`fdsim.sets.swept.feasible_interval`)."""
    A, b = R.halfspaces()
    lo = np.full(r.shape[1], -np.inf)
    hi = np.full(r.shape[1], np.inf)
    for a, bi in zip(A, b):
        g = float(a @ lam)
        e = a @ r - bi
        if g > 0:
            lo = np.maximum(lo, e / g)
        elif g < 0:
            hi = np.minimum(hi, e / g)
        else:
            bad = e > 0
            lo[bad], hi[bad] = np.inf, -np.inf
    return lo, hi


def swept_by_facets(R, lam, f_min, r, margin=0.0):
    """Membership in the swept set from the facet interval; ``margin`` (in units of
    ``f``) also returns whether the answer is that far from changing."""
    lo, hi = interval_by_facets(R, lam, r)
    inside = np.maximum(lo, f_min) <= hi
    # Distance of the answer from changing: how much hi may move before it crosses max(lo, f*).
    clear = np.abs(hi - np.maximum(lo, f_min)) > margin
    return inside, clear


def swept_by_grid(R, lam, f_min, r, f_max, n=4001):
    """Brute force: some ``f`` of a dense grid on ``[f_min, f_max]`` with ``r - lam f`` in ``R``."""
    out = np.zeros(r.shape[1], dtype=bool)
    for f in np.linspace(f_min, f_max, n):
        out |= R.contains((r - lam[:, None] * f).T, method="halfspace")
    return out


def _random_case(rng, n, m):
    R = Zonotope(rng.normal(size=n), rng.normal(size=(n, m)))
    lam = rng.normal(size=n)
    f_min = float(rng.uniform(0.2, 2.0))
    return R, lam, f_min


def _points(rng, R, lam, f_min, N):
    """Points around the swept set: R's points moved along lam by f in [-1, 3 f*] and jittered."""
    G = R.generators
    xi = rng.uniform(-1.3, 1.3, size=(G.shape[1], N))
    f = rng.uniform(-1.0, 3.0 * f_min + 1.0, size=N)
    return R.center[:, None] + G @ xi + lam[:, None] * f + rng.normal(scale=0.3, size=(R.dim, N))


@pytest.mark.parametrize("n, m", [(1, 3), (2, 2), (2, 7), (3, 6)])
def test_swept_membership_matches_brute_force_and_facets(n, m):
    rng = np.random.default_rng(SEED.spawn(1)[0].entropy + 10 * n + m)
    for _ in range(3):
        R, lam, f_min = _random_case(rng, n, m)
        P = _points(rng, R, lam, f_min, 600)
        got = SweptSetOracle.of(R, lam, f_min).contains(P)
        exact, clear = swept_by_facets(R, lam, f_min, P, margin=1e-6)
        assert np.array_equal(got[clear], exact[clear]), np.flatnonzero(got[clear] != exact[clear])[:5]
        lib_lo, lib_hi = feasible_interval(*R.halfspaces(), lam, P)
        assert np.array_equal((np.maximum(lib_lo, f_min) <= lib_hi)[clear], exact[clear])
        # Brute force on a grid of step df: only where the exact answer is 2 df from changing.
        f_max = f_min + 3.0 * f_min + 10.0
        df = (f_max - f_min) / 4000
        _, far = swept_by_facets(R, lam, f_min, P, margin=2 * df)
        lo, hi = interval_by_facets(R, lam, P)
        far &= hi < f_max - 2 * df                 # the grid ends at f_max
        grid = swept_by_grid(R, lam, f_min, P[:, far], f_max)
        assert np.array_equal(got[far], grid), np.flatnonzero(got[far] != grid)[:5]
        assert 50 < far.sum() and 0 < grid.sum() < grid.size       # both answers occur
        assert got.any() and not got.all()


def test_far_along_the_ray_and_behind_it():
    """A point a thousand MDFs along the ray is in the swept set; its mirror image behind
    R is not, nor is R itself away from the ray."""
    R = Zonotope(np.array([0.5, -0.2]), np.array([[1.0, 0.3, 0.0], [0.2, 1.0, 0.4]]))
    lam = np.array([0.8, 0.6])
    S = SweptSetOracle.of(R, lam, 2.0)
    c = R.center
    pts = np.column_stack([c + 1000 * 2.0 * lam, c - 1000 * 2.0 * lam, c, c + 2.0 * lam, [np.nan, 0.0]])
    assert S.contains(pts).tolist() == [True, False, False, True, False]


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_shipped_sets_swept_membership_matches_facets(name, request):
    """The shipped R (8 and 3182 generators): oracle against the facet interval on
    residual-like points around every fault's swept set."""
    an = request.getfixturevalue("vehicle_analysis" if name == "vehicle" else "manip_analysis")
    rng = np.random.default_rng(7)
    for f in an.faults:
        P = _points(rng, an.R, f.direction, f.mdf, 2000)
        got = SweptSetOracle.of(an.R, f.direction, f.mdf).contains(P)
        exact, clear = swept_by_facets(an.R, f.direction, f.mdf, P, margin=1e-7 * f.mdf)
        assert np.array_equal(got[clear], exact[clear]), (f.label, np.flatnonzero(got[clear] != exact[clear])[:5])
        assert 0.05 < exact.mean() < 0.95, (f.label, exact.mean())


# ------------------------------------------------------------ the detector on simulated residuals
def independent_swept_decisions(R, faults, r):
    """Decision names of the swept rule from the facet interval: ``healthy`` in R, else
    the unique fault whose swept set holds ``r``, ``unknown`` (none), ``ambiguous`` (several)."""
    inside = R.contains(r.T, method="halfspace")
    member = {f.label: swept_by_facets(R, f.direction, f.mdf, r)[0] for f in faults if f.simulable}
    hits = sum(m.astype(int) for m in member.values())
    out = np.full(r.shape[1], "unknown", dtype=object)
    out[hits > 1] = "ambiguous"
    for lab, m in member.items():
        out[m & (hits == 1)] = lab
    out[inside] = "healthy"
    return out


def _check_swept(an, det, plan, n):
    counts, rec = simulate_block(plan, [det], SEED, n, record=True)
    c = counts[det.name]
    r = rec["r"]
    names = np.array(det.labels, dtype=object)
    for k in (plan.onset - 1, plan.onset + 1, plan.onset + 4, plan.steps - 1):
        want = independent_swept_decisions(an.R, an.faults, r[k])
        got = names[det.decide(r[k], det.inside(r[k]))]
        assert np.array_equal(got, want), (k, got[got != want][:5], want[got != want][:5])
    final = independent_swept_decisions(an.R, an.faults, r[-1])
    assert dict(zip(det.labels, map(int, c.final_decision))) == {lab: int(np.sum(final == lab)) for lab in det.labels}
    return final


@pytest.mark.parametrize("label, multiple", [("f1", 2.0), ("s1", 2.0), ("s2", 1.2)])
def test_vehicle_swept_decisions_match_recomputation(vehicle, vehicle_analysis, label, multiple):
    an = vehicle_analysis
    det = hybrid_detector(an)
    assert det.isolation == "swept"
    f = next(x for x in an.faults if x.label == label)
    plan = make_plan(vehicle.model, an, steps=40, fault=FaultInjection(f.kind, f.index, multiple * f.mdf))
    final = _check_swept(an, det, plan, 1500)
    assert label in set(final)
    if label.startswith("s"):
        assert "ambiguous" in set(final)         # s1 and s2 are 10 degrees apart


def test_manipulator_swept_decisions_match_recomputation(manipulator, manip_analysis):
    an = manip_analysis
    det = hybrid_detector(an)
    f = next(x for x in an.faults if x.label == "f2")
    plan = make_plan(manipulator.model, an, steps=300, fault=FaultInjection(f.kind, f.index, 2.0 * f.mdf))
    final = _check_swept(an, det, plan, 600)
    assert {"f2", "ambiguous"} <= set(final), set(final)


def test_recomputation_sees_rotated_swept_labels(vehicle, vehicle_analysis):
    """Negative control: the swept sets with each other's labels fail the recomputation."""
    an = vehicle_analysis
    det = hybrid_detector(an)
    rotated = replace(det, fault_labels=det.fault_labels[1:] + det.fault_labels[:1])
    f = an.faults[0]
    plan = make_plan(vehicle.model, an, steps=30, fault=FaultInjection(f.kind, f.index, 2.0 * f.mdf))
    with pytest.raises(AssertionError):
        _check_swept(an, rotated, plan, 300)


def test_at_mdf_rule_calls_twice_the_mdf_unknown(vehicle, vehicle_analysis):
    """Negative control: the at-MDF rule finds a fault at 2 x MDF in no faulty set
    (unknown); the swept rule on the same residuals names it."""
    an = vehicle_analysis
    swept, at = hybrid_detector(an), hybrid_detector(an, isolation="at-mdf")
    at = replace(at, name="at-mdf")
    f = next(x for x in an.faults if x.label == "f1")
    plan = make_plan(vehicle.model, an, steps=40, fault=FaultInjection(f.kind, f.index, 2.0 * f.mdf))
    c = simulate_block(plan, [swept, at], SEED, 2000, isolate=False)
    got = {name: dict(zip(swept.labels, map(int, c[name].final_decision))) for name in ("hybrid", "at-mdf")}
    assert got["at-mdf"]["unknown"] == 2000, got
    assert got["hybrid"]["f1"] == 2000, got


def test_swept_detector_needs_its_swept_sets(vehicle_analysis):
    det = hybrid_detector(vehicle_analysis)
    with pytest.raises(Exception, match=r'isolation "swept" needs one swept set per fault \(4\), got 0'):
        SetDetector(det.name, det.oracle, det.shifts, det.fault_labels)
    with pytest.raises(Exception, match=r"isolation must be one of swept, at-mdf, got 'sweep'"):
        SetDetector.from_sets("h", vehicle_analysis.R, vehicle_analysis.faults, isolation="sweep")
