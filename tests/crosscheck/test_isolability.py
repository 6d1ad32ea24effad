"""The isolability matrix against hand computation and an independent test of
disjointness.

``m_ij`` comes from a linear programme (:mod:`fdsim.analysis.isolability`).
Checked here:

* by hand: the square ``R = [-1, 1]^2`` with ``lambda_i = (1, 0)`` and
  ``lambda_j = (1, 1)`` (``m_ij = 4``, ``m_ji = 2``), and the line (opposite
  directions isolable from 0, equal ones never);
* in the plane, by the separating-axis theorem on support functions (no linear
  programme): ``R + lambda_i f`` and the swept set of ``j`` overlap just below
  ``m_ij`` and are disjoint just above it, for every pair of the shipped scenarios;
* negative control: just below ``m_ij`` the programme's witness point lies, by the
  zonotope's own half-space test and the facet interval, in both sets, and the
  detector calls it ``ambiguous``; just above there is no witness;
* parallel fault directions (the DC motor test plant) are never isolable, with a
  warning per pair, in Python and on the command line.
"""
from __future__ import annotations

import json
import math
import warnings
from dataclasses import FrozenInstanceError
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import fdsim
from fdsim.analysis.isolability import NeverIsolableWarning, isolability, min_isolable_magnitude, overlap_witness
from fdsim.cli import main
from fdsim.methods.registry import hybrid_detector
from fdsim.sets.zonotope import Zonotope

DATA = Path(__file__).resolve().parents[1] / "data"


_TABLES: dict = {}


def _facet_supports(R: Zonotope):
    """R's facet normals ``A`` (rows) with ``h_R(a)`` and ``h_R(-a)``, once per set."""
    key = id(R)
    if key not in _TABLES:
        A, _ = R.halfspaces()
        s = np.abs(A @ R.generators).sum(axis=1)
        _TABLES[key] = (R, A, A @ R.center + s, -(A @ R.center) + s)
    return _TABLES[key][1:]


def disjoint_by_separating_axis(R: Zonotope, lam_i, f, lam_j, g_min) -> bool:
    """Whether ``R + lam_i f`` and ``R + {lam_j g : g >= g_min}`` are disjoint, in the
    plane, by the separating-axis theorem: some edge normal ``a`` of either set has
    ``max_P a.x < min_S a.y`` (the swept set's edges are R's and two parallel to lam_j;
    ``min_S a.y`` is ``-inf`` where the ray runs along ``-a``)."""
    A, h_plus, h_minus = _facet_supports(R)
    perp = np.array([-lam_j[1], lam_j[0]])
    P = np.vstack([perp, -perp])
    sp = np.abs(P @ R.generators).sum(axis=1)
    A = np.vstack([A, P])
    h_plus = np.concatenate([h_plus, P @ R.center + sp])
    h_minus = np.concatenate([h_minus, -(P @ R.center) + sp])
    scale = float(np.abs(R.generators).sum()) + 1.0
    top_p = h_plus + f * (A @ lam_i)
    t = A @ lam_j
    usable = t >= -1e-15 * np.linalg.norm(A, axis=1) * np.linalg.norm(lam_j)
    bottom_s = -h_minus + g_min * np.maximum(t, 0.0)
    return bool(np.any(usable & (top_p < bottom_s - 1e-9 * scale)))


def test_a_line_that_misses_the_swept_set_is_isolable_at_once():
    """In three outputs the line lambda_i f can miss the swept set of j altogether:
    R = [-1, 1]^3, lambda_i = e1, lambda_j = e3 with MDF 3.  R - R = [-2, 2]^3 and the
    third coordinate of lambda_i f - lambda_j g is -g <= -3: never in it, so m_ij = 0,
    and no magnitude gives a witness point."""
    R = Zonotope(np.zeros(3), np.eye(3))
    li, lj = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    assert min_isolable_magnitude(R, li, lj, 3.0) == 0.0
    assert all(overlap_witness(R, li, lj, 3.0, f) is None for f in (0.0, 1.0, 10.0))
    # Negative control: with the MDF of j at 1, lambda_j g reaches the box and they overlap near f = 0.
    assert min_isolable_magnitude(R, li, lj, 1.0) == pytest.approx(2.0, abs=1e-9)


