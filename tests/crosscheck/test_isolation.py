"""Isolation at the MDF (18b, ``isolation="at-mdf"``) pinned down against an
independent recomputation (the swept rule is in ``test_swept_isolation.py``).

The engine's tallies and the detector's decisions are recomputed from the
recorded residuals with the zonotopes' own half-space test (not the fast
membership oracle the detector uses), and every decision is compared *by
label name*, so that a detector that permutes its labels cannot pass:

* membership of every residual in ``R`` and in each faulty set
  ``R + lambda_i f_i*`` (the ``faulty_set`` of the MDF record);
* the decision at every step: healthy / the unique faulty set / ``unknown``
  (in none) / ``ambiguous`` (in several);
* the first isolation step of every run and the final decision at ``K``;
* a hand-built one-dimensional case with overlapping faulty sets, by hand and
  through the engine.
"""
from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from fdsim.analysis import analyse
from fdsim.simulation.detectors import SetDetector
from fdsim.model.scenario import load_scenario
from fdsim.simulation.engine import FaultInjection, make_plan, simulate_block
from fdsim.methods.registry import hybrid_detector
from fdsim.sets.zonotope import Zonotope

SEED = np.random.SeedSequence(8_2024)


def independent_decisions(R: Zonotope, faulty: dict[str, Zonotope], r: np.ndarray) -> np.ndarray:
    """Decision names for residuals ``r`` (n_y, n) by the rule of (18b), from
    the sets' own membership test: ``healthy`` in ``R``; else the label of the
    unique faulty set containing ``r``; ``unknown`` in none; ``ambiguous`` in
    several."""
    inside = R.contains(r.T, method="halfspace")
    member = {lab: Z.contains(r.T, method="halfspace") for lab, Z in faulty.items()}
    hits = sum(m.astype(int) for m in member.values())
    out = np.full(r.shape[1], "unknown", dtype=object)
    out[hits > 1] = "ambiguous"
    for lab, m in member.items():
        out[m & (hits == 1)] = lab
    out[inside] = "healthy"
    return out


def _faulty_sets(an) -> dict[str, Zonotope]:
    """The faulty sets of (18b) as the MDF records give them, by fault label."""
    return {f.label: f.faulty_set for f in an.faults if f.simulable}


def _named(det, codes: np.ndarray) -> np.ndarray:
    return np.array(det.labels, dtype=object)[codes]


def _check_against_recomputation(an, det, plan, n):
    """Per-step decisions, first isolation and final decision of ``det`` on
    recorded runs equal the independent recomputation; returns the names of
    all decisions (K, n) for the caller's coverage checks."""
    counts, rec = simulate_block(plan, [det], SEED, n, record=True)
    c = counts[det.name]
    r = rec["r"]
    K, onset = plan.steps, plan.onset
    faulty = _faulty_sets(an)
    names = np.empty((K, n), dtype=object)
    for k in range(K):
        names[k] = independent_decisions(an.R, faulty, r[k])
        inside = det.inside(r[k])
        assert np.array_equal(inside, names[k] == "healthy"), k
        got = _named(det, det.decide(r[k], inside))
        assert np.array_equal(got, names[k]), (k, got[got != names[k]][:5], names[k][got != names[k]][:5])
    # Membership of each faulty set, as the detector's shifts give it.
    for j, lab in enumerate(det.fault_labels):
        for k in (onset, K - 1):
            own = det.oracle.contains_shifted(r[k], det.shifts[j])
            assert np.array_equal(own, faulty[lab].contains(r[k].T, method="halfspace")), (lab, k)
    # Final decision at K, by name.
    final = {lab: int(np.count_nonzero(names[-1] == lab)) for lab in det.labels}
    assert dict(zip(det.labels, map(int, c.final_decision))) == final
    # First isolation: the first faulty step whose decision is the injected fault.
    truth = plan.fault.label
    hit = names[onset:] == truth                                  # (K - onset, n)
    first = np.where(hit.any(axis=0), np.argmax(hit, axis=0), K - onset)
    assert np.array_equal(c.first_isolation, np.bincount(first, minlength=K - onset + 1))
    return names


@pytest.fixture(scope="module")
def vehicle_setup(vehicle, vehicle_analysis):
    return vehicle, vehicle_analysis, hybrid_detector(vehicle_analysis, isolation="at-mdf")


@pytest.fixture(scope="module")
def manipulator_setup(manipulator, manip_analysis):
    return manipulator, manip_analysis, hybrid_detector(manip_analysis, isolation="at-mdf")


