"""Seeded statistical checks of swept-set isolation against the isolability analysis.

What the sets guarantee at steady state, for a fault ``i`` of magnitude ``f``
above its MDF (``r`` is in ``R + lambda_i f`` with probability >= 1 - alpha, (19b)):

* ``i`` is always a candidate there, so a wrong single fault or ``unknown`` is
  decided with probability <= alpha (*misattribution <= alpha*), at every
  magnitude above the MDF;
* above the isolation magnitude ``M_i = max(f_i*, max_j m_ij)`` no other swept set
  meets ``R + lambda_i f``, so the decision is ``i`` alone with probability
  >= 1 - alpha (*isolation failures <= alpha*).

Below ``M_i`` the isolation rate is *not* guaranteed to fall below 1 - alpha:
``R`` is a conservative box (P(r_g in R_g) = 0.97 at alpha = 0.05) and the
overlap with another swept set may hold little probability.  Measured at
0.9 M_i (seed 7, uniform): 99.8 % (vehicle s1), 99.9 % (s2), 99.9 % (manipulator
f3), 100 % for the rest.  So at 0.9 M_i only misattribution <= alpha is tested
here; that the set guarantee is lost below ``m_ij`` is shown by a witness point
in ``tests/crosscheck/test_isolability.py``.

Each verdict is a 99 % Clopper-Pearson interval against alpha
(:func:`fdsim.stats.check_rate`: ``holds`` when its upper end is <= alpha).  The
default run is sized down (one disturbance model, a few thousand runs); the slow
one takes every model, the adversary included, and 20000 runs.
"""
from __future__ import annotations

import numpy as np
import pytest

import fdsim
from fdsim.methods.registry import hybrid_detector
from fdsim.simulation.engine import FaultInjection, fault_transient, make_plan, simulate_block
from fdsim.stats import Verdict, check_rate

LEVEL = 0.99
STEPS = {"vehicle": 40, "manipulator": 300}


def _decisions(sc, an, det, label, magnitude, dist, runs, seed, record=False):
    f = next(x for x in an.faults if x.label == label)
    steps = STEPS[sc.name]
    assert fault_transient(sc.model, FaultInjection(f.kind, f.index, 1.0), steps, 10, f.direction) < 1e-3
    plan = make_plan(sc.model, an, steps=steps, disturbance=dist, fault=FaultInjection(f.kind, f.index, magnitude))
    out = simulate_block(plan, [det], np.random.SeedSequence([seed, sum(map(ord, label + dist))]), runs,
                         isolate=False, record=record)
    counts = out[0] if record else out
    d = dict(zip(det.labels, map(int, counts[det.name].final_decision)))
    return (d, out[1]["r"][-1]) if record else d


def _misattributed(d: dict, label: str) -> int:
    return sum(v for k, v in d.items() if k not in (label, "ambiguous"))


def _check_at_twice_the_mdf(sc, an, dists, runs, isolation="swept"):
    iso = fdsim.isolability(None, analysis=an, warn=False)
    det = hybrid_detector(an, isolation=isolation)
    alpha = an.alpha
    table = {}
    for f in an.faults:
        for dist in dists:
            d = _decisions(sc, an, det, f.label, 2.0 * f.mdf, dist, runs, 11)
            table[f.label, dist] = d
            mis = check_rate(_misattributed(d, f.label), runs, alpha, LEVEL)
            assert mis.verdict is Verdict.HOLDS, (f.label, dist, d)
            if iso.isolable_at(f.label, 2.0 * f.mdf):
                fail = check_rate(runs - d[f.label], runs, alpha, LEVEL)
                assert fail.verdict is Verdict.HOLDS, (f.label, dist, d)
            else:
                assert d["ambiguous"] > 0, (f.label, dist, d)        # the guarantee is gone
    return iso, table


def test_vehicle_at_twice_the_mdf(vehicle, vehicle_analysis):
    """f1 and f2 (34 degrees apart) are isolable at 2 x MDF and isolated in (nearly)
    every run (20000 runs, seed 11: f1 in all, f2 in all but one, which is unknown);
    s1 and s2 (10 degrees apart) are not: ambiguous in almost every run, isolated in
    under 1 %, misattributed in <= alpha."""
    iso, table = _check_at_twice_the_mdf(vehicle, vehicle_analysis, ("uniform",), 4000)
    assert [f for f in iso.mdf if iso.isolable_at(f, 2 * iso.mdf[f])] == ["f1", "f2"]
    for lab in ("f1", "f2"):
        assert table[lab, "uniform"][lab] >= 0.999 * 4000, table[lab, "uniform"]
    for lab in ("s1", "s2"):
        d = table[lab, "uniform"]
        assert d[lab] < 0.01 * 4000 and d["ambiguous"] > 0.98 * 4000, d