def test_square_by_hand():
    """R = [-1, 1]^2, lambda_i = (1, 0) (MDF 2), lambda_j = (1, 1) (MDF 2).  R - R = [-2, 2]^2:
    (f - g, -g) in it with g >= 2 forces g = 2 and f <= 4, so m_ij = 4; (f - g, f) with
    g >= 2 gives f <= 2, so m_ji = 2 (the MDF of j: isolated from its MDF on)."""
    R = Zonotope(np.zeros(2), np.eye(2))
    li, lj = np.array([1.0, 0.0]), np.array([1.0, 1.0])
    assert min_isolable_magnitude(R, li, lj, 2.0) == pytest.approx(4.0, abs=1e-9)
    assert min_isolable_magnitude(R, lj, li, 2.0) == pytest.approx(2.0, abs=1e-9)
    an = SimpleNamespace(R=R, faults=[
        SimpleNamespace(label="f1", direction=li, mdf=2.0, simulable=True),
        SimpleNamespace(label="f2", direction=lj, mdf=2.0, simulable=True)])
    iso = isolability(None, analysis=an)
    assert iso.isolation_magnitude("f1") == pytest.approx(4.0) and iso.isolation_magnitude("f2") == 2.0
    assert iso.isolable_at("f1", 4.01) and not iso.isolable_at("f1", 3.99)
    assert iso.pair("f1", "f2").min_isolable_mdf == pytest.approx(2.0)
    assert not disjoint_by_separating_axis(R, li, 3.9, lj, 2.0)
    assert disjoint_by_separating_axis(R, li, 4.1, lj, 2.0)
    with pytest.raises(FrozenInstanceError):
        iso.pairs = ()
    with pytest.raises(fdsim.SimulationError, match="fault must be one of f1, f2, got 'f3'"):
        iso.isolation_magnitude("f3")


def test_line_opposite_and_equal_directions():
    """n_y = 1, R = [-1, 1], MDF 2 each: an opposite direction is isolated from 0 on
    (f + g in [-2, 2] with g >= 2 needs f <= 0); the same direction never."""
    R = Zonotope(np.zeros(1), np.array([[1.0]]))
    assert min_isolable_magnitude(R, [1.0], [-1.0], 2.0) == pytest.approx(0.0, abs=1e-12)
    assert min_isolable_magnitude(R, [1.0], [3.0], 2.0 / 3.0) == math.inf


def _pairs_with_a_threshold(an, iso):
    mdf = {f.label: f for f in an.faults}
    return [(mdf[p.fault], mdf[p.against], p.min_isolable_magnitude) for p in iso.pairs
            if 0 < p.min_isolable_magnitude < math.inf]


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_threshold_by_separating_axis(name, request):
    an = request.getfixturevalue("vehicle_analysis" if name == "vehicle" else "manip_analysis")
    iso = isolability(None, analysis=an)
    pairs = _pairs_with_a_threshold(an, iso)
    assert len(pairs) >= (4 if name == "vehicle" else 12)
    for fi, fj, m in pairs:
        for x in (0.98, 0.5):
            assert not disjoint_by_separating_axis(an.R, fi.direction, x * m, fj.direction, fj.mdf), \
                (fi.label, fj.label, x)
        for x in (1.02, 2.0, 50.0):
            assert disjoint_by_separating_axis(an.R, fi.direction, x * m, fj.direction, fj.mdf), (fi.label, fj.label, x)
    # Pairs at 0: disjoint for every positive magnitude.
    zero = [p for p in iso.pairs if p.min_isolable_magnitude == 0]
    assert zero
    mdf = {f.label: f for f in an.faults}
    for p in zero:
        fi, fj = mdf[p.fault], mdf[p.against]
        assert disjoint_by_separating_axis(an.R, fi.direction, 0.05 * fi.mdf, fj.direction, fj.mdf), \
            (p.fault, p.against)