@pytest.mark.parametrize("label, multiple", [("s1", 1.5), ("f1", 1.5), ("f2", 1.0)])
def test_vehicle_isolation_matches_recomputation(vehicle_setup, label, multiple):
    """s1 at 1.5 x MDF gives every outcome (isolated, the other sensor, unknown,
    ambiguous); f1 at 1.5 x MDF isolated or unknown; f2 at its MDF isolated."""
    sc, an, det = vehicle_setup
    f = next(x for x in an.faults if x.label == label)
    plan = make_plan(sc.model, an, steps=25, fault=FaultInjection(f.kind, f.index, multiple * f.mdf))
    names = _check_against_recomputation(an, det, plan, 1500)
    seen = set(names[-1])
    assert label in seen, seen
    if label == "s1":
        assert {"s1", "unknown", "ambiguous"} <= seen, seen


def test_manipulator_isolation_matches_recomputation(manipulator_setup):
    """f1 at its MDF: the runs end healthy, isolated as another fault, unknown and
    ambiguous (six faulty sets that overlap)."""
    sc, an, det = manipulator_setup
    f = next(x for x in an.faults if x.label == "f1")
    plan = make_plan(sc.model, an, steps=30, fault=FaultInjection(f.kind, f.index, f.mdf))
    names = _check_against_recomputation(an, det, plan, 600)
    assert {"unknown", "ambiguous"} <= set(names[-1]), set(names[-1])
    assert any(lab in set(names[-1]) for lab in det.fault_labels)


def test_recomputation_sees_rotated_labels(vehicle_setup):
    """Negative control: the recomputation tells a detector whose faulty sets
    carry each other's labels from the right one."""
    sc, an, det = vehicle_setup
    rotated = replace(det, fault_labels=det.fault_labels[1:] + det.fault_labels[:1])
    f = an.faults[0]
    plan = make_plan(sc.model, an, steps=25, fault=FaultInjection(f.kind, f.index, f.mdf))
    with pytest.raises(AssertionError):
        _check_against_recomputation(an, rotated, plan, 300)


# ------------------------------------------------------ one dimension
def _fault(label, shift):
    """A minimal fault record: unit direction times an MDF of ``|shift|``."""
    return SimpleNamespace(label=label, simulable=True, direction=np.array([np.sign(shift)]), mdf=abs(shift))


def test_one_dimensional_overlapping_faulty_sets_by_hand():
    """R = [-1, 1]; f1: R + 2.5 = [1.5, 3.5]; f2: R + 3 = [2, 4]; f3: R - 2.2 =
    [-3.2, -1.2].  f1 and f2 overlap on [2, 3.5]."""
    R = Zonotope(np.zeros(1), np.array([[1.0]]))
    det = SetDetector.from_sets("h", R, [_fault("f1", 2.5), _fault("f2", 3.0), _fault("f3", -2.2)],
                                isolation="at-mdf")
    cases = {0.0: "healthy", -1.0: "healthy", 1.2: "unknown", 1.7: "f1", 2.5: "ambiguous", 3.4: "ambiguous",
             3.8: "f2", 5.0: "unknown", -2.0: "f3", -1.1: "unknown", -3.5: "unknown"}
    r = np.array([list(cases)])
    got = _named(det, det.decide(r, det.inside(r)))
    assert list(got) == list(cases.values())
    faulty = {"f1": R + np.array([2.5]), "f2": R + np.array([3.0]), "f3": R + np.array([-2.2])}
    assert list(independent_decisions(R, faulty, r)) == list(cases.values())


def test_healthy_set_takes_precedence_over_faulty_sets():
    """A faulty set below its MDF overlaps R: a residual in R is healthy even
    when it also lies in that faulty set (no alarm, no isolation)."""
    R = Zonotope(np.zeros(1), np.array([[1.0]]))
    det = SetDetector.from_sets("h", R, [_fault("f1", 1.5)], isolation="at-mdf")          # [0.5, 2.5]
    r = np.array([[0.7, 1.0, 1.2, 2.6]])
    got = _named(det, det.decide(r, det.inside(r)))
    assert list(got) == ["healthy", "healthy", "f1", "unknown"]


def test_one_dimensional_engine_isolation(make_random_model):
    """n_y = 1: every faulty set lies on the one axis, so those on the same side
    overlap; the engine's tallies equal the recomputation and every outcome
    occurs."""
    rng = np.random.default_rng(31)
    model = make_random_model(rng, 2, 1, rho=0.5, n_wz=2, n_vz=1, n_wg=2, n_vg=1, n_f=3, n_s=1)
    an = analyse(model, 0.05)
    det = hybrid_detector(an, isolation="at-mdf")
    mdf = {f.label: f for f in an.faults}
    sides = {lab: np.sign(f.direction[0]) for lab, f in mdf.items()}
    same = [a for a in sides if a != "f1" and sides[a] == sides["f1"]]
    assert same, sides                                   # f1 overlaps another faulty set
    f = mdf["f1"]
    plan = make_plan(model, an, steps=20, fault=FaultInjection(f.kind, f.index, 1.3 * f.mdf))
    names = _check_against_recomputation(an, det, plan, 1500)
    seen = set(names[plan.onset:].ravel())
    assert {"ambiguous", "unknown"} <= seen, seen
    assert any(lab in seen for lab in det.fault_labels), seen