def test_at_mdf_rule_fails_the_check(vehicle, vehicle_analysis):
    """Negative control: under the at-MDF rule a fault at 2 x MDF is in no faulty set
    (unknown: misattributed in every run), so the same check fails on f1 at once."""
    with pytest.raises(AssertionError, match=r"\('f1', 'uniform'(.|\n)*violated"):
        _check_at_twice_the_mdf(vehicle, vehicle_analysis, ("uniform",), 1000, isolation="at-mdf")


def _facet_swept(A, b, lam, f_min, r):
    """Swept-set membership from the facets (independent of the detector's oracle)."""
    g = A @ lam
    e = A @ r - b[:, None]
    lo = np.max(e[g > 0] / g[g > 0, None], axis=0, initial=-np.inf)
    hi = np.min(e[g < 0] / g[g < 0, None], axis=0, initial=np.inf)
    return np.maximum(lo, f_min) <= hi


def test_vehicle_independent_recount(vehicle, vehicle_analysis):
    """The decisions at K recounted from the recorded residuals by the facet interval:
    f1 and f2 isolated in (nearly) 100 % of the runs at 2 x MDF, s1 and s2 in under 1 %."""
    an = vehicle_analysis
    det = hybrid_detector(an)
    A, b = an.R.halfspaces()
    for f in an.faults:
        _, r = _decisions(vehicle, an, det, f.label, 2.0 * f.mdf, "uniform", 4000, 12, record=True)
        member = np.array([_facet_swept(A, b, g.direction, g.mdf, r) for g in an.faults])
        outside = ~an.R.contains(r.T, method="halfspace")
        alone = outside & member[[g.label for g in an.faults].index(f.label)] & (member.sum(axis=0) == 1)
        rate = alone.mean()
        if f.label in ("f1", "f2"):
            assert rate >= 0.999, (f.label, rate)
        else:
            assert rate < 0.01, (f.label, rate)


def test_manipulator_at_twice_the_mdf(manipulator, manip_analysis):
    """No fault of the manipulator is isolable at 2 x MDF (its isolation magnitudes are
    3.5 to 10.8 x MDF): each is named or ambiguous, misattributed in <= alpha."""
    iso, _ = _check_at_twice_the_mdf(manipulator, manip_analysis, ("uniform",), 2000)
    assert not any(iso.isolable_at(f, 2 * iso.mdf[f]) for f in iso.mdf)


@pytest.mark.parametrize("name, label", [("vehicle", "s1"), ("vehicle", "s2"), ("manipulator", "f1"),
                                         ("manipulator", "s1")])
def test_above_and_below_the_isolation_magnitude(name, label, request):
    """At 1.1 M_i: isolation failures <= alpha.  At 0.9 M_i (above the MDF): only
    misattribution <= alpha is guaranteed, and holds."""
    sc = request.getfixturevalue(name)
    an = request.getfixturevalue("vehicle_analysis" if name == "vehicle" else "manip_analysis")
    iso = fdsim.isolability(None, analysis=an, warn=False)
    det = hybrid_detector(an)
    M = iso.isolation_magnitude(label)
    assert M > 1.2 * iso.mdf[label]                      # the threshold is set by another fault, not the MDF
    runs = 3000
    above = _decisions(sc, an, det, label, 1.1 * M, "uniform", runs, 13)
    assert check_rate(runs - above[label], runs, an.alpha, LEVEL).verdict is Verdict.HOLDS, above
    below = _decisions(sc, an, det, label, 0.9 * M, "uniform", runs, 13)
    assert check_rate(_misattributed(below, label), runs, an.alpha, LEVEL).verdict is Verdict.HOLDS, below


@pytest.mark.slow
@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_every_model_at_twice_and_at_the_isolation_magnitude(name, request):
    """Slow: every fault under every disturbance model (the adversary included) at
    2 x MDF, and at 1.1 M_i / 0.9 M_i, 20000 runs each."""
    sc = request.getfixturevalue(name)
    an = request.getfixturevalue("vehicle_analysis" if name == "vehicle" else "manip_analysis")
    _check_at_twice_the_mdf(sc, an, ("uniform", "vertex", "worst"), 20000)
    iso = fdsim.isolability(None, analysis=an, warn=False)
    det = hybrid_detector(an)
    for f in an.faults:
        M = iso.isolation_magnitude(f.label)
        for dist in ("uniform", "vertex", "worst"):
            above = _decisions(sc, an, det, f.label, 1.1 * M, dist, 20000, 14)
            assert check_rate(20000 - above[f.label], 20000, an.alpha, LEVEL).verdict is Verdict.HOLDS, \
                (f.label, dist, above)
            if 0.9 * M > 1.05 * f.mdf:
                below = _decisions(sc, an, det, f.label, 0.9 * M, dist, 20000, 14)
                assert check_rate(_misattributed(below, f.label), 20000, an.alpha, LEVEL).verdict \
                    is Verdict.HOLDS, (f.label, dist, below)