@pytest.mark.parametrize("name", ["vehicle", "manipulator"])
def test_below_the_threshold_a_witness_is_ambiguous(name, request):
    """Negative control of the analysis: just below m_ij a point lies in both sets (by
    independent membership tests) and the detector cannot isolate it; just above, none."""
    an = request.getfixturevalue("vehicle_analysis" if name == "vehicle" else "manip_analysis")
    iso = isolability(None, analysis=an)
    det = hybrid_detector(an)
    seen = 0
    for fi, fj, m in _pairs_with_a_threshold(an, iso):
        if 0.99 * m <= 1.02 * fi.mdf:
            continue                                  # the witness would lie in R (no alarm)
        f = 0.99 * m
        r = overlap_witness(an.R, fi.direction, fj.direction, fj.mdf, f)
        assert r is not None, (fi.label, fj.label)
        assert (an.R + fi.direction * f).contains(r[None, :], method="halfspace")[0]
        A, b = an.R.halfspaces()
        lam = fj.direction
        g = A @ lam
        e = A @ r - b
        lo = max([fj.mdf, *(e[g > 0] / g[g > 0])])
        hi = min([np.inf, *(e[g < 0] / g[g < 0])])
        assert lo <= hi * (1 + 1e-7) + 1e-12, (fi.label, fj.label, lo, hi)       # r in the swept set of j
        label = det.labels[int(det.decide(r[:, None], det.inside(r[:, None]))[0])]
        assert label == "ambiguous", (fi.label, fj.label, label)
        assert overlap_witness(an.R, fi.direction, fj.direction, fj.mdf, 1.01 * m) is None
        seen += 1
    assert seen >= 2


def test_parallel_faults_are_never_isolated():
    sc = fdsim.load_scenario(DATA / "dcmotor3.toml")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        iso = fdsim.isolability(sc)
    lines = [str(w.message) for w in caught if issubclass(w.category, NeverIsolableWarning)]
    assert lines == ["fault f1 can never be isolated from f2: their fault directions are parallel, so the faulty "
                     "set of f1 meets the swept set of f2 at every magnitude",
                     "fault f2 can never be isolated from f1: their fault directions are parallel, so the faulty "
                     "set of f2 meets the swept set of f1 at every magnitude"]
    assert [(p.fault, p.against) for p in iso.never_isolable] == [("f1", "f2"), ("f2", "f1")]
    assert iso.isolation_magnitude("f1") == math.inf and not iso.isolable_at("f1", 1e9)
    # s1 is 6 degrees from f1: isolable, but only far above its MDF.
    assert iso.pair("s1", "f1").isolable and iso.pair("s1", "f1").min_isolable_mdf > 5
    assert "isolability" in fdsim.__all__ and "Isolability" in fdsim.__all__


def test_nearly_parallel_is_finite_and_grows_as_the_angle_closes():
    R = Zonotope(np.zeros(2), np.array([[1.0, 0.3], [0.0, 1.0]]))
    li = np.array([1.0, 0.0])
    vals = [min_isolable_magnitude(R, li, np.array([1.0, t]), 1.0) for t in (1e-1, 1e-2, 1e-3)]
    assert all(math.isfinite(v) for v in vals) and vals[0] < vals[1] < vals[2]
    assert vals[2] > 100
    assert min_isolable_magnitude(R, li, np.array([1.0, 1e-12]), 1.0) == math.inf


def test_cli_mdf_writes_and_warns(tmp_path, capsys):
    assert main(["mdf", str(DATA / "dcmotor3.toml"), "--out", str(tmp_path), "--json"]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    rows = {(r["fault"], r["against"]): r for r in doc["isolability"]}
    assert rows[("f1", "f2")] == {"fault": "f1", "against": "f2", "min_isolable_magnitude": None,
                                  "min_isolable_mdf": None, "isolable": False}
    assert rows[("s1", "f1")]["isolable"] and rows[("s1", "f1")]["min_isolable_magnitude"] > 0
    assert doc["isolation_magnitude"]["f1"] is None
    warned = [line for line in cap.err.splitlines() if line.startswith("fdsim: warning: fault ")]
    assert len(warned) == 2 and "f1 can never be isolated from f2" in warned[0]
    csv = (tmp_path / "dcmotor3" / "isolability.csv").read_text().splitlines()
    assert csv[0] == ("fault,against,min_isolable_magnitude,min_isolable_mdf,isolable,isolation_magnitude,"
                      "isolation_magnitude_mdf")
    assert csv[1].startswith("f1,f2,inf,inf,False")
